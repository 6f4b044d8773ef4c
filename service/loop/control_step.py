"""One tick of the control loop, free of threads and clocks: read -> law -> write, then the end conditions.

ros2_control's split: the hardware interface is read, the controller updates,
the hardware is written.  The scheduler (scheduler.py) decides *when* a tick
runs; this module decides *what* it does, so tests can drive it tick by tick and
offline runs can drive it in simulated time.  The law is any kind of
sim/kinds/control_law.py; nothing here knows which.
"""
from __future__ import annotations

import collections
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from sim.control.drive import DriveLimits, Driver
from sim.kinds.control_law import ControlLaw, Controller
from sim.physics.nxt_io import volts_available
from sim.studies.excitation import Excitation

from ..hardware import Hardware, Measurement

SATURATION_LIMIT_S = 1.0
# An experiment adds nothing to the balancer's volts while the robot leans past EXCITATION_PAUSE, nor for
# EXCITATION_HOLD_OFF s after: the balancer alone brings it back (with 8 deg and no hold-off, 1 of 4 60 s
# runs of 0.3 V PRBS on a robot 25 % off Table 1 ran away and fell)
EXCITATION_PAUSE = math.radians(3.0)
EXCITATION_HOLD_OFF = 1.0
# ... and after EXCITATION_MAX_PAUSES such pauses, none for the rest of the run: a robot whose balancer the
# excitation keeps pushing that far does not take it (random:1, 25 % off Table 1: calm at 0.2 deg after
# many pauses, 0.3 V again tipped it into a growing swing and a fall; the fit takes what was recorded)
EXCITATION_MAX_PAUSES = 3


@dataclass
class StepConfig:
    sample_time: float
    duration: float | None          # s, None = until stopped
    u_limit: float | None
    fall_limit: float               # rad
    saturation_limit_s: float = SATURATION_LIMIT_S
    excitation: Excitation | None = None     # an identification experiment's, in volts (sim/studies/excitation.py)
    pushes: tuple[tuple[int, float], ...] = ()                   # a replay's: (sample, rad/s), given before its read
    law_changes: tuple[tuple[int, ControlLaw, dict[str, Any]], ...] = ()   # a replay's: (sample, law, event)
    drive_limits: DriveLimits = field(default_factory=DriveLimits)        # sim/control/drive.py: limits, dead-man
    drives: tuple[tuple[int, float, float], ...] = ()    # a replay's: (sample, speed, turn) in force from then on

    @property
    def lying(self) -> bool:
        """The wheels-free motor test: the robot lies on its back and the excitation is the whole command."""
        return self.excitation is not None and self.excitation.open_loop


@dataclass
class LoopEnd:
    # stopped | emergency_stop | shutdown | duration | fell | saturated | link_lost | deadline_misses | error
    reason: str
    message: str
    k: int
    t: float


@dataclass
class DriveSample:
    """Driving at one sample: the command in force (zero once the dead-man time has passed) and the references
    the controller tracked (sim/control/drive.py)."""

    command_speed: float          # m/s, as last commanded
    command_turn: float           # rad/s
    fresh: bool                   # the command is younger than the dead-man time
    age: float                    # s since the command in force arrived (inf: none yet this run)
    speed: float                  # m/s: the speed reference (rate-limited, low-passed)
    turn: float                   # rad/s: the turn-rate reference
    theta: float                  # rad: the wheels' angle reference
    heading: float                # rad: the heading reference


@dataclass
class Tick:
    """What one tick saw and did."""

    k: int
    t: float
    measurement: Measurement
    u: float
    saturated: bool
    compute: float                  # s from the start of read to the end of write
    volts: float | None = None      # the motor voltage commanded (NXT plants)
    excitation: float | None = None  # V an identification experiment added to (or made of) the command
    steer: float = 0.0              # V the yaw loop added to the right motor and took from the left
    drive: DriveSample | None = None  # laws that drive: the command and the references tracked


class ControlStep:
    """The live law between a hardware interface's read and write."""

    def __init__(self, hardware: Hardware, law: ControlLaw, config: StepConfig,
                 on_event: Callable[[dict[str, Any]], None], phi0: float = 0.0) -> None:
        self.hw = hardware
        self.config = config
        self.law = law
        self.controller: Controller = law.controller(config.u_limit, phi0)
        self.on_event = on_event
        self._switch_to: ControlLaw | None = None      # a change of kind, taken over at the next reading
        self._pending: collections.deque[tuple[ControlLaw, dict[str, Any]]] = collections.deque()
        self._lock = threading.Lock()
        self._stop: tuple[str, str] | None = None
        self._saturated_since: float | None = None
        self._scheduled: dict[int, list[tuple[ControlLaw, dict[str, Any]]]] = {}
        self._excitation_paused_at = -math.inf
        self._excitation_pauses = 0
        self._pushes = dict(config.pushes)
        self._drives = {k: (speed, turn) for k, speed, turn in config.drives}
        self._replayed: tuple[float, float] | None = None       # a replay's command in force (sent every sample)
        self.driver = self._new_driver(law)
        self._drive_request: tuple[float, float] | None = None
        self._limits_request: DriveLimits | None = None
        for k, law, event in config.law_changes:          # a replay's, queued for the sample they came at
            self._scheduled.setdefault(k, []).append((law, event))

    # -- requests from other threads ---------------------------------------------
    def request_law(self, law: ControlLaw, event: dict[str, Any]) -> None:
        """Queued; each change takes effect at its own sample boundary, in order; a change of kind
        takes over bumplessly (``_switch``)."""
        with self._lock:
            self._pending.append((law, event))

    def stop(self, reason: str, message: str) -> None:
        self._stop = (reason, message)

    def drive(self, speed: float, turn: float) -> bool:
        """A drive command (checked by the caller), stamped with the next sample's time; False if the law in
        force has no wheel loop to drive with."""
        with self._lock:
            self._drive_request = (float(speed), float(turn))
        return self.driver is not None

    def set_drive_limits(self, limits: DriveLimits) -> None:
        with self._lock:
            self._limits_request = limits

    def _new_driver(self, law: ControlLaw, theta0: float = 0.0, heading0: float = 0.0) -> Driver | None:
        setup = law.drive
        if setup is None or self.config.lying:
            return None
        heading0 = heading0 if math.isfinite(heading0) else 0.0
        return Driver(setup, self.config.drive_limits, self.config.sample_time, theta0, heading0)

    # -- the tick -------------------------------------------------------------------
    def before(self, k: int, t: float) -> LoopEnd | None:
        """Checked at the deadline, before touching the plant: a stop, or the duration reached."""
        if self._stop is not None:
            return LoopEnd(*self._stop, k, t)
        if self.config.duration is not None and t >= self.config.duration - 1e-9:
            return LoopEnd("duration", f"ran for the requested {self.config.duration} s", k, t)
        return None

    def tick(self, k: int, t: float, now: Callable[[], float]) -> Tick:
        for law, event in self._scheduled.pop(k, ()):
            self.request_law(law, event)
        self._apply_pending(k, t)
        if k in self._pushes:
            self.hw.disturb(self._pushes[k])
            self.on_event({"type": "push", "k": k, "t": t, "phi_dot_change": self._pushes[k],
                           "message": f"replayed push of {self._pushes[k]:+.3f} rad/s"})
        started = now()
        reading = self.hw.read()                         # read
        if self._switch_to is not None:
            self._switch(self._switch_to, reading)
            self._switch_to = None
        exc = self.config.excitation
        e: float | None = None
        if exc is not None and exc.open_loop:            # the motor test: the excitation is the command
            u = e = exc.value(t)
            self.hw.write(u, volts=True)
        else:
            drive = self._drive_references(k, t)
            u = self.controller.step(reading)            # law
            if exc is not None:
                e = self._added_excitation(exc, t, reading.phi)
            if e:                                        # (a balancing law's output is volts: checked at the start)
                u += e
                excited = getattr(self.controller, "excited", None)
                if excited is not None:                  # the law's estimator predicts with what was sent
                    excited(e)
            steer = 0.0
            if self.driver is not None:                  # the yaw loop, within what the battery leaves
                steer = self.driver.steer(reading.heading, u, volts_available(reading.battery_mv))
            self.hw.write(u, volts=self.law.outputs_volts, steer=steer)   # write
            return Tick(k, t, reading, u, self.controller.saturated, now() - started, self.hw.last_volts, e,
                        steer, drive)
        return Tick(k, t, reading, u, self.controller.saturated, now() - started, self.hw.last_volts, e)

    def _drive_references(self, k: int, t: float) -> DriveSample | None:
        """The driver's references for this sample, handed to the law (a command or new limits taken first)."""
        with self._lock:
            request, self._drive_request = self._drive_request, None
            limits, self._limits_request = self._limits_request, None
        if k in self._drives:
            self._replayed = self._drives[k]
        if self._replayed is not None:
            request = self._replayed
        d = self.driver
        if d is None:
            return None
        if limits is not None:
            d.reference.set_limits(limits)
        if request is not None:
            d.command(*request, at=t)
        refs = d.step_refs(t)
        self.controller.track(*d.wheel_reference())
        speed, turn = d.reference.command
        return DriveSample(speed, turn, d.reference.fresh(t), t - d.reference.command_at, refs.speed, refs.turn,
                           refs.theta, refs.heading)

    def _added_excitation(self, exc: Excitation, t: float, phi: float) -> float:
        """The volts a balancing experiment adds at t: its signal, or 0 while the robot leans past
        EXCITATION_PAUSE or the output saturates, for EXCITATION_HOLD_OFF s after, and for good after
        EXCITATION_MAX_PAUSES such pauses (none counts before the excitation has begun)."""
        if t >= exc.start and (abs(phi) > EXCITATION_PAUSE or self.controller.saturated):
            if t - self._excitation_paused_at >= EXCITATION_HOLD_OFF:
                self._excitation_pauses += 1             # a new pause (not the same lean, sample after sample)
            self._excitation_paused_at = t
        if self._excitation_pauses >= EXCITATION_MAX_PAUSES or t - self._excitation_paused_at < EXCITATION_HOLD_OFF:
            return 0.0
        return exc.value(t)

    def after(self, tick: Tick) -> LoopEnd | None:
        """End conditions, judged on what the controller saw."""
        phi, t, k = tick.measurement.phi, tick.t, tick.k
        if not math.isfinite(phi) or abs(phi) > self.config.fall_limit:
            return LoopEnd("fell", f"|phi| = {math.degrees(abs(phi)):.1f} deg exceeded the limit of "
                                   f"{math.degrees(self.config.fall_limit):.1f} deg", k, t)
        if tick.saturated:
            self._saturated_since = t if self._saturated_since is None else self._saturated_since
            if t - self._saturated_since >= self.config.saturation_limit_s:
                return LoopEnd("saturated", f"output saturated for over {self.config.saturation_limit_s} s", k, t)
        else:
            self._saturated_since = None
        return None

    def _apply_pending(self, k: int, t: float) -> None:
        with self._lock:
            pending = self._pending.popleft() if self._pending else None
        if pending is not None:
            law, event = pending
            if law.kind == self.law.kind:
                self.controller.set_law(law)
                self.law = law
                if self.driver is not None and law.drive is not None:
                    self.driver.set_setup(law.drive)     # the references go on
            else:
                self._switch_to = law
            self.on_event({**event, "k": k, "t": t})

    def _switch(self, law: ControlLaw, m: Measurement) -> None:
        """A change of kind mid-run, without a bump in the motor voltage: the new law takes over at this
        reading from the voltage the motors have now, so its first output continues from it."""
        controller = law.controller(self.config.u_limit, m.phi)
        volts = self.hw.last_volts
        if volts is not None:                     # no motors to carry over: the new law starts fresh
            # the new law's u in its own unit: volts, or what the plant's input mode reads (a wheel
            # acceleration, taken at the old controller's estimate of the state)
            u = volts if law.outputs_volts or self.hw.config.mode == "volts" \
                else self.hw.wheel_acceleration(volts, _measurement(self.controller.estimate(m)))
            controller.take_over(m, u)
        self.controller, self.law = controller, law
        self.driver = self._new_driver(law, m.theta, m.heading)     # from where the robot is: no lurch back


def _measurement(state: Any) -> Measurement:
    return Measurement(state.phi, state.phi_dot, state.theta, state.theta_dot)
