"""The active run: starting one (everything checked first), stopping it, the emergency stop, a push, and
the read-to-write delay the last run on an NXT measured (the delay a design can take as "measured")."""
from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from sim.control.drive import DriveLimits
from sim.kinds.control_law import ControlLaw, LoopContext
from sim.physics.params import table1

from .. import __version__
from ..errors import Conflict, StorageFailure, Unprocessable
from ..hardware import Hardware, HardwareError, PlantConfig
from ..loop.process import LoopProcess
from ..records import RunInfo, RunRequest
from ..telemetry import TelemetryHub
from .recorder import RecordingError
from .session import ControllerSnapshot, LoopPlace, RecordSink, RunSession, SinkFactory
from .store import RunStore

MAX_OFFLINE_SAMPLES = 360_000   # one hour at 10 ms: a few seconds of computing
STOP_WAIT = 10.0                # s a stop waits for the run to finish its file


def run_metadata(plant: PlantConfig, law: ControlLaw) -> dict[str, dict[str, Any]]:
    """What a run's file says of the software, its controller and the model it ran on."""
    linear, params = plant.linear_model(), plant.params()
    return {"software": {"name": "nxt-balance", "version": __version__},
            "controller": {"kind": law.kind, **law.gains(), "design": law.describe()},
            "model": {"preset": plant.model, "a21": linear.a21, "b2": linear.b2},
            **({"parameters": params.as_record()} if params is not None else {})}


class RunManager:
    def __init__(self, store: RunStore, hub: TelemetryHub, shadow: bool = True, loop_process: bool = False) -> None:
        self.store, self.hub, self.shadow = store, hub, shadow
        # realtime runs loop in a process of their own (service/loop/process.py), else on a thread of this one
        self.loop_process: LoopProcess | None = LoopProcess() if loop_process else None
        self.loop_place: Callable[[], LoopPlace | None] = lambda: None   # set by the core (it knows the plant)
        self.active: RunSession | None = None
        self.measured_delay: float | None = None     # s, median read-to-write of the last NXT run
        self.estops = 0            # emergency stops so far: a start they interrupt must not go on
        self.closing = False       # set by shutdown: no run starts after it
        self.sink_factories: list[SinkFactory] = []  # front ends beyond REST (Foxglove live) take records too
        self.on_finished: Callable[[RunSession], None] | None = None
        self.lock = threading.RLock()
        self.drive_limits = DriveLimits()          # each new run's (service/domain/driving.py sets it)
        store.active_info = self.info

    # -- checks (before anything changes) -----------------------------------------------------------
    def check_startable(self) -> None:
        if self.closing:
            raise Conflict("the service is shutting down")
        if self.active is not None:
            raise Conflict(f"run {self.active.id} is active; stop it first")

    def check_request(self, request: RunRequest, plant: PlantConfig, sample_time: float) -> None:
        """An offline run (simulated time) needs a duration, a simulated plant and a bounded size."""
        if request.realtime:
            return
        if request.duration is None:
            raise Unprocessable("duration", "an offline run (realtime false) needs a duration")
        samples = request.duration / sample_time
        if samples > MAX_OFFLINE_SAMPLES:
            raise Unprocessable("duration", f"an offline run is limited to {MAX_OFFLINE_SAMPLES} samples (it "
                                            f"computes in the service's process); {request.duration} s at "
                                            f"T0 = {sample_time} s is {samples:.0f}")
        if plant.kind != "sim":
            raise Unprocessable("realtime", f"the {plant.kind} plant keeps wall-clock time; offline runs need a "
                                            "simulated plant")

    def check_idle(self, what: str) -> None:
        if self.active is not None:
            raise Conflict(f"{what} only while no run is active")

    # -- start, stop, push ------------------------------------------------------------------------
    def start(self, request: RunRequest, hw: Hardware, plant: PlantConfig, ctx: LoopContext, law: ControlLaw,
              u_limit: float | None, on_law_applied: Callable[[int, int], None],
              law_changes: tuple[tuple[int, ControlLaw, dict[str, Any]], ...] = (),
              metadata: dict[str, dict[str, Any]] | None = None) -> RunInfo:
        """Calibrate, record and run (the caller checked with ``check_startable`` and ``check_request``); the
        file's metadata is ``run_metadata``'s with ``metadata`` over it."""
        metadata = {**run_metadata(plant, law), **(metadata or {})}
        geometry = plant.params() or table1()          # the odometry's wheel radius and half track
        with self.lock:
            run_id = self.store.new_id()
            session = RunSession(run_id, self.store.path(run_id), request, hw, plant, ctx,
                                 ControllerSnapshot(law, u_limit), self.hub, on_finished=self._finished,
                                 on_gains_applied=on_law_applied, more_sinks=self._more_sinks, shadow=self.shadow,
                                 loop_place=self.loop_place() if request.realtime else None)
            session.law_changes = law_changes
            session.drive_limits = self.drive_limits
            estops = self.estops
            try:
                session.start(metadata, (geometry.R, geometry.L), cancelled=lambda: self.estops != estops)
            except HardwareError as exc:
                raise Conflict(str(exc)) from exc
            except RecordingError as exc:
                raise StorageFailure(f"{exc}; the run did not start (set --runs-dir or NXT_BALANCE_RUNS_DIR "
                                     "to a writable directory with free space)") from exc
            self.active = session           # listed before any client hears of it (run_started)
            if self.estops != estops:       # an emergency stop after calibrating: the run ends at its first tick
                session.stop("emergency_stop", "an emergency stop arrived while the run was starting")
            session.go()
            return session.info()

    def request_law(self, law: ControlLaw, event: dict[str, Any]) -> bool:
        """Hand a change to the active run (applied at its next sample); False if none is active."""
        run = self.active
        if run is None:
            return False
        run.request_law(law, event)
        return True

    def stop(self, run_id: str, emergency: bool = False, hw: Hardware | None = None) -> RunInfo:
        run = self.active
        if run is None or run.id != run_id:
            self.store.get(run_id)             # NotFound unless it is a finished run
            raise Conflict(f"run {run_id} is not active")
        return self._stop(run, emergency, hw)

    def emergency_stop(self, hw: Hardware | None) -> dict[str, Any]:
        """Motors off now, from the caller's thread (no lock: never waits for a start or a request);
        final: the hardware drops every later write until a new run starts, and a start the stop
        interrupts (calibrating) is cancelled."""
        self.estops += 1
        run = self.active
        if run is None:
            if hw is not None:
                hw.motors_off()
            return {"stopped": None, "motors": "off"}
        return self._stop(run, True, hw).model_dump()   # motors off first, from this thread, then the end

    def _stop(self, run: RunSession, emergency: bool, hw: Hardware | None) -> RunInfo:
        if emergency:
            run.motors_off()
        run.stop("emergency_stop" if emergency else "stopped", "emergency stop" if emergency else "stopped by request")
        run.wait(STOP_WAIT)
        return run.info()

    def push(self, hw: Hardware | None, phi_dot_change: float) -> dict[str, Any]:
        run = self.active
        if run is None or hw is None:
            raise Conflict("a push needs an active run")
        try:
            k = run.push(phi_dot_change)
        except HardwareError as exc:
            raise Conflict(str(exc)) from exc
        run.publish_event({"type": "push", "k": k, "t": k * run.controller.sample_time,
                           "phi_dot_change": phi_dot_change, "message": f"push of {phi_dot_change:+.3f} rad/s"})
        return {"k": k, "phi_dot_change": phi_dot_change}

    def publish_event(self, event: dict[str, Any]) -> None:
        run = self.active
        if run is not None:
            run.publish_event({"k": run.k, "t": run.k * run.controller.sample_time, **event})

    # -- what it shows ------------------------------------------------------------------------------
    def info(self) -> RunInfo | None:
        run = self.active
        return run.info() if run is not None else None

    def status(self) -> dict[str, Any]:
        run = self.active
        timing = last = None
        if run is not None and run.runner is not None:
            state = run.last_state
            last = state.model_dump(exclude_none=True) if state is not None else None
            tm = run.runner.timing
            if tm.ticks:
                timing = {"ticks": tm.ticks, "missed": tm.missed,
                          "lateness_ms_p99_recent": tm.lateness_ms(99, recent=500)}
        loop = self.loop_process
        return {"run": run.info().model_dump() if run is not None else None, "measured_delay": self.measured_delay,
                "last_sample": last, "timing": timing,
                "loop": {"place": "process", "pid": loop.pid} if loop is not None else {"place": "thread"}}

    def shutdown(self, hw: Hardware | None, timeout: float) -> None:
        """Motors off, the run ended and its file finished (within ``timeout``), no new run after."""
        self.closing = True
        run = self.active
        if run is not None:
            run.motors_off()
            run.stop("shutdown", "the service is shutting down")
            run.wait(timeout)
        elif hw is not None:
            hw.motors_off()
        if self.loop_process is not None:
            self.loop_process.close()

    # -- the loop's thread, the run's file closed --------------------------------------------------------
    def _more_sinks(self, t0_ns: int) -> list[RecordSink]:
        return [sink for factory in self.sink_factories for sink in factory(t0_ns)]

    def _finished(self, session: RunSession) -> None:
        with self.lock:
            self.store.put(session.info())
            if self.active is session:
                self.active = None
            timing = session.runner.timing if session.runner is not None else None
            if session.plant.kind in ("emulated", "nxt") and timing is not None and timing.compute:
                self.measured_delay = timing.compute_median()
        if self.on_finished is not None:
            self.on_finished(session)
