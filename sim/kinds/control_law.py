"""One interface for every controller kind: what the loop, the shadow, predictions and tuning ask of a law.

A law is a value (frozen): its gains, its sample time and what it was designed from.  Each kind
(sim/kinds/pid_law.py: the paper's PID; sim/kinds/balance_law.py: the balancing controller) implements
``ControlLaw`` and is registered in sim/kinds/law_registry.py; nothing else knows which kinds exist.

- ``controller``: the step object a running loop calls once per sample (read -> law -> write);
  ``Controller.set_law`` swaps in another law of the same kind at a sample boundary, and
  ``take_over`` starts it from a running robot without a bump (a change of kind mid-run).
- ``shadow``: the law's design model in closed loop with a copy of it (sim/studies/model_check/shadow.py).
- ``predict``: the law simulated offline on the plant of a ``LoopContext``.
- ``closed_loop_poles``: the stability check of the loop that runs, on the plant with its delay.
- ``scaled`` / ``with_gain``: one gain changed (the paper's "q0 + 3 %"), checked again by the caller.
- ``limit_cycle``: the oscillation the gear play keeps in the loop, simulated and by describing function.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

from sim.control.balance.gains import DEFAULT_DELAY
from sim.control.drive import DriveSetup
from sim.control.poles import PoleInput
from sim.physics.nxt_host import offset_tracking_alpha
from sim.physics.params import LinearReducedModel, PhysicalParams
from sim.physics.plants import NxtConfig, SimPlant, make_plant
from sim.studies.limit_cycle import measured_oscillation

if TYPE_CHECKING:
    from sim.studies.robustness import Spread
    from sim.studies.simulate import Disturbance, Trajectory


class Sensed(Protocol):
    """What a controller reads at a sample (sim.physics.plants.Reading, the service's Measurement)."""

    phi: float
    phi_dot: float
    theta: float
    theta_dot: float
    battery_mv: float             # NXT plants: the battery's last reading, mV (nan where there is none)
    heading: float                # rad, from the two tachos (sim/physics/odometry.py; nan where there are none)


@dataclass(frozen=True)
class State:
    phi: float
    phi_dot: float
    theta: float
    theta_dot: float
    battery_mv: float = math.nan          # (a Sensed too: a state handed to a controller has no battery reading)
    heading: float = math.nan


@dataclass(frozen=True)
class LoopContext:
    """The loop a law is to run in: the sim/ plant that models the loop's plant, and its link delay."""

    model: LinearReducedModel                 # the plant's reduced model (the PID's design model)
    params: PhysicalParams | None             # physical parameters (None: the published preset has none)
    fidelity: str = "full"                    # reduced | full | nxt
    input_mode: str = "v"                     # how an output that is not volts reaches the plant: v | u | volts
    simulated: bool = True                    # a simulated plant (not an emulated or real NXT)
    measured_delay: float | None = None       # s, read -> write measured on an NXT plant (None: not yet)

    @property
    def delay(self) -> float:
        """The delay the loop has: measured where it was, else the balancing design's default."""
        return DEFAULT_DELAY if self.measured_delay is None else self.measured_delay

    def plant(self, sample_time: float, fidelity: str | None = None, input_mode: str | None = None) -> SimPlant:
        """The sim/ plant that models this loop's plant (or another ``fidelity``/``input_mode`` of it); an
        `nxt` plant tracks its gyro offset as the NXT plants do."""
        fid = fidelity or self.fidelity
        nxt = NxtConfig(gyro_drift_alpha=offset_tracking_alpha(sample_time)) if fid == "nxt" else None
        mode = input_mode or (self.input_mode if fid != "reduced" else "v")
        return make_plant(fid, model=self.model, params=self.params, input_mode=mode, nxt_config=nxt)


@dataclass(frozen=True)
class DesignSpec:
    """A design request, for any kind: each kind reads the fields it needs (sim/kinds/law_registry.py)."""

    kind: str = "pid"
    domain: str = "discrete"                  # pid: continuous | discrete
    model: str = "table1"                     # pid: table1 | published
    sample_time: float | None = None
    discretization: str = "zoh"               # pid: zoh | paper
    poles: tuple[PoleInput, ...] | None = None
    zeta: float | None = None
    wn: float | None = None
    extra: tuple[PoleInput, ...] | None = None
    allow_unstable: bool = False
    delay: float | str = DEFAULT_DELAY        # balance: s, or "measured"
    weights: dict[str, float] = field(default_factory=dict)   # balance LQR: Q's diagonal by state name
    r: float | None = None                    # balance LQR: the weight of u^2
    gearbox: bool = True                      # balance: the gear play and friction part, where the robot has them


class Controller(Protocol):
    """A law running: one ``step`` per sample."""

    @property
    def saturated(self) -> bool:
        """The output limit clipped the last output."""

    def step(self, r: Sensed) -> float:
        """The output for this sample's reading (the law's unit: v, or volts when it outputs volts)."""

    def set_law(self, law: Any) -> None:
        """Another law of the same kind from the next step on (bumpless: the histories are kept)."""

    def take_over(self, r: Sensed, u: float) -> None:
        """Start from a running robot: as if ``u`` (this law's unit) had been applied at reading r."""

    def estimate(self, r: Sensed) -> State:
        """The controller's best knowledge of the state at this reading (for a take-over)."""

    def findings(self) -> dict[str, Any] | None:
        """What the controller learned of the robot while running (the balancer: the gear play and friction
        its search settled on); None if it learns nothing."""

    def track(self, theta_ref: float, theta_dot_ref: float, u_ff: float, phi_ref: float = 0.0,
              phi_dot_ref: float = 0.0) -> None:
        """Driving: the wheels' (and the body's lean's) references from the next step on (only for a law whose
        ``drive`` is not None)."""


class Shadow(Protocol):
    def step(self) -> tuple[float, float]:
        """(phi, u) at this sample, then the model advances one period."""

    def push(self, phi_dot_change: float) -> None: ...

    def set_law(self, law: Any) -> None: ...


class ControlLaw(Protocol):
    kind: ClassVar[str]
    outputs_volts: ClassVar[bool]             # True: the output is motor volts whatever the plant's input mode
    estimates_robustness: ClassVar[bool]      # the robustness Monte Carlo can run it
    gain_names: ClassVar[tuple[str, ...]]     # every gain this kind can have
    shadow_model: ClassVar[str]               # what its shadow steps (for the summary)

    @property
    def sample_time(self) -> float: ...

    @property
    def drive(self) -> DriveSetup | None:
        """What driving needs of the law's robot (sim/control/drive.py); None: this kind has no wheel loop to drive
        with."""

    def gains(self) -> dict[str, float]: ...

    def describe(self) -> dict[str, Any] | None:
        """The design this law came from (poles, weights, ...), for the API; None if set by hand."""

    def check_plant(self, ctx: LoopContext) -> None:
        """SimError naming the field if this kind cannot drive that plant."""

    def controller(self, u_limit: float | None, phi0: float = 0.0) -> Controller:
        """The law running, from a robot held at ``phi0`` (rad)."""

    def shadow(self, ctx: LoopContext, u_limit: float | None, state: tuple[float, float, float, float]) -> Shadow: ...

    def predict(self, ctx: LoopContext, duration: float, *, phi0: float, phi_dot0: float = 0.0,
                u_limit: float | None = None, disturbance: Disturbance | None = None,
                fall_limit: float | None = None, fidelity: str | None = None,
                input_mode: str | None = None) -> Trajectory: ...

    def closed_loop_poles(self, ctx: LoopContext) -> list[complex]: ...

    def scaled(self, gain: str, factor: float, ctx: LoopContext) -> ControlLaw: ...

    def with_gain(self, gain: str, value: float, ctx: LoopContext) -> ControlLaw: ...

    def with_sample_time(self, sample_time: float, ctx: LoopContext) -> ControlLaw: ...

    def robustness(self, ctx: LoopContext, runs: int, duration: float, seed: int,
                   spread: Spread | None = None) -> dict[str, Any]: ...

    def limit_cycle(self, ctx: LoopContext) -> dict[str, Any]:
        """The oscillation the law is expected to keep on the plant's gear play: {"simulated": ...,
        "describing_function": ...} (sim/studies/limit_cycle.py), each saying why where it does not apply."""


PREDICTION_S = 12.0         # s simulated for the prediction (the first SETTLE_S left out)


def simulated_limit_cycle(law: ControlLaw, ctx: LoopContext, duration: float = PREDICTION_S) -> dict[str, Any]:
    """The limit cycle the law keeps on the plant's sim/ model (the `nxt` physics where the law drives
    motors or the plant is an NXT): its own prediction from a 0.6 deg lean, measured after SETTLE_S."""
    if ctx.fidelity != "nxt" and not law.outputs_volts:
        return {"measured": False, "reason": f"the plant's model ({ctx.fidelity}) has no gears: no play, no "
                                             "limit cycle of it"}
    traj = law.predict(ctx, duration, phi0=math.radians(0.6))
    if traj.fell:
        return {"measured": False, "reason": f"the prediction falls at {traj.fell_at:.2f} s"}
    assert traj.sample_t is not None and traj.sample_u is not None
    return measured_oscillation(traj.t, traj.phi, traj.sample_u, traj.sample_t)
