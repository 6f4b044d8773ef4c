"""The service facade: the one plant, the live controller, the active run, the recorded runs.

Framework-free (no FastAPI here) so tests can drive it directly.  Its parts,
each with one job: hardware/ (the plant), controller_state (gains and their
journal), run_session (one run), run_store (files and index), modeling (model,
designs, previews), telemetry (the WebSocket hub).  Every run ends through
its session's finish, which the loop runs after it has turned the motors off.
"""
from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any

from sim.balance import DEFAULT_DELAY, BalanceDesign, design_lqr, pid_closed_loop_poles, scaled
from sim.gains import DiscreteGains
from sim.params import table1
from sim.warmup import warm_up

from . import __version__, faults, modeling
from .compute_pool import ComputePool
from .controller_state import ControllerState, JournalEntry
from .errors import Conflict, NotFound, StorageFailure, Unprocessable, UnstableChange
from .hardware import Hardware, HardwareError, PlantConfig, make_hardware
from .recorder import RecordingError
from .records import RunInfo, RunRequest
from .run_session import ControllerSnapshot, RecordSink, RunSession, SinkFactory
from .run_store import RunStore
from .schemas import DesignRequest, SimulateRequest
from .settings import Settings
from .telemetry import TelemetryHub

MAX_OFFLINE_SAMPLES = 360_000   # one hour at 10 ms: a few seconds of computing
PAPER_U_LIMIT = 9.0        # the paper's bound on the designed output (v) on simulated plants


class ServiceCore:
    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        warm_up()                        # compiled plant and law code loaded before any run's first tick
        self.store = RunStore(settings.runs_dir)
        self.hub = TelemetryHub()
        self.compute = ComputePool()
        self.hub.status_provider = self.status
        self.lock = threading.RLock()
        kind = settings.plant
        self.plant_config = PlantConfig(kind=kind, fidelity=settings.fidelity if kind == "sim" else "nxt")
        sample_time, u_limit = (0.1, PAPER_U_LIMIT) if kind == "sim" else (0.01, None)
        balance = self._default_balance() if self.plant_config.sim_fidelity == "nxt" else None
        self.controller = ControllerState.default(self.plant_config.linear_model(), sample_time,
                                                  None if balance else u_limit, balance)
        self.hardware: Hardware | None = None
        self.active: RunSession | None = None
        self.measured_delay: float | None = None     # s, median read-to-write of the last NXT run
        self.estops = 0            # emergency stops so far: a start they interrupt must not go on
        self.closing = False       # set by shutdown: no run starts after it
        self.faults = faults.parse_cli(settings.faults)   # for the emulated brick (service/faults.py)
        # front ends beyond REST (Foxglove live): more sinks for each run's records, and who to tell when
        # the live controller changed
        self.sink_factories: list[SinkFactory] = []
        self.controller_listeners: list[Callable[[], None]] = []
        self.extras: dict[str, Callable[[], Any]] = {}         # more status: name -> what to show
        self.store.rebuild_index()

    # -- plant ----------------------------------------------------------------------------------
    def plant_info(self) -> dict[str, Any]:
        return self.plant_config.as_dict()

    @staticmethod
    def _default_balance() -> BalanceDesign:
        """What NXT plants start with: the balancing controller's default LQR design (docs/balance.md)."""
        return design_lqr(table1())

    def set_plant(self, config: PlantConfig) -> dict[str, Any]:
        """A new plant starts with its own default controller: the balancing controller on the `nxt`
        physics (emulated, real, or simulated at that fidelity), the paper's PID elsewhere."""
        with self.lock:
            if self.active is not None:
                raise Conflict("the plant can only be changed while no run is active")
            config.validate()
            if config.as_dict() == self.plant_config.as_dict() and config.extra == self.plant_config.extra:
                return self.plant_info()          # the same plant: keep its controller and output limit
            if self.hardware is not None:
                self.hardware.close()
                self.hardware = None
            self.plant_config = config
            c = self.controller
            if config.sim_fidelity == "nxt" and c.kind != "balance":
                c.commit_balance(self._default_balance(), "plant", None)
            elif config.sim_fidelity != "nxt" and c.kind == "balance":
                c.commit(c.gains, 0.1 if config.kind == "sim" else 0.01, "plant", None)
            # the +-9 bound is the paper's on the designed v; on an NXT the battery limits the volts
            c.u_limit = PAPER_U_LIMIT if config.kind == "sim" and c.kind == "pid" else None
        self._controller_changed()
        return self.plant_info()

    def get_faults(self) -> dict[str, Any]:
        return {"plant": self.plant_config.kind, **self.faults.model_dump()}

    def set_faults(self, spec: faults.FaultSpec) -> dict[str, Any]:
        """Faults for the emulated brick: applied at once during a run, else at the next start; an empty
        spec clears them (and plugs the brick back in)."""
        with self.lock:
            if self.plant_config.kind != "emulated":
                raise Conflict(f"faults are injected into the emulated brick; the plant is {self.plant_config.kind} "
                               "(PUT /api/plant {\"kind\": \"emulated\"} first)")
            self.faults = spec
            brick = getattr(self.hardware, "emulated", None)
            if brick is not None and (self.active is not None or not spec.active()):
                faults.apply(spec, brick)
            if self.active is not None:
                self.active.publish_event({"type": "faults", "k": self.active.k,
                                           "t": self.active.k * self.active.controller.sample_time,
                                           "message": f"faults injected: {spec.model_dump(exclude_defaults=True)}"})
            return self.get_faults()

    def _ensure_hardware(self) -> Hardware:
        """The plant's hardware at the controller's period; the balancing controller writes volts."""
        config = self.plant_config           # the balancer writes volts through any input mode
        hw = self.hardware
        if hw is None or hw.sample_time != self.controller.sample_time or hw.config != config:
            if hw is not None:
                hw.close()
            self.hardware = hw = make_hardware(config, self.controller.sample_time)
        return hw

    # -- model, design, preview -------------------------------------------------------------------
    def model_info(self) -> dict[str, Any]:
        return modeling.model_info(self.plant_config, self.controller.sample_time)

    def design(self, body: DesignRequest) -> dict[str, Any]:
        """Computed here, counted among the computations in flight (service/compute_pool.py): a design
        takes 2-5 ms (30 ms for a PID at T0 = 1 ms, its predicted response), in slices the loop
        preempts at the switch interval; a preview takes hundreds of ms and goes to the worker."""
        if body.kind == "balance":
            out, balance = self.compute.run(False, modeling.design_balance, body, self.plant_config,
                                            self.measured_delay)
            if body.apply:
                out["applied"] = self.change_balance(balance, "design", body.force).as_dict()
            return out
        out, gains = self.compute.run(False, modeling.design, body)
        if body.apply:
            assert gains is not None           # modeling refuses apply for continuous designs
            T = 0.1 if body.sample_time is None else body.sample_time
            out["applied"] = self.change_gains(gains, T, "design", body.force, out).as_dict()
        return out

    def _candidate(self, body: DesignRequest) -> BalanceDesign:
        """A balancing design asked for by a preview or an estimate, not applied."""
        if body.kind != "balance":
            raise Unprocessable("design", "previews and estimates of a candidate take a balancing design "
                                          "(kind balance); a PID candidate is previewed by its gains")
        if body.apply:
            raise Unprocessable("design", "a candidate is not applied here: use POST /api/design")
        return modeling.design_balance(body, self.plant_config, self.measured_delay)[1]

    def robustness(self, runs: int, duration: float, seed: int,
                   candidate: DesignRequest | None = None) -> dict[str, Any]:
        """Monte Carlo estimate of the live (or a candidate) balancing design on the nxt physics
        (sim/robustness.py)."""
        from sim import robustness
        with self.lock:
            c = self.controller
            if self.active is not None:
                raise Conflict("the estimate takes both cores for seconds: not while a run keeps its deadlines")
            if candidate is not None:
                design = self._candidate(candidate)
            elif c.kind != "balance" or c.balance is None:
                raise Conflict("the robustness estimate runs the balancing controller; the live one is the PID")
            else:
                design = c.balance
        return {"design": design.as_dict(),
                "robustness": robustness.estimate(design, runs=runs, duration=duration, seed=seed).as_dict()}

    def simulate(self, body: SimulateRequest) -> dict[str, Any]:
        """Computed in the compute process while a run is active (service/compute_pool.py)."""
        c = self.controller
        isolate = self.active is not None
        given = [k for k in ("q0", "q1", "q2", "gamma") if getattr(body, k) is not None]
        if body.design is not None:
            return self.compute.run(isolate, modeling.preview_balance, self.plant_config, self._candidate(body.design),
                                    c.u_limit, body)
        if c.kind == "balance" and c.balance is not None and not given:
            return self.compute.run(isolate, modeling.preview_balance, self.plant_config, c.balance, c.u_limit, body)
        return self.compute.run(isolate, modeling.preview, self.plant_config, c.gains, c.sample_time, c.u_limit,
                                body)

    # -- controller -----------------------------------------------------------------------------
    def set_u_limit(self, u_limit: float | None) -> None:
        with self.lock:
            if self.active is not None:
                raise Conflict("the output limit can only be changed while no run is active")
            self.controller.u_limit = u_limit
        self._controller_changed()

    def _controller_changed(self) -> None:
        for listener in self.controller_listeners:
            try:
                listener()
            except Exception:  # noqa: BLE001 - a front end's failure is not the change's
                pass

    def change_gains(self, gains: DiscreteGains, sample_time: float, source: str, force: bool,
                     design: dict[str, Any] | None = None) -> JournalEntry:
        """New PID gains (the kind becomes pid), checked on the loop that runs (``_check_pid``)."""
        with self.lock:
            run = self.active
            if run is not None and abs(sample_time - run.controller.sample_time) > 1e-12:
                raise Conflict(f"sample_time {sample_time} differs from the running loop's "
                               f"{run.controller.sample_time} s; stop the run to change the period")
            self._check_pid(self.plant_config, gains, sample_time, force)
            entry = self.controller.commit(gains, sample_time, source, run.id if run else None, design)
            if run is not None:
                run.request_gains(gains, {"type": "gains_changed", "entry": entry.id, "source": source,
                                          **gains.as_dict()})
            else:
                self.hub.publish("controller", {"entry": entry.as_dict()})
        self._controller_changed()
        return entry

    def _check_pid(self, plant: PlantConfig, gains: DiscreteGains, sample_time: float, force: bool) -> None:
        """Refuse (unless forced) PID gains whose loop on the plant that runs is unstable: the reduced
        model on simulated plants, the motor-driven nxt model with the link delay on NXT physics."""
        if plant.sim_fidelity != "nxt":
            self.controller.propose(plant.linear_model(), gains, sample_time, force)
            return
        delay = self.measured_delay if plant.kind != "sim" and self.measured_delay is not None else DEFAULT_DELAY
        poles = pid_closed_loop_poles(plant.params() or table1(), gains.q0, gains.q1, gains.q2, gains.gamma,
                                      sample_time, delay, output_in_volts=plant.mode == "volts")
        if not force and max(abs(z) for z in poles) >= 1.0:
            raise UnstableChange(poles)

    def change_balance(self, balance: BalanceDesign, source: str, force: bool) -> JournalEntry:
        """A new balancing design (the kind becomes balance), checked on the loop it will run in:
        the nxt model with motors, delay and estimator."""
        with self.lock:
            if self.plant_config.sim_fidelity != "nxt":
                raise Unprocessable("kind", "the balancing controller drives the motors in volts: it needs an "
                                            "NXT plant (emulated, nxt, or sim at fidelity nxt)")
            run = self.active
            T = balance.gains.sample_time
            if run is not None and abs(T - run.controller.sample_time) > 1e-12:
                raise Conflict(f"sample_time {T} differs from the running loop's {run.controller.sample_time} s; "
                               "stop the run to change the period")
            if not balance.stable and not force:
                raise UnstableChange(balance.closed_loop_poles)
            entry = self.controller.commit_balance(balance, source, run.id if run else None)
            if run is not None:
                run.request_gains(balance, {"type": "gains_changed", "entry": entry.id, "source": source,
                                            "kind": "balance", **balance.gains.as_dict()})
            else:
                self.hub.publish("controller", {"entry": entry.as_dict()})
        self._controller_changed()
        return entry

    def adjust(self, gain: str, percent: float, force: bool, source: str = "adjust") -> JournalEntry:
        """One gain of the live controller times (1 + percent/100): the paper's 3 % change of q0 as one call."""
        with self.lock:
            c = self.controller
            if c.kind == "balance" and c.balance is not None:
                params = self.plant_config.params() or table1()
                return self.change_balance(scaled(c.balance, gain, 1 + percent / 100.0, params), source, force)
            current = c.gains.as_dict()
            if gain not in current:
                raise Unprocessable("gain", f"the PID has no gain {gain!r}; its gains are {', '.join(current)}")
            current[gain] = current[gain] * (1 + percent / 100.0)
            return self.change_gains(DiscreteGains(**current), c.sample_time, source, force)

    def set_gain(self, gain: str, value: float, force: bool, source: str) -> JournalEntry:
        """One gain of the live controller set to ``value`` (Foxglove's Parameters panel), by the same
        checks and journal as every other change; the PID's gain exactly, the balancer's by scaling
        its design (sim.balance.scaled) as adjust does."""
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise Unprocessable(gain, f"must be a finite number; got {value!r}")
        with self.lock:
            c = self.controller
            current = c.live_gains
            if gain not in current:
                raise Unprocessable(gain, f"the live {c.kind} controller has no gain {gain!r}; its gains are "
                                          f"{', '.join(current)}")
            if c.kind == "balance" and c.balance is not None:
                if current[gain] == 0.0:
                    raise Unprocessable(gain, "is 0 in the live design: scale another gain, or redesign")
                params = self.plant_config.params() or table1()
                return self.change_balance(scaled(c.balance, gain, float(value) / current[gain], params), source,
                                           force)
            pid = c.gains.as_dict()
            pid[gain] = float(value)
            return self.change_gains(DiscreteGains(**pid), c.sample_time, source, force)

    def undo(self, force: bool) -> JournalEntry:
        with self.lock:
            target = self.controller.undo_target()
            if target is None:
                raise Conflict("there is no change to undo")
            if target.kind_before == "balance":
                assert target.design_before is not None
                return self.change_balance(target.design_before, "undo", force)
            return self.change_gains(DiscreteGains(**target.before), target.sample_time_before, "undo", force)

    # -- runs -----------------------------------------------------------------------------------
    def start_run(self, request: RunRequest, plant: PlantConfig | None = None,
                  gains: tuple[DiscreteGains, float, bool] | None = None) -> RunInfo:
        """Start a run, optionally on another plant and with other gains (as PUT /api/plant and
        PUT /api/controller would), all checked before anything changes."""
        with self.lock:
            if self.closing:
                raise Conflict("the service is shutting down")
            if self.active is not None:
                raise Conflict(f"run {self.active.id} is active; stop it first")
            target = plant or self.plant_config
            if plant is not None:
                plant.validate()
            if gains is not None:
                self._check_pid(target, *gains)
            if not request.realtime:
                if request.duration is None:
                    raise Unprocessable("duration", "an offline run (realtime false) needs a duration")
                samples = request.duration / self.controller.sample_time
                if samples > MAX_OFFLINE_SAMPLES:
                    raise Unprocessable("duration", f"an offline run is limited to {MAX_OFFLINE_SAMPLES} samples "
                                                    f"(it computes in the service's process); {request.duration} s "
                                                    f"at T0 = {self.controller.sample_time} s is {samples:.0f}")
                if target.kind != "sim":
                    raise Unprocessable("realtime", f"the {target.kind} plant keeps wall-clock time; "
                                                    "offline runs need a simulated plant")
            # everything checked: now change what was asked for
            if plant is not None:
                self.set_plant(plant)
            if gains is not None:
                self.change_gains(gains[0], gains[1], "put", gains[2])
            hw = self._ensure_hardware()
            brick = getattr(hw, "emulated", None)
            if brick is not None:
                faults.apply(self.faults, brick)        # times and counts from this start
            c = self.controller
            law = c.balance if c.kind == "balance" and c.balance is not None else c.gains
            run_id = self.store.new_id()
            session = RunSession(run_id, self.store.path(run_id), request, hw, self.plant_config,
                                 ControllerSnapshot(law, c.sample_time, c.u_limit), self.hub,
                                 on_finished=self._run_finished, on_gains_applied=c.set_applied_at,
                                 more_sinks=self._more_sinks, shadow=self.settings.shadow)
            geometry = self.plant_config.params() or table1()
            estops = self.estops
            try:
                session.start(self._run_metadata(), (geometry.R, geometry.L),
                              cancelled=lambda: self.estops != estops)
            except HardwareError as exc:
                raise Conflict(str(exc)) from exc
            except RecordingError as exc:
                raise StorageFailure(f"{exc}; the run did not start (set --runs-dir or NXT_BALANCE_RUNS_DIR "
                                     "to a writable directory with free space)") from exc
            self.active = session
            return session.info()

    def _more_sinks(self, t0_ns: int) -> list[RecordSink]:
        return [sink for factory in self.sink_factories for sink in factory(t0_ns)]

    def _run_metadata(self) -> dict[str, dict[str, Any]]:
        linear = self.plant_config.linear_model()
        meta: dict[str, dict[str, Any]] = {
            "software": {"name": "nxt-balance", "version": __version__},
            "controller": {"kind": self.controller.kind, **self.controller.live_gains,
                           "design": self.controller.design},
            "model": {"preset": self.plant_config.model, "a21": linear.a21, "b2": linear.b2}}
        params = self.plant_config.params()
        if params is not None:
            meta["parameters"] = {k: getattr(params, k) for k in ("g", "m", "R", "M", "H", "jm", "Rm", "Kb",
                                                                  "Kt", "n", "fm", "fw")} | params.derived()
        return meta

    def _run_finished(self, session: RunSession) -> None:
        """Loop thread, the run's file closed: index it and tell the clients."""
        with self.lock:
            self.store.put(session.info())
            if self.active is session:
                self.active = None
            timing = session.scheduler.timing if session.scheduler is not None else None
            if session.plant.kind in ("emulated", "nxt") and timing is not None and timing.compute:
                self.measured_delay = sorted(timing.compute)[len(timing.compute) // 2]
        self.hub.publish("status", self.status())

    def stop_run(self, run_id: str, emergency: bool = False) -> RunInfo:
        with self.lock:
            run = self.active
            if run is None or run.id != run_id:
                self.store.get(run_id)             # NotFound unless it is a finished run
                raise Conflict(f"run {run_id} is not active")
        return self._stop(run, emergency)

    def emergency_stop(self) -> dict[str, Any]:
        """Motors off now, from the caller's thread (no lock: never waits for a start or a request);
        final: the hardware drops every later write until a new run starts, and a start the stop
        interrupts (calibrating) is cancelled."""
        self.estops += 1
        run = self.active
        if self.hardware is not None:
            self.hardware.motors_off()           # at once, from this thread, before the loop notices
        if run is None:
            return {"stopped": None, "motors": "off"}
        return self._stop(run, True).model_dump()

    def _stop(self, run: RunSession, emergency: bool) -> RunInfo:
        if emergency and self.hardware is not None:
            self.hardware.motors_off()
        run.stop("emergency_stop" if emergency else "stopped", "emergency stop" if emergency else "stopped by request")
        run.wait(10)
        return run.info()

    def disturb(self, phi_dot_change: float) -> dict[str, Any]:
        run, hw = self.active, self.hardware
        if run is None or hw is None:
            raise Conflict("a push needs an active run")
        try:
            hw.disturb(phi_dot_change)
        except HardwareError as exc:
            raise Conflict(str(exc)) from exc
        k = run.k
        run.publish_event({"type": "push", "k": k, "t": k * run.controller.sample_time,
                           "phi_dot_change": phi_dot_change, "message": f"push of {phi_dot_change:+.3f} rad/s"})
        return {"k": k, "phi_dot_change": phi_dot_change}

    # -- recorded runs ------------------------------------------------------------------------------
    def run_info(self, run_id: str) -> RunInfo:
        with self.lock:
            if self.active is not None and self.active.id == run_id:
                return self.active.info()
        return self.store.get(run_id)

    def list_runs(self) -> list[RunInfo]:
        with self.lock:
            active = [self.active.info()] if self.active is not None else []
        known = {r.id: r for r in self.store.all()}
        known.update({r.id: r for r in active})
        return sorted(known.values(), key=lambda r: r.id, reverse=True)

    def finished_run_path(self, run_id: str) -> str:
        """The file of a finished run: 409 while it is still recording or when it is damaged, 404 when
        there is none (the recording failed before writing it)."""
        info = self.run_info(run_id)
        if info.status in ("running", "ending"):
            raise Conflict("the run is still recording; stop it to download its file")
        path = self.store.path(run_id)
        if not path.exists():
            raise NotFound(run_id, f"run {run_id} has no file: {info.recording_error or 'it was removed'}")
        if info.status == "unreadable":
            raise Conflict(f"the file of run {run_id} is damaged: {info.end_message}")
        return str(path)

    def csv_export(self, run_id: str) -> str:
        self.finished_run_path(run_id)
        return self.store.read(run_id, self.store.csv)

    def series(self, run_id: str, fields: list[str], max_points: int) -> dict[str, list[Any]]:
        self.finished_run_path(run_id)
        return self.store.read(run_id, lambda rid: self.store.series(rid, fields, max_points))

    # -- status and shutdown ------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        run = self.active
        timing = None
        last = None
        if run is not None and run.scheduler is not None:
            last = run.last_state
            tm = run.scheduler.timing
            if tm.ticks:
                recent = sorted(tm.lateness[-500:])
                timing = {"ticks": tm.ticks, "missed": tm.missed,
                          "lateness_ms_p99_recent": recent[min(len(recent) - 1, int(0.99 * len(recent)))] * 1e3}
        return {"plant": self.plant_info(), "run": run.info().model_dump() if run else None,
                "controller": self.controller.as_dict(), "measured_delay": self.measured_delay,
                "last_sample": last.model_dump(exclude_none=True) if last else None, "timing": timing,
                "clients": len(self.hub.clients), **{name: show() for name, show in self.extras.items()}}

    def shutdown(self, timeout: float = 5.0) -> None:
        """Motors off, the run ended and its file finished (within ``timeout``), no new run after."""
        self.closing = True
        run = self.active
        if self.hardware is not None:
            self.hardware.motors_off()
        if run is not None:
            run.stop("shutdown", "the service is shutting down")
            run.wait(timeout)
        if self.hardware is not None:
            self.hardware.close()
        self.compute.close()


__all__ = ["Conflict", "NotFound", "RunRequest", "ServiceCore"]
