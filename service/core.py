"""The service facade: the one plant, the live controller, the active run, the recorded runs.

Framework-free (no FastAPI here) so tests can drive it directly.  Its parts,
each with one job: hardware/ (the plant), controller_state (gains and their
journal), run_session (one run), run_store (files and index), modeling (model,
designs, previews), telemetry (the WebSocket hub).  Every run ends through
its session's finish, which the loop runs after it has turned the motors off.
"""
from __future__ import annotations

import threading
from typing import Any

from sim.gains import DiscreteGains
from sim.params import table1
from sim.warmup import warm_up

from . import __version__, modeling
from .controller_state import ControllerState, JournalEntry
from .errors import Conflict, NotFound, Unprocessable
from .hardware import Hardware, HardwareError, PlantConfig, make_hardware
from .records import RunInfo, RunRequest
from .run_session import ControllerSnapshot, RunSession
from .run_store import RunStore
from .schemas import DesignRequest, SimulateRequest
from .settings import Settings
from .telemetry import TelemetryHub

PAPER_U_LIMIT = 9.0        # the paper's bound on the designed output (v) on simulated plants


class ServiceCore:
    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        warm_up()                        # compiled plant and law code loaded before any run's first tick
        self.store = RunStore(settings.runs_dir)
        self.hub = TelemetryHub()
        self.hub.status_provider = self.status
        self.lock = threading.RLock()
        kind = settings.plant
        self.plant_config = PlantConfig(kind=kind, fidelity=settings.fidelity if kind == "sim" else "nxt")
        sample_time, u_limit = (0.1, PAPER_U_LIMIT) if kind == "sim" else (0.01, None)
        self.controller = ControllerState.default(self.plant_config.linear_model(), sample_time, u_limit)
        self.hardware: Hardware | None = None
        self.active: RunSession | None = None
        self.store.rebuild_index()

    # -- plant ----------------------------------------------------------------------------------
    def plant_info(self) -> dict[str, Any]:
        return self.plant_config.as_dict()

    def set_plant(self, config: PlantConfig) -> dict[str, Any]:
        with self.lock:
            if self.active is not None:
                raise Conflict("the plant can only be changed while no run is active")
            config.validate()
            if self.hardware is not None:
                self.hardware.close()
                self.hardware = None
            self.plant_config = config
            # on an NXT the motor voltage is limited by the battery in the plant itself
            self.controller.u_limit = PAPER_U_LIMIT if config.kind == "sim" else None
            return self.plant_info()

    def _ensure_hardware(self) -> Hardware:
        if self.hardware is None or self.hardware.sample_time != self.controller.sample_time:
            if self.hardware is not None:
                self.hardware.close()
            self.hardware = make_hardware(self.plant_config, self.controller.sample_time)
        return self.hardware

    # -- model, design, preview -------------------------------------------------------------------
    def model_info(self) -> dict[str, Any]:
        return modeling.model_info(self.plant_config, self.controller.sample_time)

    def design(self, body: DesignRequest) -> dict[str, Any]:
        out, gains = modeling.design(body)
        if body.apply:
            assert gains is not None           # modeling refuses apply for continuous designs
            out["applied"] = self.change_gains(gains, body.sample_time, "design", body.force, out).as_dict()
        return out

    def simulate(self, body: SimulateRequest) -> dict[str, Any]:
        c = self.controller
        return modeling.preview(self.plant_config, c.gains, c.sample_time, c.u_limit, body)

    # -- controller -----------------------------------------------------------------------------
    def set_u_limit(self, u_limit: float | None) -> None:
        with self.lock:
            if self.active is not None:
                raise Conflict("the output limit can only be changed while no run is active")
            self.controller.u_limit = u_limit

    def change_gains(self, gains: DiscreteGains, sample_time: float, source: str, force: bool,
                     design: dict[str, Any] | None = None) -> JournalEntry:
        with self.lock:
            run = self.active
            if run is not None and abs(sample_time - run.controller.sample_time) > 1e-12:
                raise Conflict(f"sample_time {sample_time} differs from the running loop's "
                               f"{run.controller.sample_time} s; stop the run to change the period")
            self.controller.propose(self.plant_config.linear_model(), gains, sample_time, force)
            entry = self.controller.commit(gains, sample_time, source, run.id if run else None, design)
            if run is not None:
                run.request_gains(gains, {"type": "gains_changed", "entry": entry.id, "source": source,
                                          **gains.as_dict()})
            else:
                self.hub.publish("controller", {"entry": entry.as_dict()})
            return entry

    def adjust(self, gain: str, percent: float, force: bool) -> JournalEntry:
        """One gain times (1 + percent/100), the paper's 3 % change of q0 as one call."""
        with self.lock:
            current = self.controller.gains.as_dict()
            current[gain] = current[gain] * (1 + percent / 100.0)
            return self.change_gains(DiscreteGains(**current), self.controller.sample_time, "adjust", force)

    def undo(self, force: bool) -> JournalEntry:
        with self.lock:
            target = self.controller.undo_target()
            if target is None:
                raise Conflict("there is no change to undo")
            return self.change_gains(DiscreteGains(**target.before), target.sample_time_before, "undo", force)

    # -- runs -----------------------------------------------------------------------------------
    def start_run(self, request: RunRequest, plant: PlantConfig | None = None,
                  gains: tuple[DiscreteGains, float, bool] | None = None) -> RunInfo:
        """Start a run, optionally on another plant and with other gains (as PUT /api/plant and
        PUT /api/controller would), all checked before anything changes."""
        with self.lock:
            if self.active is not None:
                raise Conflict(f"run {self.active.id} is active; stop it first")
            target = plant or self.plant_config
            if plant is not None:
                plant.validate()
            if gains is not None:
                self.controller.propose(target.linear_model(), gains[0], gains[1], gains[2])
            if not request.realtime:
                if request.duration is None:
                    raise Unprocessable("duration", "an offline run (realtime false) needs a duration")
                if target.kind != "sim":
                    raise Unprocessable("realtime", f"the {target.kind} plant keeps wall-clock time; "
                                                    "offline runs need a simulated plant")
            # everything checked: now change what was asked for
            if plant is not None:
                self.set_plant(plant)
            if gains is not None:
                self.change_gains(gains[0], gains[1], "put", gains[2])
            hw = self._ensure_hardware()
            c = self.controller
            run_id = self.store.new_id()
            session = RunSession(run_id, self.store.path(run_id), request, hw, self.plant_config,
                                 ControllerSnapshot(c.gains, c.sample_time, c.u_limit), self.hub,
                                 on_finished=self._run_finished, on_gains_applied=c.set_applied_at)
            geometry = self.plant_config.params() or table1()
            try:
                session.start(self._run_metadata(), (geometry.R, geometry.L))
            except HardwareError as exc:
                raise Conflict(str(exc)) from exc
            self.active = session
            return session.info()

    def _run_metadata(self) -> dict[str, dict[str, Any]]:
        linear = self.plant_config.linear_model()
        meta: dict[str, dict[str, Any]] = {
            "software": {"name": "nxt-balance", "version": __version__},
            "controller": {**self.controller.gains.as_dict(), "design": self.controller.design},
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
        self.hub.publish("status", self.status())

    def stop_run(self, run_id: str, emergency: bool = False) -> RunInfo:
        with self.lock:
            run = self.active
            if run is None or run.id != run_id:
                self.store.get(run_id)             # NotFound unless it is a finished run
                raise Conflict(f"run {run_id} is not active")
        return self._stop(run, emergency)

    def emergency_stop(self) -> dict[str, Any]:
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
                       "message": f"push of {phi_dot_change:+.3f} rad/s"})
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
        """The file of a finished run (409 while it is still recording)."""
        info = self.run_info(run_id)
        if info.status != "ended":
            raise Conflict("the run is still recording; stop it to download its file")
        return str(self.store.path(run_id))

    def csv_export(self, run_id: str) -> str:
        self.finished_run_path(run_id)
        return self.store.csv(run_id)

    def series(self, run_id: str, fields: list[str], max_points: int) -> dict[str, list[Any]]:
        self.finished_run_path(run_id)
        return self.store.series(run_id, fields, max_points)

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
                "controller": self.controller.as_dict(),
                "last_sample": last.model_dump(exclude_none=True) if last else None, "timing": timing,
                "clients": len(self.hub.clients)}

    def shutdown(self) -> None:
        run = self.active
        if self.hardware is not None:
            self.hardware.motors_off()
        if run is not None:
            run.stop("shutdown", "the service is shutting down")
            run.wait(10)
        if self.hardware is not None:
            self.hardware.close()


__all__ = ["Conflict", "NotFound", "RunRequest", "ServiceCore"]
