"""The motor-driven `nxt` model linearized at upright (docs/balance.md, (B1)-(B3)).

State x = [phi, phi_dot, theta, theta_dot], input the motor voltage V on both wheels; the nonlinear
equations are sim/physics/dynamics.py's ``nxt_accelerations`` (a test checks A and B against their Jacobian).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sim.physics.dynamics import nxt_constants
from sim.physics.params import PhysicalParams

Matrix = NDArray[np.float64]


def nxt_linear_model(p: PhysicalParams) -> tuple[Matrix, Matrix]:
    """(A, B) of the motor-driven model at upright, x = [phi, phi_dot, theta, theta_dot], u = V.

    At phi = 0 the mass matrix E = [[a + 2n^2Jm, c - 2n^2Jm], [c - 2n^2Jm, b + 2n^2Jm]] acts on
    [theta_ddot, phi_ddot]; the right-hand side is linear: [2 alpha V - 2(beta + fw) theta_dot
    + 2 beta phi_dot, -2 alpha V + 2 beta theta_dot - 2 beta phi_dot + M g L phi]
    (the centripetal term c phi_dot^2 sin(phi) is second order).  docs/balance.md, eq. (B1)-(B3).
    """
    a, b, c, mgl, jm2, alpha, beta, fw = (float(v) for v in nxt_constants(p))
    inverse = np.linalg.inv(np.array([[a + jm2, c - jm2], [c - jm2, b + jm2]]))
    by_phi = inverse @ [0.0, mgl]
    by_phi_dot = inverse @ [2 * beta, -2 * beta]
    by_theta_dot = inverse @ [-2 * (beta + fw), 2 * beta]
    by_volts = inverse @ [2 * alpha, -2 * alpha]
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    A[1] = [by_phi[1], by_phi_dot[1], 0.0, by_theta_dot[1]]       # phi_ddot row
    A[3] = [by_phi[0], by_phi_dot[0], 0.0, by_theta_dot[0]]       # theta_ddot row
    B = np.array([[0.0], [by_volts[1]], [0.0], [by_volts[0]]])
    return A, B
