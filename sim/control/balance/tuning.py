"""Changing one gain of a balancing design (the balancing controller's 'q0 + 3 %'): the estimator (and the
gearbox part) stays, the running loop is checked again."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from sim.control.balance.design import BalanceDesign, finish
from sim.control.balance.gains import BalanceGains
from sim.errors import ParameterError
from sim.models.delayed import augment
from sim.physics.params import PhysicalParams


def with_gains(design: BalanceDesign, gains: BalanceGains, p: PhysicalParams) -> BalanceDesign:
    """The same design with other gains (a tuned one: the estimator stays), its running loop rechecked."""
    if (gains.sample_time, gains.delay) != (design.gains.sample_time, design.gains.delay):
        raise ParameterError("gains", "a tuned design keeps the sample time and delay it was designed for")
    for name, value in gains.as_dict().items():
        if not math.isfinite(value):
            raise ParameterError(name, f"must be a finite number; got {value!r}")
    model = design.estimator.model
    Pa, Ga = augment(model, max(model.lag, len(gains.k_u)))
    controller = [complex(z) for z in np.linalg.eigvals(Pa - Ga @ gains.vector()[None, :])]
    return finish(gains, design.estimator, "tuned", design.desired_poles, controller, p, design.weights,
                  design.gearbox)


def scaled(design: BalanceDesign, gain: str, factor: float, p: PhysicalParams) -> BalanceDesign:
    """One gain (k_phi .. k_i, k_u1 ..) times ``factor``: the balancing controller's 'q0 + 3 %'."""
    g = design.gains
    names = list(g.as_dict())
    if gain not in names:
        raise ParameterError("gain", f"the balancing controller has no gain {gain!r}; its gains are "
                                     f"{', '.join(names)}")
    if gain.startswith("k_u"):
        j = int(gain[3:]) - 1
        history = tuple(v * factor if i == j else v for i, v in enumerate(g.k_u))
        new = dataclasses.replace(g, k_u=history)
    else:
        new = dataclasses.replace(g, **{gain: getattr(g, gain) * factor})
    return with_gains(design, new, p)
