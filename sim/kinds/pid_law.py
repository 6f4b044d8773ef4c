"""The paper's discrete PID with delay (68) as a control law (sim/kinds/control_law.py).

Designed by pole placement on the reduced model (sim/control/design.py); its output u is the wheel
acceleration v (or volts, by the plant's input mode); its error is 0 - phi (eq. (49)).  Checked on
the plant that runs: the reduced model's exact ZOH on simulated reduced and full plants, the
motor-driven `nxt` model with the link delay on NXT plants (sim/control/pid_nxt.py), where nothing feeds
back the wheels and their modes sit on the unit circle.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from sim.control.controllers import DiscretePID, check_gains
from sim.control.design import PoleSpec, closed_loop_poles_discrete, design_continuous, design_discrete
from sim.control.gains import DiscreteGains
from sim.control.pid_nxt import pid_closed_loop_poles
from sim.errors import DesignError, SimError
from sim.kinds.control_law import DesignSpec, LoopContext, Sensed, State
from sim.physics.params import model_preset, table1
from sim.studies.linear import predicted_metrics
from sim.studies.model_check.shadow import PidShadow
from sim.studies.simulate import DEFAULT_FALL_LIMIT, simulate_sampled

if TYPE_CHECKING:
    from sim.studies.robustness import Spread
    from sim.studies.simulate import Disturbance, Trajectory

PAPER_SAMPLE_TIME = 0.1        # s, the paper's T0
HARDWARE_SAMPLE_TIME = 0.01    # s, a USB host cycle on an NXT
PAPER_U_LIMIT = 9.0            # the paper's bound on the designed output (v) on simulated plants


class PidController:
    """DiscretePID on 0 - phi."""

    def __init__(self, law: PidLaw, u_limit: float | None) -> None:
        self.pid = DiscretePID(law.pid, u_limit)

    @property
    def saturated(self) -> bool:
        return self.pid.saturated

    def step(self, r: Sensed) -> float:
        return self.pid.step(-r.phi)

    def set_law(self, law: PidLaw) -> None:
        self.pid.set_gains(law.pid)

    def take_over(self, r: Sensed, u: float) -> None:
        """In velocity form the next output is then u plus only this sample's change of error."""
        self.pid.take_over(-r.phi, u)

    def estimate(self, r: Sensed) -> State:
        return State(r.phi, r.phi_dot, r.theta, r.theta_dot)

    def findings(self) -> dict[str, Any] | None:
        return None

    def track(self, theta_ref: float, theta_dot_ref: float, u_ff: float, phi_ref: float = 0.0,
              phi_dot_ref: float = 0.0) -> None:
        raise SimError("drive", "the paper's PID balances on phi alone: it has no wheel loop to drive with")


@dataclass(frozen=True)
class PidLaw:
    pid: DiscreteGains
    period: float                                  # T0, s
    designed: dict[str, Any] | None = None         # the pole-placement result it came from

    kind: ClassVar[str] = "pid"
    estimates_robustness: ClassVar[bool] = False      # the Monte Carlo of sim/studies/robustness.py runs it
    outputs_volts: ClassVar[bool] = False
    gain_names: ClassVar[tuple[str, ...]] = ("q0", "q1", "q2", "gamma")
    shadow_model: ClassVar[str] = "reduced model (42), ZOH"

    def __post_init__(self) -> None:
        check_gains(self.pid.as_dict())

    # -- the kind ----------------------------------------------------------------------------------
    @staticmethod
    def is_default_on(ctx: LoopContext) -> bool:
        return ctx.fidelity != "nxt"

    @classmethod
    def default(cls, ctx: LoopContext) -> PidLaw:
        """The paper's design: zeta 0.707, wn 5 rad/s, at the paper's T0 on simulated plants."""
        T = PAPER_SAMPLE_TIME if ctx.simulated else HARDWARE_SAMPLE_TIME
        result = design_discrete(ctx.model, PoleSpec(zeta=0.707, wn=5.0), T)
        return cls(result.gains, T, {**result.as_dict(), "kind": cls.kind})

    @staticmethod
    def default_u_limit(ctx: LoopContext) -> float | None:
        """The +-9 bound is the paper's on the designed v; on an NXT the battery limits the volts."""
        return PAPER_U_LIMIT if ctx.simulated else None

    @classmethod
    def design(cls, spec: DesignSpec, ctx: LoopContext) -> tuple[dict[str, Any], PidLaw | None]:
        """Pole placement as requested: the result (gains, poles, predicted metrics) and, for a
        discrete design, the law the loop can run (a continuous one cannot drive a sampled loop)."""
        pole_spec = PoleSpec(poles=spec.poles, zeta=spec.zeta, wn=spec.wn, extra=spec.extra,
                             allow_unstable=spec.allow_unstable)
        model = model_preset(spec.model)
        if spec.domain == "continuous":
            continuous = design_continuous(model, pole_spec)
            return {**continuous.as_dict(), "predicted": predicted_metrics(continuous, model)}, None
        T = PAPER_SAMPLE_TIME if spec.sample_time is None else spec.sample_time
        discrete = design_discrete(model, pole_spec, T, spec.discretization)
        out = {**discrete.as_dict(), "kind": cls.kind, "predicted": predicted_metrics(discrete, model)}
        return out, cls(discrete.gains, T, out)

    # -- the law -----------------------------------------------------------------------------------
    @property
    def sample_time(self) -> float:
        return self.period

    def gains(self) -> dict[str, float]:
        return self.pid.as_dict()

    def describe(self) -> dict[str, Any] | None:
        return self.designed

    def check_plant(self, ctx: LoopContext) -> None:
        """The PID runs on every plant (on NXT plants its v goes through the motor model)."""

    @property
    def drive(self) -> None:
        """The paper's PID holds phi only: nothing to drive with."""
        return None

    def controller(self, u_limit: float | None, phi0: float = 0.0) -> PidController:
        return PidController(self, u_limit)

    def shadow(self, ctx: LoopContext, u_limit: float | None, state: tuple[float, float, float, float]) -> PidShadow:
        return PidShadow(ctx.model, self.pid, self.period, u_limit, state[0], state[1])

    def predict(self, ctx: LoopContext, duration: float, *, phi0: float, phi_dot0: float = 0.0,
                u_limit: float | None = None, disturbance: Disturbance | None = None,
                fall_limit: float | None = None, fidelity: str | None = None,
                input_mode: str | None = None) -> Trajectory:
        plant = ctx.plant(self.period, fidelity, input_mode)
        return simulate_sampled(plant, self.pid, self.period, duration, phi0=phi0, phi_dot0=phi_dot0,
                                u_limit=u_limit, disturbance=disturbance,
                                fall_limit=DEFAULT_FALL_LIMIT if fall_limit is None else fall_limit)

    def closed_loop_poles(self, ctx: LoopContext) -> list[complex]:
        """The reduced model's exact ZOH on simulated plants; the motor-driven model with the link delay
        (its v turned into volts by the motor model, or sent as volts) on the `nxt` physics."""
        g = self.pid
        if ctx.fidelity != "nxt":
            return closed_loop_poles_discrete(ctx.model, g, self.period, "zoh")
        return pid_closed_loop_poles(ctx.params or table1(), g.q0, g.q1, g.q2, g.gamma, self.period, ctx.delay,
                                     output_in_volts=ctx.input_mode == "volts")

    def with_gain(self, gain: str, value: float, ctx: LoopContext) -> PidLaw:
        current = self.pid.as_dict()
        if gain not in current:
            raise DesignError("gain", f"the PID has no gain {gain!r}; its gains are {', '.join(current)}")
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise DesignError(gain, f"must be a finite number; got {value!r}")
        return dataclasses.replace(self, pid=DiscreteGains(**{**current, gain: float(value)}), designed=None)

    def scaled(self, gain: str, factor: float, ctx: LoopContext) -> PidLaw:
        current = self.pid.as_dict()
        if gain not in current:
            raise DesignError("gain", f"the PID has no gain {gain!r}; its gains are {', '.join(current)}")
        return self.with_gain(gain, current[gain] * factor, ctx)

    def with_sample_time(self, sample_time: float, ctx: LoopContext) -> PidLaw:
        return dataclasses.replace(self, period=float(sample_time), designed=None)

    def limit_cycle(self, ctx: LoopContext) -> dict[str, Any]:
        """Simulated where the plant has gears (the nxt fidelity); no describing function: on an NXT plant the
        PID's v reaches the motors through the motor model's inverse at the estimated state, not the linear
        balancing loop sim/studies/limit_cycle.py analyses."""
        from sim.kinds.control_law import simulated_limit_cycle
        return {"simulated": simulated_limit_cycle(self, ctx),
                "describing_function": {"applies": False, "reason": "analysed for the balancing controller's "
                                                                    "linear loop only"}}

    def robustness(self, ctx: LoopContext, runs: int, duration: float, seed: int,
                   spread: Spread | None = None) -> dict[str, Any]:
        raise SimError("kind", "the robustness estimate runs the balancing controller on the NXT physics; "
                               "the live controller is the PID")
