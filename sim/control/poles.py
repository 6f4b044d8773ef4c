"""Desired closed-loop poles: parsing, checking, and (zeta, wn) specs.

Continuous poles are s-plane values (1/s); discrete poles are z-plane values.
"""
from __future__ import annotations

import cmath
import math
from collections.abc import Sequence

import numpy as np

from sim.errors import DesignError

CONJUGATE_TOLERANCE = 1e-9   # relative: |p - conj(q)| <= tol * max(1, |p|)
REAL_TOLERANCE = 1e-12


def parse_poles(text: str) -> list[complex]:
    """Parse "a+bj,a-bj,c" (Python complex syntax, spaces allowed, i or j)."""
    poles: list[complex] = []
    for i, part in enumerate(p.strip() for p in text.split(",")):
        if not part:
            raise DesignError("poles", f"entry {i + 1} is empty in {text!r}")
        try:
            poles.append(complex(part.replace(" ", "").replace("i", "j")))
        except ValueError:
            raise DesignError("poles", f"entry {i + 1} ({part!r}) is not a number like -3.5+3.5j") from None
    return poles


PoleInput = complex | float | Sequence[float]      # a number, or an [re, im] pair


def as_complex_list(field: str, values: Sequence[PoleInput]) -> list[complex]:
    """Accept numbers, complex numbers or [re, im] pairs; refuse anything else."""
    out: list[complex] = []
    for i, v in enumerate(values):
        if isinstance(v, bool):
            raise DesignError(field, f"entry {i + 1} must be a number, not a boolean")
        if isinstance(v, (int, float, complex)):
            c = complex(v)
        elif isinstance(v, (list, tuple)) and len(v) == 2 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            c = complex(v[0], v[1])
        else:
            raise DesignError(field, f"entry {i + 1} must be a number or an [re, im] pair; got {v!r}")
        if not (math.isfinite(c.real) and math.isfinite(c.imag)):
            raise DesignError(field, f"entry {i + 1} is not finite ({v!r})")
        out.append(c)
    return out


def check_conjugate_pairs(field: str, poles: Sequence[complex]) -> list[complex]:
    """Every complex pole must come with its conjugate; returns the poles with
    real ones made exactly real and pairs made exactly conjugate."""
    remaining = list(poles)
    fixed: list[complex] = []
    while remaining:
        p = remaining.pop(0)
        scale = max(1.0, abs(p))
        if abs(p.imag) <= REAL_TOLERANCE * scale:
            fixed.append(complex(p.real, 0.0))
            continue
        match = min(range(len(remaining)), key=lambda k: abs(remaining[k] - p.conjugate()), default=None)
        if match is None or abs(remaining[match] - p.conjugate()) > CONJUGATE_TOLERANCE * scale:
            raise DesignError(field, f"{_fmt(p)} has no conjugate partner {_fmt(p.conjugate())}: "
                                     "complex poles must come in conjugate pairs")
        remaining.pop(match)
        fixed += [p, p.conjugate()]
    return fixed


def check_count(field: str, poles: Sequence[complex], expected: int, why: str) -> None:
    if len(poles) != expected:
        raise DesignError(field, f"needs exactly {expected} poles ({why}); got {len(poles)}")


def is_stable(poles: Sequence[complex], domain: str) -> bool:
    if domain == "continuous":
        return all(p.real < 0 for p in poles)
    return all(abs(p) < 1 for p in poles)


def check_stable(field: str, poles: Sequence[complex], domain: str, allow_unstable: bool) -> None:
    if allow_unstable:
        return
    for p in poles:
        if domain == "continuous" and p.real >= 0:
            raise DesignError(field, f"{_fmt(p)} is not in the left half-plane (Re < 0 required); "
                                     "pass allow_unstable to place it anyway")
        if domain == "discrete" and abs(p) >= 1:
            hint = ""
            if p.imag == 0 and p.real < 0:
                hint = f" (discrete poles are z-plane values: did you mean exp({p.real:g}*T0)?)"
            raise DesignError(field, f"{_fmt(p)} is not inside the unit circle (|z| < 1 required){hint}; "
                                     "pass allow_unstable to place it anyway")


def second_order_pair(zeta: float, wn: float) -> list[complex]:
    """s-plane roots of s^2 + 2 zeta wn s + wn^2 (zeta > 0, wn > 0, rad/s)."""
    for name, value in (("zeta", zeta), ("wn", wn)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise DesignError(name, f"must be a finite number; got {value!r}")
    if zeta <= 0:
        raise DesignError("zeta", f"must be > 0 for a stable pair; got {zeta}")
    if zeta > 10:
        raise DesignError("zeta", f"must be <= 10; got {zeta}")
    if wn <= 0:
        raise DesignError("wn", f"must be > 0 rad/s; got {wn}")
    if wn > 1e4:
        raise DesignError("wn", f"must be <= 10000 rad/s; got {wn}")
    root = cmath.sqrt(zeta**2 - 1)
    return [complex(-zeta * wn) + wn * root, complex(-zeta * wn) - wn * root]


def s_to_z(poles: Sequence[complex], sample_time: float) -> list[complex]:
    """z = exp(s T0), eq. (60).  (The paper writes cos(sT0) + j sin(sT0), which
    drops the factor exp(Re(s) T0); its printed 0.659 +- 0.243j includes it.)"""
    return [cmath.exp(p * sample_time) for p in poles]


def poly_from_roots(poles: Sequence[complex]) -> np.ndarray:
    """Monic real polynomial with these roots (conjugate pairs assumed)."""
    return np.real(np.poly(np.array(poles, dtype=complex)))


def match_poles(achieved: Sequence[complex], desired: Sequence[complex]) -> list[complex]:
    """Order ``achieved`` to pair with ``desired`` (greedy nearest)."""
    left = list(achieved)
    ordered = []
    for d in desired:
        k = min(range(len(left)), key=lambda i: abs(left[i] - d))
        ordered.append(left.pop(k))
    return ordered


def _fmt(p: complex) -> str:
    return f"{p.real:g}{p.imag:+g}j" if p.imag else f"{p.real:g}"
