"""The model chain: full Lagrange model, decoupling, reduced model, linearization.

State order everywhere: x = [phi, phi_dot, theta, theta_dot] (eq. 18) for the
full model and x = [phi, phi_dot] for the reduced one.

The equations themselves live once, compiled, in sim/physics/dynamics.py (with the
corrections to the printed (17), (22) and (24)); these are their array-level
faces.  Tests check (24) by substituting it into (17) and recovering (27).
"""
from __future__ import annotations

import math

import numpy as np

from sim.physics.dynamics import (
    REDUCED,
    Vector,
    accelerations,
    decoupling_force,
    full_accelerations,
    full_constants,
    nxt_accelerations,
    nxt_constants,
    nxt_volts_for_wheel_acceleration,
    reduced_constants,
)
from sim.physics.params import LinearReducedModel, PhysicalParams


def full_dynamics(x: Vector, u: float, p: PhysicalParams) -> Vector:
    """State derivative of the 4th-order nonlinear model, eqs. (17), (19)-(22).

    ``u`` is the generalized force on the wheel coordinate (eq. 15), N m.
    """
    phi_ddot, theta_ddot = full_accelerations(full_constants(p), float(x[0]), float(x[1]), float(u))
    return np.array([x[1], phi_ddot, x[3], theta_ddot], dtype=np.float64)


def decoupling_input(x: Vector, v: float, p: PhysicalParams) -> float:
    """Eq. (24): the force u that makes the wheel acceleration theta_ddot equal v."""
    return float(decoupling_force(full_constants(p), float(x[0]), float(x[1]), float(v)))


def nxt_dynamics(x: Vector, volts: float, p: PhysicalParams) -> Vector:
    """State derivative of the `nxt` plant (NXTway-GS: the full model driven by two DC motors, sim/physics/dynamics.py)
    for motor voltage ``volts`` on both wheels."""
    phi_ddot, theta_ddot = nxt_accelerations(nxt_constants(p), float(x[0]), float(x[1]), float(x[3]), float(volts))
    return np.array([x[1], phi_ddot, x[3], theta_ddot], dtype=np.float64)


def voltage_for_wheel_acceleration(x: Vector, v: float, p: PhysicalParams) -> float:
    """Invert the motor model: the voltage that makes theta_ddot = v now (the `v` input on `nxt`)."""
    return float(nxt_volts_for_wheel_acceleration(nxt_constants(p), float(x[0]), float(x[1]), float(x[3]), float(v)))


def reduced_dynamics(x: Vector, v: float, model: LinearReducedModel) -> Vector:
    """Eq. (27): phi_ddot = A21 sin(phi) + B2 cos(phi) v, with v the wheel acceleration."""
    phi_ddot, _ = accelerations(REDUCED, reduced_constants(model), float(x[0]), float(x[1]), 0.0, float(v))
    return np.array([x[1], phi_ddot], dtype=np.float64)


def linearize(model: LinearReducedModel) -> tuple[Vector, Vector, Vector]:
    """Analytic linearization of (27) at the upright equilibrium (28): eq. (30).

    Returns (A, B, C) with the output y = phi (eq. 36).
    """
    A = np.array([[0.0, 1.0], [model.a21, 0.0]])
    B = np.array([[0.0], [model.b2]])
    C = np.array([[1.0, 0.0]])
    return A, B, C


def transfer_function(model: LinearReducedModel) -> tuple[Vector, Vector]:
    """G(s) = C (sI - A)^-1 B = b2 / (s^2 - a21), eqs. (41)-(42).

    Returns (num, den) as polynomial coefficients, highest power first.
    """
    return np.array([model.b2]), np.array([1.0, 0.0, -model.a21])


def controllability_matrix(model: LinearReducedModel) -> Vector:
    """Psi = [B, A B], eq. (38)."""
    A, B, _ = linearize(model)
    return np.hstack([B, A @ B])


def controllability_determinant(model: LinearReducedModel) -> float:
    """det Psi = -(M L R / (M L^2 + Jphi))^2 = -b2^2, eq. (39)."""
    return float(np.linalg.det(controllability_matrix(model)))


def controllability_determinant_no_jphi(p: PhysicalParams) -> float:
    """Eq. (40): with Jphi neglected, det Psi = -(R/L)^2."""
    return -((p.R / p.L) ** 2)


def open_loop_divergence_rate(model: LinearReducedModel) -> float:
    """sqrt(a21), 1/s: how fast a small lean grows with no input."""
    return math.sqrt(model.a21)
