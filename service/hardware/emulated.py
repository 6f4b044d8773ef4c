"""The `nxt` physics of sim/ inside an emulated brick, reached over the real USB code path."""
from __future__ import annotations

import math

import numpy as np

from nxt_link.brick import max_motor_voltage
from nxt_link.emulator import BrickConfig, EmulatedBrick, Faults
from nxt_link.usb_backend import EmulatedUsbBackend
from sim import dynamics
from sim.params import PhysicalParams, table1

from .config import PlantConfig
from .nxt import NxtHardware


class NxtPhysics:
    """The `nxt` plant of sim/ as the physics of an EmulatedBrick (wall-clock time).

    While ``held`` the body is held still at its angle (calibration, before a
    run).  Both wheel motors get the mean of ports B and C's duty.
    """

    def __init__(self, params: PhysicalParams, battery_mv: float = 8000.0, step: float = 1e-3) -> None:
        self.params = params
        self.constants = dynamics.nxt_constants(params)
        self.v_max = max_motor_voltage(battery_mv)
        self.step = step
        self.x = np.zeros(4)
        self.t: float | None = None
        self.duty = [0.0, 0.0, 0.0]
        self.held = True

    def reset(self, phi0: float, phi_dot0: float = 0.0) -> None:
        self.x = np.array([phi0, phi_dot0, 0.0, 0.0])
        self.held = True

    def advance(self, t: float) -> None:
        if self.t is None or self.held:
            self.t = t
            return
        volts = 0.5 * (self.duty[1] + self.duty[2]) / 100.0 * self.v_max
        if t - self.t > 1e-9:
            self.x = dynamics.advance(dynamics.NXT, self.constants, self.x, volts, t - self.t, self.step)
        self.t = t

    def gyro_rate_deg_s(self) -> float:
        return 0.0 if self.held else math.degrees(self.x[1])

    def motor_angle_deg(self, port: int) -> float:
        return math.degrees(self.x[2] - self.x[0])

    def set_duty(self, port: int, duty: float) -> None:
        self.duty[port] = duty


def emulated_nxt(config: PlantConfig, sample_time: float, faults: Faults | None = None) -> NxtHardware:
    """An NXT plant whose brick is emulated (firmware pacing of one telegram per ms) on the `nxt` physics."""
    physics = NxtPhysics(table1())
    brick = EmulatedBrick(physics, BrickConfig(telegram_period=0.001), faults or Faults())
    return NxtHardware(config, sample_time, EmulatedUsbBackend([brick]), physics, brick)
