"""What another controller would have done on a recorded run: the same start, pushes, drive commands and gain changes,
re-simulated on the live profile's model (the `nxt` physics for NXT runs), recorded as a run of its own.

The recorded controller is rebuilt from its gains on the law of that kind the service has (its design's
estimator and model stay the live one's: the run's file keeps the gains, not the design objects).  A
recorded gain change is replayed as the same relative change, at the same sample, when the replay's
controller is of the recorded change's kind; others are listed as skipped.
"""
from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from sim.kinds.control_law import ControlLaw, DesignSpec, LoopContext
from sim.kinds.law_registry import KINDS

from ..errors import Conflict, Unprocessable
from ..hardware import PlantConfig, make_hardware
from ..records import RunInfo, RunRequest
from ..runs import RunManager, RunStore
from .autotune import TuneJobs
from .modeling import Modeling
from .plant import PlantOwner
from .tuning import Tuner


def recorded_kind(gains: dict[str, float]) -> str:
    """The kind whose gains the run recorded (each kind's gain names are its own)."""
    for name, kind in KINDS.items():
        if gains and set(gains) <= set(kind.gain_names):
            return name
    raise Unprocessable("run_id", f"the run's gains ({', '.join(gains)}) are of no controller kind this service has")


def rebuilt(like: ControlLaw, gains: dict[str, float], ctx: LoopContext) -> ControlLaw:
    """``like`` (a law of the recorded kind) with the recorded gains."""
    law = like
    for name in like.gains():
        if name in gains and gains[name] != law.gains()[name] and law.gains()[name] != 0.0:
            law = law.with_gain(name, gains[name], ctx)
    return law


def replay_plant(info: RunInfo, live: PlantConfig) -> PlantConfig:
    """The live profile's model of the run's plant: the `nxt` physics for NXT runs, the run's fidelity else."""
    recorded = info.plant or {}
    fidelity = recorded.get("fidelity", "nxt") if recorded.get("kind") == "sim" else "nxt"
    return replace(live, kind="sim", fidelity=fidelity, rehearsal=None, extra={})


def recorded_pushes(store: RunStore, run_id: str) -> tuple[tuple[int, float], ...]:
    return tuple((int(e["k"]), float(e["phi_dot_change"])) for e in store.topic_export(run_id, "/pendulum/events")
                 if e.get("type") == "push" and e.get("phi_dot_change") is not None)


def recorded_drives(store: RunStore, run_id: str) -> tuple[tuple[int, float, float], ...]:
    """The drive commands in force, as a timeline: (sample, speed, turn) from that sample on (a lapsed command:
    zero), from the state records (each carries the command and whether it was fresh)."""
    out: list[tuple[int, float, float]] = []
    last = (0.0, 0.0)
    for s in store.topic_export(run_id, "/pendulum/state"):
        if s.get("drive_fresh") is None:
            continue
        command = (float(s["drive_speed"]), float(s["drive_turn"])) if s["drive_fresh"] else (0.0, 0.0)
        if command != last:
            out.append((int(s["k"]), *command))
            last = command
    return tuple(out)


def law_changes(info: RunInfo, law: ControlLaw, ctx: LoopContext) -> tuple[list[tuple[int, ControlLaw, dict[str, Any]]],
                                                                           list[dict[str, Any]]]:
    """The recorded gain changes as relative changes of ``law`` (same kind), and those skipped."""
    out, skipped = [], []
    before = dict(info.gains or {})
    current = law
    for change in info.gain_changes:
        after = {k: v for k, v in change.items() if k in before or k in current.gains()}
        if change.get("kind") != law.kind or set(before) != set(current.gains()):
            skipped.append({"k": change.get("k"), "kind": change.get("kind"),
                            "why": f"a change of the {change.get('kind')} controller; the replay runs {law.kind}"})
            before = {k: v for k, v in change.items() if isinstance(v, float)}
            continue
        for name, value in after.items():
            if name in before and before[name] not in (0.0, value):
                current = current.scaled(name, value / before[name], ctx)
        before = {**before, **after}
        out.append((int(change["k"]), current, {"type": "gains_changed", "entry": None, "source": "replay",
                                                "kind": current.kind, **current.gains()}))
    return out, skipped


def replay_request(info: RunInfo, pushes: tuple[tuple[int, float], ...],
                   drives: tuple[tuple[int, float, float], ...] = ()) -> RunRequest:
    r = info.request
    if r is None or info.sample_time is None:
        raise Unprocessable("run_id", "the run's file has no request to replay (recorded by an older version?)")
    if info.status != "ended":
        raise Conflict(f"run {info.id} has not ended: replay it once it has")
    duration = info.duration if info.duration else r.duration
    return RunRequest(phi0=r.phi0, phi_dot0=r.phi_dot0, duration=duration, fall_limit=r.fall_limit, realtime=False,
                      replay_of=info.id, pushes=pushes, drives=drives)


@dataclass
class ReplayPlan:
    request: RunRequest
    plant: PlantConfig
    ctx: LoopContext
    law: ControlLaw
    law_changes: tuple[tuple[int, ControlLaw, dict[str, Any]], ...]
    metadata: dict[str, dict[str, Any]]


def plan(info: RunInfo, store: RunStore, live: PlantConfig, measured_delay: float | None,
         last_of_kind: Callable[[str, LoopContext], ControlLaw],
         candidate: Callable[[DesignSpec, LoopContext], ControlLaw], design: DesignSpec | None = None,
         adjust: tuple[str, float] | None = None) -> ReplayPlan:
    """Everything a replay run needs: its request (start, pushes), plant, controller and scheduled changes; the
    recorded controller itself when neither a design nor an adjust is given."""
    pushes = recorded_pushes(store, info.id) if info.status == "ended" else ()
    drives = recorded_drives(store, info.id) if info.status == "ended" else ()
    request = replay_request(info, pushes, drives)
    plant = replay_plant(info, live)
    ctx = plant.loop_context(measured_delay)
    gains = info.gains or {}
    law = rebuilt(last_of_kind(recorded_kind(gains), ctx), gains, ctx)
    if adjust is not None:
        law = law.scaled(adjust[0], 1 + adjust[1] / 100.0, ctx)
    elif design is not None:
        law = candidate(design, ctx)
    changes, skipped = law_changes(info, law, ctx)
    metadata: dict[str, dict[str, Any]] = {"controller": {"kind": law.kind, **law.gains(), "design": law.describe()},
                "replay": {"of": info.id, "adjust": list(adjust) if adjust else None, "design": design is not None,
                           "skipped_changes": skipped}}
    return ReplayPlan(request, plant, ctx, law, tuple(changes), metadata)


class Replays:
    """Replays started as offline runs of their own, under the service's lock like any start."""

    def __init__(self, lock: threading.RLock, runs: RunManager, plant: PlantOwner, tuner: Tuner,
                 modeling: Modeling, autotune: TuneJobs) -> None:
        self.lock, self.runs, self.plant, self.tuner = lock, runs, plant, tuner
        self.modeling, self.autotune = modeling, autotune

    def start(self, run_id: str, design: DesignSpec | None = None,
              adjust: tuple[str, float] | None = None) -> RunInfo:
        """Run ``run_id`` again with ``design`` (a candidate), ``adjust`` (a gain changed by a percentage) or its
        own recorded controller, on the live profile's model."""
        runs = self.runs
        the_plan = plan(runs.store.info(run_id), runs.store, self.plant.config, runs.measured_delay,
                        self.tuner.last_of_kind, self.modeling.candidate, design, adjust)
        with self.lock:
            runs.check_startable()
            self.autotune.check_no_job("a replay")
            runs.check_request(the_plan.request, the_plan.plant, the_plan.law.sample_time)
            return runs.start(the_plan.request, make_hardware(the_plan.plant, the_plan.law.sample_time),
                              the_plan.plant, the_plan.ctx, the_plan.law, self.tuner.u_limit, lambda *_: None,
                              the_plan.law_changes, the_plan.metadata)
