"""PID design by pole placement: continuous (43)-(54) and discrete with delay (59)-(67).

Continuous: with G(s) = b2 / (s^2 + d1 s + d0) and Gc(s) = kp + ki/s + kd s, the
closed-loop characteristic polynomial (50) is
    Pc(s) = s^3 + (d1 + b2 kd) s^2 + (d0 + b2 kp) s + b2 ki,
matched coefficient by coefficient to the desired Pd(s) (51).

Discrete: with G(z) = (n1 z + n0)/(z^2 + d1 z + d0) and the controller (59)
    Gc(z) = (q0 z^2 + q1 z + q2) / ((z - 1)(z + gamma)),
    pc(z) = (z - 1)(z + gamma) D(z) + (q0 z^2 + q1 z + q2) N(z)        (62)
which is linear in (gamma, q0, q1, q2): a 4x4 system matched to pd(z) (63).

The closed-loop poles reported are the roots of the characteristic polynomial
rebuilt from the computed gains, never the requested poles echoed back.
Designs return gains and poles only; what the loop then does (its predicted
response and metrics) is sim/studies/linear.py's ``predicted_metrics``.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np

from sim.control.gains import ContinuousGains, DiscreteGains
from sim.control.poles import (
    PoleInput,
    as_complex_list,
    check_conjugate_pairs,
    check_count,
    check_stable,
    is_stable,
    poly_from_roots,
    s_to_z,
    second_order_pair,
)
from sim.errors import DesignError
from sim.models.chain import transfer_function
from sim.models.discretize import DiscreteModel, check_sample_time, discretize
from sim.physics.params import LinearReducedModel

PAPER_CONTINUOUS_EXTRA = -20.0            # eq. (51)
PAPER_DISCRETE_EXTRA_S = -20.0            # mapped: exp(-20 T0) = 0.13534 at T0 = 0.1, eq. (63)
PAPER_DISCRETE_EXTRA_Z = 0.6              # eq. (63)
SINGULAR_CONDITION = 1e12


@dataclass(frozen=True)
class PoleSpec:
    """What the user asked for: explicit poles, or (zeta, wn) plus extra poles."""

    poles: tuple[PoleInput, ...] | None = None
    zeta: float | None = None
    wn: float | None = None
    extra: tuple[PoleInput, ...] | None = None
    allow_unstable: bool = False


G = TypeVar("G", ContinuousGains, DiscreteGains)


@dataclass
class DesignResult(Generic[G]):
    domain: str                      # "continuous" | "discrete"
    model: str
    gains: G
    desired_poles: list[complex]
    closed_loop_poles: list[complex]
    characteristic_polynomial: list[float]
    stable: bool
    sample_time: float | None = None
    discretization: str | None = None
    zeta: float | None = None
    wn: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly: gains at top level, poles as [re, im] pairs."""
        out: dict[str, Any] = {"domain": self.domain, "model": self.model}
        out.update(self.gains.as_dict())
        out.update({
            "closed_loop_poles": [[p.real, p.imag] for p in self.closed_loop_poles],
            "desired_poles": [[p.real, p.imag] for p in self.desired_poles],
            "characteristic_polynomial": list(self.characteristic_polynomial),
            "stable": self.stable,
            "sample_time": self.sample_time,
            "discretization": self.discretization,
            "zeta": self.zeta,
            "wn": self.wn,
        })
        return out


# --------------------------------------------------------------------------- continuous
def continuous_characteristic(model: LinearReducedModel, g: ContinuousGains) -> np.ndarray:
    """Pc(s) of eq. (50) from the gains: s D(s) + N(s)(kd s^2 + kp s + ki)."""
    num, den = transfer_function(model)
    return np.polyadd(np.polymul([1.0, 0.0], den), np.polymul(num, [g.kd, g.kp, g.ki]))


def continuous_poles_from_spec(spec: PoleSpec) -> list[complex]:
    if spec.poles is not None:
        if spec.zeta is not None or spec.wn is not None:
            raise DesignError("poles", "give either poles or zeta/wn, not both")
        poles = as_complex_list("poles", spec.poles)
        check_count("poles", poles, 3, "PID on a 2nd-order plant gives a 3rd-order loop")
    else:
        if spec.zeta is None or spec.wn is None:
            raise DesignError("zeta", "give poles, or both zeta and wn")
        extra = as_complex_list("extra", spec.extra if spec.extra is not None else [PAPER_CONTINUOUS_EXTRA])
        check_count("extra", extra, 1, "the 3rd-order loop needs one pole beside the (zeta, wn) pair")
        poles = second_order_pair(spec.zeta, spec.wn) + extra
    poles = check_conjugate_pairs("poles" if spec.poles is not None else "extra", poles)
    check_stable("poles" if spec.poles is not None else "extra", poles, "continuous", spec.allow_unstable)
    return poles


def design_continuous(model: LinearReducedModel, spec: PoleSpec) -> DesignResult[ContinuousGains]:
    """Continuous PID (43) placing the three closed-loop poles, eqs. (50)-(54)."""
    desired = continuous_poles_from_spec(spec)
    pd = poly_from_roots(desired)        # [1, p2, p1, p0]
    num, den = transfer_function(model)
    b = float(num[-1])
    d1, d0 = float(den[1]), float(den[2])
    if b == 0 or not math.isfinite(b):
        raise DesignError("model", "the plant gain b2 is zero: the system is not controllable")
    gains = ContinuousGains(kp=(pd[2] - d0) / b, ki=pd[3] / b, kd=(pd[1] - d1) / b)
    return _result("continuous", model, gains, desired, continuous_characteristic(model, gains), spec)


# --------------------------------------------------------------------------- discrete
def discrete_characteristic(dm: DiscreteModel, g: DiscreteGains) -> np.ndarray:
    """pc(z) of eq. (62) from the gains."""
    num, den = dm.transfer_function()
    loop_den = np.polymul([1.0, -1.0], [1.0, g.gamma])
    return np.polyadd(np.polymul(loop_den, den), np.polymul([g.q0, g.q1, g.q2], num))


def discrete_poles_from_spec(spec: PoleSpec, sample_time: float) -> list[complex]:
    if spec.poles is not None:
        if spec.zeta is not None or spec.wn is not None:
            raise DesignError("poles", "give either poles or zeta/wn, not both")
        poles = as_complex_list("poles", spec.poles)
        check_count("poles", poles, 4, "the discrete PID with delay gives a 4th-order loop")
        field_name = "poles"
    else:
        if spec.zeta is None or spec.wn is None:
            raise DesignError("zeta", "give poles, or both zeta and wn")
        default_extra = [math.exp(PAPER_DISCRETE_EXTRA_S * sample_time), PAPER_DISCRETE_EXTRA_Z]
        extra = as_complex_list("extra", spec.extra if spec.extra is not None else default_extra)
        check_count("extra", extra, 2, "the 4th-order loop needs two z-plane poles beside the mapped pair")
        poles = s_to_z(second_order_pair(spec.zeta, spec.wn), sample_time) + extra
        field_name = "extra"
    poles = check_conjugate_pairs(field_name, poles)
    check_stable(field_name, poles, "discrete", spec.allow_unstable)
    return poles


def solve_discrete_gains(dm: DiscreteModel, desired: Sequence[complex]) -> DiscreteGains:
    """Solve pc(z) = pd(z) for (gamma, q0, q1, q2), coefficients of z^3 .. z^0."""
    num, den = dm.transfer_function()
    n1, n0 = float(num[0]), float(num[1])
    base = np.polymul([1.0, -1.0, 0.0], den)          # (z^2 - z) D(z): degree 4
    gamma_col = np.polymul([1.0, -1.0], den)           # (z - 1) D(z): degree 3
    q0_col = np.polymul([n1, n0], [1.0, 0.0, 0.0])     # z^2 N(z)
    q1_col = np.polymul([n1, n0], [1.0, 0.0])          # z N(z)
    q2_col = np.array([n1, n0])                        # N(z)
    M = np.column_stack([_pad(c, 4) for c in (gamma_col, q0_col, q1_col, q2_col)])
    rhs = poly_from_roots(desired)[1:] - base[1:]
    if not np.all(np.isfinite(M)) or np.linalg.cond(M) > SINGULAR_CONDITION:
        raise DesignError("model", "the pole-placement equations are singular for this plant and sample "
                                   "time (numerator and denominator share a root, or the input has no effect)")
    gamma, q0, q1, q2 = np.linalg.solve(M, rhs)
    return DiscreteGains(q0=float(q0), q1=float(q1), q2=float(q2), gamma=float(gamma))


def design_discrete(model: LinearReducedModel, spec: PoleSpec, sample_time: float = 0.1,
                    discretization: str = "zoh") -> DesignResult[DiscreteGains]:
    """Discrete PID with delay (59), placing four z-poles, eqs. (60)-(67)."""
    T = check_sample_time(sample_time)
    desired = discrete_poles_from_spec(spec, T)
    dm = discretize(model, T, discretization)
    gains = solve_discrete_gains(dm, desired)
    return _result("discrete", model, gains, desired, discrete_characteristic(dm, gains), spec, sample_time=T,
                   discretization=discretization)


def closed_loop_poles_discrete(model: LinearReducedModel, gains: DiscreteGains, sample_time: float,
                               discretization: str = "zoh") -> list[complex]:
    """Poles of the discrete loop for given gains on a given model (stability checks)."""
    dm = discretize(model, sample_time, discretization)
    return [complex(r) for r in np.roots(discrete_characteristic(dm, gains))]


def closed_loop_poles_continuous(model: LinearReducedModel, gains: ContinuousGains) -> list[complex]:
    return [complex(r) for r in np.roots(continuous_characteristic(model, gains))]


def _pad(coeffs: np.ndarray, length: int) -> np.ndarray:
    coeffs = np.asarray(coeffs, dtype=float)
    return np.concatenate([np.zeros(length - len(coeffs)), coeffs])


def _result(domain: str, model: LinearReducedModel, gains: G, desired: list[complex], characteristic: np.ndarray,
            spec: PoleSpec, **discrete: Any) -> DesignResult[G]:
    """A design's result: its gains checked finite, the poles the characteristic polynomial has, stable or not."""
    _check_finite_gains(gains.as_dict())
    achieved = [complex(r) for r in np.roots(characteristic)]
    return DesignResult(domain=domain, model=model.name, gains=gains, desired_poles=desired,
                        closed_loop_poles=achieved, characteristic_polynomial=[float(c) for c in characteristic],
                        stable=is_stable(achieved, domain), zeta=spec.zeta, wn=spec.wn, **discrete)


def _check_finite_gains(gains: dict[str, float]) -> None:
    for name, value in gains.items():
        if not math.isfinite(value):
            raise DesignError(name, "came out non-finite: the request is numerically singular")
