"""Which plant the service owns, and the model that goes with it."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from sim.control_law import LoopContext
from sim.errors import ParameterError
from sim.params import (
    LinearReducedModel,
    PhysicalParams,
    linear_model_from_params,
    model_preset,
    robot_params,
)
from sim.plants import make_plant
from sim.profile import RobotProfile, Wiring

PLANT_KINDS = ("sim", "emulated", "nxt")


@dataclass
class PlantConfig:
    kind: str = "sim"                 # sim | emulated | nxt
    fidelity: str = "full"            # sim only: reduced | full | nxt
    model: str = "table1"             # table1 | published (published: reduced fidelity only)
    input_mode: str | None = None     # v | u | volts (default per plant)
    robot: dict[str, float] = field(default_factory=dict)     # physical parameters that differ from the
    #                                   defaults (Table 1, the measured gearbox): the emulated or simulated
    #                                   robot's physics, and on a real NXT the model of the robot one owns
    extra: dict[str, Any] = field(default_factory=dict)
    # the live robot profile: its gyro and wiring (what the host reads where and how) and, for the emulated
    # brick, the whole robot; its physical parameters are ``robot``'s (the service keeps the two one)
    profile: RobotProfile = field(default_factory=RobotProfile)
    # emulated only: the robot inside the brick when it is not the profile (a rehearsal; never shown)
    rehearsal: RobotProfile | None = None
    brick: str | None = None          # NXT plants: which brick, by name or serial, when several are plugged in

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
        params = self.params()
        return model_preset(self.model) if params is None else linear_model_from_params(params)

    def params(self) -> PhysicalParams | None:
        if self.model == "published":
            if self.robot:
                raise ParameterError("robot", "the published model has no physical parameters to change "
                                              "(model table1)")
            return None
        return robot_params(self.robot)

    def loop_context(self, measured_delay: float | None = None) -> LoopContext:
        """What a control law needs to know of this plant (sim/control_law.py): its sim/ model, its input
        mode and, on NXT plants, the read-to-write delay measured there."""
        return LoopContext(self.linear_model(), self.params(), self.sim_fidelity, self.mode, self.kind == "sim",
                           measured_delay if self.kind != "sim" else None)

    def validate(self) -> None:
        """Refuse an impossible combination (SimError naming the field) before anything changes."""
        make_plant(self.sim_fidelity, model=self.linear_model(), params=self.params(), input_mode=self.mode)

    def brick_robot(self) -> RobotProfile:
        """The robot the emulated brick holds: the rehearsal's, else the one the profile describes."""
        if self.rehearsal is not None:
            return self.rehearsal
        return self.profile.with_robot_settings(self.robot) if self.robot != self.profile.physics_changes() \
            else self.profile

    @property
    def wiring(self) -> Wiring:
        return self.profile.wiring

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "fidelity": self.fidelity, "model": self.model, "input_mode": self.mode,
                "robot": dict(self.robot)}


