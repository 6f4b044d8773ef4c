"""One tick of the control loop, free of threads and clocks: read -> update -> write, then the end conditions.

ros2_control's split: the hardware interface is read, the controller updates,
the hardware is written.  The scheduler (service/scheduler.py) decides *when*
a tick runs; this module decides *what* it does, so tests can drive it tick by
tick and offline runs can drive it in simulated time.
"""
from __future__ import annotations

import collections
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sim.controllers import DiscretePID
from sim.gains import DiscreteGains

from .hardware import Hardware, Measurement

SATURATION_LIMIT_S = 1.0


@dataclass
class StepConfig:
    sample_time: float
    duration: float | None          # s, None = until stopped
    u_limit: float | None
    fall_limit: float               # rad
    saturation_limit_s: float = SATURATION_LIMIT_S


@dataclass
class LoopEnd:
    # stopped | emergency_stop | shutdown | duration | fell | saturated | link_lost | deadline_misses | error
    reason: str
    message: str
    k: int
    t: float


@dataclass
class Tick:
    """What one tick saw and did."""

    k: int
    t: float
    measurement: Measurement
    u: float
    saturated: bool
    compute: float                  # s from the start of read to the end of write


class ControlStep:
    """The discrete law (68) between a hardware interface's read and write."""

    def __init__(self, hardware: Hardware, gains: DiscreteGains, config: StepConfig,
                 on_event: Callable[[dict[str, Any]], None]) -> None:
        self.hw = hardware
        self.config = config
        self.controller = DiscretePID(gains, config.u_limit)
        self.on_event = on_event
        self._pending: collections.deque[tuple[DiscreteGains, dict[str, Any]]] = collections.deque()
        self._lock = threading.Lock()
        self._stop: tuple[str, str] | None = None
        self._saturated_since: float | None = None

    # -- requests from other threads ---------------------------------------------
    def request_gains(self, gains: DiscreteGains, event: dict[str, Any]) -> None:
        """Queued; each change takes effect at its own sample boundary, in order."""
        with self._lock:
            self._pending.append((gains, event))

    def stop(self, reason: str, message: str) -> None:
        self._stop = (reason, message)

    # -- the tick -------------------------------------------------------------------
    def before(self, k: int, t: float) -> LoopEnd | None:
        """Checked at the deadline, before touching the plant: a stop, or the duration reached."""
        if self._stop is not None:
            return LoopEnd(*self._stop, k, t)
        if self.config.duration is not None and t >= self.config.duration - 1e-9:
            return LoopEnd("duration", f"ran for the requested {self.config.duration} s", k, t)
        return None

    def tick(self, k: int, t: float, now: Callable[[], float]) -> Tick:
        self._apply_pending(k, t)
        started = now()
        reading = self.hw.read()                         # read
        u = self.controller.step(-reading.phi)           # update: e = 0 - phi
        self.hw.write(u)                                 # write
        return Tick(k, t, reading, u, self.controller.saturated, now() - started)

    def after(self, tick: Tick) -> LoopEnd | None:
        """End conditions, judged on what the controller saw."""
        phi, t, k = tick.measurement.phi, tick.t, tick.k
        if not math.isfinite(phi) or abs(phi) > self.config.fall_limit:
            return LoopEnd("fell", f"|phi| = {math.degrees(abs(phi)):.1f} deg exceeded the limit of "
                                   f"{math.degrees(self.config.fall_limit):.1f} deg", k, t)
        if tick.saturated:
            self._saturated_since = t if self._saturated_since is None else self._saturated_since
            if t - self._saturated_since >= self.config.saturation_limit_s:
                return LoopEnd("saturated", f"output saturated for over {self.config.saturation_limit_s} s", k, t)
        else:
            self._saturated_since = None
        return None

    def _apply_pending(self, k: int, t: float) -> None:
        with self._lock:
            pending = self._pending.popleft() if self._pending else None
        if pending is not None:
            gains, event = pending
            self.controller.set_gains(gains)
            self.on_event({**event, "k": k, "t": t})
