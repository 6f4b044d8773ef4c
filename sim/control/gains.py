"""Controller gain sets: the leaf of sim/ (imports nothing of the project).

Continuous PID (43): Gc(s) = kp + ki/s + kd s.
Discrete PID with delay (59): Gc(z) = (q0 + q1 z^-1 + q2 z^-2) / ((1 - z^-1)(1 + gamma z^-1)).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class ContinuousGains:
    """kp (per rad), ki (per rad s), kd (per rad/s): units of the output over units of phi."""

    kp: float
    ki: float
    kd: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class DiscreteGains:
    """q0, q1, q2 (output per rad of error) and gamma (dimensionless) of eq. (68)."""

    q0: float
    q1: float
    q2: float
    gamma: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)
