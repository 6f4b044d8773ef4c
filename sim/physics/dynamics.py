"""The plant dynamics, once, compiled: every simulation in the project integrates these.

State x = [phi, phi_dot, theta, theta_dot] (eq. 18): phi > 0 leans forward,
theta > 0 rolls forward.  ``accelerations`` returns (phi_ddot, theta_ddot)
for one plant kind and its command:

- ``REDUCED``: eq. (27), phi_ddot = A21 sin(phi) + B2 cos(phi) v; theta_ddot = v.
- ``FULL_V``: the full Lagrange model (17) with the force u from the decoupling law (24).
- ``FULL_U``: the full model (17) with the command applied as the generalized force u (15).
- ``NXT``: the full model driven by two NXT DC motors, volts in (NXTway-GS; see sim/motor.py).

The plants of sim/physics/plants.py, the batch and continuous kernels of
sim/kernels/batch_kernel.py and the robot of sim/physics/nxt_robot.py (the emulated brick's physics) all call these
functions,
so there is no second copy to drift apart.  Plant constants travel as a float
array (``*_constants`` below) because numba takes no dataclasses.

Corrections to the printed equations (re-derived from (15)-(16)):
- (17)/(22): the last term of theta_ddot is M^2 L^2 g R sin(phi) cos(phi)/Delta (the paper drops g R).
- (24): the velocity term is M L R sin(x1) x2^2 (the body rate squared), not (x2_dot)^2.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sim.jit import compiled, inlined
from sim.physics.params import LinearReducedModel, PhysicalParams
from sim.physics.vector_math import cos, sin

REDUCED, FULL_V, FULL_U, NXT = 0, 1, 2, 3

Vector = NDArray[np.float64]


# --------------------------------------------------------------------------- constants
def reduced_constants(model: LinearReducedModel) -> Vector:
    """[A21, B2] of eq. (30)."""
    return np.array([model.a21, model.b2], dtype=np.float64)


def full_constants(p: PhysicalParams) -> Vector:
    """[a, b, c, M g L]: the mass-matrix terms of eqs. (13)-(14) and the gravity term."""
    return np.array([p.wheel_inertia_term, p.body_inertia_term, p.coupling, p.M * p.g * p.L], dtype=np.float64)


def motor_constants(p: PhysicalParams) -> tuple[float, float]:
    """NXTway-GS: alpha = n Kt / Rm (N m/V), beta = n Kt Kb / Rm + fm (N m s/rad)."""
    return p.n * p.Kt / p.Rm, p.n * p.Kt * p.Kb / p.Rm + p.fm


def nxt_constants(p: PhysicalParams) -> Vector:
    """[a, b, c, M g L, 2 n^2 Jm, alpha, beta, fw] for the motor-driven model."""
    alpha, beta = motor_constants(p)
    return np.array([p.wheel_inertia_term, p.body_inertia_term, p.coupling, p.M * p.g * p.L,
                     2 * p.n**2 * p.jm, alpha, beta, p.fw], dtype=np.float64)


# --------------------------------------------------------------------------- the equations
# The helpers take sin(phi) and cos(phi) precomputed: the transcendental functions are most
# of the cost of a step, and each stage of RK4 needs them only once.
@compiled
def _decoupling(p: Vector, s: float, co: float, phi_dot: float, v: float) -> float:
    a, b, c, mgl = float(p[0]), float(p[1]), float(p[2]), float(p[3])
    return (a - (c * co) ** 2 / b) * v - c * s * phi_dot * phi_dot + c * mgl * s * co / b


@compiled
def _full(p: Vector, s: float, co: float, phi_dot: float, u: float) -> tuple[float, float]:
    a, b, c, mgl = p[0], p[1], p[2], p[3]
    delta = a * b - (c * co) ** 2
    forcing = u + c * phi_dot * phi_dot * s
    theta_ddot = (b * forcing - c * co * mgl * s) / delta
    phi_ddot = (-c * co * forcing + mgl * s * a) / delta
    return phi_ddot, theta_ddot


@compiled
def decoupling_force(p: Vector, phi: float, phi_dot: float, v: float) -> float:
    """Eq. (24): the force u on the wheel coordinate that makes theta_ddot equal v (p = full constants)."""
    return _decoupling(p, sin(phi), cos(phi), phi_dot, v)


@compiled
def full_accelerations(p: Vector, phi: float, phi_dot: float, u: float) -> tuple[float, float]:
    """Eq. (17): (phi_ddot, theta_ddot) of the full model for the generalized force u, N m."""
    return _full(p, sin(phi), cos(phi), phi_dot, u)


@inlined
def nxt_accelerations_sc(a: float, b: float, c: float, mgl: float, jm2: float, alpha: float, beta: float, fw: float,
                         s: float, co: float, phi_dot: float, theta_dot: float, volts: float) -> tuple[float, float]:
    """``nxt_accelerations`` given sin(phi) and cos(phi) and the constants one by one: the form the lane kernels'
    loops share with it (sim/kernels/balance_lanes.py)."""
    m11, m12, m22 = a + jm2, c * co - jm2, b + jm2
    f_th = 2 * alpha * volts - 2 * (beta + fw) * theta_dot + 2 * beta * phi_dot
    f_phi = -2 * alpha * volts + 2 * beta * theta_dot - 2 * beta * phi_dot
    r1 = f_th + c * phi_dot * phi_dot * s
    r2 = f_phi + mgl * s
    det = m11 * m22 - m12 * m12
    return (m11 * r2 - m12 * r1) / det, (m22 * r1 - m12 * r2) / det


@compiled
def nxt_accelerations(p: Vector, phi: float, phi_dot: float, theta_dot: float, volts: float) -> tuple[float, float]:
    """NXTway-GS, both wheels alike: (phi_ddot, theta_ddot) for the motor voltage ``volts``.

      [a + 2n^2Jm] th_dd + [c cos(phi) - 2n^2Jm] phi_dd - c phi_d^2 sin(phi) = F_th
      [c cos(phi) - 2n^2Jm] th_dd + [b + 2n^2Jm] phi_dd - M g L sin(phi)     = F_phi
      F_th  =  2 alpha V - 2 (beta + fw) th_d + 2 beta phi_d
      F_phi = -2 alpha V + 2 beta th_d - 2 beta phi_d
    """
    return nxt_accelerations_sc(p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], sin(phi), cos(phi), phi_dot,
                                theta_dot, volts)


@inlined
def rk4_sum(x: float, sixth: float, k1: float, k2: float, k3: float, k4: float) -> float:
    """RK4's step: x + h/6 (k1 + 2 (k2 + k3) + k4), ``sixth`` = h / 6; every RK4 here, scalar or over lanes, ends so."""
    return x + sixth * (k1 + 2.0 * (k2 + k3) + k4)


@compiled
def nxt_volts_for_wheel_acceleration(p: Vector, phi: float, phi_dot: float, theta_dot: float, v: float) -> float:
    """Invert the motor model: the voltage that makes theta_ddot = v now (theta_ddot is affine in V)."""
    _, at_zero = nxt_accelerations(p, phi, phi_dot, theta_dot, 0.0)
    _, at_one = nxt_accelerations(p, phi, phi_dot, theta_dot, 1.0)
    return (v - at_zero) / (at_one - at_zero)


@compiled
def accelerations(kind: int, p: Vector, phi: float, phi_dot: float, theta_dot: float,
                  command: float) -> tuple[float, float]:
    """(phi_ddot, theta_ddot) of plant ``kind`` (REDUCED, FULL_V, FULL_U, NXT) for its command."""
    if kind == REDUCED:
        return p[0] * sin(phi) + p[1] * cos(phi) * command, command
    if kind == NXT:
        return nxt_accelerations(p, phi, phi_dot, theta_dot, command)
    s, co = sin(phi), cos(phi)
    if kind == FULL_U:
        return _full(p, s, co, phi_dot, command)
    phi_ddot, _ = _full(p, s, co, phi_dot, _decoupling(p, s, co, phi_dot, command))
    return phi_ddot, command        # (24) makes theta_ddot = v: eq. (23)


@compiled
def rk4(kind: int, p: Vector, phi: float, phi_dot: float, theta: float, theta_dot: float, command: float,
        h: float, steps: int) -> tuple[float, float, float, float]:
    """Classic 4th-order Runge-Kutta, ``steps`` steps of ``h`` seconds with the command held (ZOH).

    Where the command *is* the wheel acceleration (REDUCED, and FULL_V by construction of (24),
    eq. (23)), theta is integrated exactly in closed form and RK4 runs on (phi, phi_dot) alone:
    half the arithmetic of the inner loop, which the batch runs are made of.
    """
    sixth = h / 6.0
    if kind == REDUCED or kind == FULL_V:
        for _ in range(steps):
            a1, _t = accelerations(kind, p, phi, phi_dot, 0.0, command)
            d2 = phi_dot + 0.5 * h * a1
            a2, _t = accelerations(kind, p, phi + 0.5 * h * phi_dot, d2, 0.0, command)
            d3 = phi_dot + 0.5 * h * a2
            a3, _t = accelerations(kind, p, phi + 0.5 * h * d2, d3, 0.0, command)
            d4 = phi_dot + h * a3
            a4, _t = accelerations(kind, p, phi + h * d3, d4, 0.0, command)
            phi = rk4_sum(phi, sixth, phi_dot, d2, d3, d4)
            phi_dot = rk4_sum(phi_dot, sixth, a1, a2, a3, a4)
        duration = h * steps
        theta += theta_dot * duration + 0.5 * command * duration * duration
        theta_dot += command * duration
        return phi, phi_dot, theta, theta_dot
    for _ in range(steps):
        a1, b1 = accelerations(kind, p, phi, phi_dot, theta_dot, command)
        p2, d2, w2 = phi + 0.5 * h * phi_dot, phi_dot + 0.5 * h * a1, theta_dot + 0.5 * h * b1
        a2, b2 = accelerations(kind, p, p2, d2, w2, command)
        p3, d3, w3 = phi + 0.5 * h * d2, phi_dot + 0.5 * h * a2, theta_dot + 0.5 * h * b2
        a3, b3 = accelerations(kind, p, p3, d3, w3, command)
        p4, d4, w4 = phi + h * d3, phi_dot + h * a3, theta_dot + h * b3
        a4, b4 = accelerations(kind, p, p4, d4, w4, command)
        phi = rk4_sum(phi, sixth, phi_dot, d2, d3, d4)
        theta = rk4_sum(theta, sixth, theta_dot, w2, w3, w4)
        phi_dot = rk4_sum(phi_dot, sixth, a1, a2, a3, a4)
        theta_dot = rk4_sum(theta_dot, sixth, b1, b2, b3, b4)
    return phi, phi_dot, theta, theta_dot


def advance(kind: int, p: Vector, x: Vector, command: float, duration: float, inner_step: float) -> Vector:
    """The state after ``duration`` s with the command held, RK4 at (at most) ``inner_step``."""
    steps = max(1, int(math.ceil(duration / inner_step - 1e-9)))
    return np.array(rk4(kind, p, float(x[0]), float(x[1]), float(x[2]), float(x[3]), float(command),
                        duration / steps, steps))
