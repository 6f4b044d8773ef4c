"""The hardware interface the control loop reads and writes (ros2_control's split), and what a read returns."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from .config import PlantConfig
    from .faults import FaultSpec


class HardwareError(Exception):
    """The plant failed in a way that ends the run (link lost, refused calibration)."""

    def __init__(self, reason: str, message: str) -> None:
        self.reason = reason
        super().__init__(message)


@dataclass
class Measurement:
    """What the controller sees at a sample: angles rad, rates rad/s."""

    phi: float
    phi_dot: float
    theta: float
    theta_dot: float
    true_state: list[float] | None = None     # simulated plants only: [phi, phi_dot, theta, theta_dot] (the
                                              # emulated brick adds its true pose: x, y, yaw)
    gyro_raw: int | None = None
    tacho_deg: float | None = None            # the wheels' mean tacho, deg (halves where they differ)
    round_trip: float | None = None           # s for the sensor telegrams, NXT plants
    gyro_offset: float | None = None          # counts: the tracked gyro offset, NXT plants
    battery_mv: float = math.nan              # NXT plants: the battery's last reading, mV
    tachos: tuple[int, int] | None = None     # NXT plants: (right, left) whole degrees, each as its wheel rolls
    heading: float = math.nan                 # rad from the tachos (sim/physics/odometry.py), > 0 turned left
    x: float = math.nan                       # m: the tachos' odometry in the plane the run started in
    y: float = math.nan


class Hardware(Protocol):
    """A plant the loop can drive: simulated, an emulated NXT, or a real one."""

    kind: str                 # sim | emulated | nxt
    config: PlantConfig       # what it was built for (input_mode: how write()'s u reaches the motors)
    sample_time: float

    def start(self, phi0: float, phi_dot0: float, lying: bool = False) -> dict[str, Any]:
        """Prepare a run (reset, calibrate); returns the calibration, raises HardwareError."""

    def read(self) -> Measurement: ...

    def write(self, u: float, volts: bool = False, steer: float = 0.0) -> None:
        """u as the plant's input mode reads it (v or volts), or as motor volts when ``volts``; ``steer`` V more
        on the right wheel's motor and less on the left's (the yaw loop's; 0 where it has no effect)."""

    @property
    def last_volts(self) -> float | None:
        """The motor voltage last commanded (None where there are no motors)."""

    def wheel_acceleration(self, volts: float, m: Measurement) -> float:
        """theta_ddot that ``volts`` gives at measured state m (NXT plants; for a bumpless switch)."""

    def motors_off(self) -> None:
        """Stop the motors now; never raises (every exit path calls it)."""

    def close(self) -> None: ...

    def disturb(self, phi_dot_change: float) -> None:
        """A push: the body rate jumps; HardwareError("not_supported") on a real robot."""

    def apply_faults(self, spec: FaultSpec) -> None:
        """Inject link faults; HardwareError("not_supported") except on the emulated brick."""
