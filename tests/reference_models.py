"""The plant equations written a second time, independently of sim/dynamics.py, for checks.

Straight from the Lagrangian in matrix form, M(q) q_ddot = f(q, q_dot, input), solved with
numpy's linear solver; nothing here is shared with the code under test but the parameters.
"""
import math

import numpy as np


def _mass_and_forcing(x, p, jm2=0.0):
    phi, phi_dot = x[0], x[1]
    a = (2 * p.m + p.M) * p.R**2 + 2 * (p.m * p.R**2 / 2 if p.Jw_override is None else p.Jw_override)
    b = p.M * p.L**2 + p.Jphi
    c = p.M * p.L * p.R
    mass = np.array([[a + jm2, c * math.cos(phi) - jm2], [c * math.cos(phi) - jm2, b + jm2]])
    gravity_and_centripetal = np.array([c * phi_dot**2 * math.sin(phi), p.M * p.g * p.L * math.sin(phi)])
    return mass, gravity_and_centripetal


def full_rhs(x, u, p):
    """Eqs. (13)-(16): generalized force u on theta.  Returns dx for x = [phi, phi_dot, theta, theta_dot]."""
    mass, f = _mass_and_forcing(x, p)
    theta_dd, phi_dd = np.linalg.solve(mass, f + np.array([u, 0.0]))
    return np.array([x[1], phi_dd, x[3], theta_dd])


def force_for_wheel_acceleration(x, v, p):
    """The u that makes theta_ddot = v (what (24) must give), found from two solves (theta_ddot is affine in u)."""
    at0, at1 = full_rhs(x, 0.0, p)[3], full_rhs(x, 1.0, p)[3]
    return (v - at0) / (at1 - at0)


def reduced_rhs(x, v, a21, b2):
    """Eq. (27) with theta_ddot = v."""
    return np.array([x[1], a21 * math.sin(x[0]) + b2 * math.cos(x[0]) * v, x[3], v])


def nxt_rhs(x, volts, p):
    """NXTway-GS (Yamamoto 2008, eqs. 3.11-3.18), both wheels at ``volts``."""
    alpha = p.n * p.Kt / p.Rm
    beta = p.n * p.Kt * p.Kb / p.Rm + p.fm
    phi_dot, theta_dot = x[1], x[3]
    motor = np.array([2 * alpha * volts - 2 * (beta + p.fw) * theta_dot + 2 * beta * phi_dot,
                      -2 * alpha * volts + 2 * beta * theta_dot - 2 * beta * phi_dot])
    mass, f = _mass_and_forcing(x, p, jm2=2 * p.n**2 * p.jm)
    theta_dd, phi_dd = np.linalg.solve(mass, f + motor)
    return np.array([x[1], phi_dd, x[3], theta_dd])


def continuous_pid(kp, ki, kd, limit, e, e_dot, xi):
    """Eqs. (55)-(56) with clamping anti-windup, written apart from sim/laws.py: (output, d xi/dt)."""
    raw = kp * e + xi + kd * e_dot
    saturated = limit is not None and abs(raw) > limit
    xi_rate = 0.0 if saturated and raw * ki * e > 0 else ki * e
    return (max(-limit, min(limit, raw)) if saturated else raw), xi_rate
