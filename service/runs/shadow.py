"""The shadow model beside a live run, on its own thread (off the loop's critical path).

The loop thread only appends what each tick measured (a deque append); this thread steps the design
model (sim/studies/model_check/shadow.py, through the law's ``shadow``) to the same sample, applies the run's gain
changes and pushes at the samples they took effect, and publishes a /pendulum/shadow record per
sample: the model's phi and u, the error to the measured phi, and its RMS over the last 2 s.  A
change of controller kind restarts the shadow from the state measured at that sample (the other
kind was designed on another model).
"""
from __future__ import annotations

import collections
import math
import threading
from collections.abc import Callable
from typing import Any

from sim.kinds.control_law import ControlLaw, LoopContext, Shadow

from ..records import ShadowRecord, to_json

GAP_WINDOW_S = 2.0
POLL_S = 0.02
FELL = math.pi / 2          # rad: past this the linear model means nothing; the shadow stops there


class ShadowRunner:
    def __init__(self, law: ControlLaw, ctx: LoopContext, u_limit: float | None,
                 initial: tuple[float, float, float, float], emit: Callable[[float, str], None]) -> None:
        self.ctx, self.u_limit, self.emit = ctx, u_limit, emit
        self.law = law
        self.model: Shadow = law.shadow(ctx, u_limit, initial)
        self._ticks: collections.deque[tuple[int, float, tuple[float, float, float, float]]] = collections.deque()
        self._changes: collections.deque[tuple[int, str, Any]] = collections.deque()     # (k, what, value)
        self._window: collections.deque[tuple[float, float]] = collections.deque()       # (t, error^2)
        self._sum_sq = 0.0
        self._next_k = 0
        self.last: ShadowRecord | None = None
        self.stopped: str | None = None             # why the shadow stopped early (the model fell, an error)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="shadow", daemon=True)

    # -- any thread: hand off ------------------------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def tick(self, k: int, t: float, state: tuple[float, float, float, float]) -> None:
        self._ticks.append((k, t, state))

    def change(self, k: int, law: ControlLaw) -> None:
        self._changes.append((k, "law", law))

    def push(self, k: int, phi_dot_change: float) -> None:
        self._changes.append((k, "push", phi_dot_change))

    def close(self, timeout: float = 2.0) -> None:
        """Catch up with every tick handed over, then end."""
        self._stop.set()
        self._thread.join(timeout)

    # -- the shadow's thread ----------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            stopping = self._stop.is_set()
            while self._ticks:
                tick = self._ticks.popleft()
                if self.stopped is not None:
                    continue
                try:
                    self._step(*tick)
                except Exception as exc:  # noqa: BLE001 - the shadow is an aid: it never touches the run
                    self.stopped = f"{type(exc).__name__}: {exc}"
            if stopping:
                return
            self._stop.wait(POLL_S)

    def _step(self, k: int, t: float, measured: tuple[float, float, float, float]) -> None:
        while self._next_k <= k:                    # a missed deadline skips samples: the model does not
            self._apply_changes(self._next_k, measured)
            phi, u = self.model.step()
            at = self._next_k
            self._next_k += 1
        if not math.isfinite(phi) or abs(phi) > FELL:
            self.stopped = f"the design model fell at sample {at} (|phi| > 90 deg)"
            return
        error = measured[0] - phi
        self._window.append((t, error * error))
        self._sum_sq += error * error
        while self._window and self._window[0][0] < t - GAP_WINDOW_S + 1e-9:
            self._sum_sq -= self._window.popleft()[1]
        gap = math.sqrt(max(self._sum_sq, 0.0) / len(self._window))
        self.last = ShadowRecord(k=at, t=round(t, 6), phi=phi, u=u, phi_error=error, gap_rms=gap)
        self.emit(t, to_json(self.last))

    def _apply_changes(self, k: int, measured: tuple[float, float, float, float]) -> None:
        while self._changes and self._changes[0][0] <= k:
            _k, what, value = self._changes.popleft()
            if what == "push":
                self.model.push(value)
            elif value.kind == self.law.kind:
                self.model.set_law(value)           # same kind: same model
                self.law = value
            else:                                   # another kind, another design model: restart it here
                self.model, self.law = value.shadow(self.ctx, self.u_limit, measured), value
