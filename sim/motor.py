"""The `nxt` physics: the full model driven by two NXT DC motors (NXTway-GS).

Equations (Yamamoto, NXTway-GS; both wheels driven alike, so the 2-D model
applies) with Jm the rotor inertia and n the gear ratio:

  [a + 2 n^2 Jm] th_dd + [c cos(phi) - 2 n^2 Jm] phi_dd - c phi_d^2 sin(phi) = F_th
  [c cos(phi) - 2 n^2 Jm] th_dd + [b + 2 n^2 Jm] phi_dd - M g L sin(phi)     = F_phi
  F_th  =  2 alpha V - 2 (beta + fw) th_d + 2 beta phi_d
  F_phi = -2 alpha V + 2 beta th_d - 2 beta phi_d
  alpha = n Kt / Rm,  beta = n Kt Kb / Rm + fm

a, b, c as in eqs. (13)-(14).  Unlike the paper's model, the motor torque
reacts on the body (the stator is part of it) and back-EMF opposes the
wheel's speed *relative to the body*.
"""
from __future__ import annotations

import math

import numpy as np

from .params import PhysicalParams

BATTERY_DEFAULT_MV = 8000.0


def max_motor_voltage(battery_mv: float) -> float:
    """NXTway-GS empirical full-PWM voltage, V: 0.001089 V_B[mV] - 0.625."""
    return 0.001089 * battery_mv - 0.625


def nxt_dynamics(x: np.ndarray, volts: float, p: PhysicalParams) -> np.ndarray:
    """State derivative of the `nxt` plant for motor voltage ``volts`` on both wheels."""
    phi, phi_d, _th, th_d = x
    m11, m12, m22 = _mass_matrix(phi, p)
    f_th, f_phi = _motor_forces(volts, phi_d, th_d, p)
    r1 = f_th + p.coupling * phi_d**2 * math.sin(phi)
    r2 = f_phi + p.M * p.g * p.L * math.sin(phi)
    det = m11 * m22 - m12 * m12
    th_dd = (m22 * r1 - m12 * r2) / det
    phi_dd = (m11 * r2 - m12 * r1) / det
    return np.array([phi_d, phi_dd, th_d, th_dd])


def voltage_for_wheel_acceleration(x: np.ndarray, v: float, p: PhysicalParams) -> float:
    """Invert the motor model: the voltage that makes th_dd = v now (the `v` input on `nxt`)."""
    phi, phi_d, _th, th_d = x
    m11, m12, m22 = _mass_matrix(phi, p)
    alpha, beta = motor_constants(p)
    # th_dd = (m22 r1 - m12 r2)/det with r1, r2 affine in V:
    f_th0, f_phi0 = _motor_forces(0.0, phi_d, th_d, p)
    r1_0 = f_th0 + p.coupling * phi_d**2 * math.sin(phi)
    r2_0 = f_phi0 + p.M * p.g * p.L * math.sin(phi)
    det = m11 * m22 - m12 * m12
    slope = (m22 * 2 * alpha + m12 * 2 * alpha) / det
    offset = (m22 * r1_0 - m12 * r2_0) / det
    return (v - offset) / slope


def motor_constants(p: PhysicalParams) -> tuple[float, float]:
    alpha = p.n * p.Kt / p.Rm
    beta = p.n * p.Kt * p.Kb / p.Rm + p.fm
    return alpha, beta


def _mass_matrix(phi: float, p: PhysicalParams) -> tuple[float, float, float]:
    jm2 = 2 * p.n**2 * p.jm
    return (p.wheel_inertia_term + jm2,
            p.coupling * math.cos(phi) - jm2,
            p.body_inertia_term + jm2)


def _motor_forces(volts: float, phi_d: float, th_d: float, p: PhysicalParams) -> tuple[float, float]:
    alpha, beta = motor_constants(p)
    f_th = 2 * alpha * volts - 2 * (beta + p.fw) * th_d + 2 * beta * phi_d
    f_phi = -2 * alpha * volts + 2 * beta * th_d - 2 * beta * phi_d
    return f_th, f_phi
