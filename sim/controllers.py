"""Controllers as step objects: the discrete law (68) and the continuous PID (55)-(56).

The discrete law is already in velocity (incremental) form:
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

from .design import ContinuousGains, DiscreteGains
from .errors import DesignError


@dataclass
class DiscretePIDState:
    u1: float = 0.0   # u(k-1), as applied
    u2: float = 0.0   # u(k-2)
    e1: float = 0.0   # e(k-1)
    e2: float = 0.0   # e(k-2)


class DiscretePID:
    """Eq. (68).  ``step(e)`` once per sample; ``set_gains`` takes effect at the next step."""

    def __init__(self, gains: DiscreteGains, output_limit: float | None = None) -> None:
        _check_gains(vars(gains))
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
        _check_gains(vars(gains))
        with self._lock:
            self._pending = gains

    def reset(self) -> None:
        self.state = DiscretePIDState()
        self.saturated = False

    def step(self, e: float) -> float:
        with self._lock:
            if self._pending is not None:
                self._gains, self._pending = self._pending, None
            g = self._gains
        s = self.state
        u = (1.0 - g.gamma) * s.u1 + g.gamma * s.u2 + g.q0 * e + g.q1 * s.e1 + g.q2 * s.e2
        applied = u
        if self.output_limit is not None:
            applied = min(max(u, -self.output_limit), self.output_limit)
        self.saturated = applied != u
        s.u2, s.u1, s.e2, s.e1 = s.u1, applied, s.e1, e
        return applied


class ContinuousPID:
    """Eqs. (55)-(56): xi' = ki e, u = kp e + xi + kd de/dt.

    For simulation inside an ODE: ``output`` is algebraic, ``xi_rate`` is the
    integrator's derivative.  With a limit, integration stops while the output
    is saturated in the direction the error pushes (clamping anti-windup).
    """

    def __init__(self, gains: ContinuousGains, output_limit: float | None = None) -> None:
        _check_gains(vars(gains))
        self.gains = gains
        self.output_limit = output_limit

    def output(self, e: float, e_dot: float, xi: float) -> float:
        g = self.gains
        u = g.kp * e + xi + g.kd * e_dot
        if self.output_limit is not None:
            u = min(max(u, -self.output_limit), self.output_limit)
        return u

    def xi_rate(self, e: float, e_dot: float, xi: float) -> float:
        g = self.gains
        if self.output_limit is not None:
            raw = g.kp * e + xi + g.kd * e_dot
            if abs(raw) > self.output_limit and raw * g.ki * e > 0:
                return 0.0
        return g.ki * e


def _check_gains(gains: dict[str, float]) -> None:
    for name, value in gains.items():
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise DesignError(name, f"must be a finite number; got {value!r}")
