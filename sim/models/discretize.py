"""Discretization of the reduced linear model, eqs. (31)-(37) and (57)-(58).

The paper says it uses the exact (zero-order-hold) discretization and prints
the closed form (34)-(35).  Its numbers in (37) and (58) do *not* come from
that form: Phi matches, but the printed Gamma = [-0.0038, -0.0483] equals
Phi B T0 (the integral (33) replaced by its right-end rectangle), not the
ZOH Gamma = [-0.0018, -0.0383].  Phi B T0 also explains why the printed G(z)
has a numerator constant of 8.674e-19: with Gamma = Phi B T0 that term is
exactly zero and only float round-off remains.  ``paper_gamma`` reproduces
that discretization so the published design can be checked against it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.errors import ParameterError
from sim.models.chain import linearize
from sim.physics.params import LinearReducedModel

SAMPLE_TIME_MIN = 0.001  # s
SAMPLE_TIME_MAX = 1.0    # s
DISCRETIZATIONS = ("zoh", "paper")


@dataclass(frozen=True)
class DiscreteModel:
    """x(k+1) = Phi x(k) + Gamma v(k), y = C x; and G(z) = num(z)/den(z)."""

    Phi: np.ndarray
    Gamma: np.ndarray
    C: np.ndarray
    sample_time: float
    method: str

    def transfer_function(self) -> tuple[np.ndarray, np.ndarray]:
        """G(z) = C (zI - Phi)^-1 Gamma, eq. (57); coefficients in z, highest first.

        For a 2x2 system: num = C adj(zI - Phi) Gamma, den = det(zI - Phi).
        """
        P, G = self.Phi, self.Gamma[:, 0]
        den = np.array([1.0, -np.trace(P), np.linalg.det(P)])
        # C = [1, 0]: first row of adj(zI - Phi) is [z - P22, P12]
        num = np.array([G[0], P[0, 1] * G[1] - P[1, 1] * G[0]])
        return num, den


def check_sample_time(sample_time: float) -> float:
    """Refuse sample times outside [0.001, 1] s (or non-finite), naming the field."""
    if not isinstance(sample_time, (int, float)) or isinstance(sample_time, bool) \
            or not math.isfinite(sample_time):
        raise ParameterError("sample_time", f"must be a finite number of seconds; got {sample_time!r}")
    if not SAMPLE_TIME_MIN <= sample_time <= SAMPLE_TIME_MAX:
        raise ParameterError(
            "sample_time",
            f"must be within [{SAMPLE_TIME_MIN}, {SAMPLE_TIME_MAX}] s; got {sample_time}")
    return float(sample_time)


def zoh_closed_form(model: LinearReducedModel, sample_time: float) -> DiscreteModel:
    """Exact ZOH in closed form, eqs. (34)-(35), written with cosh/sinh.

    With w = sqrt(a21): Phi = [[cosh wT, sinh(wT)/w], [w sinh wT, cosh wT]],
    Gamma = b2 [(cosh wT - 1)/w^2, sinh(wT)/w].  The paper's alpha/2 and
    beta/2 are cosh and sinh; its Gamma_1 = -R/(2g)(alpha - 2) is the same
    first entry once b2/a21 = -R/g is used.  For a21 < 0 (a hanging body) the
    hyperbolic functions become circular ones.
    """
    T = check_sample_time(sample_time)
    a, b = model.a21, model.b2
    if a > 0:
        w = math.sqrt(a)
        ch, sh_over_w, w_sh = math.cosh(w * T), math.sinh(w * T) / w, w * math.sinh(w * T)
        one_minus = (ch - 1) / a
    elif a < 0:
        w = math.sqrt(-a)
        ch, sh_over_w, w_sh = math.cos(w * T), math.sin(w * T) / w, -w * math.sin(w * T)
        one_minus = (ch - 1) / a
    else:
        ch, sh_over_w, w_sh, one_minus = 1.0, T, 0.0, T**2 / 2
    Phi = np.array([[ch, sh_over_w], [w_sh, ch]])
    Gamma = b * np.array([[one_minus], [sh_over_w]])
    return DiscreteModel(Phi, Gamma, np.array([[1.0, 0.0]]), T, "zoh")


def zoh_scipy(model: LinearReducedModel, sample_time: float) -> DiscreteModel:
    """The same ZOH computed numerically by scipy (matrix exponential)."""
    import scipy.signal  # 0.7 s to import: only this cross-check needs it

    T = check_sample_time(sample_time)
    A, B, C = linearize(model)
    Phi, Gamma, Cd, _D, _dt = scipy.signal.cont2discrete((A, B, C, np.zeros((1, 1))), T, method="zoh")
    return DiscreteModel(Phi, Gamma, Cd, T, "zoh")


def paper_gamma(model: LinearReducedModel, sample_time: float) -> DiscreteModel:
    """What the paper actually printed in (37): Phi exact, Gamma = Phi B T0."""
    exact = zoh_closed_form(model, sample_time)
    _, B, _ = linearize(model)
    return DiscreteModel(exact.Phi, exact.Phi @ B * exact.sample_time, exact.C,
                         exact.sample_time, "paper")


def discretize(model: LinearReducedModel, sample_time: float, method: str = "zoh") -> DiscreteModel:
    """``zoh`` (exact, what the paper claims) or ``paper`` (what it printed)."""
    if method == "zoh":
        return zoh_closed_form(model, sample_time)
    if method == "paper":
        return paper_gamma(model, sample_time)
    raise ParameterError("discretization", f"must be one of {', '.join(DISCRETIZATIONS)}; got {method!r}")
