"""What the service computes on its plant's model, with no state of its own: the model view,
designs, and offline previews of a controller on the plant (the facade's domain operations)."""
from __future__ import annotations

import math
from typing import Any

from sim.balance import BalanceDesign, design_lqr, design_poles
from sim.design import PoleSpec, design_continuous, design_discrete
from sim.discretize import discretize
from sim.gains import DiscreteGains
from sim.linear import predicted_metrics
from sim.models import controllability_determinant, controllability_matrix, transfer_function
from sim.params import model_preset
from sim.simulate import Disturbance, simulate_balance, simulate_sampled

from .errors import Unprocessable
from .hardware import PlantConfig
from .schemas import DesignRequest, SimulateRequest


def model_info(plant: PlantConfig, sample_time: float) -> dict[str, Any]:
    """The plant's reduced model, its transfer function, controllability and both discretizations."""
    m = plant.linear_model()
    num, den = transfer_function(m)
    out: dict[str, Any] = {
        "preset": plant.model, "a21": m.a21, "b2": m.b2, "G_s": {"num": num.tolist(), "den": den.tolist()},
        "controllability_matrix": controllability_matrix(m).tolist(),
        "controllability_determinant": controllability_determinant(m), "sample_time": sample_time,
        "open_loop_poles_s": [math.sqrt(m.a21), -math.sqrt(m.a21)]}
    for method in ("zoh", "paper"):
        d = discretize(m, sample_time, method)
        zn, zd = d.transfer_function()
        out[f"discrete_{method}"] = {"Phi": d.Phi.tolist(), "Gamma": d.Gamma[:, 0].tolist(),
                                     "G_z": {"num": zn.tolist(), "den": zd.tolist()}}
    params = plant.params()
    if params is not None:
        out["parameters"] = params.derived()
    return out


def design(body: DesignRequest) -> tuple[dict[str, Any], DiscreteGains | None]:
    """Pole placement as requested: the result (gains, poles, predicted metrics) and, for a
    discrete design, the gains the loop could apply."""
    spec = PoleSpec(poles=tuple(body.poles) if body.poles is not None else None, zeta=body.zeta, wn=body.wn,
                    extra=tuple(body.extra) if body.extra is not None else None, allow_unstable=body.allow_unstable)
    model = model_preset(body.model)
    if body.domain == "continuous":
        if body.apply:
            raise Unprocessable("apply", "only a discrete design can drive the loop; use domain=discrete")
        continuous = design_continuous(model, spec)
        return {**continuous.as_dict(), "predicted": predicted_metrics(continuous, model)}, None
    discrete = design_discrete(model, spec, 0.1 if body.sample_time is None else body.sample_time,
                               body.discretization)
    return {**discrete.as_dict(), "predicted": predicted_metrics(discrete, model)}, discrete.gains


def design_balance(body: DesignRequest, plant: PlantConfig,
                   measured_delay: float | None) -> tuple[dict[str, Any], BalanceDesign]:
    """The balancing controller on the plant's physical model: LQR, or every pole placed; with
    delay "measured", at the read-to-write latency the last NXT run measured."""
    params = plant.params()
    if params is None:
        raise Unprocessable("model", "the balancing controller needs the physical parameters (model table1)")
    T = 0.01 if body.sample_time is None else body.sample_time
    if body.delay == "measured":
        if measured_delay is None:
            raise Unprocessable("delay", "no delay measured yet: run on an NXT plant (emulated or real) first")
        delay = measured_delay
    else:
        delay = float(body.delay)
    if body.poles is not None:
        d = design_poles(params, list(body.poles), T, delay, allow_unstable=body.allow_unstable)
    else:
        d = design_lqr(params, T, delay, body.weights, body.r)
    return {**d.as_dict(), "delay_source": "measured" if body.delay == "measured" else "given"}, d


def preview_balance(plant: PlantConfig, design: BalanceDesign, limit: float | None,
                    body: SimulateRequest) -> dict[str, Any]:
    """The live balancing controller simulated offline on the `nxt` physics (volts, offset tracked)."""
    T = design.gains.sample_time
    model = plant.sim_plant(T, "nxt", "volts")
    dist = Disturbance(body.push_at if body.push_at is not None else 1.0, body.push) if body.push else None
    traj = simulate_balance(model, design, body.duration, phi0=math.radians(body.phi0_deg),
                            u_limit=limit if body.use_u_limit else None, disturbance=dist)
    return {"kind": "balance", "gains": design.gains.as_dict(), "sample_time": T, "fidelity": "nxt",
            "u_limit": limit, **traj.as_dict(max_points=1000)}


def preview(plant: PlantConfig, live: DiscreteGains, live_sample_time: float, live_limit: float | None,
            body: SimulateRequest) -> dict[str, Any]:
    """A candidate (or the live) controller simulated offline on the current plant's model."""
    g = live.as_dict()
    given = {k: getattr(body, k) for k in ("q0", "q1", "q2", "gamma") if getattr(body, k) is not None}
    if given and len(given) != 4:
        raise Unprocessable("q0", "give all four of q0, q1, q2, gamma, or none (the live gains)")
    g.update(given)
    fidelity = body.fidelity or plant.sim_fidelity
    T = body.sample_time or live_sample_time
    limit = (body.u_limit or live_limit) if body.use_u_limit else None
    model = plant.sim_plant(T, fidelity, body.input_mode)
    dist = Disturbance(body.push_at if body.push_at is not None else 1.0, body.push) if body.push else None
    traj = simulate_sampled(model, DiscreteGains(**g), T, body.duration, phi0=math.radians(body.phi0_deg),
                            u_limit=limit, disturbance=dist)
    return {"gains": g, "sample_time": T, "fidelity": fidelity, "u_limit": limit, **traj.as_dict(max_points=1000)}
