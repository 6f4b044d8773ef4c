"""The `nxt` physics: the full model driven by two NXT DC motors (NXTway-GS).

Equations (Yamamoto, NXTway-GS; both wheels driven alike, so the 2-D model
applies) in sim/dynamics.py (``nxt_accelerations``).  Unlike the paper's model,
the motor torque reacts on the body (the stator is part of it) and back-EMF
opposes the wheel's speed *relative to the body*.  These are the array-level
faces of those equations, with the battery-to-voltage rule.
"""
from __future__ import annotations

import numpy as np

from .dynamics import Vector, motor_constants, nxt_accelerations, nxt_constants, nxt_volts_for_wheel_acceleration
from .params import PhysicalParams

BATTERY_DEFAULT_MV = 8000.0

__all__ = ["BATTERY_DEFAULT_MV", "max_motor_voltage", "motor_constants", "nxt_dynamics",
           "voltage_for_wheel_acceleration"]


def max_motor_voltage(battery_mv: float) -> float:
    """NXTway-GS empirical full-PWM voltage, V: 0.001089 V_B[mV] - 0.625."""
    return 0.001089 * battery_mv - 0.625


def nxt_dynamics(x: Vector, volts: float, p: PhysicalParams) -> Vector:
    """State derivative of the `nxt` plant for motor voltage ``volts`` on both wheels."""
    phi_ddot, theta_ddot = nxt_accelerations(nxt_constants(p), float(x[0]), float(x[1]), float(x[3]), float(volts))
    return np.array([x[1], phi_ddot, x[3], theta_ddot], dtype=np.float64)


def voltage_for_wheel_acceleration(x: Vector, v: float, p: PhysicalParams) -> float:
    """Invert the motor model: the voltage that makes th_dd = v now (the `v` input on `nxt`)."""
    return float(nxt_volts_for_wheel_acceleration(nxt_constants(p), float(x[0]), float(x[1]), float(x[3]), float(v)))
