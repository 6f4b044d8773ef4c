"""Linear closed-loop responses from an initial lean (what figures 4-6 show).

Continuous: the reduced linear model (29) with the PID (55)-(56), state
[phi, phi_dot, xi], solved exactly by the matrix exponential.
Discrete: the discrete model x(k+1) = Phi x(k) + Gamma u(k) with the law (68).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

from sim.control.controllers import DiscretePID
from sim.control.design import DesignResult
from sim.control.gains import ContinuousGains, DiscreteGains
from sim.models.discretize import DiscreteModel, discretize
from sim.physics.params import LinearReducedModel
from sim.studies.metrics import response_metrics


@dataclass
class LinearResponse:
    t: np.ndarray
    phi: np.ndarray
    phi_dot: np.ndarray
    u: np.ndarray


def continuous_response(model: LinearReducedModel, gains: ContinuousGains, phi0: float, duration: float,
                        step: float = 1e-3) -> LinearResponse:
    a, b = model.a21, model.b2
    kp, ki, kd = gains.kp, gains.ki, gains.kd
    # u = -kp phi - kd phi_dot + xi ; xi' = -ki phi
    Acl = np.array([[0.0, 1.0, 0.0],
                    [a - b * kp, -b * kd, b],
                    [-ki, 0.0, 0.0]])
    n = int(round(duration / step))
    E = scipy.linalg.expm(Acl * step)
    X = np.empty((n + 1, 3))
    X[0] = [phi0, 0.0, 0.0]
    for k in range(n):
        X[k + 1] = E @ X[k]
    u = -kp * X[:, 0] - kd * X[:, 1] + X[:, 2]
    return LinearResponse(np.arange(n + 1) * step, X[:, 0], X[:, 1], u)


def discrete_response(dm: DiscreteModel, gains: DiscreteGains, phi0: float, duration: float) -> LinearResponse:
    n = int(round(duration / dm.sample_time))
    pid = DiscretePID(gains)
    x = np.array([phi0, 0.0])
    X = np.empty((n + 1, 2))
    U = np.empty(n + 1)
    X[0] = x
    for k in range(n + 1):
        U[k] = pid.step(-X[k, 0])
        if k < n:
            X[k + 1] = dm.Phi @ X[k] + dm.Gamma[:, 0] * U[k]
    return LinearResponse(np.arange(n + 1) * dm.sample_time, X[:, 0], X[:, 1], U)


def predicted_metrics(result: DesignResult[Any], model: LinearReducedModel, phi0: float = 0.01,
                      duration: float = 5.0) -> dict[str, Any]:
    """Metrics of the linear loop from phi0, plus the dominant-pair estimates."""
    if isinstance(result.gains, ContinuousGains):
        r = continuous_response(model, result.gains, phi0, duration)
    else:
        dm = discretize(model, result.sample_time or 0.0, result.discretization or "zoh")
        r = discrete_response(dm, result.gains, phi0, duration)
    diverged = not np.all(np.isfinite(r.phi)) or abs(r.phi[-1]) > abs(phi0)
    m = response_metrics(r.t, r.phi, r.u, None, diverged)
    m.pop("fell")
    m.pop("theta_drift_rate")
    m["diverges"] = bool(diverged)
    m["phi0"] = phi0
    if result.zeta is not None and result.wn is not None and 0 < result.zeta < 1:
        decay = result.zeta * result.wn        # 1/s; underflows to 0 for zeta, wn near 1e-300
        m["dominant_settling_time_2pct"] = 4.0 / decay if decay > 0 else None   # no decay, no settling
        m["dominant_overshoot"] = float(np.exp(-np.pi * result.zeta / np.sqrt(1 - result.zeta**2)))
    return m
