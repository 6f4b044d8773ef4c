"""A finished run's summary: what it measured, what the model predicted for the same run, how the loop kept time."""
from __future__ import annotations

from typing import Any

import numpy as np

from sim.errors import SimError
from sim.kinds.control_law import ControlLaw, LoopContext
from sim.studies.metrics import response_metrics

from ..loop import Timing

MAX_PREDICTION_S = 60.0


def summarize(t: list[float], phi: list[float], u: list[float], theta: list[float], *, fell: bool, timing: Timing,
              priority: str, ctx: LoopContext, law: ControlLaw, u_limit: float | None,
              phi0: float, phi_dot0: float, fall_limit: float,
              gain_changes: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """Measured metrics (true state where the plant is simulated), timing, and the prediction of the
    same run by an offline simulation on the plant's model; equal on a deterministic simulated plant.
    The prediction runs the start gains throughout: a run whose gains changed says so."""
    if len(t) < 2:
        return {"measured": None, "predicted": None}
    measured: dict[str, Any] = dict(response_metrics(np.array(t), np.array(phi), np.array(u), np.array(theta), fell))
    measured["timing"] = {"ticks": timing.ticks, "missed": timing.missed, "priority": priority,
                          "lateness_ms_p50": timing.lateness_ms(50), "lateness_ms_p99": timing.lateness_ms(99),
                          "lateness_ms_max": timing.lateness_ms(100), "compute_ms_p99": timing.compute_ms(99),
                          # on NXT plants read -> write spans the sensor telegrams to the motor telegram:
                          # the delay the balancing design assumes (a design can take it: delay "measured")
                          "read_to_write_ms_p50": timing.compute_ms(50),
                          "read_to_write_ms_p99": timing.compute_ms(99)}
    predicted = predict(t[-1], ctx=ctx, law=law, u_limit=u_limit, phi0=phi0, phi_dot0=phi_dot0,
                        fall_limit=fall_limit)
    changes = gain_changes or []
    predicted["gains"] = {"kind": law.kind, **law.gains()}
    if changes:
        predicted["note"] = (f"predicted with the start gains throughout; the run changed them {len(changes)} "
                             f"time(s), first at k = {changes[0]['k']} (gain_changes)")
    return {"measured": measured, "predicted": predicted, "gain_changes": changes}


def predict(last_t: float, *, ctx: LoopContext, law: ControlLaw, u_limit: float | None, phi0: float,
            phi_dot0: float, fall_limit: float) -> dict[str, Any]:
    try:
        duration = min(last_t + law.sample_time, MAX_PREDICTION_S)
        traj = law.predict(ctx, duration, phi0=phi0, phi_dot0=phi_dot0, u_limit=u_limit, fall_limit=fall_limit)
    except SimError as exc:
        return {"error": str(exc)}
    assert traj.sample_t is not None and traj.sample_u is not None
    # compare like with like: the prediction at the same sample instants as the measurement
    idx = np.searchsorted(traj.t, traj.sample_t - 1e-9)
    return dict(response_metrics(traj.sample_t, traj.phi[idx], traj.sample_u, traj.theta[idx], traj.fell))
