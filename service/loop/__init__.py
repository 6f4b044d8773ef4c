"""The real-time loop: one tick (read -> law -> write, end conditions), the scheduler that keeps its
deadlines, and the clocks (wall or simulated)."""
from .clock import Clock, SimulatedClock, WallClock
from .control_step import ControlStep, LoopEnd, StepConfig, Tick
from .scheduler import Scheduler, TickTiming, Timing

__all__ = ["Clock", "ControlStep", "LoopEnd", "Scheduler", "SimulatedClock", "StepConfig", "Tick", "TickTiming",
           "Timing", "WallClock"]
