"""Driving while balancing: what a forward-speed and turn-rate command becomes for the balancer and the yaw loop.

NXTway-GS (``balance_control(cmd_forward, cmd_turn, ...)``) low-passes its commands and lets the balancer track
a wheel-angle reference; the turn there is open loop.  Here, because the two motors differ (sim/params.py: the
left one 4 % weaker), the heading is closed-loop too:

- ``DriveReference``: the commanded speed (m/s) and turn rate (rad/s), held only while fresh (the dead-man
  rule: no new command for ``deadman`` s and the target is zero), rate-limited (``accel``, ``turn_accel``)
  and then low-passed (``smoothing`` s), so a step on the stick reaches the balancer as a smooth ramp; it
  integrates them into the wheels' angle reference theta_ref = int v / R and the heading reference
  psi_ref = int turn.  A reference that returns to zero stops the robot where it is, not where it began.
- ``YawLoop``: the motors' voltage difference (half of it added to the right, taken from the left) from the
  heading error: PI on psi_ref - psi with the steady voltage a turn rate takes fed forward
  (sim/yaw.py's equation), clipped to what the balancer's voltage leaves of the battery's.
- ``steady_volts``: the voltage a wheel speed takes on the flat (back-EMF and friction), fed forward to the
  balancer so the integral does not have to find it.

Pure computation: times are the loop's (s since the run began), units SI.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from .dynamics import motor_constants
from .errors import ParameterError
from .params import PhysicalParams
from .yaw import DAMPING, HALF_TRACK, yaw_constants

DEFAULT_DEADMAN = 0.5          # s: Foxglove's Teleop panel publishes at 10 Hz by default; a lost client stops


@dataclass(frozen=True)
class DriveLimits:
    """What a drive command may ask and how fast the references may follow it."""

    max_speed: float = 0.3           # m/s (the motors' no-load speed at 8 V is ~0.6 m/s on 4 cm wheels)
    max_turn: float = 2.0            # rad/s
    accel: float = 0.3               # m/s^2: the speed reference's rate limit (lean ~ a / g: ~2 deg)
    turn_accel: float = 4.0          # rad/s^2
    smoothing: float = 0.5           # s: the low-pass after the rate limit (0.15 s: 3.9-5.8 deg on the square)
    deadman: float = DEFAULT_DEADMAN  # s without a fresh command before the target is zero

    def __post_init__(self) -> None:
        for name, low, high in (("max_speed", 0.0, 1.0), ("max_turn", 0.0, 10.0), ("accel", 0.01, 5.0),
                                ("turn_accel", 0.01, 50.0), ("smoothing", 0.0, 2.0), ("deadman", 0.05, 10.0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or not low <= value <= high:
                raise ParameterError(name, f"must be within [{low:g}, {high:g}]; got {value!r}")

    def with_deadman(self, seconds: float) -> DriveLimits:
        return replace(self, deadman=seconds)

    def as_dict(self) -> dict[str, float]:
        return {"max_speed": self.max_speed, "max_turn": self.max_turn, "accel": self.accel,
                "turn_accel": self.turn_accel, "smoothing": self.smoothing, "deadman": self.deadman}


def check_command(speed: object, turn: object, limits: DriveLimits) -> tuple[float, float]:
    """(speed, turn) as numbers within the limits, or a ParameterError naming the field and the limit."""
    out = []
    for name, value, limit, unit in (("speed", speed, limits.max_speed, "m/s"), ("turn", turn, limits.max_turn,
                                                                                   "rad/s")):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ParameterError(name, f"must be a finite number of {unit}; got {value!r}")
        if abs(value) > limit:
            raise ParameterError(name, f"must be within [-{limit:g}, {limit:g}] {unit}; got {value!r}")
        out.append(float(value))
    return out[0], out[1]


@dataclass
class DriveRefs:
    """The references at one sample."""

    speed: float = 0.0               # m/s the wheels are to roll at
    turn: float = 0.0                # rad/s the heading is to turn at
    theta: float = 0.0               # rad: the wheels' angle reference (int speed / R)
    heading: float = 0.0             # rad: the heading reference (int turn)


class DriveReference:
    """Commands in (any time), references out (once per sample)."""

    def __init__(self, limits: DriveLimits, wheel_radius: float) -> None:
        self.limits = limits
        self.radius = wheel_radius
        self.command = (0.0, 0.0)
        self.command_at = -math.inf       # loop time of the last command
        self.refs = DriveRefs()
        self._limited = [0.0, 0.0]        # the rate-limited speed and turn, before the low-pass

    def set_command(self, speed: float, turn: float, at: float) -> None:
        self.command = (float(speed), float(turn))
        self.command_at = float(at)

    def set_limits(self, limits: DriveLimits) -> None:
        self.limits = limits

    def fresh(self, now: float) -> bool:
        """A command younger than the dead-man time is in force."""
        return now - self.command_at <= self.limits.deadman + 1e-9

    def target(self, now: float) -> tuple[float, float]:
        """The command while fresh, else zero (the dead-man rule)."""
        return self.command if self.fresh(now) else (0.0, 0.0)

    def step(self, now: float, T: float) -> DriveRefs:
        """The references for the sample at ``now``, ``T`` s after the last one."""
        lim = self.limits
        target = self.target(now)
        for i, (rate, cap) in enumerate(((lim.accel, lim.max_speed), (lim.turn_accel, lim.max_turn))):
            wanted = min(max(target[i], -cap), cap)
            step = rate * T
            self._limited[i] += min(max(wanted - self._limited[i], -step), step)
        a = 1.0 if lim.smoothing <= 0 else 1.0 - math.exp(-T / lim.smoothing)
        r = self.refs
        speed = r.speed + a * (self._limited[0] - r.speed)
        turn = r.turn + a * (self._limited[1] - r.turn)
        theta = r.theta + 0.5 * T * (r.speed + speed) / self.radius
        heading = r.heading + 0.5 * T * (r.turn + turn)
        self.refs = DriveRefs(speed, turn, theta, heading)
        return self.refs


def steady_volts(p: PhysicalParams, theta_dot: float) -> float:
    """The motor voltage that keeps the wheels at ``theta_dot`` rad/s on the flat with the body upright: back-EMF
    and viscous friction (beta theta_dot = alpha V); the Coulomb friction the balancer's gearbox part cancels."""
    alpha, beta = motor_constants(p)
    return (beta + p.fw) * theta_dot / (alpha * p.mean_motor_strength)


@dataclass(frozen=True)
class YawGains:
    kp: float        # V per rad of heading error (of the half difference)
    ki: float        # V per rad s
    feedforward: float   # V per rad/s of turn rate

    def as_dict(self) -> dict[str, float]:
        return {"kp": self.kp, "ki": self.ki, "feedforward": self.feedforward}


def yaw_gains(p: PhysicalParams, bandwidth: float = 8.0, integral_time: float = 0.5) -> YawGains:
    """PI on the heading at ``bandwidth`` rad/s: the yaw is a first-order lag of ~10 ms (sim/yaw.py: J / damping)
    after a gain g = 2 k alpha / damping (rad/s per volt of the half difference), so kp = bandwidth / g puts the
    crossing there; with the link's delay and the sample (~25 ms: 11 deg at 8 rad/s), the yaw's own lag (5 deg)
    and the integral's (14 deg) the phase margin is about 60 deg."""
    c = yaw_constants(p)
    alpha, _beta = motor_constants(p)
    gain = 2 * c[HALF_TRACK] * alpha / c[DAMPING]
    kp = bandwidth / gain
    return YawGains(kp, kp / integral_time, 1.0 / gain)


class YawLoop:
    """The heading held or turned: the half voltage difference, once per sample."""

    def __init__(self, gains: YawGains, sample_time: float) -> None:
        self.gains = gains
        self.T = sample_time
        self.integral = 0.0
        self.steer = 0.0

    def step(self, heading: float, refs: DriveRefs, headroom: float) -> float:
        """``heading`` rad (the tachos'), ``headroom`` V the balancer's command leaves; returns the half difference."""
        g = self.gains
        error = refs.heading - heading
        raw = g.kp * error + g.ki * self.integral + g.feedforward * refs.turn
        limit = max(headroom, 0.0)
        steer = min(max(raw, -limit), limit)
        if steer == raw or raw * error < 0:       # clamping anti-windup: no integral while pushed to the limit
            self.integral += self.T * error
        self.steer = steer
        return steer


@dataclass(frozen=True)
class DriveSetup:
    """What driving needs of the robot's model: wheel radius, the speed's steady voltage, the yaw loop's gains."""

    wheel_radius: float                # m
    volts_per_wheel_rate: float        # V per rad/s of the wheels (steady_volts)
    yaw: YawGains

    def as_dict(self) -> dict[str, object]:
        return {"wheel_radius": self.wheel_radius, "volts_per_wheel_rate": self.volts_per_wheel_rate,
                "yaw": self.yaw.as_dict()}


def drive_setup(p: PhysicalParams) -> DriveSetup:
    return DriveSetup(p.R, steady_volts(p, 1.0), yaw_gains(p))


class Driver:
    """The references and the yaw loop of one run: ``refs`` before the balancer's step, ``steer`` after it."""

    def __init__(self, setup: DriveSetup, limits: DriveLimits, sample_time: float, theta0: float = 0.0,
                 heading0: float = 0.0) -> None:
        self.setup = setup
        self.T = sample_time
        self.reference = DriveReference(limits, setup.wheel_radius)
        self.reference.refs = DriveRefs(theta=theta0, heading=heading0)
        self.yaw = YawLoop(setup.yaw, sample_time)
        self.refs = self.reference.refs

    def set_setup(self, setup: DriveSetup) -> None:
        """Another law's robot model (a redesign): the references and the yaw loop's integral go on."""
        self.setup = setup
        self.yaw.gains = setup.yaw

    def command(self, speed: float, turn: float, at: float) -> None:
        self.reference.set_command(speed, turn, at)

    def step_refs(self, now: float) -> DriveRefs:
        self.refs = self.reference.step(now, self.T)
        return self.refs

    def wheel_reference(self) -> tuple[float, float, float]:
        """(theta_ref rad, theta_dot_ref rad/s, the steady voltage V) for the balancer."""
        rate = self.refs.speed / self.setup.wheel_radius
        return self.refs.theta, rate, self.setup.volts_per_wheel_rate * rate

    def steer(self, heading: float, balance_volts: float, v_max: float) -> float:
        """The half voltage difference for this sample; 0 where the tachos give no heading."""
        if not math.isfinite(heading):
            return 0.0
        return self.yaw.step(heading, self.refs, v_max - abs(balance_volts))
