"""The one plant the service owns: its configuration, its hardware (built for the live period), and the
faults injected into it (the emulated brick: applied at once during a run, else at the next start)."""
from __future__ import annotations

from typing import Any

from ..errors import Conflict
from ..hardware import FaultSpec, Hardware, PlantConfig, make_hardware


class PlantOwner:
    def __init__(self, config: PlantConfig, faults: FaultSpec) -> None:
        self.config = config
        self.faults = faults
        self.hardware: Hardware | None = None

    def info(self) -> dict[str, Any]:
        return self.config.as_dict()

    def replace(self, config: PlantConfig) -> bool:
        """Switch to another plant (the caller checked that no run is active); False if it is the same."""
        config.validate()
        if config.as_dict() == self.config.as_dict() and config.extra == self.config.extra:
            return False
        self.close()
        self.config = config
        return True

    def hardware_for(self, sample_time: float) -> Hardware:
        """The plant's hardware at this period (rebuilt when the period or the plant changed), its faults
        applied from this start on (times and counts start now)."""
        hw = self.hardware
        if hw is None or hw.sample_time != sample_time or hw.config != self.config:
            self.close()
            self.hardware = hw = make_hardware(self.config, sample_time)
        if self.config.kind == "emulated":
            hw.apply_faults(self.faults)
        return hw

    def get_faults(self) -> dict[str, Any]:
        return {"plant": self.config.kind, **self.faults.model_dump()}

    def set_faults(self, spec: FaultSpec, running: bool) -> None:
        if self.config.kind != "emulated":
            raise Conflict(f"faults are injected into the emulated brick; the plant is {self.config.kind} "
                           "(PUT /api/plant {\"kind\": \"emulated\"} first)")
        self.faults = spec
        if self.hardware is not None and (running or not spec.active()):
            self.hardware.apply_faults(spec)

    def motors_off(self) -> None:
        if self.hardware is not None:
            self.hardware.motors_off()

    def close(self) -> None:
        if self.hardware is not None:
            self.hardware.close()
            self.hardware = None
