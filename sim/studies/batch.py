"""Vectorized closed-loop simulation of many runs at once (numpy over the run axis).

Each run has its own plant numbers (a21, b2 for ``reduced``; the mass-matrix
terms for ``full``), discrete gains and initial state.  The discrete law (68)
runs every T0, the command is held, and the plant is integrated by RK4 at a
fixed inner step.  Used for regions of attraction and R/L sweeps.  The runs go
through the lane kernel (sim/kernels/batch_lanes.py), which tests hold to the scalar
reference kernel (sim/kernels/batch_kernel.py ``run_batch``) to 1e-9.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim.control.gains import DiscreteGains
from sim.errors import ParameterError
from sim.kernels.batch_lanes import run_batch_lanes
from sim.models.discretize import check_sample_time
from sim.physics.dynamics import FULL_V, REDUCED
from sim.physics.params import LinearReducedModel, PhysicalParams
from sim.studies.simulate import DEFAULT_FALL_LIMIT, check_duration


@dataclass
class BatchResult:
    fell: np.ndarray          # bool per run
    fell_at: np.ndarray       # s, nan if it did not fall
    final_state: np.ndarray   # (N, 4) true state at the end (frozen at the fall)
    peak_abs_u: np.ndarray
    final_abs_phi: np.ndarray


ArrayLike = float | np.ndarray


def _broadcast(n: int, **arrays: ArrayLike) -> dict[str, np.ndarray]:
    out = {}
    for name, value in arrays.items():
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 0:
            arr = np.full(n, float(arr))
        if arr.shape != (n,):
            raise ParameterError(name, f"must be a scalar or have one value per run ({n}); got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ParameterError(name, "must be finite")
        out[name] = arr
    return out


def simulate_batch(fidelity: str, gains: DiscreteGains | dict[str, ArrayLike], *, phi0: ArrayLike,
                   phi_dot0: ArrayLike = 0.0,
                   sample_time: float = 0.1, duration: float = 5.0, inner_step: float = 1e-3,
                   u_limit: float | None = None, model: LinearReducedModel | None = None,
                   params: PhysicalParams | None = None, a21: ArrayLike | None = None,
                   b2: ArrayLike | None = None, full_terms: dict[str, ArrayLike] | None = None,
                   fall_limit: float = DEFAULT_FALL_LIMIT) -> BatchResult:
    """Run N closed loops; N is the length of the longest per-run array.

    ``reduced``: give ``model`` or per-run ``a21``/``b2``.  ``full`` (input v
    through (24)): give ``params`` or per-run ``full_terms`` with keys
    a (wheel term), b (body term), c (M L R), mgl (M g L).
    """
    T = check_sample_time(sample_time)
    duration = check_duration(duration)
    g = gains if isinstance(gains, dict) else gains.as_dict()
    sizes = [np.size(v) for v in (phi0, phi_dot0, *g.values(), a21 if a21 is not None else 0,
                                  b2 if b2 is not None else 0)]
    if full_terms:
        sizes += [np.size(v) for v in full_terms.values()]
    n = max(sizes)
    G = _broadcast(n, q0=g["q0"], q1=g["q1"], q2=g["q2"], gamma=g["gamma"])
    X0 = _broadcast(n, phi0=phi0, phi_dot0=phi_dot0)

    if fidelity == "reduced":
        if a21 is None or b2 is None:
            if model is None:
                raise ParameterError("model", "reduced batch needs model or a21/b2")
            a21, b2 = model.a21, model.b2
        P = _broadcast(n, a21=a21, b2=b2)
        plant = np.column_stack([P["a21"], P["b2"], np.zeros(n), np.zeros(n)])
        kind = REDUCED
    elif fidelity == "full":
        if full_terms is None:
            if params is None:
                raise ParameterError("model", "full batch needs params or full_terms")
            full_terms = {"a": params.wheel_inertia_term, "b": params.body_inertia_term,
                          "c": params.coupling, "mgl": params.M * params.g * params.L}
        P = _broadcast(n, **full_terms)
        plant = np.column_stack([P["a"], P["b"], P["c"], P["mgl"]])
        kind = FULL_V
    else:
        raise ParameterError("fidelity", f"batch runs reduced or full; got {fidelity!r}")
    if u_limit is not None and not (math.isfinite(u_limit) and u_limit > 0):
        raise ParameterError("u_limit", f"must be a positive number or omitted; got {u_limit!r}")
    samples = int(round(duration / T))
    sub = max(1, int(round(T / inner_step)))
    final, fell_at, peak = run_batch_lanes(
        kind, plant, np.column_stack([G["q0"], G["q1"], G["q2"], G["gamma"]]),
        np.column_stack([X0["phi0"], X0["phi_dot0"]]), T, sub,
        -1.0 if u_limit is None else float(u_limit), float(fall_limit), samples)
    return BatchResult(np.isfinite(fell_at), fell_at, final, peak, np.abs(final[:, 0]))


def region_of_attraction(fidelity: str, gains: DiscreteGains, phi0_grid: np.ndarray,
                         phi_dot0_grid: np.ndarray | None = None, *, settle_tolerance: float = math.radians(0.5),
                         **kwargs: Any) -> dict[str, Any]:
    """Which starts are caught: a run counts if it did not fall and ends with |phi| < tolerance.

    Returns the grid, a boolean map (phi_dot0 x phi0) and, along phi_dot0 = 0,
    the largest |phi0| interval around zero that is caught.
    """
    phi0_grid = np.asarray(phi0_grid, dtype=float)
    dots = np.zeros(1) if phi_dot0_grid is None else np.asarray(phi_dot0_grid, dtype=float)
    P, D = np.meshgrid(phi0_grid, dots)
    res = simulate_batch(fidelity, gains, phi0=P.ravel(), phi_dot0=D.ravel(), **kwargs)
    ok = (~res.fell) & (res.final_abs_phi < settle_tolerance)
    caught = ok.reshape(P.shape)
    row0 = caught[int(np.argmin(np.abs(dots)))]
    return {"phi0": phi0_grid, "phi_dot0": dots, "caught": caught,
            "max_abs_phi0": _largest_caught_interval(phi0_grid, row0)}


def _largest_caught_interval(grid: np.ndarray, caught: np.ndarray) -> float:
    """Largest r such that every grid point with |phi0| <= r is caught."""
    order = np.argsort(np.abs(grid))
    r = 0.0
    for i in order:
        if not caught[i]:
            break
        r = abs(grid[i])
    return float(r)
