"""The shadow model: the linear model a controller was designed on, in closed loop with a copy of it.

Stepped one sample at a time beside a run, from the run's initial state, with the run's gain changes
and pushes, it shows what the design predicts the robot does; the gap between the two is how far
the design's model is from the robot (small for the simulated full model, larger for the `nxt`
physics with its motors, quantization and noise).

- PID: the reduced model (42) discretized by exact ZOH at T0 (sim.discretize), in closed loop with the
  discrete PID (68) on -phi: x = [phi, phi_dot], x(k+1) = Phi x(k) + Gamma u(k).
- Balancing controller: the design's own delayed model (sim.balance.DelayedModel, the nxt model
  with motors at upright), x(k+1) = Phi x(k) + Gamma0 u(k-l+1) + Gamma1 u(k-l), with the controller
  (and its estimator) fed the model's noise-free outputs y = [phi, phi_dot, theta].
"""
from __future__ import annotations

import collections

import numpy as np

from .balance import BalanceDesign
from .controllers import BalanceController, DiscretePID
from .discretize import discretize
from .gains import DiscreteGains
from .params import LinearReducedModel


class PidShadow:
    """The PID's design model (the reduced model) in closed loop with a copy of the PID."""

    kind = "pid"

    def __init__(self, model: LinearReducedModel, gains: DiscreteGains, sample_time: float,
                 u_limit: float | None, phi0: float, phi_dot0: float = 0.0) -> None:
        dm = discretize(model, sample_time, "zoh")
        self.Phi, self.Gamma = dm.Phi, dm.Gamma[:, 0]
        self.pid = DiscretePID(gains, u_limit)
        self.x = np.array([phi0, phi_dot0], dtype=float)

    def step(self) -> tuple[float, float]:
        """(phi, u) at this sample (rad, the PID's u), then the model advances one period."""
        phi = float(self.x[0])
        u = self.pid.step(-phi)
        self.x = self.Phi @ self.x + self.Gamma * u
        return phi, u

    def push(self, phi_dot_change: float) -> None:
        self.x[1] += phi_dot_change

    def set_law(self, gains: DiscreteGains) -> None:
        self.pid.set_gains(gains)


class BalanceShadow:
    """The balancing design's delayed nxt model in closed loop with a copy of the controller (volts)."""

    kind = "balance"

    def __init__(self, design: BalanceDesign, u_limit: float | None, phi0: float, phi_dot0: float = 0.0,
                 theta0: float = 0.0, theta_dot0: float = 0.0) -> None:
        self.model = design.estimator.model
        self.controller = BalanceController(design, u_limit)
        self.controller.reset(phi0)
        self.x = np.array([phi0, phi_dot0, theta0, theta_dot0], dtype=float)
        self.past: collections.deque[float] = collections.deque([0.0] * (self.model.lag + 1),
                                                                maxlen=self.model.lag + 1)   # u(k), u(k-1), ...

    def step(self) -> tuple[float, float]:
        """(phi, u) at this sample (rad, volts), then the model advances one period."""
        phi, phi_dot, theta = (float(v) for v in self.x[:3])
        u = self.controller.step(phi, phi_dot, theta)
        self.past.appendleft(u)
        m, lag = self.model, self.model.lag
        if lag == 0:
            self.x = m.Phi @ self.x + m.Gamma0[:, 0] * self.past[0]
        else:
            self.x = m.Phi @ self.x + m.Gamma0[:, 0] * self.past[lag - 1] + m.Gamma1[:, 0] * self.past[lag]
        return phi, u

    def push(self, phi_dot_change: float) -> None:
        self.x[1] += phi_dot_change

    def set_law(self, design: BalanceDesign) -> None:
        self.controller.set_design(design)
