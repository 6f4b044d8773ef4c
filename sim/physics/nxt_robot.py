"""The robot itself, as the brick sees it: the `nxt` physics and its sensors on the brick's 1 ms tick.

One class for both places the robot lives: inside the simulated `nxt` plant (sim/physics/plants.py, which
adds the link's delay and the host's estimate) and inside the emulated brick (nxt_link/emulator.py
takes it as its ``BrickPhysics``; it drives it with the PWM the firmware applies and reads the
gyro and the tachos from it).  So the simulated plant and the emulated brick are the same robot:
with the same seed and the same commands at the same ticks they give the same counts
(tests/test_nxt_io.py).

The brick's firmware samples its inputs and encoders and applies a new duty once per 1 ms tick
(reference, sections 5-6): the state is integrated tick by tick (sim/physics/drivetrain.py: today's model with
gear backlash, dry friction and battery sag, for the wheels' common motion; sim/physics/yaw.py: the turn the two
motors' difference makes, each wheel's motor at its own port's duty), a duty set between ticks takes effect
at the next one,
and a reading returns the last tick's sample.  The tacho counts the motor side of the gear play.
While ``held`` (a person holds the robot still: calibration, between runs) the body does not move
and the gyro sees no rate, but its noise and drift go on.  ``hanging`` (the body test): a person holds the
robot by its wheels and the body swings below the axle, the hand not perfectly still (sim/physics/hand.py).
An output the firmware lets float (coast: no MOTORON, or power 0 without BRAKE) passes no current: its motor
neither brakes by its back-EMF nor draws on the battery (sim/physics/drivetrain.py ``floating``).
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from sim.physics import drivetrain, yaw
from sim.physics.dynamics import Vector
from sim.physics.hand import Hand
from sim.physics.nxt_io import (
    BATTERY_DEFAULT_MV,
    TICK,
    drifted_offset,
    first_tick_at_or_after,
    gyro_counts,
    max_motor_voltage,
)
from sim.physics.params import PhysicalParams

WHEEL_PORTS = (1, 2)               # B and C (nxtOSEK wiring): the right and the left wheel's motor
NXTWAY_WHEELS = ((1, 1), (2, 1))   # (port, polarity) of the right and the left wheel's motor


@dataclass(frozen=True)
class GyroConfig:
    """The HiTechnic gyro of the robot (reference section 5): the one set of defaults for every robot.

    The offset's drift is a random walk; 0.05 counts/sqrt(s) (about 0.4 counts a minute) stands for the
    temperature and supply wander the reference reports without a figure (no datasheet was available).
    """

    offset: float = 600.0                    # counts at rest
    counts_per_deg_s: float = 1.0
    noise_counts: float = 0.5                # standard deviation, counts
    drift_counts_per_sqrt_s: float = 0.05    # random walk of the offset
    sign: float = 1.0                        # +1: positive counts when the body pitches forward


class NxtRobot:
    """True state on the tick grid (sim/physics/drivetrain.py's: body, wheels, the motor side and its contact);
    PWM duties in, counts out.  ``battery_mv``: the cells' open-circuit voltage."""

    def __init__(self, params: PhysicalParams, gyro: GyroConfig | None = None,
                 battery_mv: float = BATTERY_DEFAULT_MV, seed: int = 0, tick: float = TICK,
                 wheels: tuple[tuple[int, int], ...] = NXTWAY_WHEELS) -> None:
        """``wheels``: (output port, polarity) of each wheel's motor as the robot is built: polarity -1 is a motor
        mounted the other way round: positive power rolls that wheel backwards while its tacho, which turns
        with the motor, still counts up.  A port with no wheel's motor reads 0."""
        self.params = params
        self.wheels = tuple((int(p), int(s)) for p, s in wheels)
        self.constants = drivetrain.robot_constants(params)
        # the forward motion while the motors turn opposite ways: their frictions cancel in it (sim/physics/yaw.py)
        self._turning_constants = yaw.turning_constants(self.constants)
        self.yaw_constants = yaw.yaw_constants(params)
        self.strengths = (params.right_motor_strength, params.left_motor_strength)
        self.yaw_state = np.zeros(2)              # [psi, psi'] (rad, rad/s; > 0 turns left, seen from above)
        self.pose = np.zeros(2)                   # x, y (m) of the axle's middle in the plane the run started in
        self.gyro = gyro or GyroConfig()
        self.battery_mv = battery_mv
        self.v_max = max_motor_voltage(battery_mv)       # at no load; the battery sags under the motors' current
        self.seed = int(seed)
        self.tick = tick
        self.ticks = 0                            # ticks integrated so far: the robot's own clock
        self.now = 0.0                            # s: the last time it was advanced to
        self.held = True
        self.held_rate = 0.0                      # rad/s the person holding the robot tilts it at (bring-up)
        self.held_turn: tuple[float, float] | None = None    # (start s, duration s) of a full turn by hand
        self.state = drivetrain.initial_state(0.0, 0.0, self.constants[drivetrain.GAP])
        self.applied = 0.0                        # V at the motors during the last tick
        self.terminal_mv = drivetrain.battery_terminal_mv(self.constants, battery_mv, 0.0, 0.0)
        self.duty = [0.0, 0.0, 0.0]
        self._pending: collections.deque[tuple[int, int, float]] = collections.deque()   # (tick, port, duty)
        self.gyro_offset = self.gyro.offset       # the sensor's true offset now (it wanders)
        self._offset_tick = 0
        # lying on its back, wheels free (the wheels-free motor test): one drivetrain state per wheel, or None
        self.lying: list[np.ndarray] | None = None
        self._lying_constants: list[np.ndarray] | None = None   # each wheel's drivetrain, made when first needed
        self.floating = [False, False, False]     # each output's H-bridge open (coast)
        # held by the wheels, the body hanging (the body test): (its drivetrain, floating), the hand; or None
        self.hanging: tuple[np.ndarray, np.ndarray] | None = None
        self.hand: Hand | None = None
        self._hanging_inertia = 0.0               # kg m^2 about the axle, rotors included
        self._hanging_moment = 0.0                # kg m: M L (+ m d of a taped mass)

    # -- state ----------------------------------------------------------------------------------
    @property
    def x(self) -> Vector:
        """[phi, phi_dot, theta, theta_dot]."""
        return self.state[:4].copy()

    @x.setter
    def x(self, value: Vector) -> None:
        """Body and wheels set; the motor side follows them, in contact where it was (or centred in the gap)."""
        s = self.state
        s[:4] = [float(v) for v in value[:4]]
        half = 0.5 * self.constants[drivetrain.GAP]
        s[drivetrain.PSI_M] = s[2] - s[0] + s[drivetrain.MODE] * half
        s[drivetrain.OMEGA_M] = s[3] - s[1] if s[drivetrain.MODE] != 0 else 0.0

    @property
    def t(self) -> float:
        """s on the robot's clock: the tick the state is at."""
        return self.ticks * self.tick

    def reset(self, phi0: float = 0.0, phi_dot0: float = 0.0) -> None:
        """Put the robot at a lean, wheels at 0 (the gear play centred), and hold it there (its clock and sensors
        go on)."""
        self.state = drivetrain.initial_state(float(phi0), float(phi_dot0), self.constants[drivetrain.GAP])
        self.yaw_state = np.zeros(2)
        self.pose = np.zeros(2)
        self.held = True
        self.held_rate = 0.0
        self.held_turn = None
        self.lying = None
        self.hanging = None

    def release(self) -> None:
        self.held = False

    def hold(self) -> None:
        self.held = True

    def lie_down(self) -> None:
        """The robot on its back, wheels in the air, each turned by its own motor alone (the body still)."""
        if self._lying_constants is None:
            self._lying_constants = [drivetrain.lying_constants(self.params, strength=k) for k in self.strengths]
        gap = self._lying_constants[0][drivetrain.GAP]
        self.lying = [drivetrain.initial_state(0.0, 0.0, gap) for _ in self.wheels]
        self.hanging = None
        self.held = False

    def hang(self, added_mass: float = 0.0, added_height: float = 0.0, seed: int = 0) -> None:
        """The person holds the robot up by its wheels and the body hangs below the axle at rest (phi = pi), with
        ``added_mass`` kg taped ``added_height`` m from the axle (the second body test), the hand as a hand is."""
        p = self.params
        c = drivetrain.hanging_constants(p, added_mass, added_height)
        self.hanging = (c, drivetrain.floating(c, p))
        self.hand = Hand(seed)
        self._hanging_inertia = float(c[1] + c[4])
        self._hanging_moment = p.M * p.L + added_mass * added_height
        self.lying = None
        self.held = False
        self.held_turn = None
        self.state = drivetrain.initial_state(math.pi, 0.0, c[drivetrain.GAP])

    def lift(self, angle: float, rate: float = 0.0) -> None:
        """The hanging body lifted ``angle`` rad to one side and let go at ``rate`` rad/s (a hand never lets go
        quite at rest)."""
        c = self.hanging[0] if self.hanging is not None else self.constants
        self.state = drivetrain.initial_state(math.pi + float(angle), float(rate), c[drivetrain.GAP])

    def stand_up(self) -> None:
        """Back on its wheels, held upright (as after reset)."""
        self.lying = None
        self.reset(0.0, 0.0)

    def push(self, phi_dot_change: float) -> None:
        """A disturbance impulse: an instantaneous change of the body rate, rad/s."""
        self.state[drivetrain.PHI_DOT] += phi_dot_change
        if self.state[drivetrain.MODE] != 0:              # in contact the drivetrain turns with the wheels
            self.state[drivetrain.OMEGA_M] = self.state[drivetrain.THETA_DOT] - self.state[drivetrain.PHI_DOT]
            self.state[drivetrain.STUCK] = 0.0

    # -- actuators --------------------------------------------------------------------------------
    def set_floating(self, port: int, floating: bool) -> None:
        """Whether the firmware leaves ``port``'s output open (coast) from now on."""
        self.floating[port] = bool(floating)

    def _wheels_float(self) -> bool:
        return all(self.floating[p] for p, _ in self.wheels)

    def set_duty(self, port: int, duty: float) -> None:
        """The PWM duty (-100..100) the firmware applies to ``port`` from the next tick on."""
        if self.duty[port] == duty and not any(p == port for _, p, _ in self._pending):
            return
        self.schedule_duty(port, duty, self.now)

    def schedule_duty(self, port: int, duty: float, arrives: float) -> None:
        """A duty that reaches the brick at ``arrives`` (s on the robot's clock; the simulated plant's link
        delay): it takes effect at the first tick at or after that."""
        self._pending.append((first_tick_at_or_after(arrives, self.tick), port, float(duty)))

    def duty_fraction(self) -> float:
        """The mean PWM the wheels get now, -1..1 (the wheels' motors' duties, each as its cable turns it)."""
        return sum(sign * self.duty[p] for p, sign in self.wheels) / len(self.wheels) / 100.0

    def wheel_duties(self) -> tuple[float, float]:
        """(right, left) PWM, -1..1, each as its cable turns its wheel."""
        (pr, sr), (pl, sl) = self.wheels[0], self.wheels[-1]
        return sr * self.duty[pr] / 100.0, sl * self.duty[pl] / 100.0

    def volts(self) -> float:
        """The motor voltage in the last tick (the battery as it sagged)."""
        return self.applied

    def battery_level_mv(self) -> float:
        """The battery's terminal voltage at the last tick, mV (GETBATTERYLEVEL reports it in whole ADC steps)."""
        return float(self.terminal_mv)

    # -- time -------------------------------------------------------------------------------------
    def step(self) -> None:
        """One tick: the duties due now take effect, then the state moves on by one tick."""
        while self._pending and self._pending[0][0] <= self.ticks:     # arrivals come in order
            _tick, port, duty = self._pending.popleft()
            self.duty[port] = duty
        if self.lying is not None and self._lying_constants is not None:
            applied = []
            for (port, sign), x, c in zip(self.wheels, self.lying, self._lying_constants, strict=True):
                duty = sign * self.duty[port] / 100.0
                if self.floating[port]:
                    c = drivetrain.floating(c, self.params)
                volts, self.terminal_mv = drivetrain.robot_tick(c, x, duty, self.battery_mv, self.tick)
                applied.append(volts)
            self.applied = sum(applied) / len(applied)
        elif self.hanging is not None:
            self._hanging_tick()
        elif self.held:
            self.applied, self.terminal_mv = 0.0, drivetrain.battery_terminal_mv(self.constants, self.battery_mv,
                                                                                 0.0, 0.0)
        else:
            self._drive_tick()
        self.ticks += 1
        self.now = max(self.now, self.t)

    def _hanging_tick(self) -> None:
        """Held by the wheels: the hand's motion (an impulse on the body each tick, the pivot's acceleration times
        the body's moment), then the drivetrain between the swinging body and the held wheels."""
        assert self.hanging is not None and self.hand is not None
        s = self.state
        a = self.hand.acceleration(self.t)
        s[drivetrain.PHI_DOT] -= self._hanging_moment * a * math.cos(float(s[drivetrain.PHI])) \
            / self._hanging_inertia * self.tick
        if s[drivetrain.MODE] != 0:
            s[drivetrain.OMEGA_M] = s[drivetrain.THETA_DOT] - s[drivetrain.PHI_DOT]
            s[drivetrain.STUCK] = 0.0
        c = self.hanging[1] if self._wheels_float() else self.hanging[0]
        self.applied, self.terminal_mv = drivetrain.robot_tick(c, s, self.duty_fraction(), self.battery_mv,
                                                               self.tick)

    def _drive_tick(self) -> None:
        """On its wheels: the forward motion and pitch (sim/physics/drivetrain.py) on the motors' strength-weighted mean
        duty, then the yaw (sim/physics/yaw.py) on their difference, then the pose."""
        right, left = self.wheel_duties()
        k_right, k_left = self.strengths
        s, y = self.state, self.yaw_state
        constants, turning_constants = self.constants, self._turning_constants
        if self._wheels_float():
            constants = drivetrain.floating(constants, self.params)
            turning_constants = drivetrain.floating(turning_constants, self.params)
        theta0, heading0 = float(s[drivetrain.THETA]), float(y[yaw.YAW])
        self.applied, self.terminal_mv = yaw.drive_tick(constants, turning_constants, self.yaw_constants, s, y, right,
                                                        left, k_right, k_left, self.battery_mv, self.tick)
        ds = self.params.R * (float(s[drivetrain.THETA]) - theta0)
        heading = 0.5 * (heading0 + float(y[yaw.YAW]))
        self.pose[0] += ds * math.cos(heading)
        self.pose[1] += ds * math.sin(heading)

    def true_pose(self) -> tuple[float, float, float]:
        """(x m, y m, yaw rad) of the robot in the plane it was put down in."""
        return float(self.pose[0]), float(self.pose[1]), float(self.yaw_state[yaw.YAW])

    def advance(self, t: float) -> None:
        """Bring the robot to time ``t`` (s on its clock): every whole tick up to t."""
        while (self.ticks + 1) * self.tick <= t + 1e-12:
            self.step()
        self.now = max(self.now, t)

    def turn_over(self, duration: float) -> None:
        """The person holding the robot turns it one full turn about its axle, forward, in ``duration`` s, from
        now, and holds it as it was (the gyro-scale step of the bring-up check)."""
        self.held = True
        self.lying = None
        self.hanging = None
        self.held_turn = (self.t, float(duration))

    def held_body_rate(self) -> float:
        """rad/s the held body turns at: a tilt, or a full turn's smooth rate (2 pi / D (1 - cos 2 pi t / D): no
        jerk at its ends, as a hand turns)."""
        if self.held_turn is not None:
            start, span = self.held_turn
            u = (self.t - start) / span
            if 0.0 <= u <= 1.0:
                return 2 * math.pi / span * (1 - math.cos(2 * math.pi * u))
        return self.held_rate

    # -- sensors (the last tick's sample) -------------------------------------------------------------
    def gyro_counts(self) -> int:
        g = self.gyro
        self.gyro_offset = drifted_offset(self.gyro_offset, g.drift_counts_per_sqrt_s,
                                          (self.ticks - self._offset_tick) * self.tick, self.seed, self.ticks)
        self._offset_tick = self.ticks
        if self.lying is not None:
            rate = 0.0
        else:
            rate = self.held_body_rate() if self.held else float(self.state[drivetrain.PHI_DOT])
        return gyro_counts(self.gyro_offset, g.counts_per_deg_s, g.sign, rate, g.noise_counts, self.seed,
                           self.ticks)

    def motor_angle_deg(self, port: int) -> float:
        """The motor side's angle relative to the body, degrees (the encoder sits there; the brick floors it):
        the common motion's plus (right wheel) or minus (left) the yaw's share, W / 2R psi; 0 on a port with no
        wheel's motor."""
        for i, (p, sign) in enumerate(self.wheels):
            if p == port:
                if self.lying is not None:
                    return sign * math.degrees(float(self.lying[i][drivetrain.PSI_M]))
                turn = self.yaw_constants[yaw.HALF_TRACK] * float(self.yaw_state[yaw.YAW])
                side = 1.0 if i == 0 else -1.0
                return sign * math.degrees(float(self.state[drivetrain.PSI_M]) + side * turn)
        return 0.0
