"""One run with the loop on a thread of the service's own process: offline runs in simulated time, tests that
reach into the plant, and `--loop thread`.  The same interface as ProcessRun (service/loop/process.py)."""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sim.control.drive import DriveLimits
from sim.kinds.control_law import ControlLaw

from ..hardware import Hardware
from .clock import Clock
from .control_step import ControlStep, LoopEnd, StepConfig, Tick
from .scheduler import Scheduler, TickTiming, Timing


class ThreadRun:
    def __init__(self, hw: Hardware, law: ControlLaw, config: StepConfig, clock: Clock, phi0: float,
                 phi_dot0: float, on_sample: Callable[[Tick, TickTiming], None],
                 on_event: Callable[[dict[str, Any]], None], on_end: Callable[[LoopEnd], None]) -> None:
        self.hw, self.phi0, self.phi_dot0 = hw, phi0, phi_dot0
        self.step = ControlStep(hw, law, config, on_event=on_event, phi0=phi0)
        self.scheduler = Scheduler(self.step, clock, config.sample_time, on_sample=on_sample, on_end=on_end)

    def prepare(self) -> dict[str, Any]:
        calibration: dict[str, Any] = self.hw.start(self.phi0, self.phi_dot0, self.step.config.lying) or {}
        return calibration

    def go(self) -> None:
        self.scheduler.start()

    def stop(self, reason: str, message: str) -> None:
        self.step.stop(reason, message)

    def request_law(self, law: ControlLaw, event: dict[str, Any]) -> None:
        self.step.request_law(law, event)

    def motors_off(self) -> None:
        self.hw.motors_off()

    def drive(self, speed: float, turn: float) -> bool:
        return self.step.drive(speed, turn)

    def set_drive_limits(self, limits: DriveLimits) -> None:
        self.step.set_drive_limits(limits)

    def push(self, phi_dot_change: float) -> int:
        self.hw.disturb(phi_dot_change)
        return self.scheduler.k

    def findings(self) -> dict[str, Any] | None:
        return self.step.controller.findings()

    @property
    def k(self) -> int:
        return self.scheduler.k

    @property
    def last_tick(self) -> Tick | None:
        return self.scheduler.last_tick

    @property
    def timing(self) -> Timing:
        return self.scheduler.timing

    @property
    def priority(self) -> str:
        return self.scheduler.priority
