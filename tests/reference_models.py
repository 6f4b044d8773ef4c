"""The plant equations written a second time, independently of sim/physics/dynamics.py, for checks.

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
    """Eqs. (55)-(56) with clamping anti-windup, written apart from sim/control/laws.py: (output, d xi/dt)."""
    raw = kp * e + xi + kd * e_dot
    saturated = limit is not None and abs(raw) > limit
    xi_rate = 0.0 if saturated and raw * ki * e > 0 else ki * e
    return (max(-limit, min(limit, raw)) if saturated else raw), xi_rate


def drivetrain_rhs(y, volts, p, stiffness=3e3, damping_ratio=1.5, eps=2e-4):
    """The truer drivetrain written apart from sim/physics/drivetrain.py, as one smooth, stiff ODE (integrate it with an
    implicit method): y = [phi, phi_dot, theta, theta_dot, psi, psi_dot], psi the motor side's angle relative
    to the body (both motors alike).  The hybrid model's rigid contact, plastic impacts and exact sticking
    become a stiff one-sided spring-damper on the gear play and a regularized (tanh) friction with a static
    peak; both tend to the hybrid model as stiffness grows and eps shrinks."""
    phi, phi_dot, theta, theta_dot, psi, psi_dot = y
    J = p.n**2 * p.jm
    alpha = p.n * p.Kt / p.Rm
    beta = p.n * p.Kt * p.Kb / p.Rm + p.fm
    half = math.radians(p.gap_deg) / 2
    delta, delta_dot = psi - (theta - phi), psi_dot - (theta_dot - phi_dot)
    damping = 2 * damping_ratio * math.sqrt(stiffness * J)
    if delta > half:                                   # pushing the wheel forward: compression only
        mesh = max(0.0, stiffness * (delta - half) + damping * delta_dot)
    elif delta < -half:
        mesh = min(0.0, stiffness * (delta + half) + damping * delta_dot)
    else:
        mesh = 0.0
    # friction: Coulomb plus a static peak near rest (Brown & McPhee's regularized form)
    v = psi_dot / eps
    friction = p.coulomb * math.tanh(v) + (p.static - p.coulomb) * (v / 4) / (0.25 * (v / 4) ** 2 + 0.75) ** 2
    psi_ddot = (alpha * volts - beta * psi_dot - friction - mesh) / J
    mass, f = _mass_and_forcing(np.array([phi, phi_dot, theta, theta_dot]), p)
    theta_dd, phi_dd = np.linalg.solve(mass, f + np.array([2 * mesh - 2 * p.fw * theta_dot, -2 * mesh]))
    return np.array([phi_dot, phi_dd, theta_dot, theta_dd, psi_dot, psi_ddot])


def battery_volts(duty, p, voc_mv, omega):
    """The motor voltage at PWM ``duty`` with the battery sagging under both motors and the brick (solved by
    fixed-point iteration, apart from sim/physics/drivetrain.py's closed form)."""
    terminal = voc_mv / 1000.0
    for _ in range(50):
        v_max = 1.089 * terminal - 0.625
        current = (duty * v_max - p.Kb * p.n * omega) / p.Rm
        terminal = voc_mv / 1000.0 - p.battery_resistance * (p.idle_current + 2 * duty * current)
    return duty * (1.089 * terminal - 0.625)
