"""Simulated plants behind one read / write / advance interface (ros2_control style).

Fidelities (architecture notes):
- ``reduced``: model (27), input v (wheel acceleration, rad/s^2).
- ``full``: the 4th-order model (17); the controller output is either v mapped
  to the force through the decoupling law (24) (``input_mode="v"``, what the
  paper simulates), or applied directly as the generalized force u
  (``input_mode="u"``, the paper's eq. (15) read literally: 1 V = 1 N m).
- ``nxt``: the full model driven by two DC motors (sim/motor.py); the command
  is a motor voltage (``input_mode="volts"``, what the paper did on the
  robot) or v turned into volts through the motor model (``input_mode="v"``).
  PWM is quantized to whole percent of the battery-limited voltage; the gyro
  gives integer counts with offset, drift and noise, phi is the integrated
  gyro, the tacho counts whole degrees, and a command reaches the motors a
  link delay after it is written.

Between samples the command is held (zero-order hold) and the state is
integrated by classic RK4 with a fixed inner step (default 1 ms), compiled in
sim/physics/dynamics.py; against scipy's solve_ivp on independently written equations
the error over 3 s is below 1e-9 rad (tests/test_simulate.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.errors import ParameterError
from sim.physics import dynamics
from sim.physics.dynamics import Vector
from sim.physics.nxt_host import NxtHostEstimator
from sim.physics.nxt_io import (
    BATTERY_DEFAULT_MV,
    battery_reading_mv,
    max_motor_voltage,
    mean_tacho,
    power_for_volts,
    volts_for_power,
)
from sim.physics.nxt_robot import WHEEL_PORTS, GyroConfig, NxtRobot
from sim.physics.odometry import Odometry
from sim.physics.params import LinearReducedModel, PhysicalParams, linear_model_from_params

FIDELITIES = ("reduced", "full", "nxt")
INPUT_MODES = {"reduced": ("v",), "full": ("v", "u"), "nxt": ("volts", "v")}
DEFAULT_INPUT_MODE = {"reduced": "v", "full": "v", "nxt": "volts"}


@dataclass
class Reading:
    """What the controller sees at a sample: angles rad, rates rad/s."""

    phi: float
    phi_dot: float
    theta: float
    theta_dot: float
    gyro_raw: int | None = None
    tacho_deg: float | None = None     # the wheels' motors' mean tacho, deg (what theta is made of)
    battery_mv: float = math.nan       # NXT plants: the battery's last reading (its terminal voltage), mV
    tachos: tuple[int, int] | None = None   # (right, left) whole degrees, each as its wheel rolls forward
    heading: float = math.nan          # rad, from the tachos (sim/physics/odometry.py)
    x: float = math.nan                # m, the odometry's position
    y: float = math.nan


class SimPlant:
    """Base: true state x = [phi, phi_dot, theta, theta_dot], command held between writes."""

    fidelity = "base"

    def __init__(self, input_mode: str, kind: int, constants: Vector, inner_step: float = 1e-3) -> None:
        if input_mode not in INPUT_MODES[self.fidelity]:
            raise ParameterError("input_mode", f"must be one of {', '.join(INPUT_MODES[self.fidelity])} "
                                               f"for the {self.fidelity} plant; got {input_mode!r}")
        if not (1e-5 <= inner_step <= 0.1):
            raise ParameterError("inner_step", f"must be within [1e-5, 0.1] s; got {inner_step}")
        self.input_mode = input_mode
        self.inner_step = inner_step
        self.kind = kind                 # which equations of sim/physics/dynamics.py
        self.constants = constants
        self.x: Vector = np.zeros(4)
        self.t = 0.0
        self.command = 0.0

    # -- interface --------------------------------------------------------
    def reset(self, phi0: float = 0.0, phi_dot0: float = 0.0) -> None:
        self.x = np.array([phi0, phi_dot0, 0.0, 0.0])
        self.t = 0.0
        self.command = 0.0

    def read(self) -> Reading:
        phi, phi_dot, theta, theta_dot = self.x
        return Reading(float(phi), float(phi_dot), float(theta), float(theta_dot))

    def write(self, command: float) -> None:
        self.command = float(command)

    def push(self, phi_dot_change: float) -> None:
        """A disturbance impulse: an instantaneous change of the body rate, rad/s."""
        self.x = self.x.copy()
        self.x[1] += phi_dot_change

    def advance(self, duration: float) -> None:
        self.x = dynamics.advance(self.kind, self.constants, self.x, self.applied_command(), duration,
                                  self.inner_step)
        self.t += duration

    def derivative(self, x: Vector) -> Vector:
        """dx/dt at state x under the command now applied (for checks against other integrators)."""
        phi_ddot, theta_ddot = dynamics.accelerations(self.kind, self.constants, float(x[0]), float(x[1]),
                                                      float(x[3]), self.applied_command())
        return np.array([x[1], phi_ddot, x[3], theta_ddot])

    def applied_command(self) -> float:
        """What the equations receive: the written command, unless the plant delays it."""
        return self.command


class ReducedPlant(SimPlant):
    """Model (27).  theta is integrated from v so the drift can be seen."""

    fidelity = "reduced"

    def __init__(self, model: LinearReducedModel, input_mode: str = "v", inner_step: float = 1e-3) -> None:
        super().__init__(input_mode, dynamics.REDUCED, dynamics.reduced_constants(model), inner_step)
        self.model = model


class FullPlant(SimPlant):
    """Model (17); the command is v through (24), or the force u itself."""

    fidelity = "full"

    def __init__(self, params: PhysicalParams, input_mode: str = "v", inner_step: float = 1e-3) -> None:
        kind = dynamics.FULL_V if input_mode == "v" else dynamics.FULL_U
        super().__init__(input_mode, kind, dynamics.full_constants(params), inner_step)
        self.params = params


@dataclass
class NxtConfig:
    """The robot and its link as the simulated `nxt` plant runs them."""

    battery_mv: float = BATTERY_DEFAULT_MV
    link_delay: float = 0.003          # s from write() to the brick
    gyro: GyroConfig = field(default_factory=GyroConfig)
    gyro_drift_alpha: float | None = None   # the host's offset tracking, None = off
    calibration_samples: int = 100     # readings at rest (one per tick) before the run
    battery_period: float = 1.0        # s between the host's battery readings during a run (as NxtHardware)
    seed: int = 0


class NxtPlant(SimPlant):
    """The real robot as far as the controller can tell (see module docstring): the robot of
    sim/physics/nxt_robot.py (the same one the emulated brick runs), the link's delay, and the host's
    estimate of sim/physics/nxt_host.py (the same one the service's NXT plant runs)."""

    fidelity = "nxt"

    def __init__(self, params: PhysicalParams, input_mode: str = "volts", inner_step: float = 1e-3,
                 config: NxtConfig | None = None) -> None:
        self.params = params
        self.config = config or NxtConfig()
        self.robot = self._new_robot(inner_step)
        super().__init__(input_mode, dynamics.NXT, dynamics.nxt_constants(params), inner_step)
        self._setup_host()

    def _new_robot(self, inner_step: float) -> NxtRobot:
        c = self.config
        return NxtRobot(self.params, c.gyro, c.battery_mv, c.seed, tick=inner_step)

    def _setup_host(self) -> None:
        self._read_battery()
        g = self.config.gyro
        self.host = NxtHostEstimator(g.counts_per_deg_s, g.sign, self.config.gyro_drift_alpha)
        self.odometry = Odometry(self.params.R, self.params.W)
        self.steer_volts = 0.0
        self.last_volts = 0.0
        self.power = 0
        self._last_reading: Reading | None = None
        self._ticks0 = self.robot.ticks            # the robot's clock when the run started

    @property
    def x(self) -> Vector:
        return self.robot.x

    @x.setter
    def x(self, value: Vector) -> None:
        self.robot.x = value

    @property
    def applied_volts(self) -> float:
        """The voltage at the motors now (a command reaches them a link delay after it is written)."""
        return self.robot.volts()

    def reset(self, phi0: float = 0.0, phi_dot0: float = 0.0) -> None:
        """A fresh robot (same seed: the same noise) at the lean, calibrated at rest as the service does
        before a run, one reading per tick; the person holding the robot tells the estimator its angle."""
        self.robot = self._new_robot(self.inner_step)
        self.robot.reset(phi0, phi_dot0)
        samples = []
        for _ in range(self.config.calibration_samples):
            samples.append(self.robot.gyro_counts())
            self.robot.step()
        self.robot.release()
        self._setup_host()
        self.calibration = self.host.calibrate(samples)
        self.host.phi = phi0
        self.t = 0.0
        self.command = 0.0

    def _read_battery(self) -> None:
        """The host turns volts into PWM with the battery voltage it last read (GETBATTERYLEVEL, as NxtHardware):
        before the run, then once every ``battery_period``, in a telegram right after a motor command (it
        reaches the brick with it, a link delay after the write; the reading sags with the load)."""
        self.battery_mv = battery_reading_mv(self.robot.battery_level_mv())
        self.v_max = max_motor_voltage(self.battery_mv)
        self._battery_tick = self.robot.ticks
        self._battery_at: float | None = None

    def _battery_telegram(self) -> None:
        """Answer a battery reading due by now (before the robot steps past its arrival, as the brick would)."""
        if self._battery_at is not None and (self.robot.ticks + 1) * self.inner_step > self._battery_at + 1e-12:
            self._read_battery()

    def quantize(self, volts: float) -> tuple[int, float]:
        """Volts -> whole-percent PWM of the battery-limited maximum, and back."""
        power = power_for_volts(volts, self.v_max)
        return power, volts_for_power(power, self.v_max)

    def write(self, command: float, in_volts: bool = False, steer: float = 0.0) -> None:
        """The command as the plant's input mode reads it, or as volts when ``in_volts`` (the
        balancing controller's output, whatever the mode); ``steer`` V added to the right wheel's motor and
        taken from the left's (the yaw loop's, sim/control/drive.py)."""
        self.command = float(command)
        if in_volts or self.input_mode == "volts":
            volts = command
        else:   # model inverse from what the sensors say, not from the true state
            r = self._last_reading or self.read()
            theta_dot = 0.0 if math.isnan(r.theta_dot) else r.theta_dot
            volts = dynamics.nxt_volts_for_wheel_acceleration(self.constants, r.phi, r.phi_dot, theta_dot, command)
        self.power, self.last_volts = self.quantize(volts)
        arrives = self.robot.t + self.config.link_delay
        if steer == 0.0:
            powers = (self.power, self.power)
        else:
            (right, v_right), (left, v_left) = self.quantize(volts + steer), self.quantize(volts - steer)
            powers, self.last_volts = (right, left), 0.5 * (v_right + v_left)
        self.steer_volts = float(steer)
        for port, power in zip(WHEEL_PORTS, powers, strict=True):
            self.robot.schedule_duty(port, power, arrives)
        if self._battery_at is None and \
                (self.robot.ticks - self._battery_tick) * self.inner_step >= self.config.battery_period - 1e-9:
            self._battery_at = arrives
            self._battery_telegram()

    def wheel_acceleration(self, volts: float, r: Reading) -> float:
        """theta_ddot that ``volts`` gives at the state the sensors report (the motor model forward)."""
        theta_dot = 0.0 if math.isnan(r.theta_dot) else r.theta_dot
        return float(dynamics.nxt_accelerations(self.constants, r.phi, r.phi_dot, theta_dot, volts)[1])

    def read(self) -> Reading:
        raw = self.robot.gyro_counts()
        # the encoders count the motor sides (their common motion and the yaw's share), in whole degrees
        right, left = (int(math.floor(self.robot.motor_angle_deg(port))) for port in WHEEL_PORTS)
        tacho = mean_tacho(right, left)
        phi_hat, rate, theta_hat, theta_dot = self.host.update(self.t, raw, tacho)
        x, y, heading = self.odometry.update(right, left, phi_hat)
        self._last_reading = Reading(phi_hat, rate, theta_hat, theta_dot, raw, tacho, self.battery_mv, (right, left),
                                     heading, x, y)
        return self._last_reading

    def push(self, phi_dot_change: float) -> None:
        self.robot.push(phi_dot_change)

    def advance(self, duration: float) -> None:
        """Tick by tick (``duration`` in whole ticks); a command lands at the first tick at or after its arrival."""
        for _ in range(max(1, int(round(duration / self.inner_step)))):
            self._battery_telegram()
            self.robot.step()
        self._battery_telegram()
        self.t = (self.robot.ticks - self._ticks0) * self.inner_step

    def applied_command(self) -> float:
        return self.robot.volts()


def make_plant(fidelity: str, *, model: LinearReducedModel | None = None, params: PhysicalParams | None = None,
               input_mode: str | None = None, inner_step: float = 1e-3,
               nxt_config: NxtConfig | None = None) -> SimPlant:
    """Build a plant of the given fidelity; ``reduced`` needs a model, the others physical parameters."""
    if fidelity not in FIDELITIES:
        raise ParameterError("fidelity", f"must be one of {', '.join(FIDELITIES)}; got {fidelity!r}")
    mode = input_mode or DEFAULT_INPUT_MODE[fidelity]
    if fidelity == "reduced":
        if model is None:
            if params is None:
                raise ParameterError("model", "the reduced plant needs a model or physical parameters")
            model = linear_model_from_params(params)
        return ReducedPlant(model, mode, inner_step)
    if params is None:
        raise ParameterError("model", f"the {fidelity} plant needs physical parameters (preset table1); "
                                      "the published preset only defines the reduced model")
    if fidelity == "full":
        return FullPlant(params, mode, inner_step)
    return NxtPlant(params, mode, inner_step, nxt_config)

