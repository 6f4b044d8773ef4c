"""The control laws, once, compiled: the step objects of sim/control/controllers.py and the batch
kernels of sim/kernels/batch_kernel.py both evaluate these.

A limit <= 0 means "no limit" (numba has no Optional floats on the hot path).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sim.jit import compiled

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]


@compiled
def pid_with_delay(q0: float, q1: float, q2: float, gamma: float, u1: float, u2: float,
                   e: float, e1: float, e2: float) -> float:
    """Eq. (68): u(k) = (1 - gamma) u(k-1) + gamma u(k-2) + q0 e(k) + q1 e(k-1) + q2 e(k-2)."""
    return (1.0 - gamma) * u1 + gamma * u2 + q0 * e + q1 * e1 + q2 * e2


@compiled
def saturate(u: float, limit: float) -> float:
    """Clip to [-limit, limit]; limit <= 0: no limit."""
    if limit > 0:
        return min(max(u, -limit), limit)
    return u


@compiled
def continuous_pid(kp: float, ki: float, kd: float, limit: float, e: float, e_dot: float,
                   xi: float) -> tuple[float, float]:
    """Eqs. (55)-(56): (output, d xi/dt) of u = kp e + xi + kd de/dt, xi' = ki e.

    With a limit the output is clipped and the integrator is clamped while the output
    is saturated in the direction the error pushes it (clamping anti-windup).
    """
    raw = kp * e + xi + kd * e_dot
    xi_rate = ki * e
    if limit > 0 and abs(raw) > limit and raw * ki * e > 0:
        xi_rate = 0.0
    return saturate(raw, limit), xi_rate


@compiled
def balance_law(K: Vector, M: Matrix, Phi: Matrix, gamma0: Vector, gamma1: Vector, lag: int, T: float,
                limit: float, estimate: Vector, history: Vector, phi: float, phi_dot: float,
                theta: float, theta_ref: float = 0.0, theta_dot_ref: float = 0.0,
                u_ff: float = 0.0, phi_ref: float = 0.0, phi_dot_ref: float = 0.0) -> tuple[float, float]:
    """One sample of the balancing controller (sim/control/balance.py, docs/balance.md (B7)-(B9)).

    K = [k_phi, k_phi_dot, k_theta, k_theta_dot, k_i, k_u1, k_u2, ...] (k_uj multiplies u(k-j));
    M (4 x 3) the estimator gain on y = [phi, phi_dot, theta]; Phi, gamma0, gamma1, lag the delayed
    model.  ``estimate`` = [x_pred (4), xi] and ``history`` = [u(k-1), u(k-2), ...] are updated in
    place.  Driving (sim/control/drive.py): the wheels track theta_ref, theta_dot_ref (rad, rad/s), the body phi_ref,
    phi_dot_ref (the lean the acceleration takes) and u_ff (V) is the voltage they take; the feedback acts on
    the deviations from them, xi integrates the wheel angle's error.  Returns (applied, unlimited) u, volts.
    """
    i0, i1, i2 = phi - estimate[0], phi_dot - estimate[1], theta - estimate[2]
    x0 = estimate[0] + M[0, 0] * i0 + M[0, 1] * i1 + M[0, 2] * i2
    x1 = estimate[1] + M[1, 0] * i0 + M[1, 1] * i1 + M[1, 2] * i2
    x2 = estimate[2] + M[2, 0] * i0 + M[2, 1] * i1 + M[2, 2] * i2
    x3 = estimate[3] + M[3, 0] * i0 + M[3, 1] * i1 + M[3, 2] * i2
    s = (K[0] * (x0 - phi_ref) + K[1] * (x1 - phi_dot_ref) + K[2] * (x2 - theta_ref) + K[3] * (x3 - theta_dot_ref)
         + K[4] * estimate[4])
    for j in range(K.shape[0] - 5):
        s += K[5 + j] * (history[j] - u_ff)
    u = u_ff - s
    applied = saturate(u, limit)
    newer = applied if lag <= 1 else history[lag - 2]        # u(k - l + 1)
    older = history[lag - 1] if lag > 0 else 0.0             # u(k - l)
    for r in range(4):
        estimate[r] = (Phi[r, 0] * x0 + Phi[r, 1] * x1 + Phi[r, 2] * x2 + Phi[r, 3] * x3
                       + gamma0[r] * newer + gamma1[r] * older)
    estimate[4] += T * (theta - theta_ref)
    for j in range(history.shape[0] - 1, 0, -1):
        history[j] = history[j - 1]
    history[0] = applied
    return applied, u
