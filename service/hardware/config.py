"""Which plant the service owns, and the model that goes with it."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from sim.errors import ParameterError
from sim.kinds.control_law import LoopContext
from sim.physics.params import (
    LinearReducedModel,
    PhysicalParams,
    linear_model_from_params,
    model_preset,
    robot_params,
)
from sim.physics.plants import make_plant
from sim.physics.profile import RobotProfile, Wiring

PLANT_KINDS = ("sim", "emulated", "nxt")


@dataclass
class PlantConfig:
    kind: str = "sim"                 # sim | emulated | nxt
    fidelity: str = "full"            # sim only: reduced | full | nxt
    model: str = "table1"             # table1 | published (published: reduced fidelity only)
    input_mode: str | None = None     # v | u | volts (default per plant)
    extra: dict[str, Any] = field(default_factory=dict)
    # the live robot profile, the one place the robot's physics is held: its physical parameters (the emulated
    # or simulated robot's, and on a real NXT the model of the robot one owns), its gyro and wiring (what the
    # host reads where and how); ``robot`` is derived from it
    profile: RobotProfile = field(default_factory=RobotProfile)
    # emulated only: the robot inside the brick when it is not the profile (a rehearsal; never shown)
    rehearsal: RobotProfile | None = None
    brick: str | None = None          # NXT plants: which brick, by name or serial, when several are plugged in

    @staticmethod
    def profile_for(live: RobotProfile, robot: dict[str, float] | None, model: str = "table1") -> RobotProfile:
        """The profile a plant asked for with ``robot`` settings implies (sim/physics/profile.py's
        ``with_robot_settings``: those values entered, every other physical parameter back at its default);
        ``None`` keeps the live one.  Checked: a ParameterError names ``robot.NAME`` and its limit."""
        if robot is None or robot == live.physics_changes():
            return live
        if model == "published" and robot:
            raise ParameterError("robot", "the published model has no physical parameters to change (model table1)")
        robot_params(robot)
        return live.with_robot_settings(robot)

    @property
    def robot(self) -> dict[str, float]:
        """The physical parameters that differ from the defaults (Table 1, the measured gearbox), from the
        profile; none on the published model (it has no physics to take them)."""
        return {} if self.model == "published" else self.profile.physics_changes()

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
            return None
        return robot_params(self.robot)

    def loop_context(self, measured_delay: float | None = None) -> LoopContext:
        """What a control law needs to know of this plant (sim/kinds/control_law.py): its sim/ model, its input
        mode and, on NXT plants, the read-to-write delay measured there."""
        return LoopContext(self.linear_model(), self.params(), self.sim_fidelity, self.mode, self.kind == "sim",
                           measured_delay if self.kind != "sim" else None)

    def validate(self) -> None:
        """Refuse an impossible combination (SimError naming the field) before anything changes."""
        make_plant(self.sim_fidelity, model=self.linear_model(), params=self.params(), input_mode=self.mode)

    def brick_robot(self) -> RobotProfile:
        """The robot the emulated brick holds: the rehearsal's, else the one the profile describes."""
        return self.rehearsal if self.rehearsal is not None else self.profile

    @property
    def wiring(self) -> Wiring:
        return self.profile.wiring

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "fidelity": self.fidelity, "model": self.model, "input_mode": self.mode,
                "robot": dict(self.robot)}


