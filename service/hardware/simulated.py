"""A sim/ plant (reduced, full or nxt fidelity) behind the hardware interface.

Each read advances the plant exactly one sample period, so a run is deterministic, matches the
offline simulation, and can run in simulated time.
"""
from __future__ import annotations

import math
import threading
from typing import Any

from sim.physics.plants import NxtPlant, Reading

from .config import PlantConfig
from .faults import FaultSpec
from .interface import HardwareError, Measurement


class SimulatedHardware:
    kind = "sim"

    def __init__(self, config: PlantConfig, sample_time: float) -> None:
        self.config = config
        self.sample_time = sample_time
        self.plant = config.loop_context().plant(sample_time)
        self._started = False
        self.lock = threading.Lock()
        self._halted = True               # as NxtHardware: no write after motors_off until the next start

    def start(self, phi0: float, phi_dot0: float, lying: bool = False) -> dict[str, Any]:
        if lying:
            raise HardwareError("not_supported", "a wheels-free motor test needs an NXT (the emulated brick or a "
                                                 "real one): the simulated plants have no robot to lay down")
        with self.lock:
            self.plant.reset(phi0, phi_dot0)
            self._started = False
            self._halted = False
            if not isinstance(self.plant, NxtPlant):                 # only the `nxt` fidelity has a gyro
                return {}
            offset, noise = self.plant.calibration
        return {"gyro_offset": offset, "gyro_noise": noise}

    def read(self) -> Measurement:
        with self.lock:
            if self._started:
                # in inner steps, as sim.studies.simulate's sampled loop does: the very same plant calls, so a run
                # equals its offline prediction
                inner = self.plant.inner_step
                for _ in range(max(1, int(round(self.sample_time / inner)))):
                    self.plant.advance(inner)
            self._started = True
            r = self.plant.read()
            offset = self.plant.host.offset if isinstance(self.plant, NxtPlant) else None
            true = [float(v) for v in self.plant.x]
            if isinstance(self.plant, NxtPlant):
                true += list(self.plant.robot.true_pose())
            return Measurement(r.phi, r.phi_dot, r.theta, 0.0 if math.isnan(r.theta_dot) else r.theta_dot,
                               true, r.gyro_raw, r.tacho_deg, gyro_offset=offset,
                               battery_mv=r.battery_mv, tachos=r.tachos, heading=r.heading, x=r.x, y=r.y)

    def write(self, u: float, volts: bool = False, steer: float = 0.0) -> None:
        with self.lock:
            if self._halted:
                return
            if isinstance(self.plant, NxtPlant):       # only the `nxt` fidelity has two motors to steer with
                self.plant.write(u, in_volts=volts, steer=steer)
            elif volts:
                raise HardwareError("not_supported", "volts need a plant with motors (fidelity nxt)")
            else:
                self.plant.write(u)

    @property
    def last_volts(self) -> float | None:
        return self.plant.last_volts if isinstance(self.plant, NxtPlant) else None

    def wheel_acceleration(self, volts: float, m: Measurement) -> float:
        if not isinstance(self.plant, NxtPlant):
            raise HardwareError("not_supported", "no motors in this plant")
        return self.plant.wheel_acceleration(volts, Reading(m.phi, m.phi_dot, m.theta, m.theta_dot))

    def disturb(self, phi_dot_change: float) -> None:
        with self.lock:
            self.plant.push(phi_dot_change)

    def apply_faults(self, spec: FaultSpec) -> None:
        raise HardwareError("not_supported", "faults are injected into the emulated brick")

    def motors_off(self) -> None:
        with self.lock:
            self._halted = True
            try:
                # motors off is 0 V where there are motors (0 in v mode would still drive them)
                if isinstance(self.plant, NxtPlant):
                    self.plant.write(0.0, in_volts=True)
                else:
                    self.plant.write(0.0)
            except Exception:  # noqa: BLE001 - the safety path must not raise
                pass

    def close(self) -> None:
        self.motors_off()
