"""Hardware interfaces the control loop reads and writes (simulated, emulated NXT, real NXT), and the
emulated brick's faults."""
from __future__ import annotations

from typing import Any

from .config import PLANT_KINDS, PlantConfig
from .emulated import EmulatedNxtHardware
from .faults import FaultSpec
from .interface import Hardware, HardwareError, Measurement
from .nxt import NxtHardware
from .simulated import SimulatedHardware

__all__ = ["PLANT_KINDS", "EmulatedNxtHardware", "FaultSpec", "Hardware", "HardwareError", "Measurement",
           "NxtHardware", "PlantConfig", "SimulatedHardware", "make_hardware"]


def make_hardware(config: PlantConfig, sample_time: float, brick: Any = None) -> Hardware:
    """The plant's hardware; ``brick``: the emulated brick to drive (a RemoteBrick of its own process), else
    one in this process."""
    if config.kind == "sim":
        return SimulatedHardware(config, sample_time)
    if config.kind == "emulated":
        return EmulatedNxtHardware(config, sample_time, brick)
    if config.kind == "nxt":
        return NxtHardware(config, sample_time)
    raise ValueError(f"unknown plant kind {config.kind!r}")
