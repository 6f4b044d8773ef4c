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

from sim.balance import BalanceDesign
from sim.controllers import BalanceController, DiscretePID
from sim.gains import DiscreteGains

from .hardware import Hardware, Measurement

SATURATION_LIMIT_S = 1.0

# what a run is controlled by: the paper's PID gains, or a balancing design (its output is volts)
Law = DiscreteGains | BalanceDesign


def law_kind(law: Law) -> str:
    return "balance" if isinstance(law, BalanceDesign) else "pid"


def law_gains(law: Law) -> dict[str, float]:
    return law.gains.as_dict() if isinstance(law, BalanceDesign) else law.as_dict()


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
    volts: float | None = None      # the motor voltage commanded (NXT plants)


class ControlStep:
    """The live law between a hardware interface's read and write: the PID (68) on -phi, or the
    balancing controller on phi, phi_dot and theta."""

    def __init__(self, hardware: Hardware, law: Law, config: StepConfig,
                 on_event: Callable[[dict[str, Any]], None], phi0: float = 0.0) -> None:
        self.hw = hardware
        self.config = config
        self.controller: DiscretePID | BalanceController
        if isinstance(law, BalanceDesign):
            self.controller = BalanceController(law, config.u_limit)
            self.controller.reset(phi0)
        else:
            self.controller = DiscretePID(law, config.u_limit)
        self.on_event = on_event
        self._switch_to: Law | None = None       # a change of kind, taken over at the next reading
        self._pending: collections.deque[tuple[Law, dict[str, Any]]] = collections.deque()
        self._lock = threading.Lock()
        self._stop: tuple[str, str] | None = None
        self._saturated_since: float | None = None

    # -- requests from other threads ---------------------------------------------
    def request_gains(self, law: Law, event: dict[str, Any]) -> None:
        """Queued; each change takes effect at its own sample boundary, in order; a change of kind
        takes over bumplessly (``_switch``)."""
        with self._lock:
            self._pending.append((law, event))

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
        if self._switch_to is not None:
            self._switch(self._switch_to, reading)
            self._switch_to = None
        c = self.controller                              # update
        u = c.step(reading.phi, reading.phi_dot, reading.theta) if isinstance(c, BalanceController) \
            else c.step(-reading.phi)                    # (the PID's error is 0 - phi)
        self.hw.write(u, volts=isinstance(c, BalanceController))   # write: the balancer's u is volts
        return Tick(k, t, reading, u, self.controller.saturated, now() - started, self.hw.last_volts)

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
            law, event = pending
            c = self.controller
            if isinstance(c, BalanceController) and isinstance(law, BalanceDesign):
                c.set_design(law)
            elif isinstance(c, DiscretePID) and isinstance(law, DiscreteGains):
                c.set_gains(law)
            else:
                self._switch_to = law
            self.on_event({**event, "k": k, "t": t})

    def _switch(self, law: Law, m: Measurement) -> None:
        """A change of kind mid-run, without a bump in the motor voltage: the new controller takes over at
        this reading from the voltage the motors have now, so its first output continues from it."""
        volts = self.hw.last_volts
        if volts is None:                         # no motors to carry over: start the new law fresh
            self.controller = BalanceController(law, self.config.u_limit) if isinstance(law, BalanceDesign) \
                else DiscretePID(law, self.config.u_limit)
            return
        if isinstance(law, BalanceDesign):
            balance = BalanceController(law, self.config.u_limit)
            balance.take_over(m.phi, m.phi_dot, m.theta, m.theta_dot, volts)
            self.controller = balance
        else:
            pid = DiscretePID(law, self.config.u_limit)
            # the PID's u is what the plant's input mode reads: v (a wheel acceleration) or volts; the
            # wheel acceleration the voltage gives is taken at the balancer's estimate of the state (the
            # tacho's differenced theta_dot is +-1.7 rad/s of quantization at 10 ms)
            state = m
            c = self.controller
            if isinstance(c, BalanceController):
                x = c.estimate
                state = Measurement(float(x[0]), float(x[1]), float(x[2]), float(x[3]))
            u = volts if self.hw.config.mode == "volts" else self.hw.wheel_acceleration(volts, state)
            pid.take_over(-m.phi, u)
            self.controller = pid
