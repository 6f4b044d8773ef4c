"""Designing the balancing controller: LQR or every closed-loop pole placed on the delayed,
integral-augmented `nxt` model (docs/balance.md, (B7)); the estimator it runs on is designed with it."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim.control.balance.estimator import Estimator, design_estimator
from sim.control.balance.gains import (
    DEFAULT_DELAY,
    DEFAULT_Q,
    DEFAULT_SAMPLE_TIME,
    BalanceGains,
    Matrix,
    default_weights,
)
from sim.control.balance.gearbox import GearboxDesign, design_gearbox, needs_gearbox
from sim.control.balance.loop import closed_loop_poles
from sim.control.poles import PoleInput, as_complex_list, check_conjugate_pairs
from sim.errors import DesignError, ParameterError
from sim.models.delayed import DelayedModel, augment, discretize_with_delay
from sim.models.nxt_linear import nxt_linear_model
from sim.physics.params import PhysicalParams


@dataclass
class BalanceDesign:
    gains: BalanceGains
    estimator: Estimator
    method: str                                  # lqr | poles
    desired_poles: list[complex] | None
    design_poles: list[complex]                  # controller poles on the model (full state known)
    closed_loop_poles: list[complex]             # the loop that runs: controller and estimator
    stable: bool
    weights: dict[str, float] = field(default_factory=dict)
    gearbox: GearboxDesign | None = None         # play and dry friction: the hybrid observer and compensator

    def as_dict(self) -> dict[str, Any]:
        def pairs(ps: list[complex] | None) -> list[list[float]] | None:
            return None if ps is None else [[p.real, p.imag] for p in ps]
        return {"kind": "balance", "method": self.method, **self.gains.as_dict(),
                "sample_time": self.gains.sample_time, "delay": self.gains.delay,
                "estimator_poles": pairs(self.estimator.poles), "desired_poles": pairs(self.desired_poles),
                "design_poles": pairs(self.design_poles), "closed_loop_poles": pairs(self.closed_loop_poles),
                "max_pole_magnitude": max(abs(p) for p in self.closed_loop_poles), "stable": self.stable,
                "weights": self.weights, "gearbox": None if self.gearbox is None else self.gearbox.as_dict()}


def _gains_from_vector(K: Matrix, model: DelayedModel) -> BalanceGains:
    k = [float(v) for v in np.ravel(K)]
    if not all(math.isfinite(v) for v in k):
        raise DesignError("gains", "came out non-finite: the request is numerically singular")
    history = tuple(reversed(k[5:]))               # k_u[0] multiplies u(k-1)
    return BalanceGains(k[0], k[1], k[2], k[3], k[4], history, model.sample_time, model.delay)


def design_lqr(p: PhysicalParams, sample_time: float = DEFAULT_SAMPLE_TIME, delay: float = DEFAULT_DELAY,
               weights: dict[str, float] | None = None, r: float | None = None,
               noise: dict[str, float] | None = None, gearbox: bool = True) -> BalanceDesign:
    """Discrete LQR (python-control ``dlqr``) on the delayed, integral-augmented nxt model.

    ``weights``: Q's diagonal by state name (phi, phi_dot, theta, theta_dot, theta_integral;
    the command-history states get 0), over the defaults; ``r``: the weight of u^2 (V^-2).  The defaults: under
    a gearbox part, the weights searched with it (sim/control/balance/gains.py GEARBOX_Q), else NXTway-GS's.
    ``gearbox``: on a robot with play or dry friction, add the hybrid observer and compensator
    (sim/control/balance/gearbox.py); False: the linear law alone, as on an ideal gearbox.
    """
    import control
    with_gearbox = gearbox and needs_gearbox(p)
    base_q, base_r = default_weights(with_gearbox)
    q = {**base_q, **(weights or {})}
    r = base_r if r is None else r
    unknown = set(q) - set(DEFAULT_Q)
    if unknown:
        raise ParameterError("weights", f"unknown state(s) {', '.join(sorted(unknown))}; "
                                        f"weights are {', '.join(DEFAULT_Q)}")
    for name, value in q.items():
        if not (math.isfinite(value) and value >= 0):
            raise ParameterError(f"weights.{name}", f"must be a finite number >= 0; got {value!r}")
    if not (math.isfinite(r) and r > 0):
        raise ParameterError("r", f"must be a finite number > 0; got {r!r}")
    model = discretize_with_delay(*nxt_linear_model(p), sample_time, delay)
    Pa, Ga = augment(model)
    Q = np.diag([q[n] for n in DEFAULT_Q] + [0.0] * model.lag)
    try:
        K, _S, poles = control.dlqr(Pa, Ga, Q, np.array([[r]]))
    except (np.linalg.LinAlgError, ValueError, control.ControlArgument) as exc:
        raise DesignError("weights", f"the LQR problem has no stabilizing solution ({exc}); every state the "
                                     "loop must hold (theta, theta_integral) needs a weight > 0") from exc
    return finish(_gains_from_vector(K, model), design_estimator(model, noise), "lqr", None,
                   [complex(z) for z in poles], p, {**q, "r": r}, design_gearbox(p, model) if with_gearbox else None)


def design_poles(p: PhysicalParams, poles: list[PoleInput], sample_time: float = DEFAULT_SAMPLE_TIME,
                 delay: float = DEFAULT_DELAY, noise: dict[str, float] | None = None,
                 allow_unstable: bool = False, gearbox: bool = True) -> BalanceDesign:
    """Every closed-loop pole of the state feedback placed (python-control ``place``): 5 + l z-plane
    poles for the 4 states, the wheel-angle integral and the l delayed commands."""
    import control
    model = discretize_with_delay(*nxt_linear_model(p), sample_time, delay)
    Pa, Ga = augment(model)
    desired = check_conjugate_pairs("poles", as_complex_list("poles", poles))
    if len(desired) != Pa.shape[0]:
        raise DesignError("poles", f"needs exactly {Pa.shape[0]} z-plane poles (4 states, the wheel-angle "
                                   f"integral and {model.lag} delayed command(s)); got {len(desired)}")
    if not allow_unstable and any(abs(z) >= 1 for z in desired):
        raise DesignError("poles", "every pole must be inside the unit circle (|z| < 1); pass allow_unstable "
                                   "to place it anyway")
    try:
        K = control.place(Pa, Ga, desired)
    except ValueError as exc:                        # e.g. a pole repeated more often than there are inputs
        raise DesignError("poles", f"cannot be placed: {exc}") from exc
    achieved = [complex(z) for z in np.linalg.eigvals(Pa - Ga @ np.atleast_2d(K))]
    return finish(_gains_from_vector(K, model), design_estimator(model, noise), "poles", desired, achieved,
                   p, {}, design_gearbox(p, model) if gearbox else None)


def finish(gains: BalanceGains, estimator: Estimator, method: str, desired: list[complex] | None,
            design_poles: list[complex], p: PhysicalParams, weights: dict[str, float],
            gearbox: GearboxDesign | None = None) -> BalanceDesign:
    running = closed_loop_poles(p, gains, estimator)
    return BalanceDesign(gains, estimator, method, desired, design_poles, running,
                         max(abs(z) for z in running) < 1, weights, gearbox)
