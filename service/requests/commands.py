"""What a request body asks of the service, once for every front end (REST routes, Foxglove services).

Each function takes a validated request body (schemas.py) and calls the facade, so a start, an
adjust or a design means the same whether it comes over HTTP or from Foxglove.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from sim.control.gains import DiscreteGains
from sim.kinds.control_law import ControlLaw, DesignSpec
from sim.kinds.pid_law import PidLaw
from sim.studies.autotune import CostWeights, SearchSpace, TuneSettings
from sim.studies.robustness import Spread

from ..domain import JournalEntry, PreviewSpec, ServiceCore
from ..domain.identification import experiment_request
from ..errors import Unprocessable
from ..hardware import PlantConfig
from ..records import RunInfo, RunRequest
from .schemas import (
    AdjustRequest,
    DesignRequest,
    ExperimentRequest,
    GainsRequest,
    PlantRequest,
    ReplayRequest,
    RobotRequest,
    RobustnessRequest,
    RunStartRequest,
    SimulateRequest,
    TuneRequest,
)

PID_GAINS = ("q0", "q1", "q2", "gamma")       # the fields of a PID given by its gains (PUT /api/controller)


def robot(core: ServiceCore, body: RobotRequest) -> dict[str, Any]:
    """PUT /api/robot: a whole profile (TOML) and/or parameters entered."""
    from sim.errors import ParameterError
    from sim.physics.profile import RobotProfile
    if body.toml is not None:
        if body.parameters:
            raise ParameterError("parameters", "give either a whole profile (toml) or parameters, not both")
        profile = RobotProfile.from_toml(body.toml)
        return core.robot_setup.change(profile if body.name is None else replace(profile, name=body.name), "put",
                                 body.note or "a whole profile (PUT /api/robot)")
    if not body.parameters and body.name is None:
        raise ParameterError("parameters", "give at least one parameter to change (or a name, or toml)")
    return core.robot_setup.set_parameters(dict(body.parameters), body.note, body.name)


EXPERIMENT_DEFAULTS = {"motor_test": (6.0, 0.15, 40.0), "balance_prbs": (0.3, 0.05, 60.0)}


def experiment(core: ServiceCore, body: ExperimentRequest) -> RunInfo:
    from sim.studies.excitation import Excitation
    amplitude, bit_time, duration = EXPERIMENT_DEFAULTS[body.kind]
    excitation = Excitation(body.kind, body.amplitude or amplitude, body.bit_time or bit_time,
                            body.duration or duration, body.seed)
    return core.start_run(experiment_request(excitation, core.plant.config.kind, core.tuner.law, body.robot_lying))


def replay(core: ServiceCore, run_id: str, body: ReplayRequest) -> RunInfo:
    if body.design is not None and body.adjust is not None:
        raise Unprocessable("design", "give either a design or an adjust, not both")
    adjust = (body.adjust.gain, body.adjust.percent) if body.adjust is not None else None
    return core.replays.start(run_id, design_spec(body.design) if body.design is not None else None, adjust)


def plant_config(body: PlantRequest, core: ServiceCore) -> PlantConfig:
    """The plant asked for; without ``robot`` the live profile (a change of plant kind is not a change of robot:
    a profile loaded from a file must survive the dashboard's plant switch)."""
    robot = dict(body.robot) if body.robot is not None else None
    return PlantConfig(kind=body.kind, fidelity=body.fidelity if body.kind == "sim" else "nxt", model=body.model,
                       input_mode=body.input_mode,
                       profile=PlantConfig.profile_for(core.robot.profile, robot, body.model))


def design_spec(body: DesignRequest) -> DesignSpec:
    return DesignSpec(kind=body.kind, domain=body.domain, model=body.model, sample_time=body.sample_time,
                      discretization=body.discretization,
                      poles=tuple(body.poles) if body.poles is not None else None, zeta=body.zeta, wn=body.wn,
                      extra=tuple(body.extra) if body.extra is not None else None,
                      allow_unstable=body.allow_unstable, delay=body.delay, weights=body.weights or {}, r=body.r,
                      gearbox=body.gearbox)


def candidate_spec(body: DesignRequest) -> DesignSpec:
    """A design to preview or estimate, not to apply."""
    if body.apply:
        raise Unprocessable("design", "a candidate is not applied here: use POST /api/design")
    return design_spec(body)


def pid_law(c: ServiceCore, body: GainsRequest) -> PidLaw:
    return PidLaw(DiscreteGains(body.q0, body.q1, body.q2, body.gamma), body.sample_time or c.tuner.law.sample_time)


def start_run(c: ServiceCore, body: RunStartRequest) -> RunInfo:
    law = (pid_law(c, body.controller), body.controller.force) if body.controller is not None else None
    request = RunRequest(phi0=math.radians(body.phi0_deg), phi_dot0=body.phi_dot0, duration=body.duration,
                         fall_limit=math.radians(body.fall_limit_deg), realtime=body.realtime)
    return c.start_run(request, plant_config(body.plant, c) if body.plant is not None else None, law)


def with_entry(c: ServiceCore, entry: JournalEntry) -> dict[str, Any]:
    """The live controller and the journal entry a change made."""
    return {**c.tuner.as_dict(), "applied": entry.as_dict()}


def put_controller(c: ServiceCore, body: GainsRequest) -> dict[str, Any]:
    return with_entry(c, c.tuner.change(pid_law(c, body), "put", body.force))


def adjust(c: ServiceCore, body: AdjustRequest, source: str = "adjust") -> dict[str, Any]:
    return with_entry(c, c.tuner.adjust(body.gain, body.percent, body.force, source))


def design(c: ServiceCore, body: DesignRequest) -> dict[str, Any]:
    return c.designs.design(design_spec(body), body.apply, body.force)


def simulate(c: ServiceCore, body: SimulateRequest) -> dict[str, Any]:
    """A candidate design, a PID given by its gains, or the live controller, simulated offline."""
    spec = PreviewSpec(phi0=math.radians(body.phi0_deg), duration=body.duration, fidelity=body.fidelity,
                       input_mode=body.input_mode, u_limit=body.u_limit, use_u_limit=body.use_u_limit,
                       push_at=body.push_at, push=body.push)
    given = {k: getattr(body, k) for k in PID_GAINS if getattr(body, k) is not None}
    law: ControlLaw | None = None
    if body.design is not None:
        law = c.modeling.candidate(candidate_spec(body.design), c.context())
    elif given:
        if len(given) != len(PID_GAINS):
            raise Unprocessable("q0", "give all four of q0, q1, q2, gamma, or none (the live gains)")
        law = PidLaw(DiscreteGains(**given), body.sample_time or c.tuner.law.sample_time)
    elif body.sample_time is not None and body.sample_time != c.tuner.law.sample_time:
        law = c.tuner.law.with_sample_time(body.sample_time, c.context())
    return c.designs.preview(law, spec)


def tune_settings(body: TuneRequest) -> TuneSettings:
    space = SearchSpace() if body.sample_times is None else SearchSpace(sample_times=tuple(body.sample_times))
    spread = Spread.parse(body.spread) if body.spread is not None else Spread()
    return TuneSettings(body.candidates, body.runs, body.duration, body.seed, body.batch, body.delay,
                        CostWeights(**body.cost.model_dump()), space, spread)


def robustness(c: ServiceCore, body: RobustnessRequest) -> dict[str, Any]:
    candidate = candidate_spec(body.design) if body.design is not None else None
    spread = Spread.parse(body.spread) if body.spread is not None else None      # (checked: 422 naming the entry)
    return c.designs.robustness(body.runs, body.duration, body.seed, candidate, spread)
