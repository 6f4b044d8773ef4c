"""The model chain: full Lagrange model, decoupling, reduced model, linearization.

State order everywhere: x = [phi, phi_dot, theta, theta_dot] (eq. 18) for the
full model and x = [phi, phi_dot] for the reduced one.

Corrections to the printed equations (checked by re-deriving (15)-(16)):
- (17)/(22): the last term of theta_ddot is M^2 L^2 g R sin(phi)cos(phi)/Delta;
  the paper drops the factor g R.
- (24): the velocity term is M L R sin(x1) x2^2 (the body rate squared), not
  (x2_dot)^2 as printed.
Tests check (24) by substituting it into (17) and recovering (27).
"""
from __future__ import annotations

import math

import numpy as np

from .params import LinearReducedModel, PhysicalParams


def full_dynamics(x: np.ndarray, u: float, p: PhysicalParams) -> np.ndarray:
    """State derivative of the 4th-order nonlinear model, eqs. (17), (19)-(22).

    ``u`` is the generalized force on the wheel coordinate (eq. 15), N m.
    """
    phi, phi_dot, _theta, theta_dot = x
    a = p.wheel_inertia_term
    b = p.body_inertia_term
    c = p.coupling
    s, co = math.sin(phi), math.cos(phi)
    delta = a * b - (c * co) ** 2
    forcing = u + c * phi_dot**2 * s
    theta_ddot = (b * forcing - c * co * p.M * p.g * p.L * s) / delta
    phi_ddot = (-c * co * forcing + p.M * p.g * p.L * s * a) / delta
    return np.array([phi_dot, phi_ddot, theta_dot, theta_ddot])


def decoupling_input(x: np.ndarray, v: float, p: PhysicalParams) -> float:
    """Eq. (24): the force u that makes the wheel acceleration theta_ddot equal v."""
    phi, phi_dot = x[0], x[1]
    b = p.body_inertia_term
    c = p.coupling
    s, co = math.sin(phi), math.cos(phi)
    return ((p.wheel_inertia_term - (c * co) ** 2 / b) * v
            - c * s * phi_dot**2
            + c * p.M * p.g * p.L * s * co / b)


def reduced_dynamics(x: np.ndarray, v: float, model: LinearReducedModel) -> np.ndarray:
    """Eq. (27): phi_ddot = A21 sin(phi) + B2 cos(phi) v, with v the wheel acceleration."""
    phi, phi_dot = x[0], x[1]
    return np.array([phi_dot, model.a21 * math.sin(phi) + model.b2 * math.cos(phi) * v])


def linearize(model: LinearReducedModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Analytic linearization of (27) at the upright equilibrium (28): eq. (30).

    Returns (A, B, C) with the output y = phi (eq. 36).
    """
    A = np.array([[0.0, 1.0], [model.a21, 0.0]])
    B = np.array([[0.0], [model.b2]])
    C = np.array([[1.0, 0.0]])
    return A, B, C


def transfer_function(model: LinearReducedModel) -> tuple[np.ndarray, np.ndarray]:
    """G(s) = C (sI - A)^-1 B = b2 / (s^2 - a21), eqs. (41)-(42).

    Returns (num, den) as polynomial coefficients, highest power first.
    """
    return np.array([model.b2]), np.array([1.0, 0.0, -model.a21])


def controllability_matrix(model: LinearReducedModel) -> np.ndarray:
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
