"""The balancing controller (sim/control/balance/, docs/balance.md) as a control law (sim/kinds/control_law.py).

State feedback on the estimated body and wheel state, the wheel-angle integral and the delayed
commands; its output is motor volts whatever the plant's input mode, so it runs on NXT plants only
(emulated, real, or simulated at the `nxt` fidelity).  Checked on the loop that runs: plant, the
plant's delay, integral and estimator (sim/control/balance/loop.py).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from sim.control.balance import BalanceDesign, closed_loop_poles, design_lqr, design_poles, scaled
from sim.control.balance.gains import DEFAULT_SAMPLE_TIME
from sim.control.controllers import BalanceController
from sim.control.drive import DriveSetup, drive_setup
from sim.errors import DesignError, ParameterError, SimError
from sim.kinds.control_law import DesignSpec, LoopContext, Sensed, State
from sim.physics.params import PhysicalParams, table1
from sim.studies import robustness as monte_carlo
from sim.studies.model_check.shadow import BalanceShadow
from sim.studies.simulate import DEFAULT_FALL_LIMIT, simulate_balance

if TYPE_CHECKING:
    from sim.studies.simulate import Disturbance, Trajectory


class BalanceRuntime:
    """BalanceController on what the host measures: phi and phi_dot from the gyro, theta from the tacho."""

    def __init__(self, law: BalanceLaw, u_limit: float | None, phi0: float = 0.0) -> None:
        self.balance = BalanceController(law.balance, u_limit)
        self.balance.reset(phi0)

    @property
    def saturated(self) -> bool:
        return self.balance.saturated

    def step(self, r: Sensed) -> float:
        return self.balance.step(r.phi, r.phi_dot, r.theta, r.battery_mv)

    def set_law(self, law: BalanceLaw) -> None:
        self.balance.set_design(law.balance)

    def track(self, theta_ref: float, theta_dot_ref: float, u_ff: float, phi_ref: float = 0.0,
              phi_dot_ref: float = 0.0) -> None:
        """Driving: the wheels' and the body's references from the next step on (sim/control/drive.py's Driver)."""
        self.balance.track(theta_ref, theta_dot_ref, u_ff, phi_ref, phi_dot_ref)

    def excited(self, extra: float) -> None:
        self.balance.excited(extra)

    def take_over(self, r: Sensed, u: float) -> None:
        self.balance.take_over(r.phi, r.phi_dot, r.theta, r.theta_dot, u, r.battery_mv)

    def estimate(self, r: Sensed) -> State:
        """The estimator's state (the differenced tacho is +-1.7 rad/s of quantization at 10 ms)."""
        x = self.balance.state_estimate()
        return State(float(x[0]), float(x[1]), float(x[2]), float(x[3]))

    def findings(self) -> dict[str, Any] | None:
        """The play and friction the balancer's search settled on (None on an ideal gearbox)."""
        found = self.balance.gearbox_found()
        return None if found is None else {"gearbox": found}


def _params(ctx: LoopContext) -> PhysicalParams:
    if ctx.params is None:
        raise DesignError("model", "the balancing controller needs the physical parameters (model table1)")
    return ctx.params


@dataclass(frozen=True)
class BalanceLaw:
    balance: BalanceDesign
    drive: DriveSetup | None = None                  # driving (sim/control/drive.py), from the design's robot

    kind: ClassVar[str] = "balance"
    estimates_robustness: ClassVar[bool] = True      # the Monte Carlo of sim/studies/robustness.py runs it
    outputs_volts: ClassVar[bool] = True
    gain_names: ClassVar[tuple[str, ...]] = ("k_phi", "k_phi_dot", "k_theta", "k_theta_dot", "k_i", "k_u1", "k_u2")
    shadow_model: ClassVar[str] = "the nxt physics of the plant (gear play, friction, sag), noise-free gyro"

    # -- the kind ----------------------------------------------------------------------------------
    @staticmethod
    def is_default_on(ctx: LoopContext) -> bool:
        return ctx.fidelity == "nxt"

    @classmethod
    def default(cls, ctx: LoopContext) -> BalanceLaw:
        """NXTway-GS's LQR weights on the plant's physics (docs/balance.md)."""
        p = ctx.params or table1()
        return cls(design_lqr(p), drive_setup(p))

    @staticmethod
    def default_u_limit(ctx: LoopContext) -> float | None:
        return None                             # the battery limits the volts

    @classmethod
    def design(cls, spec: DesignSpec, ctx: LoopContext) -> tuple[dict[str, Any], BalanceLaw]:
        """LQR, or every pole placed; with delay "measured", at the read-to-write latency the last NXT run
        measured."""
        params = _params(ctx)
        T = DEFAULT_SAMPLE_TIME if spec.sample_time is None else spec.sample_time
        if spec.delay == "measured":
            if ctx.measured_delay is None:
                raise ParameterError("delay", "no delay measured yet: run on an NXT plant (emulated or real) first")
            delay = ctx.measured_delay
        elif isinstance(spec.delay, str):
            raise ParameterError("delay", f"must be a number of seconds or \"measured\"; got {spec.delay!r}")
        else:
            delay = float(spec.delay)
        if spec.poles is not None:
            d = design_poles(params, list(spec.poles), T, delay, allow_unstable=spec.allow_unstable,
                             gearbox=spec.gearbox)
        else:
            d = design_lqr(params, T, delay, spec.weights or None, spec.r,
                           gearbox=spec.gearbox)
        source = "measured" if spec.delay == "measured" else "given"
        return {**d.as_dict(), "delay_source": source}, cls(d, drive_setup(params))

    # -- the law -----------------------------------------------------------------------------------
    @property
    def sample_time(self) -> float:
        return self.balance.gains.sample_time

    def gains(self) -> dict[str, float]:
        return self.balance.gains.as_dict()

    def describe(self) -> dict[str, Any]:
        return self.balance.as_dict()

    def check_plant(self, ctx: LoopContext) -> None:
        if ctx.fidelity != "nxt":
            raise SimError("kind", "the balancing controller drives the motors in volts: it needs an NXT plant "
                                   "(emulated, nxt, or sim at fidelity nxt)")

    def controller(self, u_limit: float | None, phi0: float = 0.0) -> BalanceRuntime:
        return BalanceRuntime(self, u_limit, phi0)

    def shadow(self, ctx: LoopContext, u_limit: float | None,
               state: tuple[float, float, float, float]) -> BalanceShadow:
        return BalanceShadow(self.balance, u_limit, *state, params=ctx.params, delay=ctx.delay)

    def predict(self, ctx: LoopContext, duration: float, *, phi0: float, phi_dot0: float = 0.0,
                u_limit: float | None = None, disturbance: Disturbance | None = None,
                fall_limit: float | None = None, fidelity: str | None = None,
                input_mode: str | None = None) -> Trajectory:
        """On the `nxt` physics in volts (the balancer's output), whatever the plant's input mode."""
        plant = ctx.plant(self.sample_time, "nxt", "volts")
        return simulate_balance(plant, self.balance, duration, phi0=phi0, phi_dot0=phi_dot0, u_limit=u_limit,
                                disturbance=disturbance,
                                fall_limit=DEFAULT_FALL_LIMIT if fall_limit is None else fall_limit, drive=self.drive)

    def closed_loop_poles(self, ctx: LoopContext) -> list[complex]:
        g = self.balance.gains
        return closed_loop_poles(ctx.params or table1(), g, self.balance.estimator,
                                 ctx.measured_delay if ctx.measured_delay is not None else g.delay)

    def scaled(self, gain: str, factor: float, ctx: LoopContext) -> BalanceLaw:
        p = ctx.params or table1()
        return BalanceLaw(scaled(self.balance, gain, factor, p), self.drive or drive_setup(p))

    def with_gain(self, gain: str, value: float, ctx: LoopContext) -> BalanceLaw:
        """A gain set to ``value`` by scaling the design's (the estimator stays)."""
        current = self.gains()
        if gain not in current:
            raise DesignError("gain", f"the balancing controller has no gain {gain!r}; its gains are "
                                      f"{', '.join(current)}")
        if current[gain] == 0.0:
            raise DesignError(gain, "is 0 in the live design: scale another gain, or redesign")
        return self.scaled(gain, float(value) / current[gain], ctx)

    def with_sample_time(self, sample_time: float, ctx: LoopContext) -> BalanceLaw:
        raise DesignError("sample_time", "the balancing design is discrete at its T0: redesign it (kind balance, "
                                         "sample_time)")

    def limit_cycle(self, ctx: LoopContext) -> dict[str, Any]:
        """Simulated on the nxt physics, and the describing function of the play in the linear loop (which
        applies without the gearbox part: sim/studies/limit_cycle.py)."""
        from sim.kinds.control_law import simulated_limit_cycle
        from sim.studies.limit_cycle import backlash_describing_function
        return {"simulated": simulated_limit_cycle(self, ctx),
                "describing_function": backlash_describing_function(ctx.params or table1(), self.balance,
                                                                    ctx.delay)}

    def robustness(self, ctx: LoopContext, runs: int, duration: float, seed: int,
                   spread: monte_carlo.Spread | None = None) -> dict[str, Any]:
        """Monte Carlo runs on the nxt physics over the stated spread (the default one unless given) around the
        plant's robot (sim/studies/robustness.py)."""
        return monte_carlo.estimate(self.balance, runs=runs, duration=duration, spread=spread, seed=seed,
                                    p=ctx.params).as_dict()
