"""Controllers as step objects around the compiled laws of sim/laws.py.

The discrete law (68) is already in velocity (incremental) form:
    u(k) = u(k-1) - gamma (u(k-1) - u(k-2)) + q0 e(k) + q1 e(k-1) + q2 e(k-2),
so the gains only shape the *increment*.  Changing them at a sample boundary
while keeping the histories is therefore bumpless: the output does not jump
by anything proportional to the accumulated integral action, only by
(new - old gains) times the current errors, which is zero at equilibrium.
With an output limit the stored u is the applied (saturated) value, which
gives anti-windup for free in this form.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from .balance import BalanceDesign
from .errors import DesignError
from .gains import DiscreteGains
from .laws import balance_law, pid_with_delay, saturate


@dataclass
class DiscretePIDState:
    u1: float = 0.0   # u(k-1), as applied
    u2: float = 0.0   # u(k-2)
    e1: float = 0.0   # e(k-1)
    e2: float = 0.0   # e(k-2)


class DiscretePID:
    """Eq. (68).  ``step(e)`` once per sample; ``set_gains`` takes effect at the next step."""

    def __init__(self, gains: DiscreteGains, output_limit: float | None = None) -> None:
        check_gains(gains.as_dict())
        self._gains = gains
        self._pending: DiscreteGains | None = None
        self._lock = threading.Lock()
        self.output_limit = output_limit
        self.state = DiscretePIDState()
        self.saturated = False

    @property
    def gains(self) -> DiscreteGains:
        with self._lock:
            return self._pending or self._gains

    def set_gains(self, gains: DiscreteGains) -> None:
        """Queue new gains; the next ``step`` uses all four of them together."""
        check_gains(gains.as_dict())
        with self._lock:
            self._pending = gains

    def reset(self) -> None:
        self.state = DiscretePIDState()
        self.saturated = False

    def take_over(self, e: float, u: float) -> None:
        """Start from a running loop without a bump: as if u had been applied at error e for a while
        (in velocity form the next output is then u plus only this sample's change of error)."""
        self.state = DiscretePIDState(u1=u, u2=u, e1=e, e2=e)

    def step(self, e: float) -> float:
        with self._lock:
            if self._pending is not None:
                self._gains, self._pending = self._pending, None
            g = self._gains
        s = self.state
        u = pid_with_delay(g.q0, g.q1, g.q2, g.gamma, s.u1, s.u2, e, s.e1, s.e2)
        applied = saturate(u, self.output_limit or 0.0)
        self.saturated = applied != u
        s.u2, s.u1, s.e2, s.e1 = s.u1, applied, s.e1, e
        return applied


def check_gains(gains: dict[str, float]) -> None:
    """Every gain a finite number, or a DesignError naming it."""
    for name, value in gains.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise DesignError(name, f"must be a finite number; got {value!r}")


class BalanceController:
    """The balancing law (sim/laws.py ``balance_law``; design: sim/balance.py): state feedback on the
    estimated state, the wheel-angle integral and the delayed commands, in volts.  ``step`` once per
    sample with what the host measured (phi, phi_dot from the gyro, theta from the tacho);
    ``set_design`` takes effect at the next step."""

    def __init__(self, design: BalanceDesign, output_limit: float | None = None) -> None:
        self._design = design
        self._pending: BalanceDesign | None = None
        self._lock = threading.Lock()
        self.output_limit = output_limit
        self.saturated = False
        self.reset()

    @property
    def design(self) -> BalanceDesign:
        with self._lock:
            return self._pending or self._design

    def set_design(self, design: BalanceDesign) -> None:
        with self._lock:
            self._pending = design

    def reset(self, phi: float = 0.0) -> None:
        lag = self._design.estimator.model.lag
        self.estimate = np.array([phi, 0.0, 0.0, 0.0, 0.0])          # [x_pred (4), xi]
        self.history = np.zeros(max(lag, len(self._design.gains.k_u), 1))   # u(k-1), u(k-2), ...
        self._arrays(self._design)

    def take_over(self, phi: float, phi_dot: float, theta: float, theta_dot: float, volts: float) -> None:
        """Start from a running robot without a bump: the estimate at the measured state, the command
        history at the voltage now applied, and xi such that the first output is that voltage."""
        self.reset(phi)
        self.estimate[:4] = [phi, phi_dot, theta, theta_dot]
        self.history[:] = volts
        g = self._design.gains
        feedback = (g.k_phi * phi + g.k_phi_dot * phi_dot + g.k_theta * theta + g.k_theta_dot * theta_dot
                    + sum(k * volts for k in g.k_u))
        self.estimate[4] = (-volts - feedback) / g.k_i if g.k_i else 0.0

    def _arrays(self, design: BalanceDesign) -> None:
        m = design.estimator.model
        need = max(m.lag, len(design.gains.k_u), 1)
        if self.history.size < need:          # a new design that remembers more commands
            self.history = np.concatenate([self.history, np.zeros(need - self.history.size)])
        self._law = (design.gains.law_vector(), np.ascontiguousarray(design.estimator.M),
                     np.ascontiguousarray(m.Phi), m.Gamma0[:, 0].copy(), m.Gamma1[:, 0].copy(), m.lag,
                     m.sample_time)

    def step(self, phi: float, phi_dot: float, theta: float) -> float:
        with self._lock:
            if self._pending is not None:
                self._design, self._pending = self._pending, None
                self._arrays(self._design)
        K, M, Phi, g0, g1, lag, T = self._law
        applied, u = balance_law(K, M, Phi, g0, g1, lag, T, self.output_limit or 0.0, self.estimate, self.history,
                                 phi, phi_dot, theta)
        self.saturated = applied != u
        return float(applied)
