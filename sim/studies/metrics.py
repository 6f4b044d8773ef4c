"""Response metrics of a run: settling, overshoot, peak |u|, IAE, fall, theta drift.

The paper's responses start from a lean phi0 and return to 0, so the 2 %
band is taken relative to the largest |phi| of the response, overshoot is
the largest excursion past zero (opposite sign to the start) and undershoot
the largest excursion further away than the start, both relative to that
starting deviation.
"""
from __future__ import annotations

import math

import numpy as np

SETTLING_BAND = 0.02


def settling_time(t: np.ndarray, y: np.ndarray, band: float = SETTLING_BAND) -> float | None:
    """First time after which |y| stays within band * max|y|; None if it never settles."""
    y = np.asarray(y, dtype=float)
    if y.size == 0 or not np.all(np.isfinite(y)):
        return None
    peak = float(np.max(np.abs(y)))
    if peak == 0:
        return 0.0
    outside = np.nonzero(np.abs(y) > band * peak)[0]
    if outside.size == 0:
        return float(t[0])
    last = outside[-1]
    if last == y.size - 1:
        return None
    return float(t[last + 1])


def overshoot_undershoot(y: np.ndarray, y0: float | None = None) -> tuple[float, float]:
    """(overshoot, undershoot) as fractions of the starting deviation."""
    y = np.asarray(y, dtype=float)
    start = float(y[0] if y0 is None else y0)
    if start == 0 or not np.all(np.isfinite(y)):
        return 0.0, 0.0
    sign = math.copysign(1.0, start)
    over = max(0.0, float(np.max(-sign * y))) / abs(start)
    under = max(0.0, float(np.max(sign * y)) - abs(start)) / abs(start)
    return over, under


def drift_rate(t: np.ndarray, theta: np.ndarray, tail: float = 1 / 3) -> float | None:
    """Slope of theta over the last third of the run (least squares), rad/s."""
    t = np.asarray(t, dtype=float)
    theta = np.asarray(theta, dtype=float)
    mask = np.isfinite(theta) & (t >= t[0] + (1 - tail) * (t[-1] - t[0]))
    if mask.sum() < 2:
        return None
    return float(np.polyfit(t[mask], theta[mask], 1)[0])


def iae(t: np.ndarray, y: np.ndarray) -> float:
    """Integral of |y| dt (trapezoid)."""
    y = np.abs(np.asarray(y, dtype=float))
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def response_metrics(t: np.ndarray, phi: np.ndarray, u: np.ndarray, theta: np.ndarray | None,
                     fell: bool) -> dict[str, float | bool | None]:
    over, under = overshoot_undershoot(phi)
    return {
        "settling_time": None if fell else settling_time(t, phi),
        "overshoot": over,
        "undershoot": under,
        "peak_abs_u": float(np.max(np.abs(u))) if len(u) else 0.0,
        "iae": iae(t, phi),
        "fell": bool(fell),
        "theta_drift_rate": None if theta is None or fell else drift_rate(t, theta),
    }
