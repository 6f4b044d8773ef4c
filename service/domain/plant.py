"""The one plant the service owns: its configuration, its hardware (built for the live period), and the
faults injected into it (the emulated brick: applied at once during a run, else at the next start)."""
from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from ..errors import Conflict
from ..hardware import FaultSpec, Hardware, NxtHardware, PlantConfig, make_hardware
from ..hardware.brick_process import BrickHost
from ..loop.process import LoopProcess
from ..runs.session import LoopPlace


class PlantOwner:
    """``brick_process``: the emulated brick runs in a process of its own (when the loop does, so that a loop
    that dies leaves a brick the service can still reach), else in this one."""

    def __init__(self, config: PlantConfig, faults: FaultSpec, brick_process: bool = False) -> None:
        self.config = config
        self.faults = faults
        self.hardware: Hardware | None = None
        self.brick_process = brick_process
        self.brick_host: BrickHost | None = None
        self._host_lock = threading.Lock()    # the link's watch and a run's start may both start the brick first

    def loop_place(self, process: LoopProcess | None) -> LoopPlace | None:
        """Where a realtime run loops: the loop's own process (None: a thread here), told where the brick is."""
        return None if process is None else LoopPlace(process, self.brick_address(), self.motors_off_through_link)

    def brick_info(self) -> dict[str, Any]:
        return {"emulated_brick": self.brick_host.info()} if self.brick_host is not None else {}

    def brick_address(self) -> tuple[str, bytes] | None:
        """The emulated brick's process (started on first need), for the loop's process to connect to."""
        if self.config.kind != "emulated" or not self.brick_process:
            return None
        host = self._brick_host()
        return host.address, host.authkey

    def _brick_host(self) -> BrickHost:
        with self._host_lock:
            if self.brick_host is None:
                self.brick_host = BrickHost(self.config.brick_robot())
            return self.brick_host

    def motors_off_through_link(self) -> None:
        """The loop's process died with the motors as it left them: a real or emulated brick keeps driving
        them, so the service turns them off itself, over its own connection to the brick."""
        hw = self.hardware
        if isinstance(hw, NxtHardware):
            hw.take_over_motors_off()

    def info(self) -> dict[str, Any]:
        return self.config.as_dict()

    def replace(self, config: PlantConfig) -> bool:
        """Switch to another plant (the caller checked that no run is active); False if it is the same."""
        config.validate()
        if (config.as_dict(), config.extra, config.profile, config.rehearsal) == (
                self.config.as_dict(), self.config.extra, self.config.profile, self.config.rehearsal):
            return False
        self.close()
        self.config = config
        return True

    def hardware_for(self, sample_time: float, start: bool = True) -> Hardware:
        """The plant's hardware at this period (rebuilt when the period or the plant changed); for a ``start`` (a
        run, a bring-up step), its faults applied from now on (times and counts start now).  The link's watch
        asks with ``start`` False: a look between runs must not replay the faults (an empty set plugs the
        emulated brick back in)."""
        hw = self.hardware
        if hw is None or hw.sample_time != sample_time or hw.config != self.config:
            self._close_hardware()
            brick = self._brick_host().connect() if self.config.kind == "emulated" and self.brick_process else None
            self.hardware = hw = make_hardware(self.config, sample_time, brick=brick)
        if start and self.config.kind == "emulated":
            hw.apply_faults(self.faults)
        return hw

    def get_faults(self) -> dict[str, Any]:
        return {"plant": self.config.kind, **self.faults.model_dump()}

    def set_faults(self, spec: FaultSpec, running: bool, publish_event: Callable[[dict[str, Any]], None]
                   ) -> dict[str, Any]:
        """Faults into the emulated brick (a running one at once; an idle one's next start takes them), told to
        the run's clients as an event."""
        if self.config.kind != "emulated":
            raise Conflict(f"faults are injected into the emulated brick; the plant is {self.config.kind} "
                           "(PUT /api/plant {\"kind\": \"emulated\"} first)")
        self.faults = spec
        if self.hardware is not None and (running or not spec.active()):
            self.hardware.apply_faults(spec)
        publish_event({"type": "faults", "message": f"faults injected: {spec.model_dump(exclude_defaults=True)}"})
        return self.get_faults()

    def motors_off(self) -> None:
        if self.hardware is not None:
            self.hardware.motors_off()

    def close_hardware(self) -> None:
        """The service's own link to the brick closed (a run's loop, or the next call, opens one again)."""
        self._close_hardware()

    def _close_hardware(self) -> None:
        if self.hardware is not None:
            self.hardware.close()
            self.hardware = None

    def close(self) -> None:
        """Another plant chosen: the link closed and an emulated brick put away."""
        self._close_hardware()
        with self._host_lock:
            if self.brick_host is not None:
                self.brick_host.close()
                self.brick_host = None

    def leave(self) -> None:
        """The service shuts down: the link closed (motors off); an emulated brick stays on as a real one does, a
        few seconds, so that what its motors do after can be asked."""
        self._close_hardware()
        with self._host_lock:
            if self.brick_host is not None:
                self.brick_host.leave()
                self.brick_host = None
