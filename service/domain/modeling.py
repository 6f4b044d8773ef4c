"""What the service computes on its plant's model: the model view, designs, offline previews of a law on
the plant, and the robustness estimate; it owns the compute pool that keeps the long ones away from
the control loop while a run is active (compute_pool.py)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from sim.kinds.control_law import ControlLaw, DesignSpec, LoopContext
from sim.kinds.law_registry import design
from sim.models.chain import controllability_determinant, controllability_matrix, transfer_function
from sim.models.discretize import discretize
from sim.studies.robustness import Spread
from sim.studies.simulate import Disturbance

from ..errors import Conflict, Unprocessable
from ..hardware import PlantConfig
from .compute_pool import ComputePool


@dataclass(frozen=True)
class PreviewSpec:
    """How to preview a law offline (POST /api/simulate)."""

    phi0: float = math.radians(0.6)          # rad
    duration: float = 5.0                    # s
    fidelity: str | None = None              # another fidelity of the plant's model (the PID's preview)
    input_mode: str | None = None
    u_limit: float | None = None             # None: the live limit
    use_u_limit: bool = True
    push_at: float | None = None             # s (default 1 s)
    push: float | None = None                # rad/s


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


def preview(law: ControlLaw, ctx: LoopContext, spec: PreviewSpec, live_u_limit: float | None) -> dict[str, Any]:
    """The law simulated offline on the plant's model (a law that outputs volts, on the `nxt` physics)."""
    limit = (spec.u_limit or live_u_limit) if spec.use_u_limit else None
    dist = Disturbance(spec.push_at if spec.push_at is not None else 1.0, spec.push) if spec.push else None
    traj = law.predict(ctx, spec.duration, phi0=spec.phi0, u_limit=limit, disturbance=dist, fidelity=spec.fidelity,
                       input_mode=spec.input_mode)
    fidelity = "nxt" if law.outputs_volts else (spec.fidelity or ctx.fidelity)
    return {"kind": law.kind, "gains": law.gains(), "sample_time": law.sample_time, "fidelity": fidelity,
            "u_limit": limit, **traj.as_dict(max_points=1000), "limit_cycle": law.limit_cycle(ctx)}


def robustness(law: ControlLaw, ctx: LoopContext, runs: int, duration: float, seed: int,
               spread: Spread | None = None) -> dict[str, Any]:
    return {"design": law.describe(), "robustness": law.robustness(ctx, runs, duration, seed, spread)}


class Modeling:
    """Designs (in place: 2-5 ms, counted among the computations in flight), previews (hundreds of ms: in the
    compute process while a run keeps its deadlines) and robustness estimates (seconds on both cores: not
    during a run)."""

    def __init__(self, pool: ComputePool | None = None) -> None:
        self.pool = pool if pool is not None else ComputePool()

    def design(self, spec: DesignSpec, ctx: LoopContext) -> tuple[dict[str, Any], ControlLaw | None]:
        return self.pool.run(False, design, spec, ctx)

    def candidate(self, spec: DesignSpec, ctx: LoopContext) -> ControlLaw:
        """A design asked for by a preview or an estimate, not applied."""
        _out, law = self.design(spec, ctx)
        if law is None:
            raise Unprocessable("design", "a continuous design cannot drive the sampled loop: give a discrete one")
        return law

    def preview(self, law: ControlLaw, ctx: LoopContext, spec: PreviewSpec, live_u_limit: float | None,
                isolate: bool) -> dict[str, Any]:
        return self.pool.run(isolate, preview, law, ctx, spec, live_u_limit)

    def robustness(self, law: ControlLaw, ctx: LoopContext, runs: int, duration: float, seed: int,
                   running: bool, spread: Spread | None = None) -> dict[str, Any]:
        if running:
            raise Conflict("the estimate takes both cores for seconds: not while a run keeps its deadlines")
        if not law.estimates_robustness:
            raise Conflict(f"the robustness estimate runs the balancing controller on the NXT physics; the live "
                           f"controller is the {law.kind}")
        return robustness(law, ctx, runs, duration, seed, spread)

    def close(self) -> None:
        self.pool.close()
