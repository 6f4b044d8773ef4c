"""The live controller and its journal (every change: before, after, when, which sample).

Two kinds: ``pid``, the paper's discrete PID (68) (gains q0, q1, q2, gamma), and ``balance``, the
balancing controller of sim/balance.py (gains k_phi .. k_u1, with its estimator).  Only one is live.
"""
from __future__ import annotations

import threading
import time
from dataclasses import asdict, dataclass, field
from typing import Any

from sim.balance import BalanceDesign
from sim.design import PoleSpec, closed_loop_poles_discrete, design_discrete
from sim.gains import DiscreteGains
from sim.params import LinearReducedModel
from sim.poles import is_stable

from .errors import UnstableChange


@dataclass
class JournalEntry:
    id: int
    source: str                     # design | adjust | put | undo | plant
    before: dict[str, Any]
    after: dict[str, Any]
    sample_time_before: float
    sample_time_after: float
    at: float                       # unix time of the request
    run_id: str | None = None
    k: int | None = None            # sample index at which it took effect (None between runs)
    kind_before: str = "pid"
    kind_after: str = "pid"
    # the balancing designs themselves (gains and estimator), for undo; not part of the JSON
    design_before: BalanceDesign | None = field(default=None, repr=False)
    design_after: BalanceDesign | None = field(default=None, repr=False)

    def as_dict(self) -> dict[str, Any]:
        return {k: v for k, v in asdict(self).items() if k not in ("design_before", "design_after")}


class ControllerState:
    def __init__(self, gains: DiscreteGains, sample_time: float, u_limit: float | None) -> None:
        self.gains = gains
        self.sample_time = sample_time
        self.u_limit = u_limit
        self.design: dict[str, Any] | None = None
        self.kind = "pid"
        self.balance: BalanceDesign | None = None
        self.journal: list[JournalEntry] = []
        self._undo_stack: list[JournalEntry] = []
        self.lock = threading.Lock()

    @classmethod
    def default(cls, model: LinearReducedModel, sample_time: float = 0.1, u_limit: float | None = 9.0,
                balance: BalanceDesign | None = None) -> ControllerState:
        """The paper's PID (zeta 0.707, wn 5); with ``balance``, that design is live instead."""
        result = design_discrete(model, PoleSpec(zeta=0.707, wn=5.0), sample_time)
        state = cls(result.gains, sample_time, u_limit)
        state.design = result.as_dict()
        if balance is not None:
            state.kind, state.balance, state.design = "balance", balance, balance.as_dict()
            state.sample_time = balance.gains.sample_time
        return state

    @property
    def live_gains(self) -> dict[str, float]:
        """The gains of the live controller, by name."""
        if self.kind == "balance" and self.balance is not None:
            return self.balance.gains.as_dict()
        return self.gains.as_dict()

    def set_applied_at(self, entry_id: int, k: int) -> None:
        """The loop applied journal entry ``entry_id`` at sample ``k``."""
        with self.lock:
            for entry in self.journal:
                if entry.id == entry_id:
                    entry.k = k

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, **self.live_gains, "sample_time": self.sample_time, "u_limit": self.u_limit,
                "design": self.design}

    def propose(self, model: LinearReducedModel, gains: DiscreteGains, sample_time: float,
                force: bool) -> list[complex]:
        """Refuse (unless forced) gains whose loop on the plant's exact ZOH model is unstable."""
        poles = closed_loop_poles_discrete(model, gains, sample_time, "zoh")
        if not is_stable(poles, "discrete") and not force:
            raise UnstableChange(poles)
        return poles

    def commit(self, gains: DiscreteGains, sample_time: float, source: str, run_id: str | None,
               design: dict[str, Any] | None = None) -> JournalEntry:
        """Make these PID gains live (the kind becomes pid)."""
        with self.lock:
            entry = JournalEntry(len(self.journal) + 1, source, self.live_gains, gains.as_dict(),
                                 self.sample_time, sample_time, time.time(), run_id, kind_before=self.kind,
                                 kind_after="pid", design_before=self.balance)
            self.gains, self.sample_time = gains, sample_time
            self.design, self.kind = design, "pid"
            return self._journal(entry, source)

    def commit_balance(self, balance: BalanceDesign, source: str, run_id: str | None) -> JournalEntry:
        """Make this balancing design live (the kind becomes balance)."""
        with self.lock:
            T = balance.gains.sample_time
            entry = JournalEntry(len(self.journal) + 1, source, self.live_gains, balance.gains.as_dict(),
                                 self.sample_time, T, time.time(), run_id, kind_before=self.kind,
                                 kind_after="balance", design_before=self.balance, design_after=balance)
            self.balance, self.sample_time, self.kind, self.design = balance, T, "balance", balance.as_dict()
            return self._journal(entry, source)

    def _journal(self, entry: JournalEntry, source: str) -> JournalEntry:
        """Append (the caller holds the lock); an undo consumes the change it reverts."""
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
