"""Compiled inner loop of the batch simulation (numba), one run per thread task.

Pure numpy spent ~85 % of its time in np.sin/np.cos (~8 ns an element on
these CPUs, no SIMD) plus temporaries; the compiled loop keeps each run's
state in registers and spreads runs over the cores.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

REDUCED, FULL = 0, 1


@njit(cache=True, inline="always")
def _phi_ddot(kind, p, s, co, phi_dot, v):
    if kind == REDUCED:
        return p[0] * s + p[1] * co * v            # (27): a21 sin + b2 cos v
    a, b, c, mgl = p[0], p[1], p[2], p[3]
    u = (a - (c * co) ** 2 / b) * v - c * s * phi_dot * phi_dot + c * mgl * s * co / b   # (24)
    delta = a * b - (c * co) ** 2
    return (-c * co * (u + c * phi_dot * phi_dot * s) + mgl * s * a) / delta            # (17)


@njit(cache=True, parallel=True)
def run_batch(kind, plant, gains, x0, T, sub, u_limit, fall_limit, samples):
    """plant (n, 4), gains (n, 4) = q0 q1 q2 gamma, x0 (n, 2); u_limit <= 0 means none.

    Returns final (n, 4), fell_at (n,) (nan if it stayed up), peak |u| (n,).
    """
    n = x0.shape[0]
    final = np.empty((n, 4))
    fell_at = np.full(n, np.nan)
    peak = np.zeros(n)
    h = T / sub
    for i in prange(n):
        p = plant[i]
        q0, q1, q2, gm = gains[i, 0], gains[i, 1], gains[i, 2], gains[i, 3]
        phi, phi_dot, theta, theta_dot = x0[i, 0], x0[i, 1], 0.0, 0.0
        u1 = u2 = e1 = e2 = 0.0
        pk = 0.0
        for k in range(samples):
            e = -phi
            u = (1 - gm) * u1 + gm * u2 + q0 * e + q1 * e1 + q2 * e2
            if u_limit > 0:
                u = min(max(u, -u_limit), u_limit)
            pk = max(pk, abs(u))
            u2, u1, e2, e1 = u1, u, e1, e
            for _ in range(sub):
                k1p = phi_dot
                k1v = _phi_ddot(kind, p, math.sin(phi), math.cos(phi), phi_dot, u)
                a2 = phi + 0.5 * h * k1p
                k2p = phi_dot + 0.5 * h * k1v
                k2v = _phi_ddot(kind, p, math.sin(a2), math.cos(a2), k2p, u)
                a3 = phi + 0.5 * h * k2p
                k3p = phi_dot + 0.5 * h * k2v
                k3v = _phi_ddot(kind, p, math.sin(a3), math.cos(a3), k3p, u)
                a4 = phi + h * k3p
                k4p = phi_dot + h * k3v
                k4v = _phi_ddot(kind, p, math.sin(a4), math.cos(a4), k4p, u)
                phi += h / 6.0 * (k1p + 2.0 * (k2p + k3p) + k4p)
                phi_dot += h / 6.0 * (k1v + 2.0 * (k2v + k3v) + k4v)
            theta += theta_dot * T + 0.5 * u * T * T     # theta_ddot = v, held
            theta_dot += u * T
            if not abs(phi) <= fall_limit:
                fell_at[i] = (k + 1) * T
                break
        final[i, 0], final[i, 1], final[i, 2], final[i, 3] = phi, phi_dot, theta, theta_dot
        peak[i] = pk
    return final, fell_at, peak


# --------------------------------------------------------------------------- continuous loop
INPUT_V, INPUT_U = 0, 1


@njit(cache=True)
def closed_loop_rhs(kind, mode, p, kp, ki, kd, lim, x):
    """Continuous PID (55)-(56) around the reduced (27) or full (17) model.

    x = [phi, phi_dot, theta, theta_dot, xi]; e = -phi.  With lim > 0 the
    output is clipped and the integrator clamped while saturated.
    """
    phi, phi_dot, th_dot, xi = x[0], x[1], x[3], x[4]
    e = -phi
    raw = kp * e + xi - kd * phi_dot
    cmd = raw
    xi_rate = ki * e
    if lim > 0:
        cmd = min(max(raw, -lim), lim)
        if abs(raw) > lim and raw * ki * e > 0:
            xi_rate = 0.0
    s, co = math.sin(phi), math.cos(phi)
    out = np.empty(5)
    out[0] = phi_dot
    out[2] = th_dot
    out[4] = xi_rate
    if kind == REDUCED or mode == INPUT_V:
        out[1] = _phi_ddot(kind, p, s, co, phi_dot, cmd)
        out[3] = cmd                      # decoupled: theta_ddot = v
    else:                                 # full model, output applied as the force u of (15)
        a, b, c, mgl = p[0], p[1], p[2], p[3]
        delta = a * b - (c * co) ** 2
        forcing = cmd + c * phi_dot * phi_dot * s
        out[1] = (-c * co * forcing + mgl * s * a) / delta
        out[3] = (b * forcing - c * co * mgl * s) / delta
    return out


@njit(cache=True)
def run_continuous(kind, mode, p, kp, ki, kd, lim, x0, h, steps, fall_limit):
    """Fixed-step RK4; stops after the step where |phi| passes fall_limit. Returns (states, steps done)."""
    X = np.empty((steps + 1, 5))
    X[0] = x0
    x = x0.copy()
    for i in range(steps):
        k1 = closed_loop_rhs(kind, mode, p, kp, ki, kd, lim, x)
        k2 = closed_loop_rhs(kind, mode, p, kp, ki, kd, lim, x + 0.5 * h * k1)
        k3 = closed_loop_rhs(kind, mode, p, kp, ki, kd, lim, x + 0.5 * h * k2)
        k4 = closed_loop_rhs(kind, mode, p, kp, ki, kd, lim, x + h * k3)
        x = x + h / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
        X[i + 1] = x
        if not abs(x[0]) <= fall_limit:
            return X[: i + 2], i + 1
    return X, steps
