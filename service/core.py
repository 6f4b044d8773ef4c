"""The service's state: one plant, the live controller, the active run and the run index.

Framework-free (no FastAPI here) so it can be driven from tests directly.
Every run ends through ``_finish``, which the loop calls after it has
already turned the motors off.
"""
from __future__ import annotations

import csv
import io
import math
import re
import secrets
import threading
import time
from dataclasses import asdict, dataclass, field
from datetime import datetime, UTC
from pathlib import Path

import numpy as np

from sim.gains import DiscreteGains
from sim.errors import SimError
from sim.metrics import response_metrics
from sim.params import table1
from sim.plants import make_plant
from sim.simulate import simulate_sampled
from sim.warmup import warm_up

from . import __version__
from .controller_state import ControllerState, JournalEntry
from .hardware import HardwareError, PlantConfig, make_hardware
from .loop import ControlLoop, LoopConfig, LoopEnd, Sample
from .recorder import McapRecorder, is_complete, read_messages, read_metadata, repair
from .settings import Settings
from .telemetry import TelemetryHub

RUN_ID = re.compile(r"^[0-9]{8}-[0-9]{6}-[0-9a-f]{6}$")
MAX_SAMPLES_KEPT = 2_000_000


class Conflict(Exception):
    """The request is valid but the service's state forbids it now (409)."""


class NotFoundError(Exception):
    pass


@dataclass
class RunRequest:
    phi0: float = math.radians(0.6)
    phi_dot0: float = 0.0
    duration: float | None = None
    fall_limit: float = math.radians(45.0)


@dataclass
class Run:
    id: str
    path: Path
    request: RunRequest
    plant: dict
    gains: dict
    sample_time: float
    u_limit: float | None
    started_at: float
    status: str = "running"             # running | ended
    end_reason: str | None = None
    end_message: str | None = None
    ended_at: float | None = None
    summary: dict = field(default_factory=dict)
    calibration: dict = field(default_factory=dict)
    loop: ControlLoop | None = None
    recorder: McapRecorder | None = None
    t: list = field(default_factory=list)
    phi: list = field(default_factory=list)
    u: list = field(default_factory=list)
    theta: list = field(default_factory=list)
    finished: threading.Event = field(default_factory=threading.Event)

    def info(self) -> dict:
        duration = (self.ended_at or time.time()) - self.started_at
        return {"id": self.id, "status": self.status, "started_at": self.started_at, "duration": duration,
                "end_reason": self.end_reason, "end_message": self.end_message, "plant": self.plant,
                "gains": self.gains, "sample_time": self.sample_time, "u_limit": self.u_limit,
                "request": asdict(self.request), "calibration": self.calibration, "summary": self.summary,
                "samples": len(self.t)}


class ServiceCore:
    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        warm_up()                        # compiled plant and law code loaded before any run's first tick
        self.runs_dir = Path(settings.runs_dir)
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        self.hub = TelemetryHub()
        self.hub.status_provider = self.status
        self.lock = threading.RLock()
        kind = settings.plant
        self.plant_config = PlantConfig(kind=kind, fidelity=settings.fidelity if kind == "sim" else "nxt")
        sample_time, u_limit = (0.1, 9.0) if kind == "sim" else (0.01, None)
        self.controller = ControllerState.default(self.plant_config.linear_model(), sample_time, u_limit)
        self.hardware = None
        self.active: Run | None = None
        self.runs: dict[str, dict] = {}
        self.rebuild_index()

    # -- plant ----------------------------------------------------------------------
    def plant_info(self) -> dict:
        return {"kind": self.plant_config.kind, "fidelity": self.plant_config.fidelity,
                "model": self.plant_config.model, "input_mode": self.plant_config.mode}

    def set_plant(self, config: PlantConfig) -> dict:
        with self.lock:
            if self.active is not None:
                raise Conflict("the plant can only be changed while no run is active")
            make_plant(config.fidelity if config.kind == "sim" else "nxt", model=config.linear_model(),
                       params=config.params(), input_mode=config.mode)     # validates the combination
            if self.hardware is not None:
                self.hardware.close()
                self.hardware = None
            self.plant_config = config
            # the +-9 limit is the paper's bound on the designed output (v); on an NXT the motor
            # voltage is limited by the battery in the plant itself
            self.controller.u_limit = 9.0 if config.kind == "sim" else None
            return self.plant_info()

    def _ensure_hardware(self):
        if self.hardware is None or getattr(self.hardware, "sample_time", None) != self.controller.sample_time:
            if self.hardware is not None:
                self.hardware.close()
            self.hardware = make_hardware(self.plant_config, self.controller.sample_time)
        return self.hardware

    # -- controller -----------------------------------------------------------------------
    def set_u_limit(self, u_limit: float | None) -> None:
        with self.lock:
            if self.active is not None:
                raise Conflict("the output limit can only be changed while no run is active")
            self.controller.u_limit = u_limit

    def change_gains(self, gains: DiscreteGains, sample_time: float, source: str, force: bool,
                     design: dict | None = None) -> JournalEntry:
        with self.lock:
            run = self.active
            if run is not None and abs(sample_time - run.sample_time) > 1e-12:
                raise Conflict(f"sample_time {sample_time} differs from the running loop's {run.sample_time} s; "
                               "stop the run to change the period")
            self.controller.propose(self.plant_config.linear_model(), gains, sample_time, force)
            entry = self.controller.commit(gains, sample_time, source, run.id if run else None, design)
            if run is not None and run.loop is not None:
                run.loop.request_gains(gains, {"type": "gains_changed", "entry": entry.id, "source": source,
                                               **asdict(gains)})
            else:
                self.hub.publish("controller", {"entry": entry.as_dict()})
            return entry

    def undo(self, force: bool) -> JournalEntry:
        with self.lock:
            target = self.controller.undo_target()
            if target is None:
                raise Conflict("there is no change to undo")
            return self.change_gains(DiscreteGains(**target.before), target.sample_time_before, "undo", force)

    # -- runs -----------------------------------------------------------------------------
    def start_run(self, request: RunRequest) -> dict:
        with self.lock:
            if self.active is not None:
                raise Conflict(f"run {self.active.id} is active; stop it first")
            hw = self._ensure_hardware()
            run_id = datetime.now(UTC).strftime("%Y%m%d-%H%M%S-") + secrets.token_hex(3)
            c = self.controller
            run = Run(run_id, self.runs_dir / f"{run_id}.mcap", request, self.plant_info(), asdict(c.gains),
                      c.sample_time, c.u_limit, time.time())
            try:
                run.calibration = hw.start(request.phi0, request.phi_dot0) or {}
            except HardwareError as exc:
                raise Conflict(str(exc)) from exc
            loop = ControlLoop(hw, c.gains, LoopConfig(c.sample_time, request.duration, c.u_limit, request.fall_limit),
                               on_sample=lambda s: self._on_sample(run, s),
                               on_event=lambda e: self._on_event(run, e),
                               on_end=lambda end: self._finish(run, end))
            run.loop = loop
            linear = self.plant_config.linear_model()
            meta = {"run": {"id": run_id, "started_at": run.started_at, "software": f"nxt-balance {__version__}",
                            "plant": run.plant, "request": asdict(request), "sample_time": run.sample_time,
                            "u_limit": run.u_limit},
                    "controller": {**run.gains, "design": c.design},
                    "model": {"preset": self.plant_config.model, "a21": linear.a21, "b2": linear.b2},
                    "calibration": run.calibration}
            params = self.plant_config.params()
            if params is not None:
                meta["parameters"] = {k: getattr(params, k) for k in ("g", "m", "R", "M", "H", "jm", "Rm", "Kb",
                                                                          "Kt", "n", "fm", "fw")} | params.derived()
            geometry_params = params or table1()
            run.recorder = McapRecorder(run.path, meta, time.time_ns(),
                                        geometry=(geometry_params.R, geometry_params.L))
            run.recorder.start()
            self.active = run
            self.runs[run_id] = run.info()
            # announced before the first sample exists, so no client clears it away
            self._on_event(run, {"type": "run_started", "k": 0, "t": 0.0, "message": f"run {run_id} started"})
            loop.start()
            return run.info()

    def stop_run(self, run_id: str, emergency: bool = False) -> dict:
        with self.lock:
            run = self.active
            if run is None or run.id != run_id:
                if run_id in self.runs:
                    raise Conflict(f"run {run_id} is not active")
                raise NotFoundError(run_id)
        return self._stop(run, emergency)

    def emergency_stop(self) -> dict:
        run = self.active
        if self.hardware is not None:
            self.hardware.motors_off()           # at once, from this thread, before the loop notices
        if run is None:
            return {"stopped": None, "motors": "off"}
        return self._stop(run, True)

    def _stop(self, run: Run, emergency: bool) -> dict:
        if emergency and self.hardware is not None:
            self.hardware.motors_off()
        run.loop.stop("emergency_stop" if emergency else "stopped",
                      "emergency stop" if emergency else "stopped by request")
        run.finished.wait(10)
        return run.info()

    def disturb(self, phi_dot_change: float) -> dict:
        run = self.active
        if run is None:
            raise Conflict("a push needs an active run")
        try:
            self.hardware.disturb(phi_dot_change)
        except (HardwareError, AttributeError) as exc:
            raise Conflict(str(exc)) from exc
        k = run.loop.k
        self._on_event(run, {"type": "push", "k": k, "t": k * run.sample_time,
                             "message": f"push of {phi_dot_change:+.3f} rad/s"})
        return {"k": k, "phi_dot_change": phi_dot_change}

    # -- loop callbacks (loop thread: hand off only) ------------------------------------------
    def _on_sample(self, run: Run, s: Sample) -> None:
        payload = {"k": s.k, "t": round(s.t, 6), "phi": s.phi, "phi_dot": s.phi_dot, "theta": s.theta,
                   "theta_dot": s.theta_dot, "u": s.u, "saturated": s.saturated}
        if s.gyro_raw is not None:
            payload["gyro_raw"] = s.gyro_raw
            payload["tacho_deg"] = s.tacho_deg
        if s.true_state is not None:
            payload.update(true_phi=s.true_state[0], true_phi_dot=s.true_state[1],
                           true_theta=s.true_state[2], true_theta_dot=s.true_state[3])
        self.hub.publish("sample", payload)
        rec = run.recorder
        rec.put("/pendulum/state", s.t, payload)
        timing = {"k": s.k, "t": s.t, "lateness": s.lateness, "period": s.period, "compute": s.compute,
                  "missed": s.missed}
        if s.round_trip is not None:
            timing["round_trip"] = s.round_trip
        rec.put("/pendulum/timing", s.t, timing)
        if len(run.t) < MAX_SAMPLES_KEPT:
            run.t.append(s.t)
            run.phi.append(s.true_state[0] if s.true_state else s.phi)
            run.u.append(s.u)
            run.theta.append(s.true_state[2] if s.true_state else s.theta)

    def _on_event(self, run: Run, event: dict) -> None:
        t = float(event.get("t", 0.0))
        self.hub.publish("event", {"run": run.id, **event})
        if run.recorder is None:
            return
        if event.get("type") == "gains_changed":
            run.recorder.put("/pendulum/controller", t, {k: event[k] for k in ("k", "t", "q0", "q1", "q2", "gamma")}
                             | {"source": event.get("source", "")})
            entry = next((e for e in self.controller.journal if e.id == event.get("entry")), None)
            if entry is not None:
                entry.k = event["k"]
        run.recorder.put("/pendulum/events", t, {"k": int(event.get("k", 0)), "t": t, "type": event["type"],
                                                 "message": str(event.get("message", event["type"]))})

    def _finish(self, run: Run, end: LoopEnd) -> None:
        """Loop thread, after motors off: summary, close the file, update the index."""
        run.status, run.end_reason, run.end_message, run.ended_at = "ending", end.reason, end.message, time.time()
        self._on_event(run, {"type": "run_ended", "k": end.k, "t": end.t,
                             "message": f"{end.reason}: {end.message}"})
        try:
            run.summary = self._summary(run)
        except Exception as exc:  # noqa: BLE001 - a summary failure must not lose the file
            run.summary = {"error": f"summary failed: {exc}"}
        rec = run.recorder
        rec.finish({"summary": {"end_reason": end.reason, "end_message": end.message, "ended_at": run.ended_at,
                                "metrics": run.summary, "dropped_records": rec.dropped}})
        if rec.failed:
            run.summary["recording"] = rec.failed
        run.status = "ended"
        with self.lock:
            self.runs[run.id] = run.info()
            if self.active is run:
                self.active = None
        self.hub.publish("status", self.status())
        run.finished.set()

    def _summary(self, run: Run) -> dict:
        t = np.array(run.t)
        if len(t) < 2:
            return {"measured": None, "predicted": None}
        fell = run.end_reason == "fell"
        measured = response_metrics(t, np.array(run.phi), np.array(run.u), np.array(run.theta), fell)
        measured["iae"] = float(measured["iae"])
        timing = run.loop.timing
        lat = np.array(timing.lateness) * 1e3
        measured["timing"] = {"ticks": timing.ticks, "missed": timing.missed, "priority": run.loop.priority,
                              "lateness_ms_p50": float(np.percentile(lat, 50)),
                              "lateness_ms_p99": float(np.percentile(lat, 99)), "lateness_ms_max": float(lat.max()),
                              "compute_ms_p99": float(np.percentile(np.array(timing.compute) * 1e3, 99))}
        predicted = None
        try:
            cfg = self.plant_config
            fidelity = cfg.fidelity if run.plant["kind"] == "sim" else "nxt"
            plant = make_plant(fidelity, model=cfg.linear_model(), params=cfg.params(), input_mode=cfg.mode)
            duration = min(float(t[-1]) + run.sample_time, 60.0)
            traj = simulate_sampled(plant, DiscreteGains(**run.gains), run.sample_time, duration,
                                    phi0=run.request.phi0, phi_dot0=run.request.phi_dot0, u_limit=run.u_limit,
                                    fall_limit=run.request.fall_limit)
            # compare like with like: the prediction at the same sample instants as the measurement
            idx = np.searchsorted(traj.t, traj.sample_t - 1e-9)
            predicted = response_metrics(traj.sample_t, traj.phi[idx], traj.sample_u, traj.theta[idx], traj.fell)
        except SimError as exc:
            predicted = {"error": str(exc)}
        return {"measured": measured, "predicted": predicted}

    # -- index, files --------------------------------------------------------------------------
    def rebuild_index(self) -> None:
        """Runs from the files; an unfinished file (a crash) is repaired and marked."""
        for path in sorted(self.runs_dir.glob("*.mcap")):
            run_id = path.stem
            if not RUN_ID.match(run_id):
                continue
            try:
                if not is_complete(path):
                    repair(path, {"summary": {"end_reason": "crashed", "end_message":
                                              "the service stopped without finishing this run; "
                                              "the file was repaired at start-up"}})
                meta = read_metadata(path)
            except Exception as exc:  # noqa: BLE001 - one bad file must not stop the service
                self.runs[run_id] = {"id": run_id, "status": "unreadable", "end_reason": "unreadable",
                                     "end_message": str(exc)}
                continue
            self.runs[run_id] = _info_from_metadata(run_id, meta)

    def run_path(self, run_id: str) -> Path:
        if not RUN_ID.match(run_id):
            raise ValueError("run id must look like 20261213-101500-a1b2c3")
        if run_id not in self.runs:
            raise NotFoundError(run_id)
        if self.active is not None and self.active.id == run_id:
            raise Conflict("the run is still recording; stop it to download its file")
        return self.runs_dir / f"{run_id}.mcap"

    def run_info(self, run_id: str) -> dict:
        if not RUN_ID.match(run_id):
            raise ValueError("run id must look like 20261213-101500-a1b2c3")
        with self.lock:
            if self.active is not None and self.active.id == run_id:
                return self.active.info()
            if run_id not in self.runs:
                raise NotFoundError(run_id)
            return self.runs[run_id]

    def csv_export(self, run_id: str) -> str:
        path = self.run_path(run_id)
        out = io.StringIO()
        cols = ["k", "t", "phi", "phi_dot", "theta", "theta_dot", "u", "saturated"]
        w = csv.DictWriter(out, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for _topic, _ns, msg in read_messages(path, ["/pendulum/state"]):
            w.writerow(msg)
        return out.getvalue()

    # -- status and shutdown ----------------------------------------------------------------------
    def status(self) -> dict:
        run = self.active
        last = run.loop.last_sample if run and run.loop else None
        timing = None
        if run is not None and run.loop is not None and run.loop.timing.ticks:
            lat = run.loop.timing.lateness[-500:]
            timing = {"ticks": run.loop.timing.ticks, "missed": run.loop.timing.missed,
                      "lateness_ms_p99_recent": float(np.percentile(np.array(lat) * 1e3, 99))}
        return {"plant": self.plant_info(), "run": run.info() if run else None, "controller": self.controller.as_dict(),
                "last_sample": last.as_dict() if last else None, "timing": timing,
                "clients": len(self.hub.clients)}

    def shutdown(self) -> None:
        run = self.active
        if self.hardware is not None:
            self.hardware.motors_off()
        if run is not None:
            run.loop.stop("shutdown", "the service is shutting down")
            run.finished.wait(10)
        if self.hardware is not None:
            self.hardware.close()


def _info_from_metadata(run_id: str, meta: dict[str, dict[str, str]]) -> dict:
    import json

    def load(d: dict[str, str]) -> dict:
        out = {}
        for k, v in d.items():
            try:
                out[k] = json.loads(v)
            except (ValueError, TypeError):
                out[k] = v
        return out
    run = load(meta.get("run", {}))
    summary = load(meta.get("summary", {}))
    started = run.get("started_at")
    ended = summary.get("ended_at")
    return {"id": run_id, "status": "ended", "started_at": started,
            "duration": (ended - started) if isinstance(ended, (int, float)) and isinstance(started, (int, float))
            else None,
            "end_reason": summary.get("end_reason", "crashed"), "end_message": summary.get("end_message"),
            "plant": run.get("plant"), "gains": load(meta.get("controller", {})),
            "sample_time": run.get("sample_time"), "u_limit": run.get("u_limit"), "request": run.get("request"),
            "calibration": load(meta.get("calibration", {})), "summary": summary.get("metrics", {})}
