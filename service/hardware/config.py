"""Which plant the service owns, and the model that goes with it."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from sim.control_law import LoopContext
from sim.params import LinearReducedModel, PhysicalParams, linear_model_from_params, model_preset, table1
from sim.plants import make_plant

PLANT_KINDS = ("sim", "emulated", "nxt")


@dataclass
class PlantConfig:
    kind: str = "sim"                 # sim | emulated | nxt
    fidelity: str = "full"            # sim only: reduced | full | nxt
    model: str = "table1"             # table1 | published (published: reduced fidelity only)
    input_mode: str | None = None     # v | u | volts (default per plant)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def mode(self) -> str:
        """v by default everywhere: on NXT plants v goes through the motor model, because the
        paper's volts-as-v falls at every sample time we tried (see the reproduction report)."""
        return self.input_mode or "v"

    @property
    def sim_fidelity(self) -> str:
        """The fidelity of sim/ that models this plant (emulated and real NXTs are the `nxt` physics)."""
        return self.fidelity if self.kind == "sim" else "nxt"

    def linear_model(self) -> LinearReducedModel:
        return model_preset(self.model) if self.model == "published" else linear_model_from_params(table1())

    def params(self) -> PhysicalParams | None:
        return None if self.model == "published" else table1()

    def loop_context(self, measured_delay: float | None = None) -> LoopContext:
        """What a control law needs to know of this plant (sim/control_law.py): its sim/ model, its input
        mode and, on NXT plants, the read-to-write delay measured there."""
        return LoopContext(self.linear_model(), self.params(), self.sim_fidelity, self.mode, self.kind == "sim",
                           measured_delay if self.kind != "sim" else None)

    def validate(self) -> None:
        """Refuse an impossible combination (SimError naming the field) before anything changes."""
        make_plant(self.sim_fidelity, model=self.linear_model(), params=self.params(), input_mode=self.mode)

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "fidelity": self.fidelity, "model": self.model, "input_mode": self.mode}
