"""Hardware interfaces the control loop reads and writes (ros2_control's split).

- ``SimulatedHardware``: a sim/ plant (reduced, full or nxt fidelity) that
  advances exactly one sample period per read, so a run is deterministic
  and matches the offline simulation.
- ``NxtHardware``: a brick over the real USB code path (nxt_link).  With an
  ``EmulatedBrick`` behind the emulated pyusb backend it runs on the `nxt`
  physics of sim/ (``NxtPhysics`` below), in wall-clock time; with the
  default backend it talks to a real NXT.

Every interface has ``motors_off()``, which never raises.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from nxt_link.brick import Brick, max_motor_voltage
from nxt_link.emulator import BrickConfig, EmulatedBrick, Faults
from nxt_link.errors import NxtError
from nxt_link.gyro import calibrate
from nxt_link.transport import UsbTransport
from nxt_link.usb_backend import EmulatedUsbBackend
from sim import dynamics
from sim.motor import voltage_for_wheel_acceleration
from sim.params import LinearReducedModel, PhysicalParams, linear_model_from_params, model_preset, table1
from sim.plants import make_plant
from sim.sensors import GyroEstimator, NxtStateEstimator


class HardwareError(Exception):
    """The plant failed in a way that ends the run (link lost, refused calibration)."""

    def __init__(self, reason: str, message: str) -> None:
        self.reason = reason
        super().__init__(message)


@dataclass
class Measurement:
    phi: float
    phi_dot: float
    theta: float
    theta_dot: float
    true_state: list[float] | None = None     # simulated plants only
    gyro_raw: int | None = None
    tacho_deg: int | None = None
    round_trip: float | None = None           # s, NXT plants


@dataclass
class PlantConfig:
    kind: str = "sim"                 # sim | emulated | nxt
    fidelity: str = "full"            # sim only: reduced | full | nxt
    model: str = "table1"             # table1 | published (published: reduced fidelity only)
    input_mode: str | None = None     # v | u | volts (default per plant)
    extra: dict = field(default_factory=dict)

    @property
    def mode(self) -> str:
        """v by default everywhere: on NXT plants v goes through the motor model, because the
        paper's volts-as-v falls at every sample time we tried (see the reproduction report)."""
        return self.input_mode or "v"

    def linear_model(self) -> LinearReducedModel:
        return model_preset(self.model) if self.model == "published" else linear_model_from_params(table1())

    def params(self) -> PhysicalParams | None:
        return None if self.model == "published" else table1()


class SimulatedHardware:
    kind = "sim"

    def __init__(self, config: PlantConfig, sample_time: float) -> None:
        self.config = config
        self.sample_time = sample_time
        self.plant = make_plant(config.fidelity, model=config.linear_model(), params=config.params(),
                                input_mode=config.mode)
        self._started = False
        self.lock = threading.Lock()

    def start(self, phi0: float, phi_dot0: float) -> dict:
        self.plant.reset(phi0, phi_dot0)
        self._started = False
        calibration = getattr(self.plant, "calibration", None)      # only the `nxt` fidelity has a gyro
        if calibration is None:
            return {}
        return {"gyro_offset": calibration[0], "gyro_noise": calibration[1]}

    def read(self) -> Measurement:
        with self.lock:
            if self._started:
                self.plant.advance(self.sample_time)
            self._started = True
            r = self.plant.read()
            return Measurement(r.phi, r.phi_dot, r.theta, 0.0 if math.isnan(r.theta_dot) else r.theta_dot,
                               [float(v) for v in self.plant.x], r.gyro_raw, r.tacho_deg)

    def write(self, u: float) -> None:
        with self.lock:
            self.plant.write(u)

    def disturb(self, phi_dot_change: float) -> None:
        with self.lock:
            self.plant.push(phi_dot_change)

    def motors_off(self) -> None:
        with self.lock:
            try:
                self.plant.write(0.0)
            except Exception:  # noqa: BLE001 - the safety path must not raise
                pass

    def close(self) -> None:
        self.motors_off()



class NxtPhysics:
    """The `nxt` plant of sim/ as the physics of an EmulatedBrick (wall-clock time).

    While ``held`` the body is held still at its angle (calibration, before a
    run).  Both wheel motors get the mean of ports B and C's duty.
    """

    def __init__(self, params: PhysicalParams, battery_mv: float = 8000.0, step: float = 1e-3) -> None:
        self.params = params
        self.constants = dynamics.nxt_constants(params)
        self.v_max = max_motor_voltage(battery_mv)
        self.step = step
        self.x = np.zeros(4)
        self.t: float | None = None
        self.duty = [0.0, 0.0, 0.0]
        self.held = True

    def reset(self, phi0: float, phi_dot0: float = 0.0) -> None:
        self.x = np.array([phi0, phi_dot0, 0.0, 0.0])
        self.held = True

    def advance(self, t: float) -> None:
        if self.t is None or self.held:
            self.t = t
            return
        volts = 0.5 * (self.duty[1] + self.duty[2]) / 100.0 * self.v_max
        if t - self.t > 1e-9:
            self.x = dynamics.advance(dynamics.NXT, self.constants, self.x, volts, t - self.t, self.step)
        self.t = t

    def gyro_rate_deg_s(self) -> float:
        return 0.0 if self.held else math.degrees(self.x[1])

    def motor_angle_deg(self, port: int) -> float:
        return math.degrees(self.x[2] - self.x[0])

    def set_duty(self, port: int, duty: float) -> None:
        self.duty[port] = duty


class NxtHardware:
    """A brick through nxt_link; phi integrated from the gyro, theta from the tacho."""

    def __init__(self, config: PlantConfig, sample_time: float, backend=None,
                 physics: NxtPhysics | None = None, brick: EmulatedBrick | None = None) -> None:
        self.config = config
        self.kind = config.kind
        self.sample_time = sample_time
        self.physics = physics
        self.emulated = brick
        self.brick = Brick(UsbTransport(backend, timeout_ms=max(20, int(sample_time * 1000))))
        self.params = table1()
        self.estimator = NxtStateEstimator(GyroEstimator())
        self._state = np.zeros(4)
        self.calibration: dict = {}
        self._link_failed = False
        self.lock = threading.Lock()

    @classmethod
    def emulated_brick(cls, config: PlantConfig, sample_time: float, faults: Faults | None = None) -> "NxtHardware":
        physics = NxtPhysics(table1())
        brick = EmulatedBrick(physics, BrickConfig(telegram_period=0.001), faults or Faults())
        return cls(config, sample_time, EmulatedUsbBackend([brick]), physics, brick)

    def start(self, phi0: float, phi_dot0: float) -> dict:
        try:
            if self._link_failed:          # the cable may be back: start from a fresh handshake
                self.brick.close()
                self._link_failed = False
            if self.brick.transport.dev is None:
                self.brick.open()
            if self.physics is not None:
                self.physics.reset(phi0, phi_dot0)
            time.sleep(0.03)              # the gyro port is valid ~20 ms after SETINPUTMODE
            cal = calibrate(self.brick.gyro_raw, samples=30, interval=0.002)
        except NxtError as exc:
            self.motors_off()
            raise HardwareError("calibration_failed", f"gyro calibration failed: {exc}") from exc
        gyro = GyroEstimator()
        gyro.offset, gyro.noise = cal.offset, cal.noise
        gyro.phi = phi0               # the person holding the robot knows its angle
        self.estimator = NxtStateEstimator(gyro)
        self.calibration = {"gyro_offset": cal.offset, "gyro_noise": cal.noise, "samples": cal.samples,
                            "battery_mv": self.brick.battery_mv}
        if self.physics is not None:
            self.physics.held = False
        return self.calibration

    def read(self) -> Measurement:
        t0 = time.perf_counter()
        try:
            raw = self.brick.gyro_raw()
            tacho = (self.brick.tacho(self.brick.wheel_ports[0]) + self.brick.tacho(self.brick.wheel_ports[1])) // 2
        except NxtError as exc:
            self._link_failed = True
            raise HardwareError("link_lost", f"NXT link failed: {exc}") from exc
        now = time.perf_counter()
        phi, rate, theta, theta_dot = self.estimator.update(now, raw, tacho)
        theta_dot = 0.0 if math.isnan(theta_dot) else theta_dot
        self._state = np.array([phi, rate, theta, theta_dot])
        true = [float(v) for v in self.physics.x] if self.physics is not None else None
        return Measurement(phi, rate, theta, theta_dot, true, raw, tacho, now - t0)

    def write(self, u: float) -> None:
        volts = u if self.config.mode == "volts" else voltage_for_wheel_acceleration(self._state, u, self.params)
        try:
            self.brick.set_voltage(volts)
        except NxtError as exc:
            self._link_failed = True
            raise HardwareError("link_lost", f"NXT link failed: {exc}") from exc

    def disturb(self, phi_dot_change: float) -> None:
        if self.physics is None:
            raise HardwareError("not_supported", "a push can only be given to a simulated or emulated robot")
        with self.emulated.lock:
            self.physics.x = self.physics.x + np.array([0.0, phi_dot_change, 0.0, 0.0])

    def motors_off(self) -> None:
        self.brick.motors_off_quietly()
        if self.physics is not None:
            self.physics.held = True

    def close(self) -> None:
        self.motors_off()
        self.brick.close()



def make_hardware(config: PlantConfig, sample_time: float):
    if config.kind == "sim":
        return SimulatedHardware(config, sample_time)
    if config.kind == "emulated":
        return NxtHardware.emulated_brick(config, sample_time)
    if config.kind == "nxt":
        return NxtHardware(config, sample_time)
    raise ValueError(f"unknown plant kind {config.kind!r}")
