"""The balancing controller's loop as it runs, as one linear map: the plant with the actual delay, the
wheel-angle integral, the command history and the estimator built on the design's delay.  Its poles
are the check every balancing design and every change of its gains passes."""
from __future__ import annotations

import numpy as np

from sim.control.balance.estimator import MEASURED, Estimator
from sim.control.balance.gains import BalanceGains, Matrix
from sim.models.delayed import augment, discretize_with_delay
from sim.models.nxt_linear import nxt_linear_model
from sim.physics.params import PhysicalParams


def closed_loop_matrix(p: PhysicalParams, gains: BalanceGains, estimator: Estimator,
                       delay: float | None = None) -> Matrix:
    """The linear closed loop as it runs: the plant with the actual ``delay`` (default: the one
    designed for; give the measured one to check a design against it), xi, the command history,
    and the estimator's prediction x_pred(k), which is built on the *design's* delay.

    State w = [x (4), xi, u(k-H) .. u(k-1), x_pred (4)]; u(k) = -K [x_hat, xi, history],
    x_hat = x_pred + M (C x - C x_pred).
    """
    d = gains.delay if delay is None else delay
    plant = discretize_with_delay(*nxt_linear_model(p), gains.sample_time, d)
    est = estimator.model
    H = max(plant.lag, est.lag, len(gains.k_u))
    Pa, Ga = augment(plant, H)
    n = Pa.shape[0]                                 # 5 + H
    N = n + 4
    MC = estimator.M @ MEASURED                     # 4 x 4
    # x_hat = (I - MC) x_pred + MC x  (as rows over w)
    x_hat = np.zeros((4, N))
    x_hat[:, :4] = MC
    x_hat[:, n:] = np.eye(4) - MC
    k = gains.vector()                              # over [x, xi, u(k-l) .. u(k-1)] of the design's lag
    history = list(gains.k_u) + [0.0] * (H - len(gains.k_u))
    law = k[:4] @ x_hat                             # u(k) = -law . w
    law[4] += gains.k_i
    for j in range(H):                              # k_u[j] multiplies u(k-1-j), stored at n-1-j
        law[n - 1 - j] += history[j]
    W = np.zeros((N, N))
    W[:n, :n] = Pa
    W[:n, :] -= Ga @ law[None, :]
    # the estimator's prediction: Phi x_hat + Gamma0 u(k - l_e + 1) + Gamma1 u(k - l_e)
    W[n:, :] = est.Phi @ x_hat
    for gamma, age in ((est.Gamma0, est.lag - 1 if est.lag else 0), (est.Gamma1, est.lag)):
        if est.lag == 0 and gamma is est.Gamma1:
            continue
        if age == 0:                                # u(k) itself
            W[n:, :] -= gamma @ law[None, :]
        else:
            W[n:, n - age] += gamma[:, 0]
    return W


def closed_loop_poles(p: PhysicalParams, gains: BalanceGains, estimator: Estimator,
                      delay: float | None = None) -> list[complex]:
    return [complex(z) for z in np.linalg.eigvals(closed_loop_matrix(p, gains, estimator, delay))]
