"""The robot itself, as the brick sees it: the `nxt` physics and its sensors on the brick's 1 ms tick.

One class for both places the robot lives: inside the simulated `nxt` plant (sim/plants.py, which
adds the link's delay and the host's estimate) and inside the emulated brick (nxt_link/emulator.py
takes it as its ``BrickPhysics``; it drives it with the PWM the firmware applies and reads the
gyro and the tachos from it).  So the simulated plant and the emulated brick are the same robot:
with the same seed and the same commands at the same ticks they give the same counts
(tests/test_nxt_io.py).

The brick's firmware samples its inputs and encoders and applies a new duty once per 1 ms tick
(reference, sections 5-6): the state is integrated tick by tick (RK4 of sim/dynamics.py), a duty
set between ticks takes effect at the next one, and a reading returns the last tick's sample.
While ``held`` (a person holds the robot still: calibration, between runs) the body does not move
and the gyro sees no rate, but its noise and drift go on.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from . import dynamics
from .dynamics import Vector
from .nxt_io import TICK, drifted_offset, first_tick_at_or_after, gyro_counts, max_motor_voltage
from .params import PhysicalParams

BATTERY_DEFAULT_MV = 8000.0
WHEEL_PORTS = (1, 2)               # B and C (nxtOSEK wiring); both wheels get their mean until yaw exists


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
    """True state x = [phi, phi_dot, theta, theta_dot] on the tick grid; PWM duties in, counts out."""

    def __init__(self, params: PhysicalParams, gyro: GyroConfig | None = None,
                 battery_mv: float = BATTERY_DEFAULT_MV, seed: int = 0, tick: float = TICK) -> None:
        self.params = params
        self.constants = dynamics.nxt_constants(params)
        self.gyro = gyro or GyroConfig()
        self.battery_mv = battery_mv
        self.v_max = max_motor_voltage(battery_mv)
        self.seed = int(seed)
        self.tick = tick
        self.ticks = 0                            # ticks integrated so far: the robot's own clock
        self.now = 0.0                            # s: the last time it was advanced to
        self.held = True
        self._x = (0.0, 0.0, 0.0, 0.0)
        self.duty = [0.0, 0.0, 0.0]
        self._pending: collections.deque[tuple[int, int, float]] = collections.deque()   # (tick, port, duty)
        self.gyro_offset = self.gyro.offset       # the sensor's true offset now (it wanders)
        self._offset_tick = 0

    # -- state ----------------------------------------------------------------------------------
    @property
    def x(self) -> Vector:
        return np.array(self._x)

    @x.setter
    def x(self, value: Vector) -> None:
        self._x = (float(value[0]), float(value[1]), float(value[2]), float(value[3]))

    @property
    def t(self) -> float:
        """s on the robot's clock: the tick the state is at."""
        return self.ticks * self.tick

    def reset(self, phi0: float = 0.0, phi_dot0: float = 0.0) -> None:
        """Put the robot at a lean, wheels at 0, and hold it there (its clock and sensors go on)."""
        self._x = (float(phi0), float(phi_dot0), 0.0, 0.0)
        self.held = True

    def release(self) -> None:
        self.held = False

    def hold(self) -> None:
        self.held = True

    def push(self, phi_dot_change: float) -> None:
        """A disturbance impulse: an instantaneous change of the body rate, rad/s."""
        phi, phi_dot, theta, theta_dot = self._x
        self._x = (phi, phi_dot + phi_dot_change, theta, theta_dot)

    # -- actuators --------------------------------------------------------------------------------
    def set_duty(self, port: int, duty: float) -> None:
        """The PWM duty (-100..100) the firmware applies to ``port`` from the next tick on."""
        if self.duty[port] == duty and not any(p == port for _, p, _ in self._pending):
            return
        self.schedule_duty(port, duty, self.now)

    def schedule_duty(self, port: int, duty: float, arrives: float) -> None:
        """A duty that reaches the brick at ``arrives`` (s on the robot's clock; the simulated plant's link
        delay): it takes effect at the first tick at or after that."""
        self._pending.append((first_tick_at_or_after(arrives, self.tick), port, float(duty)))

    def volts(self) -> float:
        """The motor voltage both wheels get now (the mean of the wheel ports' duties)."""
        return sum(self.duty[p] for p in WHEEL_PORTS) / len(WHEEL_PORTS) / 100.0 * self.v_max

    # -- time -------------------------------------------------------------------------------------
    def step(self) -> None:
        """One tick: the duties due now take effect, then the state moves on by one tick."""
        while self._pending and self._pending[0][0] <= self.ticks:     # arrivals come in order
            _tick, port, duty = self._pending.popleft()
            self.duty[port] = duty
        if not self.held:
            self._x = dynamics.rk4(dynamics.NXT, self.constants, *self._x, self.volts(), self.tick, 1)
        self.ticks += 1
        self.now = max(self.now, self.t)

    def advance(self, t: float) -> None:
        """Bring the robot to time ``t`` (s on its clock): every whole tick up to t."""
        while (self.ticks + 1) * self.tick <= t + 1e-12:
            self.step()
        self.now = max(self.now, t)

    # -- sensors (the last tick's sample) -------------------------------------------------------------
    def gyro_counts(self) -> int:
        g = self.gyro
        self.gyro_offset = drifted_offset(self.gyro_offset, g.drift_counts_per_sqrt_s,
                                          (self.ticks - self._offset_tick) * self.tick, self.seed, self.ticks)
        self._offset_tick = self.ticks
        rate = 0.0 if self.held else self._x[1]
        return gyro_counts(self.gyro_offset, g.counts_per_deg_s, g.sign, rate, g.noise_counts, self.seed,
                           self.ticks)

    def motor_angle_deg(self, port: int) -> float:
        """The motor shaft's angle relative to the body, degrees (the encoder floors it)."""
        return math.degrees(self._x[2] - self._x[0])
