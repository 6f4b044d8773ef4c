"""The live controller's gains and their journal (every change: before, after, when, which sample)."""
from __future__ import annotations

import threading
import time
from dataclasses import asdict, dataclass
from typing import Any

from sim.design import PoleSpec, closed_loop_poles_discrete, design_discrete
from sim.gains import DiscreteGains
from sim.params import LinearReducedModel
from sim.poles import is_stable

from .errors import UnstableChange


@dataclass
class JournalEntry:
    id: int
    source: str                     # design | adjust | put | undo | plant
    before: dict
    after: dict
    sample_time_before: float
    sample_time_after: float
    at: float                       # unix time of the request
    run_id: str | None = None
    k: int | None = None            # sample index at which it took effect (None between runs)

    def as_dict(self) -> dict:
        return asdict(self)


class ControllerState:
    def __init__(self, gains: DiscreteGains, sample_time: float, u_limit: float | None) -> None:
        self.gains = gains
        self.sample_time = sample_time
        self.u_limit = u_limit
        self.design: dict | None = None
        self.journal: list[JournalEntry] = []
        self._undo_stack: list[JournalEntry] = []
        self.lock = threading.Lock()

    @classmethod
    def default(cls, model: LinearReducedModel, sample_time: float = 0.1, u_limit: float | None = 9.0
                ) -> ControllerState:
        result = design_discrete(model, PoleSpec(zeta=0.707, wn=5.0), sample_time)
        state = cls(result.gains, sample_time, u_limit)
        state.design = result.as_dict()
        return state

    def set_applied_at(self, entry_id: int, k: int) -> None:
        """The loop applied journal entry ``entry_id`` at sample ``k``."""
        with self.lock:
            for entry in self.journal:
                if entry.id == entry_id:
                    entry.k = k

    def as_dict(self) -> dict[str, Any]:
        return {**self.gains.as_dict(), "sample_time": self.sample_time, "u_limit": self.u_limit,
                "design": self.design}

    def propose(self, model: LinearReducedModel, gains: DiscreteGains, sample_time: float,
                force: bool) -> list[complex]:
        """Refuse (unless forced) gains whose loop on the plant's exact ZOH model is unstable."""
        poles = closed_loop_poles_discrete(model, gains, sample_time, "zoh")
        if not is_stable(poles, "discrete") and not force:
            raise UnstableChange(poles)
        return poles

    def commit(self, gains: DiscreteGains, sample_time: float, source: str, run_id: str | None,
               design: dict | None = None) -> JournalEntry:
        with self.lock:
            entry = JournalEntry(len(self.journal) + 1, source, self.gains.as_dict(), gains.as_dict(),
                                 self.sample_time, sample_time, time.time(), run_id)
            self.gains, self.sample_time = gains, sample_time
            self.design = design
            self.journal.append(entry)
            if source == "undo":
                self._undo_stack.pop()
            else:
                self._undo_stack.append(entry)
            return entry

    def undo_target(self) -> JournalEntry | None:
        """The change an undo would revert (the newest not yet undone)."""
        with self.lock:
            return self._undo_stack[-1] if self._undo_stack else None
