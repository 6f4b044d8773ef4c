"""Clocks for the control loop: the wall clock for the robot, simulated time for tests and offline runs.

The scheduler asks a clock what time it is and to wait for a deadline; nothing
else in the loop knows which clock it has.  With ``SimulatedClock`` waiting is
free and nothing takes time, so a 30 s run of a simulated plant finishes as
fast as the plant can be integrated, sample for sample the same as a live run.
"""
from __future__ import annotations

import time
from typing import Protocol

SPIN_BEFORE = 0.0015      # s: sleep until this long before a deadline, then spin


class Clock(Protocol):
    realtime: bool

    def now(self) -> float:
        """Monotonic seconds."""

    def sleep_until(self, deadline: float) -> None:
        """Return at ``deadline`` (``now()`` units), or at once if it has passed."""

    def unix_ns(self) -> int:
        """Wall-clock time now, ns since the epoch (MCAP log times)."""


class WallClock:
    """perf_counter; sleeps to ~1.5 ms before a deadline, then spins (sleep alone wakes up to ~1 ms late)."""

    realtime = True

    def now(self) -> float:
        return time.perf_counter()

    def sleep_until(self, deadline: float) -> None:
        remaining = deadline - time.perf_counter()
        if remaining > SPIN_BEFORE:
            time.sleep(remaining - SPIN_BEFORE)
        while time.perf_counter() < deadline:
            pass

    def unix_ns(self) -> int:
        return time.time_ns()


class SimulatedClock:
    """Time that moves only when the loop waits: every tick starts exactly on its deadline."""

    realtime = False

    def __init__(self, start: float = 0.0, unix_ns_at_start: int | None = None) -> None:
        self._t = start
        self._unix0 = time.time_ns() if unix_ns_at_start is None else unix_ns_at_start
        self._start = start

    def now(self) -> float:
        return self._t

    def sleep_until(self, deadline: float) -> None:
        self._t = max(self._t, deadline)

    def unix_ns(self) -> int:
        return self._unix0 + int(round((self._t - self._start) * 1e9))
