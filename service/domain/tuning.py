"""The live controller and its journal: one commit path and one acceptance check for every controller kind.

Every change (a design applied, a gain adjusted or set, PUT /api/controller, an undo, a plant's
default) is a law of sim/kinds/control_law.py, checked on the loop that runs (the plant with its delay;
refused while unstable unless forced), journaled (before, after, when, which run and, once applied,
at which sample), and handed to the active run at its next sample boundary or published to the
clients between runs.
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from sim.kinds.control_law import ControlLaw, LoopContext
from sim.kinds.law_registry import default_kind

from ..errors import Conflict, Unprocessable, UnstableChange
from ..runs import RunManager
from ..telemetry import TelemetryHub


@dataclass
class JournalEntry:
    id: int
    source: str                     # design | adjust | put | undo | plant | foxglove
    before: dict[str, Any]
    after: dict[str, Any]
    sample_time_before: float
    sample_time_after: float
    at: float                       # unix time of the request
    run_id: str | None = None
    k: int | None = None            # sample index at which it took effect (None between runs)
    kind_before: str = "pid"
    kind_after: str = "pid"
    # the laws themselves, for undo; not part of the JSON
    law_before: ControlLaw | None = field(default=None, repr=False)
    law_after: ControlLaw | None = field(default=None, repr=False)

    def as_dict(self) -> dict[str, Any]:
        return {k: v for k, v in asdict(self).items() if k not in ("law_before", "law_after")}


class Tuner:
    def __init__(self, law: ControlLaw, u_limit: float | None, runs: RunManager, hub: TelemetryHub,
                 context: Callable[[], LoopContext]) -> None:
        self.law, self.u_limit = law, u_limit
        self.runs, self.hub, self.context = runs, hub, context
        self.journal: list[JournalEntry] = []
        self._undo_stack: list[JournalEntry] = []
        self._last_of_kind: dict[str, ControlLaw] = {law.kind: law}
        self.listeners: list[Callable[[], None]] = []    # told after every change (the Foxglove parameters)
        self.lock = threading.RLock()

    @classmethod
    def for_plant(cls, ctx: LoopContext, runs: RunManager, hub: TelemetryHub,
                  context: Callable[[], LoopContext]) -> Tuner:
        kind = default_kind(ctx)
        return cls(kind.default(ctx), kind.default_u_limit(ctx), runs, hub, context)

    # -- what it shows ------------------------------------------------------------------------------
    @property
    def kind(self) -> str:
        return self.law.kind

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.law.kind, **self.law.gains(), "sample_time": self.law.sample_time,
                "u_limit": self.u_limit, "design": self.law.describe()}

    # -- the one path of every change ------------------------------------------------------------------
    def check(self, law: ControlLaw, ctx: LoopContext, force: bool) -> list[complex]:
        """The one acceptance check: the kind can drive this plant, and its loop on the plant (with the
        plant's delay) is stable, or the change is forced."""
        law.check_plant(ctx)
        poles = law.closed_loop_poles(ctx)
        if not force and not all(abs(z) < 1.0 for z in poles):
            raise UnstableChange(poles)
        return poles

    def change(self, law: ControlLaw, source: str, force: bool, ctx: LoopContext | None = None) -> JournalEntry:
        """Check, journal, and hand to the active run at a sample boundary (or publish between runs)."""
        ctx = ctx or self.context()
        with self.lock:
            run = self.runs.active
            if run is not None and abs(law.sample_time - run.controller.sample_time) > 1e-12:
                raise Conflict(f"sample_time {law.sample_time} differs from the running loop's "
                               f"{run.controller.sample_time} s; stop the run to change the period")
            self.check(law, ctx, force)
            entry = self._commit(law, source, run.id if run is not None else None)
            event = {"type": "gains_changed", "entry": entry.id, "source": source, "kind": law.kind, **law.gains()}
            if not self.runs.request_law(law, event):
                self.hub.publish("controller", {"entry": entry.as_dict()})
        self._notify()
        return entry

    def _commit(self, law: ControlLaw, source: str, run_id: str | None) -> JournalEntry:
        old = self.law
        entry = JournalEntry(len(self.journal) + 1, source, old.gains(), law.gains(), old.sample_time,
                             law.sample_time, time.time(), run_id, kind_before=old.kind, kind_after=law.kind,
                             law_before=old, law_after=law)
        self.law = self._last_of_kind[law.kind] = law
        self.journal.append(entry)
        if source == "undo":
            self._undo_stack.pop()                    # an undo consumes the change it reverts
        else:
            self._undo_stack.append(entry)
        return entry

    def _notify(self) -> None:
        for listener in self.listeners:
            try:
                listener()
            except Exception:  # noqa: BLE001 - a front end's failure is not the change's
                pass

    # -- the changes users ask for -------------------------------------------------------------------
    def adjust(self, gain: str, percent: float, force: bool, source: str = "adjust") -> JournalEntry:
        """One gain of the live controller times (1 + percent/100): the paper's 3 % change of q0 as one call."""
        ctx = self.context()
        with self.lock:
            return self.change(self.law.scaled(gain, 1 + percent / 100.0, ctx), source, force, ctx)

    def set_gain(self, gain: str, value: float, force: bool, source: str) -> JournalEntry:
        """One gain of the live controller set to ``value`` (Foxglove's Parameters panel)."""
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise Unprocessable(gain, f"must be a finite number; got {value!r}")
        ctx = self.context()
        with self.lock:
            if gain not in self.law.gains():
                raise Unprocessable(gain, f"the live {self.law.kind} controller has no gain {gain!r}; its gains are "
                                          f"{', '.join(self.law.gains())}")
            return self.change(self.law.with_gain(gain, float(value), ctx), source, force, ctx)

    def set_sample_time(self, sample_time: float, force: bool, source: str) -> JournalEntry:
        ctx = self.context()
        with self.lock:
            return self.change(self.law.with_sample_time(sample_time, ctx), source, force, ctx)

    def undo(self, force: bool) -> JournalEntry:
        with self.lock:
            target = self._undo_stack[-1] if self._undo_stack else None
            if target is None or target.law_before is None:
                raise Conflict("there is no change to undo")
            return self.change(target.law_before, "undo", force)

    def set_u_limit(self, u_limit: float | None) -> None:
        with self.lock:
            self.runs.check_idle("the output limit can be changed")
            self.u_limit = u_limit
        self._notify()

    def plant_changed(self, ctx: LoopContext, robot_changed: bool = False) -> None:
        """A new plant brings its default kind (the balancing controller on the `nxt` physics, the paper's
        PID elsewhere): the last law of that kind, or its default design; and that kind's output limit.
        Another robot (its physical parameters changed) gets its kind's default design for that robot: a law
        designed for other physics (another gearbox, say) is not carried over."""
        with self.lock:
            kind = default_kind(ctx)
            if robot_changed:
                self._last_of_kind.clear()
            if self.law.kind != kind.kind or robot_changed:
                law = self._last_of_kind.get(kind.kind) or kind.default(ctx)
                self.check(law, ctx, force=True)
                self._commit(law, "plant", None)
                self.hub.publish("controller", {"entry": self.journal[-1].as_dict()})
            self.u_limit = kind.default_u_limit(ctx)
        self._notify()

    def last_of_kind(self, kind: str, ctx: LoopContext) -> ControlLaw:
        """The last law of ``kind`` this service had, or that kind's default design on ``ctx``."""
        from sim.kinds.law_registry import kind_of
        with self.lock:
            return self._last_of_kind.get(kind) or kind_of(kind).default(ctx)

    def applied_at(self, entry_id: int, k: int) -> None:
        """The loop applied journal entry ``entry_id`` at sample ``k``."""
        with self.lock:
            for entry in self.journal:
                if entry.id == entry_id:
                    entry.k = k
