"""When the control step runs: a fixed period with absolute deadlines, on its own thread.

A realtime run's scheduler runs in the loop's own process (service/loop/worker.py), where nothing else
takes the interpreter: the service's web server, WebSocket hub, Foxglove server, shadow, recorder and
model computations are in another process (issue 18: on a thread of the service they moved deadlines by
up to 70 ms under load; in its own process at T0 = 2 ms under the same load 0-26 deadlines a minute are
still missed).  There it asks for SCHED_FIFO where allowed and, for the run only, that CPUs wake at once
(a PM QoS request: on these virtual machines a halted CPU came back up to 15 ms late; the host can still
take a CPU away, up to 26 ms seen, which no process can prevent: benchmarks/bench_idle_wakeup.py), and the
wall clock sleeps until ~1.5 ms before each deadline, then spins.  Offline runs (simulated time), tests that
reach into the plant and `serve --loop thread` run it on a thread of the service's process (service/loop/thread_run.py).

With a ``SimulatedClock`` the same code runs in simulated time: no waiting,
no missed deadline, every tick exactly on its deadline.
Consumers get each tick through ``on_sample``, which must hand off and return.
"""
from __future__ import annotations

import gc
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..hardware import HardwareError
from ..hardware.realtime import CpuWakeLatency, raise_priority
from .clock import Clock
from .control_step import ControlStep, LoopEnd, Tick

# Missed deadlines in a row that end a run, as time, not ticks: ten ticks were 20 ms at T0 = 2 ms (one
# GIL stall ended a run) and a second at 0.1 s.  100 ms without control is what the robot survives.
MISSED_TIME_LIMIT = 0.1     # s
MAX_TIMING_KEPT = 1_000_000


@dataclass
class TickTiming:
    lateness: float           # s the tick started after its deadline
    period: float             # s since the previous tick started
    missed: int               # deadlines missed so far


@dataclass
class Timing:
    ticks: int = 0
    missed: int = 0
    lateness: list[float] = field(default_factory=list)
    compute: list[float] = field(default_factory=list)

    def add(self, lateness: float, compute: float, missed: int | None = None) -> None:
        """One tick: its lateness and read -> write, s (kept up to MAX_TIMING_KEPT); ``missed`` so far, where
        the caller counts them elsewhere (the loop's own process)."""
        self.ticks += 1
        if missed is not None:
            self.missed = missed
        if len(self.lateness) < MAX_TIMING_KEPT:
            self.lateness.append(lateness)
            self.compute.append(compute)

    def lateness_ms(self, q: float, recent: int | None = None) -> float:
        """The q-th percentile of the lateness, ms (over the last ``recent`` ticks if given)."""
        values = self.lateness[-recent:] if recent else self.lateness
        return float(np.percentile(np.asarray(values) * 1e3, q)) if values else 0.0

    def compute_ms(self, q: float) -> float:
        """The q-th percentile of read -> write, ms (on NXT plants: the link's read-to-write latency)."""
        return float(np.percentile(np.asarray(self.compute) * 1e3, q)) if self.compute else 0.0

    def compute_median(self) -> float:
        """s: the delay a balancing design can take as "measured" (the median read -> write)."""
        return sorted(self.compute)[len(self.compute) // 2]


class Scheduler:
    def __init__(self, step: ControlStep, clock: Clock, sample_time: float,
                 on_sample: Callable[[Tick, TickTiming], None], on_end: Callable[[LoopEnd], None],
                 missed_time_limit: float = MISSED_TIME_LIMIT) -> None:
        self.step = step
        self.clock = clock
        self.sample_time = sample_time
        self.on_sample, self.on_end = on_sample, on_end
        self.missed_time_limit = missed_time_limit
        self.thread = threading.Thread(target=self.run, name="control-loop", daemon=True)
        self.timing = Timing()
        self.k = 0
        self.last_tick: Tick | None = None
        self.end: LoopEnd | None = None
        self.priority = "normal"

    def start(self) -> None:
        # Objects alive now (the app, numpy, the plant) never need collecting: freezing them
        # keeps the collector's pauses short while the loop runs.  Collect first: garbage frozen
        # here (the previous run's cycles, still uncollected) would never be freed.  Only before a
        # wall-clock run: a collection holds the GIL (0.15-0.33 s of the service's heap), and a run on
        # a simulated clock (a replay, a preview) has no deadline to protect, while the service's other
        # threads (the heartbeat a loop process watches) do.
        if self.clock.realtime:
            gc.collect()
            gc.freeze()
        self.thread.start()

    def run(self) -> None:
        """The loop; ends on the step's end conditions, a stop, a hardware failure or a crash,
        and always with the motors off before anyone hears of the end."""
        wake: CpuWakeLatency | None = None
        if self.clock.realtime:
            try:
                wake = CpuWakeLatency.from_env()     # held for the run only: an idle service lets its CPUs sleep
            except ValueError:                       # (the service refused to start with a wrong setting)
                wake = CpuWakeLatency(None)
            self.priority = f"{raise_priority()}, {wake.describe()}"
        T = self.sample_time
        end: LoopEnd | None = None
        t_start = deadline = self.clock.now()
        previous_start: float | None = None
        missed_streak = 0
        late_since: float | None = None       # start of the first tick of a streak of overruns
        try:
            while True:
                self.clock.sleep_until(deadline)
                started = self.clock.now()
                t = self.k * T
                end = self.step.before(self.k, t)
                if end is not None:
                    break
                tick = self.step.tick(self.k, t, self.clock.now)
                timing = TickTiming(started - deadline, T if previous_start is None else started - previous_start,
                                    self.timing.missed)
                previous_start = started
                self.timing.add(timing.lateness, tick.compute)
                self.last_tick = tick
                self.on_sample(tick, timing)
                end = self.step.after(tick)
                if end is not None:
                    break
                # each deadline from its sample's index, not a running sum: 0.01 s added 600 times to this
                # machine's clock (~37,000 s) drifted 1.2e-9 s, past the duration's 1e-9 s tolerance, which
                # ended a 6 s run after 600 samples or 601 by chance
                self.k += 1
                deadline = t_start + self.k * T
                now = self.clock.now()
                if now > deadline:                                  # overran: skip the missed slots
                    skipped = int((now - deadline) // T) + 1
                    self.timing.missed += skipped
                    missed_streak += skipped
                    self.k += skipped
                    deadline = t_start + self.k * T
                    late_since = started if late_since is None else late_since
                    if now - late_since > self.missed_time_limit:
                        end = LoopEnd("deadline_misses", f"{missed_streak} deadlines missed in a row "
                                      f"({(now - late_since) * 1e3:.0f} ms late)", self.k, t)
                        break
                else:
                    missed_streak, late_since = 0, None
        except HardwareError as exc:
            end = LoopEnd(exc.reason, str(exc), self.k, self.clock.now() - t_start)
        except Exception as exc:  # noqa: BLE001 - any crash must still stop the motors and end the run
            end = LoopEnd("error", f"{type(exc).__name__}: {exc}", self.k, self.clock.now() - t_start)
        finally:
            self.step.hw.motors_off()
            if wake is not None:
                wake.release()
            self.end = end or LoopEnd("error", "loop ended unexpectedly", self.k, 0.0)
            try:
                self.on_end(self.end)
            finally:
                # frozen objects are never collected: without this every finished run (its samples, its
                # reference cycles) stayed in memory for good, ~350 MB per hour at 500 Hz
                gc.unfreeze()
