"""The control loop: read -> update -> write at a fixed period with absolute deadlines.

It runs in its own thread, not in the asyncio event loop and not in a
process.  A thread shares the plant objects (the emulated brick, the USB
handle) and the controller with the API without any serialization, and gain
changes are a pointer swap at a sample boundary.  The price is the GIL: the
event loop can delay the loop thread by up to the interpreter's switch
interval, so the service lowers it to 0.2 ms (``sys.setswitchinterval``), the
loop asks for SCHED_FIFO where allowed, and it sleeps until ~1.5 ms before
each deadline, then spins.  benchmarks/bench_loop.py measured, at 10 ms with
50 WebSocket clients and MCAP recording: p99 period jitter 0.3 ms, no missed
deadline (with SCHED_FIFO; at normal priority the 2-core machine missed 5 in
60 s).  A process would isolate the GIL completely but needs every gain
change, sample and plant call marshalled across; not worth it at these rates.

Consumers (WebSocket hub, MCAP recorder) get each sample through a bounded,
non-blocking hand-off; the loop never waits for them.
"""
from __future__ import annotations

import gc
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from sim.controllers import DiscretePID
from sim.gains import DiscreteGains

from .hardware import HardwareError, Measurement

SPIN_BEFORE = 0.0015      # s: sleep until this long before a deadline, then spin
MISSED_STREAK_LIMIT = 10
SATURATION_LIMIT_S = 1.0


@dataclass
class Sample:
    k: int
    t: float                  # s since the run started (the deadline, not the wake-up)
    phi: float
    phi_dot: float
    theta: float
    theta_dot: float
    u: float
    saturated: bool
    lateness: float           # s the tick started after its deadline
    period: float             # s since the previous tick started
    compute: float            # s from read to the end of write
    missed: int               # deadlines missed so far
    true_state: list[float] | None = None
    gyro_raw: int | None = None
    tacho_deg: int | None = None
    round_trip: float | None = None

    def as_dict(self) -> dict:
        d = {k: v for k, v in vars(self).items() if v is not None}
        return d


@dataclass
class LoopConfig:
    sample_time: float
    duration: float | None          # s, None = until stopped
    u_limit: float | None
    fall_limit: float               # rad
    saturation_limit_s: float = SATURATION_LIMIT_S
    missed_streak_limit: int = MISSED_STREAK_LIMIT


@dataclass
class LoopEnd:
    reason: str                     # stopped | emergency_stop | duration | fell | saturated | link_lost | deadline_misses | error
    message: str
    k: int
    t: float


@dataclass
class Timing:
    ticks: int = 0
    missed: int = 0
    lateness: list[float] = field(default_factory=list)
    compute: list[float] = field(default_factory=list)


class ControlLoop:
    """One run's loop.  ``on_sample`` and ``on_event`` must not block (they hand off)."""

    def __init__(self, hardware, gains: DiscreteGains, config: LoopConfig,
                 on_sample: Callable[[Sample], None], on_event: Callable[[dict], None],
                 on_end: Callable[[LoopEnd], None]) -> None:
        self.hw = hardware
        self.config = config
        self.controller = DiscretePID(gains, config.u_limit)
        self.on_sample, self.on_event, self.on_end = on_sample, on_event, on_end
        self._pending: tuple[DiscreteGains, dict] | None = None
        self._pending_lock = threading.Lock()
        self._stop: tuple[str, str] | None = None
        self.thread = threading.Thread(target=self._run, name="control-loop", daemon=True)
        self.timing = Timing()
        self.k = 0
        self.last_sample: Sample | None = None
        self.end: LoopEnd | None = None
        self.t_start_unix_ns = 0
        self.t_start = 0.0
        self.priority = "normal"

    # -- API side -------------------------------------------------------------
    def start(self) -> None:
        # Objects alive now (the app, numpy, the plant) never need collecting: freezing them
        # keeps the collector's pauses short while the loop runs.
        gc.freeze()
        self.thread.start()

    def request_gains(self, gains: DiscreteGains, event: dict) -> None:
        """Applied atomically at the next sample boundary; the event gets that sample's index."""
        with self._pending_lock:
            self._pending = (gains, event)

    def stop(self, reason: str = "stopped", message: str = "stopped by request") -> None:
        self._stop = (reason, message)

    def join(self, timeout: float | None = None) -> None:
        self.thread.join(timeout)

    @property
    def running(self) -> bool:
        return self.thread.is_alive()

    # -- the loop ----------------------------------------------------------------
    def _raise_priority(self) -> str:
        """Ask for a real-time (SCHED_FIFO) or at least a higher-priority slot for this thread.

        On a loaded 2-core machine the kernel otherwise deschedules the loop for whole time
        slices.  Needs root or CAP_SYS_NICE; without them the loop runs at normal priority.
        """
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))   # 0 = this thread on Linux
            return "SCHED_FIFO 10"
        except (AttributeError, PermissionError, OSError):
            pass
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), -10)
            return "nice -10"
        except (AttributeError, PermissionError, OSError):
            return "normal"

    def _run(self) -> None:
        self.priority = self._raise_priority()
        T = self.config.sample_time
        end: LoopEnd | None = None
        self.t_start_unix_ns = time.time_ns()
        self.t_start = time.perf_counter()
        deadline = self.t_start
        previous_start = None
        saturated_since: float | None = None
        missed_streak = 0
        try:
            while True:
                self._wait_until(deadline)
                started = time.perf_counter()
                lateness = started - deadline
                t = deadline - self.t_start
                if self._stop is not None:
                    end = LoopEnd(*self._stop, self.k, t)
                    break
                if self.config.duration is not None and t >= self.config.duration - 1e-9:
                    end = LoopEnd("duration", f"ran for the requested {self.config.duration} s", self.k, t)
                    break
                self._apply_pending_gains()
                reading: Measurement = self.hw.read()                      # read
                u = self.controller.step(-reading.phi)                     # update, e = 0 - phi
                self.hw.write(u)                                           # write
                done = time.perf_counter()
                period = started - previous_start if previous_start is not None else T
                previous_start = started
                sample = Sample(self.k, t, reading.phi, reading.phi_dot, reading.theta, reading.theta_dot, u,
                                self.controller.saturated, lateness, period, done - started,
                                self.timing.missed, reading.true_state, reading.gyro_raw, reading.tacho_deg,
                                reading.round_trip)
                self._account(sample)
                self.last_sample = sample
                self.on_sample(sample)
                # end conditions, judged on what the controller sees
                if not math.isfinite(reading.phi) or abs(reading.phi) > self.config.fall_limit:
                    end = LoopEnd("fell", f"|phi| = {math.degrees(abs(reading.phi)):.1f} deg exceeded the "
                                          f"limit of {math.degrees(self.config.fall_limit):.1f} deg", self.k, t)
                    break
                if self.controller.saturated:
                    saturated_since = t if saturated_since is None else saturated_since
                    if t - saturated_since >= self.config.saturation_limit_s:
                        end = LoopEnd("saturated", f"output saturated for over {self.config.saturation_limit_s} s",
                                      self.k, t)
                        break
                else:
                    saturated_since = None
                self.k += 1
                deadline += T
                now = time.perf_counter()
                if now > deadline:                                          # overran: skip missed slots
                    skipped = int((now - deadline) // T) + 1
                    self.timing.missed += skipped
                    missed_streak += skipped
                    deadline += skipped * T
                    self.k += skipped
                    if missed_streak >= self.config.missed_streak_limit:
                        end = LoopEnd("deadline_misses", f"{missed_streak} deadlines missed in a row", self.k, t)
                        break
                else:
                    missed_streak = 0
        except HardwareError as exc:
            end = LoopEnd(exc.reason, str(exc), self.k, time.perf_counter() - self.t_start)
        except Exception as exc:  # noqa: BLE001 - any crash must still stop the motors and end the run
            end = LoopEnd("error", f"{type(exc).__name__}: {exc}", self.k, time.perf_counter() - self.t_start)
        finally:
            self.hw.motors_off()
            self.end = end or LoopEnd("error", "loop ended unexpectedly", self.k, 0.0)
            self.on_end(self.end)

    def _apply_pending_gains(self) -> None:
        with self._pending_lock:
            pending, self._pending = self._pending, None
        if pending is not None:
            gains, event = pending
            self.controller.set_gains(gains)
            event = dict(event, k=self.k, t=(self.k * self.config.sample_time))
            self.on_event(event)

    def _account(self, s: Sample) -> None:
        tm = self.timing
        tm.ticks += 1
        if len(tm.lateness) < 1_000_000:
            tm.lateness.append(s.lateness)
            tm.compute.append(s.compute)

    @staticmethod
    def _wait_until(deadline: float) -> None:
        remaining = deadline - time.perf_counter()
        if remaining > SPIN_BEFORE:
            time.sleep(remaining - SPIN_BEFORE)
        while time.perf_counter() < deadline:
            pass
