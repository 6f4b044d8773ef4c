"""The balancing controller's state estimate: a steady-state Kalman filter in current-estimator form on the
delayed model, from what the host measures, y = [phi, phi_dot, theta] (docs/balance.md, (B8)-(B9)).

theta_dot cannot be differenced from a whole-degree tacho (1 deg per 10 ms is 1.7 rad/s of quantization):
a loop that tried it had a real pole at z = 1.25 on the `nxt` physics (docs/balance.md, section 4).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.control.balance.gains import DEFAULT_NOISE, Matrix
from sim.errors import ParameterError
from sim.models.delayed import DelayedModel


@dataclass(frozen=True)
class Estimator:
    """x_hat(k|k) = x_pred + M (y(k) - C x_pred), x_pred(k+1) = Phi x_hat(k|k) + Gamma0 u(k-l+1) + Gamma1 u(k-l);
    y = [phi, phi_dot, theta] (what the gyro and tacho give)."""

    model: DelayedModel
    M: Matrix                                    # 4 x 3 current-estimator gain
    poles: list[complex]


MEASURED = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])   # y = C x


def design_estimator(model: DelayedModel, noise: dict[str, float] | None = None) -> Estimator:
    """Steady-state Kalman filter (python-control ``dlqe``) for x from y = [phi, phi_dot, theta];
    the delayed commands are known, so only the 4 plant states are estimated."""
    import control
    sd = {**DEFAULT_NOISE, **(noise or {})}
    for name, value in sd.items():
        if name not in DEFAULT_NOISE:
            raise ParameterError("noise", f"unknown entry {name!r}; entries are {', '.join(DEFAULT_NOISE)}")
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(f"noise.{name}", f"must be a finite number > 0; got {value!r}")
    T = model.sample_time
    G = np.array([[0.5 * T * T, 0.0], [T, 0.0], [0.0, 0.5 * T * T], [0.0, T]])   # accelerations held a sample
    QN = np.eye(2) * sd["acceleration"] ** 2
    RN = np.diag([sd["phi"] ** 2, sd["phi_dot"] ** 2, sd["theta"] ** 2])
    _L, P, _E = control.dlqe(model.Phi, G, MEASURED, QN, RN)
    M = P @ MEASURED.T @ np.linalg.inv(MEASURED @ P @ MEASURED.T + RN)            # current form
    poles = [complex(z) for z in np.linalg.eigvals(model.Phi @ (np.eye(4) - M @ MEASURED))]
    return Estimator(model, M, poles)
