"""The model-trust fit beside a live run, on its own thread (sim/studies/model_check/trust.py).

The loop thread only appends each sample's state record (a deque append); this thread turns them into the
fit's samples, fits a window every STRIDE samples (the compiled fit runs without the GIL) and publishes a
/pendulum/model_trust record for each: the window's figure, the live figure (the 10th percentile over the last
10 s) and the floor it is measured against.  A thread that falls behind drops what it cannot fit (the figure is
an aid: it never holds the run back).
"""
from __future__ import annotations

import collections
import threading
from collections.abc import Callable
from typing import Any

from sim.physics.params import PhysicalParams
from sim.studies.model_check.trust import ModelTrust, TrustSample

from ..records import ModelTrustRecord, StateRecord

POLL_S = 0.05
MAX_BACKLOG = 1000                  # samples (10 s): more waiting and the oldest are dropped (a CPU-starved thread)


class TrustRunner:
    def __init__(self, params: PhysicalParams, gyro_scale: float, sample_time: float, floor_counts: float,
                 emit: Callable[[ModelTrustRecord], None], command_is_volts: bool) -> None:
        self.trust = ModelTrust(params, gyro_scale, sample_time, floor_counts)      # (an NXT's link: "nxt")
        self.sample_time, self.emit = sample_time, emit
        self.command_is_volts = command_is_volts
        self._records: collections.deque[tuple[StateRecord, float]] = collections.deque()
        self.dropped = 0
        self.last: ModelTrustRecord | None = None
        self.stopped: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="model-trust", daemon=True)

    # -- any thread: hand off ------------------------------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def sample(self, record: StateRecord, lateness: float) -> None:
        self._records.append((record, lateness))

    def push(self, k: int) -> None:
        """An outside push at sample k: no window that holds it is fitted."""
        self.trust.mark_push(k)

    def close(self, timeout: float = 2.0) -> dict[str, Any]:
        """Fit what was handed over (for at most ``timeout``), then end; the run's figure."""
        self._stop.set()
        self._thread.join(timeout)
        summary = self.trust.summary()
        summary.update(dropped_samples=self.dropped, stopped=self.stopped)
        return summary

    # -- the fit's thread ----------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            stopping = self._stop.is_set()
            while len(self._records) > MAX_BACKLOG:
                self._records.popleft()
                self.dropped += 1
            while self._records:
                record, lateness = self._records.popleft()
                if self.stopped is not None:
                    continue
                try:
                    self._take(record, lateness)
                except Exception as exc:  # noqa: BLE001 - the figure is an aid: it never touches the run
                    self.stopped = f"{type(exc).__name__}: {exc}"
            if stopping:
                return
            self._stop.wait(POLL_S)

    def _take(self, r: StateRecord, lateness: float) -> None:
        if r.gyro_raw is None or r.tacho_right is None or r.tacho_left is None or r.volts is None or \
                r.battery_mv is None:
            raise ValueError("the run's samples carry no gyro counts, tachos, volts or battery (not an NXT plant)")
        # (the law's output is each wheel's command only where it is volts)
        found = self.trust.add(TrustSample.of(r.k, r.gyro_raw, (r.tacho_right, r.tacho_left), r.volts, r.battery_mv,
                                              r.u if self.command_is_volts else None, r.steer,
                                              r.k * self.sample_time + lateness, r.read_to_write))
        if found is None:
            return
        figure = self.trust.figure()
        floor = self.trust.floor_counts
        self.last = ModelTrustRecord(k=found.k, t=round(found.k * self.sample_time, 6),
                                     window_counts=found.rms_counts, figure_counts=figure, floor_counts=floor,
                                     ratio=None if figure is None else figure / floor)
        self.emit(self.last)
