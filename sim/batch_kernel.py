"""Compiled loops over many runs and over one continuous run (numba).

Pure numpy spent ~85 % of its time in np.sin/np.cos (~8 ns an element on
these CPUs, no SIMD) plus temporaries; the compiled loop keeps each run's
state in registers and spreads runs over the cores.  The plant equations and
the control laws are those of sim/dynamics.py and sim/laws.py, the same ones
the step-by-step plants and controllers use.
"""
from __future__ import annotations

import numpy as np
from numba import prange

from .dynamics import Vector, accelerations, rk4
from .jit import compiled, compiled_parallel
from .laws import continuous_pid, pid_with_delay, saturate

Matrix = Vector


@compiled_parallel
def run_batch(kind: int, plant: Matrix, gains: Matrix, x0: Matrix, T: float, sub: int, u_limit: float,
              fall_limit: float, samples: int) -> tuple[Matrix, Vector, Vector]:
    """The discrete law (68) on N plants: plant (N, k) constants of ``kind`` (sim/dynamics.py),
    gains (N, 4) = q0 q1 q2 gamma, x0 (N, 2) = phi0, phi_dot0; u_limit <= 0 means none.

    Returns final (N, 4), fell_at (N,) (nan if it stayed up), peak |u| (N,).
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
            u = saturate(pid_with_delay(q0, q1, q2, gm, u1, u2, e, e1, e2), u_limit)
            pk = max(pk, abs(u))
            u2, u1, e2, e1 = u1, u, e1, e
            phi, phi_dot, theta, theta_dot = rk4(kind, p, phi, phi_dot, theta, theta_dot, u, h, sub)
            if not abs(phi) <= fall_limit:
                fell_at[i] = (k + 1) * T
                break
        final[i, 0], final[i, 1], final[i, 2], final[i, 3] = phi, phi_dot, theta, theta_dot
        peak[i] = pk
    return final, fell_at, peak


# --------------------------------------------------------------------------- continuous loop
@compiled
def closed_loop_rhs(kind: int, p: Vector, kp: float, ki: float, kd: float, lim: float, x: Vector) -> Vector:
    """Continuous PID (55)-(56) around plant ``kind``: x = [phi, phi_dot, theta, theta_dot, xi], e = -phi."""
    cmd, xi_rate = continuous_pid(kp, ki, kd, lim, -x[0], -x[1], x[4])
    phi_ddot, theta_ddot = accelerations(kind, p, x[0], x[1], x[3], cmd)
    out = np.empty(5)
    out[0], out[1], out[2], out[3], out[4] = x[1], phi_ddot, x[3], theta_ddot, xi_rate
    return out


@compiled
def run_continuous(kind: int, p: Vector, kp: float, ki: float, kd: float, lim: float, x0: Vector, h: float,
                   sub: int, steps: int, fall_limit: float) -> tuple[Matrix, int]:
    """RK4 with ``sub`` inner steps per recorded step of ``h`` s; stops after the step where |phi|
    passes fall_limit.  Returns (states at every recorded step, steps done)."""
    X = np.empty((steps + 1, 5))
    X[0] = x0
    x = x0.copy()
    g = h / sub
    for i in range(steps):
        for _ in range(sub):
            k1 = closed_loop_rhs(kind, p, kp, ki, kd, lim, x)
            k2 = closed_loop_rhs(kind, p, kp, ki, kd, lim, x + 0.5 * g * k1)
            k3 = closed_loop_rhs(kind, p, kp, ki, kd, lim, x + 0.5 * g * k2)
            k4 = closed_loop_rhs(kind, p, kp, ki, kd, lim, x + g * k3)
            x = x + g / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
        X[i + 1] = x
        if not abs(x[0]) <= fall_limit:
            return X[: i + 2], i + 1
    return X, steps
