"""Driving while balancing: what a forward-speed and turn-rate command becomes for the balancer and the yaw loop.

NXTway-GS (``balance_control(cmd_forward, cmd_turn, ...)``) low-passes its commands and lets the balancer track
a wheel-angle reference; the turn there is open loop.  Here, because the two motors differ (sim/physics/params.py: the
left one 4 % weaker), the heading is closed-loop too:

- ``DriveReference``: the commanded speed (m/s) and turn rate (rad/s), held only while fresh (the dead-man
  rule: no new command for ``deadman`` s and the target is zero), reached along a jerk-limited profile (the
  acceleration within ``accel``, its rate within ``jerk``; the same for the turn), so a step on the stick
  reaches the balancer as a smooth ramp that ends when the target is reached (a low-pass after the rate limit,
  as before, left a tail: the wheels still rolled at 0.044 m/s 2 s after the dead-man time); it integrates
  them into the wheels' angle reference theta_ref = int v / R and the heading reference psi_ref = int turn.
  A reference that returns to zero stops the robot where it is, not where it began.
- ``YawLoop``: the motors' voltage difference (half of it added to the right, taken from the left) from the
  heading error: PI on psi_ref - psi with the steady voltage a turn rate takes fed forward
  (sim/physics/yaw.py's equation), clipped to what the balancer's voltage leaves of the battery's.
- ``steady_volts``: the voltage a wheel speed takes on the flat (back-EMF and friction), fed forward to the
  balancer so the integral does not have to find it; ``acceleration_feedforward``: the lean and the voltage a
  steady wheel acceleration takes, so the balancer tracks a state that can be (a stop begins by leaning back)
  instead of finding it out of its errors (the wheels overshot the stop and rolled back).

Pure computation: times are the loop's (s since the run began), units SI.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import cast

from sim.errors import ParameterError
from sim.physics.dynamics import motor_constants, nxt_constants
from sim.physics.params import PhysicalParams
from sim.physics.yaw import DAMPING, HALF_TRACK, yaw_constants

DEFAULT_DEADMAN = 0.5          # s: Foxglove's Teleop panel publishes at 10 Hz by default; a lost client stops


@dataclass(frozen=True)
class DriveLimits:
    """What a drive command may ask and how fast the references may follow it."""

    max_speed: float = 0.3           # m/s (the motors' no-load speed at 8 V is ~0.6 m/s on 4 cm wheels)
    max_turn: float = 2.0            # rad/s
    accel: float = 0.3               # m/s^2: the speed reference's rate limit (lean ~ a / g: ~2 deg)
    turn_accel: float = 4.0          # rad/s^2
    jerk: float = 0.75               # m/s^3: the acceleration's rate limit (0.4 s to full acceleration)
    turn_jerk: float = 20.0          # rad/s^3
    deadman: float = DEFAULT_DEADMAN  # s without a fresh command before the target is zero
    brake: float = 0.3               # m/s^2: the speed reference's rate limit toward a stop (lapsed or commanded)
    brake_jerk: float = 1.5          # m/s^3: ... and its acceleration's (0.2 s to full braking: a stop is quick)

    def __post_init__(self) -> None:
        for name, low, high in (("max_speed", 0.0, 1.0), ("max_turn", 0.0, 10.0), ("accel", 0.01, 5.0),
                                ("turn_accel", 0.01, 50.0), ("jerk", 0.05, 100.0), ("turn_jerk", 0.5, 1000.0),
                                ("deadman", 0.05, 10.0), ("brake", 0.01, 5.0), ("brake_jerk", 0.05, 100.0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or not low <= value <= high:
                raise ParameterError(name, f"must be within [{low:g}, {high:g}]; got {value!r}")

    def with_deadman(self, seconds: object) -> DriveLimits:
        """These limits with another dead-man time, checked (a bool, a string or nan is refused by name)."""
        limits = replace(self, deadman=cast(float, seconds))      # (checked in __post_init__)
        return replace(limits, deadman=float(limits.deadman))

    def as_dict(self) -> dict[str, float]:
        return {"max_speed": self.max_speed, "max_turn": self.max_turn, "accel": self.accel,
                "turn_accel": self.turn_accel, "jerk": self.jerk, "turn_jerk": self.turn_jerk, "deadman": self.deadman,
                "brake": self.brake, "brake_jerk": self.brake_jerk}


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
    accel: float = 0.0               # m/s^2: the speed's rate
    jerk: float = 0.0                # m/s^3: the acceleration's


class DriveReference:
    """Commands in (any time), references out (once per sample)."""

    def __init__(self, limits: DriveLimits, wheel_radius: float) -> None:
        self.limits = limits
        self.radius = wheel_radius
        self.command = (0.0, 0.0)
        self.command_at = -math.inf       # loop time of the last command
        self.refs = DriveRefs()
        self._accel = [0.0, 0.0]          # the references' own accelerations (speed, turn)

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
        r = self.refs
        accel, jerk = (lim.brake, lim.brake_jerk) if target[0] == 0.0 else (lim.accel, lim.jerk)
        speed, self._accel[0] = jerk_limited(r.speed, self._accel[0], min(max(target[0], -lim.max_speed),
                                                                         lim.max_speed), accel, jerk, T)
        turn, self._accel[1] = jerk_limited(r.turn, self._accel[1], min(max(target[1], -lim.max_turn), lim.max_turn),
                                            lim.turn_accel, lim.turn_jerk, T)
        jerk = (self._accel[0] - r.accel) / T
        theta = r.theta + 0.5 * T * (r.speed + speed) / self.radius
        heading = r.heading + 0.5 * T * (r.turn + turn)
        self.refs = DriveRefs(speed, turn, theta, heading, self._accel[0], jerk)
        return self.refs


def jerk_limited(v: float, a: float, target: float, accel: float, jerk: float, T: float) -> tuple[float, float]:
    """One sample of a jerk-limited ramp from (v, its rate a) toward ``target``, (v, a) a sample on.  The new rate is
    the one from which ramping it down to zero as fast as the jerk allows lands exactly on the target
    (v + T (a + x) / 2 + x |x| / 2 jerk = target, solved for x), within ``jerk`` T of the last and within
    +-``accel``: no overshoot and no tail; from v0 to v1 takes |v1 - v0| / accel + accel / jerk."""
    g = target - v - 0.5 * T * a
    x = math.copysign(jerk * (-0.5 * T + math.sqrt(0.25 * T * T + 2.0 * abs(g) / jerk)), g)
    bound = max(accel, abs(a) - jerk * T)          # a lower limit than the rate in force: reached at the jerk
    a_new = min(max(x, a - jerk * T, -bound), a + jerk * T, bound)
    v_new = v + 0.5 * T * (a + a_new)
    landed = abs(target - v_new) <= 1e-9 * max(1.0, abs(target)) or (target - v_new) * (target - v) < 0
    if landed and abs(a_new) <= jerk * T:
        return target, 0.0                        # landed: the last step of the ramp down
    return v_new, a_new


def steady_volts(p: PhysicalParams, theta_dot: float) -> float:
    """The motor voltage that keeps the wheels at ``theta_dot`` rad/s on the flat with the body upright: back-EMF
    and viscous friction (beta theta_dot = alpha V); the Coulomb friction the balancer's gearbox part cancels."""
    alpha, beta = motor_constants(p)
    return (beta + p.fw) * theta_dot / (alpha * p.mean_motor_strength)


def acceleration_feedforward(p: PhysicalParams) -> tuple[float, float]:
    """(lean rad, volts V) per rad/s^2 of steady wheel acceleration: docs/balance.md (B1) with the body's lean
    steady (phi_dot = phi_ddot = 0): (a + J) theta_ddot = 2 alpha V - 2 (beta + fw) theta_dot and
    (c - J) theta_ddot = -2 alpha V + 2 beta theta_dot + M g L phi, so V takes (a + J) / 2 alpha per rad/s^2
    beyond the speed's steady volts, and phi = ((a + c) theta_ddot + 2 fw theta_dot) / M g L (the rotors'
    J drops out of the lean).  The lean leads: forward acceleration needs the body forward (1.6 a / g here)."""
    a, _b, c, mgl, jm2, alpha, _beta, _fw = (float(v) for v in nxt_constants(p))
    return (a + c) / mgl, (a + jm2) / (2 * alpha * p.mean_motor_strength)


@dataclass(frozen=True)
class YawGains:
    kp: float        # V per rad of heading error (of the half difference)
    ki: float        # V per rad s
    feedforward: float   # V per rad/s of turn rate

    def as_dict(self) -> dict[str, float]:
        return {"kp": self.kp, "ki": self.ki, "feedforward": self.feedforward}


def yaw_gains(p: PhysicalParams, bandwidth: float = 8.0, integral_time: float = 0.5) -> YawGains:
    """PI on the heading at ``bandwidth`` rad/s: the yaw is a first-order lag of ~10 ms (sim/physics/yaw.py: J /
    damping)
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
    lean_per_wheel_accel: float = 0.0  # rad per rad/s^2 of the wheels (acceleration_feedforward)
    volts_per_wheel_accel: float = 0.0  # V per rad/s^2

    def as_dict(self) -> dict[str, object]:
        return {"wheel_radius": self.wheel_radius, "volts_per_wheel_rate": self.volts_per_wheel_rate,
                "lean_per_wheel_accel": self.lean_per_wheel_accel, "volts_per_wheel_accel": self.volts_per_wheel_accel,
                "yaw": self.yaw.as_dict()}


def drive_setup(p: PhysicalParams) -> DriveSetup:
    lean, volts = acceleration_feedforward(p)
    return DriveSetup(p.R, steady_volts(p, 1.0), yaw_gains(p), lean, volts)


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

    def wheel_reference(self) -> tuple[float, float, float, float, float]:
        """(theta_ref rad, theta_dot_ref rad/s, the voltage they take V, phi_ref rad, phi_dot_ref rad/s) for the
        balancer: the wheels' angle and rate, and the lean and its rate their acceleration takes."""
        s, R = self.setup, self.setup.wheel_radius
        rate, accel, jerk = self.refs.speed / R, self.refs.accel / R, self.refs.jerk / R
        return (self.refs.theta, rate, s.volts_per_wheel_rate * rate + s.volts_per_wheel_accel * accel,
                s.lean_per_wheel_accel * accel, s.lean_per_wheel_accel * jerk)

    def steer(self, heading: float, balance_volts: float, v_max: float) -> float:
        """The half voltage difference for this sample; 0 where the tachos give no heading."""
        if not math.isfinite(heading):
            return 0.0
        return self.yaw.step(heading, self.refs, v_max - abs(balance_volts))
