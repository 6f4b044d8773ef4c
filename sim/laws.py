"""The control laws, once, compiled: the step objects of sim/controllers.py and the batch
kernels of sim/batch_kernel.py both evaluate these.

A limit <= 0 means "no limit" (numba has no Optional floats on the hot path).
"""
from __future__ import annotations

from .jit import compiled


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
