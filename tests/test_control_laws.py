"""One control-law interface (sim/kinds/control_law.py): every registered kind through it, and a third kind written
here, registered, and run by the service without a line of the service changed."""
import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import pytest

from service.domain import ServiceCore
from service.records import RunRequest
from service.records.mcap_files import read_messages
from service.settings import Settings
from sim.errors import DesignError, SimError
from sim.kinds import law_registry
from sim.kinds.control_law import ControlLaw, DesignSpec, LoopContext, State
from sim.physics.params import linear_model_from_params, table1

P = table1()


def context(fidelity: str, simulated: bool = True) -> LoopContext:
    return LoopContext(linear_model_from_params(P), P, fidelity, "v", simulated)


@pytest.mark.parametrize("fidelity,kind", [("full", "pid"), ("nxt", "balance")])
def test_each_plant_defaults_to_its_kind_and_the_law_keeps_the_interfaces_promises(fidelity, kind):
    ctx = context(fidelity)
    k = law_registry.default_kind(ctx)
    law: ControlLaw = k.default(ctx)
    assert k.kind == kind == law.kind and set(law.gains()) <= set(law_registry.gain_names())
    assert max(abs(z) for z in law.closed_loop_poles(ctx)) < 1                     # its own plant: stable
    name = next(iter(law.gains()))
    bigger = law.scaled(name, 1.03, ctx)
    assert bigger.gains()[name] == pytest.approx(law.gains()[name] * 1.03, rel=1e-12) and bigger.kind == kind
    assert law.with_gain(name, law.gains()[name], ctx).gains() == pytest.approx(law.gains())
    with pytest.raises(DesignError):
        law.with_gain("no_such_gain", 1.0, ctx)
    traj = law.predict(ctx, 2.0, phi0=math.radians(1))
    assert not traj.fell and abs(traj.phi[-1]) < math.radians(1)
    shadow = law.shadow(ctx, None, (math.radians(1), 0.0, 0.0, 0.0))
    phis = [shadow.step()[0] for _ in range(int(2.0 / law.sample_time))]
    assert abs(phis[-1]) < abs(phis[0])                                           # its design model settles
    controller = law.controller(None, math.radians(1))
    u = controller.step(State(math.radians(1), 0.0, 0.0, 0.0))
    assert math.isfinite(u) and u != 0.0 and controller.saturated is False


def test_the_balancer_cannot_drive_a_plant_without_motors_and_the_pid_has_no_robustness_estimate():
    full, nxt = context("full"), context("nxt")
    balance = law_registry.kind_of("balance").default(nxt)
    with pytest.raises(SimError) as exc:
        balance.check_plant(full)
    assert exc.value.field == "kind"
    pid = law_registry.kind_of("pid").default(full)
    assert not pid.estimates_robustness and balance.estimates_robustness
    with pytest.raises(SimError):
        law_registry.kind_of("nope")


def test_a_design_spec_of_either_kind_goes_through_the_registry():
    out, law = law_registry.design(DesignSpec(kind="pid", zeta=0.707, wn=5.0, sample_time=0.1), context("full"))
    assert law is not None and out["q0"] == law.gains()["q0"] and out["kind"] == "pid"
    out, law = law_registry.design(DesignSpec(kind="balance", weights={"phi": 1e6}), context("nxt"))
    assert law is not None and out["weights"]["phi"] == 1e6 and law.sample_time == 0.01
    out, law = law_registry.design(DesignSpec(kind="pid", domain="continuous", zeta=0.7, wn=5.0), context("full"))
    assert law is None and "kp" in out                                          # a continuous PID cannot run


# --------------------------------------------------------------------------- a third kind, written here
class _HoldController:
    saturated = False

    def __init__(self, law: "HoldLaw") -> None:
        self.law = law

    def step(self, r: Any) -> float:
        return self.law.kp * r.phi + self.law.kd * r.phi_dot          # volts: lean forward, drive forward

    def set_law(self, law: "HoldLaw") -> None:
        self.law = law

    def take_over(self, r: Any, u: float) -> None:
        pass

    def estimate(self, r: Any) -> State:
        return State(r.phi, r.phi_dot, r.theta, r.theta_dot)

    def findings(self) -> dict[str, Any] | None:
        return None


class _NoShadow:
    def step(self) -> tuple[float, float]:
        return 0.0, 0.0

    def push(self, phi_dot_change: float) -> None:
        pass

    def set_law(self, law: Any) -> None:
        pass


@dataclass(frozen=True)
class HoldLaw:
    """A PD on the body angle in volts: it holds the robot up for seconds while the wheels wander."""

    kp: float = 33.0
    kd: float = 2.8
    kind: ClassVar[str] = "hold"
    outputs_volts: ClassVar[bool] = True
    estimates_robustness: ClassVar[bool] = False
    gain_names: ClassVar[tuple[str, ...]] = ("kp_hold", "kd_hold")
    shadow_model: ClassVar[str] = "none"
    drive: ClassVar[None] = None             # no wheel loop: it cannot be driven

    @staticmethod
    def is_default_on(ctx: LoopContext) -> bool:
        return False

    @property
    def sample_time(self) -> float:
        return 0.01

    def gains(self) -> dict[str, float]:
        return {"kp_hold": self.kp, "kd_hold": self.kd}

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, **self.gains()}

    def check_plant(self, ctx: LoopContext) -> None:
        if ctx.fidelity != "nxt":
            raise SimError("kind", "volts need motors")

    def controller(self, u_limit: float | None, phi0: float = 0.0) -> _HoldController:
        return _HoldController(self)

    def shadow(self, ctx: LoopContext, u_limit: float | None, state: tuple[float, ...]) -> _NoShadow:
        return _NoShadow()

    def predict(self, ctx: LoopContext, duration: float, **kwargs: Any) -> Any:
        raise SimError("kind", "no prediction for this kind")

    def closed_loop_poles(self, ctx: LoopContext) -> list[complex]:
        return [0.5 + 0j]

    def scaled(self, gain: str, factor: float, ctx: LoopContext) -> "HoldLaw":
        return self.with_gain(gain, self.gains()[gain] * factor, ctx)

    def with_gain(self, gain: str, value: float, ctx: LoopContext) -> "HoldLaw":
        return dataclasses.replace(self, **{gain.removesuffix("_hold"): value})

    def with_sample_time(self, sample_time: float, ctx: LoopContext) -> "HoldLaw":
        raise DesignError("sample_time", "fixed")

    def robustness(self, ctx: LoopContext, runs: int, duration: float, seed: int) -> dict[str, Any]:
        raise SimError("kind", "none")

    def limit_cycle(self, ctx: LoopContext) -> dict[str, Any]:
        return {"simulated": {"measured": False, "reason": "no prediction"},
                "describing_function": {"applies": False, "reason": "not analysed"}}


def test_a_third_kind_is_one_class_and_its_registration(tmp_path, monkeypatch):
    """The service tunes, journals, runs and records a kind it has never heard of; only the registry knows it."""
    monkeypatch.setitem(law_registry.KINDS, HoldLaw.kind, HoldLaw)
    core = ServiceCore(Settings(plant="sim", fidelity="nxt", runs_dir=tmp_path))
    try:
        entry = core.tuner.change(HoldLaw(), "test", force=False)
        assert entry.kind_before == "balance" and entry.kind_after == "hold" and core.tuner.as_dict()["kp_hold"] == 33
        core.tuner.adjust("kp_hold", 3.0, force=False)
        assert core.tuner.law.kp == pytest.approx(33 * 1.03)
        info = core.start_run(RunRequest(phi0=math.radians(1), duration=1.0, realtime=False))
        assert core.runs.active is not None and core.runs.active.wait(30)
        info = core.store.info(info.id)
        assert info.end_reason == "duration" and info.gains == {"kp_hold": pytest.approx(33.99), "kd_hold": 2.8}
        assert "error" in info.summary["predicted"]                 # it predicts nothing: the summary says so
        states = [m for _t, _ns, m in read_messages(core.store.path(info.id), ["/pendulum/state"])]
        # it held the body up (left alone it would fall from 1 deg within half a second)
        assert len(states) == 100 and max(abs(s["true_phi"]) for s in states) < math.radians(20)
        assert np.mean([s["volts"] for s in states[:5]]) > 0                  # it drove the motors
        core.tuner.undo(force=False)                                          # back through the journal
        core.tuner.undo(force=False)
        assert core.tuner.law.kind == "balance"
    finally:
        core.shutdown()
