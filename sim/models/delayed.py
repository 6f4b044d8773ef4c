"""Exact zero-order hold with an input delay, and the state augmented with the wheel-angle integral and
the delayed commands (docs/balance.md, (B4)-(B6); Astrom & Wittenmark, Computer-Controlled Systems, sec. 2.3)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim.errors import ParameterError

Matrix = NDArray[np.float64]


@dataclass(frozen=True)
class DelayedModel:
    """x(k+1) = Phi x(k) + Gamma0 u(k - l + 1) + Gamma1 u(k - l): ZOH with an input delay (l - 1) T + tau."""

    Phi: Matrix
    Gamma0: Matrix
    Gamma1: Matrix
    lag: int                # l: how many past commands the state needs (0: no delay)
    sample_time: float
    delay: float


def _zoh(A: Matrix, B: Matrix, t: float) -> tuple[Matrix, Matrix]:
    """(e^(A t), integral_0^t e^(A s) ds B) from one matrix exponential."""
    import scipy.linalg
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * t)
    return E[:n, :n], E[:n, n:]


def discretize_with_delay(A: Matrix, B: Matrix, sample_time: float, delay: float) -> DelayedModel:
    """Exact ZOH with an input delay (Astrom & Wittenmark, sec. 2.3): d = (l - 1) T + tau, 0 < tau <= T,
    Phi = e^(AT), Gamma0 = int_0^(T - tau) e^(As) ds B, Gamma1 = e^(A(T - tau)) int_0^tau e^(As) ds B."""
    if not (math.isfinite(sample_time) and sample_time > 0):
        raise ParameterError("sample_time", f"must be a positive number of seconds; got {sample_time!r}")
    if not (math.isfinite(delay) and 0 <= delay <= 5 * sample_time):
        raise ParameterError("delay", f"must be within [0, 5 sample times] = [0, {5 * sample_time:g}] s; "
                                      f"got {delay!r}")
    Phi, Gamma = _zoh(A, B, sample_time)
    if delay == 0:
        return DelayedModel(Phi, Gamma, np.zeros_like(Gamma), 0, sample_time, 0.0)
    lag = math.ceil(delay / sample_time - 1e-12)
    tau = delay - (lag - 1) * sample_time
    early, gamma0 = _zoh(A, B, sample_time - tau)
    _, gamma_tau = _zoh(A, B, tau)
    return DelayedModel(Phi, gamma0, early @ gamma_tau, lag, sample_time, delay)


def augment(model: DelayedModel, history: int | None = None) -> tuple[Matrix, Matrix]:
    """z(k+1) = Pa z(k) + Ga u(k), z = [x (4), xi, u(k-H), ..., u(k-1)], xi(k+1) = xi(k) + T theta(k).

    H = ``history`` past commands (at least the model's lag l; more when a law uses older ones).
    """
    lag, T = model.lag, model.sample_time
    H = lag if history is None else history
    if H < lag:
        raise ParameterError("history", f"must be at least the delay's {lag} sample(s); got {H}")
    n = 5 + H
    Pa = np.zeros((n, n))
    Ga = np.zeros((n, 1))
    Pa[:4, :4] = model.Phi
    Pa[4, 2], Pa[4, 4] = T, 1.0

    def command(age: int) -> tuple[Matrix, int] | tuple[Matrix, None]:
        """Where u(k - age) sits: a column of Pa (age >= 1) or Ga (age 0)."""
        return (Pa, 5 + H - age) if age >= 1 else (Ga, None)

    for gamma, age in ((model.Gamma0, lag - 1 if lag else 0), (model.Gamma1, lag)):
        if lag == 0 and gamma is model.Gamma1:
            continue
        target, column = command(age)
        if column is None:
            target[:4] += gamma
        else:
            target[:4, column:column + 1] += gamma
    for j in range(5, n - 1):                      # the command history shifts by one
        Pa[j, j + 1] = 1.0
    if H:
        Ga[n - 1, 0] = 1.0                         # u(k) becomes u(k-1)
    return Pa, Ga
