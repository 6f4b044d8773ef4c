"""A finished run's summary: what it measured, what the model predicted for the same run, how the loop kept time."""
from __future__ import annotations

from typing import Any

import numpy as np

from sim.balance import BalanceDesign
from sim.errors import SimError
from sim.gains import DiscreteGains
from sim.metrics import response_metrics
from sim.simulate import simulate_balance, simulate_sampled

from .hardware import PlantConfig
from .scheduler import Timing

MAX_PREDICTION_S = 60.0


def summarize(t: list[float], phi: list[float], u: list[float], theta: list[float], *, fell: bool, timing: Timing,
              priority: str, plant: PlantConfig, law: DiscreteGains | BalanceDesign, sample_time: float,
              u_limit: float | None,
              phi0: float, phi_dot0: float, fall_limit: float,
              gain_changes: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """Measured metrics (true state where the plant is simulated), timing, and the prediction of the
    same run by an offline simulation on the plant's model; equal on a deterministic simulated plant.
    The prediction runs the start gains throughout: a run whose gains changed says so."""
    if len(t) < 2:
        return {"measured": None, "predicted": None}
    measured: dict[str, Any] = dict(response_metrics(np.array(t), np.array(phi), np.array(u), np.array(theta), fell))
    lat = np.array(timing.lateness) * 1e3
    measured["timing"] = {"ticks": timing.ticks, "missed": timing.missed, "priority": priority,
                          "lateness_ms_p50": float(np.percentile(lat, 50)),
                          "lateness_ms_p99": float(np.percentile(lat, 99)), "lateness_ms_max": float(lat.max()),
                          "compute_ms_p99": float(np.percentile(np.array(timing.compute) * 1e3, 99)),
                          # on NXT plants read -> write spans the sensor telegrams to the motor telegram:
                          # the delay the balancing design assumes (a design can take it: delay "measured")
                          "read_to_write_ms_p50": float(np.percentile(np.array(timing.compute) * 1e3, 50)),
                          "read_to_write_ms_p99": float(np.percentile(np.array(timing.compute) * 1e3, 99))}
    predicted = predict(t[-1], plant=plant, law=law, sample_time=sample_time, u_limit=u_limit,
                        phi0=phi0, phi_dot0=phi_dot0, fall_limit=fall_limit)
    changes = gain_changes or []
    predicted["gains"] = {"kind": "balance" if isinstance(law, BalanceDesign) else "pid",
                          **(law.gains.as_dict() if isinstance(law, BalanceDesign) else law.as_dict())}
    if changes:
        predicted["note"] = (f"predicted with the start gains throughout; the run changed them {len(changes)} "
                             f"time(s), first at k = {changes[0]['k']} (gain_changes)")
    return {"measured": measured, "predicted": predicted, "gain_changes": changes}


def predict(last_t: float, *, plant: PlantConfig, law: DiscreteGains | BalanceDesign, sample_time: float,
            u_limit: float | None, phi0: float, phi_dot0: float, fall_limit: float) -> dict[str, Any]:
    try:
        duration = min(last_t + sample_time, MAX_PREDICTION_S)
        if isinstance(law, BalanceDesign):        # the balancer's u is volts into the nxt physics
            traj = simulate_balance(plant.sim_plant(sample_time, "nxt", "volts"), law, duration, phi0=phi0,
                                    phi_dot0=phi_dot0, u_limit=u_limit, fall_limit=fall_limit)
        else:
            traj = simulate_sampled(plant.sim_plant(sample_time), law, sample_time, duration, phi0=phi0,
                                    phi_dot0=phi_dot0, u_limit=u_limit, fall_limit=fall_limit)
    except SimError as exc:
        return {"error": str(exc)}
    assert traj.sample_t is not None and traj.sample_u is not None
    # compare like with like: the prediction at the same sample instants as the measurement
    idx = np.searchsorted(traj.t, traj.sample_t - 1e-9)
    return dict(response_metrics(traj.sample_t, traj.phi[idx], traj.sample_u, traj.theta[idx], traj.fell))
