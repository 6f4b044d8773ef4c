"""Designs on the live plant: the model view, a design (applied through the tuner's one path of every change), a
preview of the live law or a candidate, the robustness estimate, the redesign on the live profile, and an
auto-tune candidate made live.  The computing itself is modeling.py's (in its compute pool)."""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sim.kinds.control_law import ControlLaw, DesignSpec, LoopContext
from sim.studies.robustness import Spread

from ..errors import Unprocessable
from .autotune import TuneJobs
from .modeling import Modeling, PreviewSpec, model_info
from .plant import PlantOwner
from .tuning import Tuner


class Designs:
    def __init__(self, modeling: Modeling, tuner: Tuner, plant: PlantOwner, autotune: TuneJobs,
                 context: Callable[[], LoopContext], running: Callable[[], bool]) -> None:
        """``context``: the loop a law would run in now; ``running``: whether a run keeps its deadlines."""
        self.modeling, self.tuner, self.plant, self.autotune = modeling, tuner, plant, autotune
        self.context, self.running = context, running

    def model_info(self) -> dict[str, Any]:
        return model_info(self.plant.config, self.tuner.law.sample_time)

    def design(self, spec: DesignSpec, apply: bool, force: bool) -> dict[str, Any]:
        out, law = self.modeling.design(spec, self.context())
        if apply:
            if law is None:
                raise Unprocessable("apply", "only a discrete design can drive the loop; use domain=discrete")
            out["applied"] = self.tuner.change(law, "design", force).as_dict()
        return out

    def preview(self, law: ControlLaw | None, spec: PreviewSpec) -> dict[str, Any]:
        """The live law (or ``law``) simulated offline; in the compute process while a run is active."""
        return self.modeling.preview(law or self.tuner.law, self.context(), spec, self.tuner.u_limit,
                                     isolate=self.running())

    def robustness(self, runs: int, duration: float, seed: int, candidate: DesignSpec | None = None,
                   spread: Spread | None = None) -> dict[str, Any]:
        ctx = self.context()
        law = self.modeling.candidate(candidate, ctx) if candidate is not None else self.tuner.law
        return self.modeling.robustness(law, ctx, runs, duration, seed, running=self.running(), spread=spread)

    def redesign(self) -> dict[str, Any]:
        """The balancer designed on the live profile and applied; beside it the paper's PID by pole placement on
        the reduced model the profile implies (applied on a simulated plant, shown on an NXT one)."""
        on_nxt = self.context().fidelity == "nxt"
        balance = self.design(DesignSpec(kind="balance", sample_time=0.01), apply=on_nxt, force=False)
        pid = self.design(DesignSpec(kind="pid", domain="discrete", sample_time=0.1, zeta=0.707, wn=5.0),
                          apply=not on_nxt, force=False)             # (the paper's T0, zeta and wn)
        return {"balance": balance, "pid": pid}

    def apply_tune(self, job_id: str, number: int, force: bool) -> dict[str, Any]:
        """A candidate of an auto-tune job made the live controller: designed again on the live profile, checked
        and journaled (source "tune"; undo: POST /api/controller/undo)."""
        job, c = self.autotune.candidate(job_id, number)
        _out, law = self.modeling.design(self.autotune.spec_of(job, c), self.context())
        assert law is not None
        entry = self.tuner.change(law, "tune", force)
        return {**self.tuner.as_dict(), "applied": entry.as_dict(), "candidate": c.as_dict()}
