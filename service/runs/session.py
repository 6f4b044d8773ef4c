"""One run: its hardware start, control step and scheduler, its recording and telemetry, its end and summary.

Everything a tick produces goes out through the record contract (service/records/):
each record is serialized once and the same text goes to the MCAP file and to the
WebSocket hub.  The loop thread only hands off; it never waits for a consumer.
"""
from __future__ import annotations

import json
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from sim.control.drive import DriveLimits
from sim.kinds.control_law import ControlLaw, LoopContext
from sim.studies.model_check.trust import floor_counts

from ..hardware import Hardware, HardwareError, PlantConfig
from ..loop import Clock, LoopEnd, SimulatedClock, StepConfig, Tick, TickTiming, WallClock
from ..loop.process import LoopProcess, ProcessRun
from ..loop.thread_run import ThreadRun
from ..loop.worker import RunSpec
from ..records import (
    ControllerRecord,
    EventRecord,
    ModelTrustRecord,
    RunInfo,
    RunRequest,
    StateRecord,
    TimingRecord,
    log_time_ns,
    to_json,
    visual,
)
from ..telemetry import TelemetryHub
from .recorder import McapRecorder, RecordingError
from .shadow import ShadowRunner
from .store import END_RECORD, START_RECORD, info_metadata
from .summary import summarize
from .trust import TrustRunner


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def _pose(state: StateRecord) -> tuple[float, float, float] | None:
    """Where the 3D view puts the robot: its true pose where the plant knows it, else the tachos' odometry."""
    if state.true_x is not None and state.true_y is not None and state.true_yaw is not None:
        return state.true_x, state.true_y, state.true_yaw
    if state.x is not None and state.y is not None and state.heading is not None:
        return state.x, state.y, state.heading
    return None


MAX_SAMPLES_KEPT = 2_000_000       # for the summary; about 64 MB at the most
SCENE_REPEAT_S = 1.0               # /scene again every second: a viewer that joins mid-run sees the robot


class RecordSink(Protocol):
    """Where a run's records go: the MCAP recorder, the Foxglove live server.  Hands off, never blocks."""

    def put(self, topic: str, t: float, text: str) -> None: ...


# given the run's start (unix ns), the sinks besides the file that take its records
SinkFactory = Callable[[int], list[RecordSink]]


@dataclass
class ControllerSnapshot:
    """The live controller when the run starts: its law (any kind) and the output limit."""

    law: ControlLaw
    u_limit: float | None

    @property
    def sample_time(self) -> float:
        return self.law.sample_time


@dataclass
class LoopPlace:
    """Where a realtime run's loop runs: the loop's own process, and what it needs of the service's plant."""

    process: LoopProcess
    brick: tuple[str, bytes] | None          # the emulated brick's process
    motors_off_through_link: Callable[[], None]    # after the loop's process died


class RunSession:
    def __init__(self, run_id: str, path: Path, request: RunRequest, hardware: Hardware, plant: PlantConfig,
                 ctx: LoopContext, controller: ControllerSnapshot, hub: TelemetryHub,
                 on_finished: Callable[[RunSession], None],
                 on_gains_applied: Callable[[int, int], None], more_sinks: SinkFactory | None = None,
                 shadow: bool = True, loop_place: LoopPlace | None = None) -> None:
        self.id, self.path, self.request = run_id, path, request
        self.hw, self.plant, self.ctx, self.controller, self.hub = hardware, plant, ctx, controller, hub
        self.on_finished, self.on_gains_applied = on_finished, on_gains_applied
        self.started_at = time.time()
        self.status = "running"
        self.end: LoopEnd | None = None
        self.calibration: dict[str, Any] = {}
        self.summary: dict[str, Any] = {}
        self.finished = threading.Event()
        self._t: list[float] = []
        self._phi: list[float] = []
        self._u: list[float] = []
        self._theta: list[float] = []
        self.gain_changes: list[dict[str, Any]] = []      # as applied, in order (the run's gain history)
        self.recorder: McapRecorder | None = None
        self.more_sinks = more_sinks
        self.shadow_enabled = shadow
        self.shadow: ShadowRunner | None = None
        self.trust: TrustRunner | None = None
        self._laws: dict[int, ControlLaw] = {}       # journal entry -> the law it asked for (for the shadow)
        self._gap_max = 0.0
        self.sinks: list[RecordSink] = []
        self.geometry: tuple[float, float] | None = None      # (R, L) for /tf and /scene
        self.t0_ns = 0
        self._last_tf_t: float | None = None
        self._last_scene_t: float | None = None
        self.loop_place = loop_place if request.realtime else None    # offline runs: in this process
        self.law_changes: tuple[tuple[int, ControlLaw, dict[str, Any]], ...] = ()    # a replay's, at their samples
        self.runner: ThreadRun | ProcessRun | None = None
        self.drive_limits = DriveLimits()

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self, extra_metadata: dict[str, dict[str, Any]], geometry: tuple[float, float],
              cancelled: Callable[[], bool] = lambda: False) -> None:
        """Calibrate (HardwareError if that fails: nothing has started), then open the recording; ``go``
        runs it.  ``cancelled`` is asked after calibrating: an emergency stop meanwhile ends the start there."""
        c, r = self.controller, self.request
        clock: Clock = WallClock() if r.realtime else SimulatedClock()
        place = self.loop_place
        if place is not None:
            spec = RunSpec(self.plant, c.sample_time, c.law, c.u_limit, r.duration, r.fall_limit, r.phi0, r.phi_dot0,
                           place.brick, str(self.path), os.getpid(), r.excitation, self.drive_limits)
            self.runner = ProcessRun(place.process, spec, on_sample=self._on_tick, on_event=self.publish_event,
                                     on_end=self._finish, on_crash=place.motors_off_through_link)
        else:
            self.runner = ThreadRun(self.hw, c.law, StepConfig(c.sample_time, r.duration, c.u_limit, r.fall_limit,
                                                               excitation=r.excitation, pushes=r.pushes,
                                                               law_changes=self.law_changes,
                                                               drive_limits=self.drive_limits, drives=r.drives),
                                    clock, r.phi0, r.phi_dot0, on_sample=self._on_tick, on_event=self.publish_event,
                                    on_end=self._finish)
        self.calibration = self.runner.prepare()
        if cancelled():
            self.runner.motors_off()
            raise HardwareError("emergency_stop", "an emergency stop arrived while the run was starting")
        metadata = {START_RECORD: info_metadata(self.info()), **extra_metadata, "calibration": self.calibration}
        self.geometry, self.t0_ns = geometry, clock.unix_ns()
        self.recorder = McapRecorder(self.path, metadata, self.t0_ns, visual=True,
                                     block_when_full=not self.request.realtime, on_failure=self._recording_failed)
        try:
            self.recorder.start()
        except RecordingError:
            self.runner.motors_off()
            raise
        self.sinks = [self.recorder, *(self.more_sinks(self.t0_ns) if self.more_sinks is not None else [])]
        if self.shadow_enabled and self.request.excitation is None:     # (the design model knows no excitation)
            r = self.request
            self.shadow = ShadowRunner(c.law, self.ctx, c.u_limit, (r.phi0, r.phi_dot0, 0.0, 0.0), self._emit_shadow)
            self.shadow.start()
        self.trust = self._model_trust()
        if self.trust is not None:
            self.trust.start()

    def _model_trust(self) -> TrustRunner | None:
        """The model-trust fit (service/runs/trust.py) on an NXT plant (emulated or real) standing on its wheels (not
        the motor test's lying robot).  Not on the simulated plant: it is the profile, its model exact by making."""
        r, params = self.request, self.ctx.params
        if not self.shadow_enabled or params is None or self.plant.kind == "sim" or \
                (r.excitation is not None and r.excitation.open_loop):
            return None
        profile = self.plant.profile
        return TrustRunner(params, profile.values["gyro_scale"] * float(profile.wiring.gyro_sign),
                           self.controller.sample_time, floor_counts(float(profile.values["gyro_noise"])),
                           self._emit_trust, command_is_volts=self.controller.law.outputs_volts)

    def go(self) -> None:
        """Announce the run (before its first sample exists, so no client clears that away) and start the
        loop.  Separate from ``start``: whoever lists runs must know this one before a client hears of it."""
        assert self.runner is not None
        self.publish_event({"type": "run_started", "k": 0, "t": 0.0, "message": f"run {self.id} started"})
        self.runner.go()

    def stop(self, reason: str, message: str) -> None:
        if self.runner is not None:
            self.runner.stop(reason, message)

    def motors_off(self) -> None:
        """At once, from the caller's thread (an emergency stop): in the loop's process if it runs there."""
        if self.runner is not None:
            self.runner.motors_off()
        else:
            self.hw.motors_off()

    def push(self, phi_dot_change: float) -> int:
        """The robot pushed (the emulated brick or a simulation); the sample index it landed at."""
        if self.runner is None:
            raise HardwareError("not_running", "a push needs an active run")
        return self.runner.push(phi_dot_change)

    def drive(self, speed: float, turn: float) -> None:
        """A drive command (checked by service/domain/driving.py) to the loop: taken at its next sample."""
        if self.runner is None:
            raise HardwareError("not_running", "a drive command needs an active run")
        self.runner.drive(speed, turn)

    def set_drive_limits(self, limits: DriveLimits) -> None:
        self.drive_limits = limits
        if self.runner is not None:
            self.runner.set_drive_limits(limits)

    def wait(self, timeout: float) -> bool:
        return self.finished.wait(timeout)

    def request_law(self, law: ControlLaw, event: dict[str, Any]) -> None:
        if event.get("entry") is not None:
            self._laws[int(event["entry"])] = law
        if self.runner is not None:
            self.runner.request_law(law, event)

    @property
    def k(self) -> int:
        return self.runner.k if self.runner is not None else 0

    @property
    def last_state(self) -> StateRecord | None:
        tick = self.runner.last_tick if self.runner is not None else None
        return None if tick is None else self._state(tick)

    def info(self) -> RunInfo:
        last = self.runner.last_tick if self.runner is not None else None
        duration = self.end.t if self.end is not None else (last.t if last is not None else 0.0)
        return RunInfo(id=self.id, status=self.status, started_at=self.started_at, duration=duration,
                       end_reason=self.end.reason if self.end else None,
                       end_message=self.end.message if self.end else None, plant=self.plant.as_dict(),
                       gains=self.controller.law.gains(), sample_time=self.controller.sample_time,
                       u_limit=self.controller.u_limit,
                       request=self.request,
                       calibration=self.calibration, summary=self.summary, samples=len(self._t),
                       gain_changes=list(self.gain_changes),
                       recording="failed" if self.recorder is not None and self.recorder.failed else "ok",
                       recording_error=self.recorder.failed if self.recorder is not None else None)

    # -- loop thread: hand off only ---------------------------------------------------------------
    def _state(self, tick: Tick) -> StateRecord:
        m, true, d = tick.measurement, tick.measurement.true_state, tick.drive
        pose = true[4:7] if true and len(true) >= 7 else None
        return StateRecord(k=tick.k, t=round(tick.t, 6), phi=m.phi, phi_dot=m.phi_dot, theta=m.theta,
                           theta_dot=m.theta_dot, u=tick.u, saturated=tick.saturated, gyro_raw=m.gyro_raw,
                           tacho_deg=m.tacho_deg, gyro_offset=m.gyro_offset,
                           read_to_write=tick.compute if m.round_trip is not None else None, volts=tick.volts,
                           excitation=tick.excitation,
                           battery_mv=m.battery_mv if math.isfinite(m.battery_mv) else None,
                           tacho_right=m.tachos[0] if m.tachos else None, tacho_left=m.tachos[1] if m.tachos else None,
                           heading=_finite(m.heading), x=_finite(m.x), y=_finite(m.y),
                           steer=tick.steer if m.tachos else None,
                           drive_speed=d.command_speed if d else None, drive_turn=d.command_turn if d else None,
                           drive_fresh=d.fresh if d else None, drive_age=_finite(d.age) if d else None,
                           ref_speed=d.speed if d else None,
                           ref_turn=d.turn if d else None, ref_theta=d.theta if d else None,
                           ref_heading=d.heading if d else None,
                           true_phi=true[0] if true else None, true_phi_dot=true[1] if true else None,
                           true_theta=true[2] if true else None, true_theta_dot=true[3] if true else None,
                           true_x=pose[0] if pose else None, true_y=pose[1] if pose else None,
                           true_yaw=pose[2] if pose else None)

    def _on_tick(self, tick: Tick, timing: TickTiming) -> None:
        state = self._state(tick)
        text = to_json(state)
        self.hub.publish_sample(state.t, text)
        phi = state.true_phi if state.true_phi is not None else state.phi
        theta = state.true_theta if state.true_theta is not None else state.theta
        self._emit("/pendulum/state", state.t, text)
        self._emit("/pendulum/timing", state.t, to_json(TimingRecord(
            k=tick.k, t=state.t, lateness=timing.lateness, period=timing.period, compute=tick.compute,
            missed=timing.missed, round_trip=tick.measurement.round_trip)))
        self._visualize(state.t, phi, theta, _pose(state))
        if self.shadow is not None:
            m = tick.measurement
            self.shadow.tick(tick.k, state.t, (m.phi, m.phi_dot, m.theta, m.theta_dot))
        if self.trust is not None:
            self.trust.sample(state, timing.lateness)
        if len(self._t) < MAX_SAMPLES_KEPT:
            self._t.append(state.t)
            self._phi.append(phi)
            self._u.append(tick.u)
            self._theta.append(theta)

    def _emit(self, topic: str, t: float, text: str) -> None:
        """One record to every sink: the same text in the file and on the live server."""
        for sink in self.sinks:
            sink.put(topic, t, text)

    def _emit_trust(self, record: ModelTrustRecord) -> None:
        """The model-trust thread: its record to the clients (a few a second) and every sink."""
        self.hub.publish("model_trust", {"run": self.id, **record.model_dump(exclude_none=True)})
        self._emit("/pendulum/model_trust", record.t, to_json(record))

    def _emit_shadow(self, t: float, text: str) -> None:
        """The shadow's thread: its record to the clients and every sink."""
        self.hub.publish_shadow(t, text)
        self._emit("/pendulum/shadow", t, text)
        if self.shadow is not None and self.shadow.last is not None:
            self._gap_max = max(self._gap_max, self.shadow.last.gap_rms)

    def _visualize(self, t: float, phi: float, theta: float, pose: tuple[float, float, float] | None) -> None:
        """Foxglove's 3D view: /tf at most VIZ_RATE a second, /scene at the start and every second."""
        if self.geometry is None or (self._last_tf_t is not None and t - self._last_tf_t < 1.0 / visual.VIZ_RATE):
            return
        R, L = self.geometry
        ns = log_time_ns(self.t0_ns, t)
        if self._last_scene_t is None or t - self._last_scene_t >= SCENE_REPEAT_S - 1e-9:
            self._last_scene_t = t
            self._emit("/scene", t, json.dumps(visual.scene(ns, R, L)))
        self._last_tf_t = t
        self._emit("/tf", t, json.dumps(visual.transforms(ns, phi, theta, R, pose)))

    def publish_event(self, event: dict[str, Any]) -> None:
        """An event of this run to the clients and the sinks (any thread; hands off only)."""
        t = float(event.get("t", 0.0))
        k = int(event.get("k", 0))
        self.hub.publish("event", {"run": self.id, **event})
        if event.get("type") == "gains_changed":
            gains = {name: event[name] for name in ControllerRecord.model_fields if name in event
                     and name not in ("k", "t", "kind", "source")}
            self.gain_changes.append({"k": k, "t": t, "entry": event.get("entry"), "source": event.get("source"),
                                      "kind": event.get("kind", "pid"), **gains})
            self._emit("/pendulum/controller", t, to_json(ControllerRecord(
                k=k, t=t, kind=str(event.get("kind", "pid")), source=str(event.get("source", "")), **gains)))
            if event.get("entry") is not None:
                self.on_gains_applied(int(event["entry"]), k)
                law = self._laws.pop(int(event["entry"]), None)
                if law is not None and self.shadow is not None:
                    self.shadow.change(k, law)
        if event.get("type") == "push" and self.shadow is not None:
            self.shadow.push(k, float(event.get("phi_dot_change", 0.0)))
        if event.get("type") == "push" and self.trust is not None:
            self.trust.push(k)
        message = str(event.get("message", event["type"]))
        self._emit("/pendulum/events", t, to_json(EventRecord(
            k=k, t=t, type=str(event["type"]), message=message, phi_dot_change=event.get("phi_dot_change"))))
        level = visual.log_level(str(event["type"]), event.get("reason"))
        self._emit("/log", t, json.dumps(visual.log(log_time_ns(self.t0_ns, t), level,
                                                      f"[{event['type']}] {message}", f"run {self.id}")))

    def _recording_failed(self, message: str) -> None:
        """Writer thread: the file ended early; the run goes on (the loop never waits on a disk)."""
        k = self.k
        self.hub.publish("event", {"run": self.id, "type": "recording_failed", "k": k,
                                   "t": k * self.controller.sample_time, "message": f"recording stopped: {message}"})

    def _finish(self, end: LoopEnd) -> None:
        """Loop thread, after motors off: summary, close the file, hand the run back."""
        self.end, self.status = end, "ending"
        self.publish_event({"type": "run_ended", "k": end.k, "t": end.t, "reason": end.reason,
                            "message": f"{end.reason}: {end.message}"})
        try:
            assert self.runner is not None
            r, c = self.request, self.controller
            self.summary = summarize(self._t, self._phi, self._u, self._theta, fell=end.reason == "fell",
                                     timing=self.runner.timing, priority=self.runner.priority,
                                     ctx=self.ctx, law=c.law, u_limit=c.u_limit, phi0=r.phi0, phi_dot0=r.phi_dot0,
                                     fall_limit=r.fall_limit, gain_changes=self.gain_changes)
        except Exception as exc:  # noqa: BLE001 - a summary failure must not lose the file
            self.summary = {"error": f"summary failed: {exc}"}
        if self.runner is not None:                   # what the controller learned of the robot (its gearbox)
            self.summary["controller_found"] = self.runner.findings()
            self.summary["loop"] = "process" if isinstance(self.runner, ProcessRun) else "thread"   # where it ran
            if isinstance(self.runner, ProcessRun):
                self.summary["boundary_ms"] = self.runner.crossing_ms()
                if self.runner.lost:
                    self.summary["samples_lost"] = self.runner.lost
        if self.shadow is not None:
            self.shadow.close()                       # its last records before the file closes
            last = self.shadow.last
            self.summary["shadow"] = {"gap_rms_deg_last_2s": math.degrees(last.gap_rms) if last else None,
                                      "gap_rms_deg_max": math.degrees(self._gap_max),
                                      "stopped": self.shadow.stopped,
                                      "model": self.controller.law.shadow_model}
        if self.trust is not None:
            self.summary["model_trust"] = self.trust.close()        # its last records before the file closes
        rec = self.recorder
        assert rec is not None
        self.summary["dropped_records"] = rec.dropped
        final = self.info().model_copy(update={"status": "ended"})
        rec.finish({END_RECORD: info_metadata(final)})
        if rec.failed:
            self.summary["recording_error"] = rec.failed
        self.status = "ended"
        self.on_finished(self)
        self.finished.set()
