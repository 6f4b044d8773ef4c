"""An NXT brick through nxt_link: phi integrated from the gyro, theta from the tachos.

Each sample is the brick's control cycle split at the controller: ``read`` is
``Brick.read_sensors`` (gyro and a tacho), ``write`` is ``Brick.drive`` (one
telegram to all output ports), the same calls ``Brick.control_cycle`` makes and
benchmarks/bench_link.py times.  With an EmulatedBrick behind the emulated
pyusb backend it runs on the `nxt` physics of sim/ in wall-clock time; with
the default backend it talks to a real NXT.
"""
from __future__ import annotations

import math
import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from nxt_link.brick import Brick, max_motor_voltage, volts_to_power
from nxt_link.emulator import EmulatedBrick
from nxt_link.errors import NxtError
from nxt_link.gyro import calibrate
from nxt_link.transport import UsbTransport
from sim.balance import offset_tracking_alpha
from sim.motor import nxt_dynamics, voltage_for_wheel_acceleration
from sim.params import table1
from sim.sensors import GyroEstimator, NxtStateEstimator

from .config import PlantConfig
from .interface import HardwareError, Measurement

if TYPE_CHECKING:
    from .emulated import NxtPhysics


class NxtHardware:
    simulated_time = False            # the brick keeps its own (wall-clock) time

    def __init__(self, config: PlantConfig, sample_time: float, backend: Any = None,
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
        self.calibration: dict[str, Any] = {}
        self._link_failed = False
        self._last_volts = 0.0
        # the loop reads and writes from its thread, an emergency stop turns the motors off from another:
        # one lock orders them on the link, and ``_halted`` (set by motors_off, cleared by start) makes
        # the stop final: a write the loop computed before the stop never reaches the brick after it
        self.lock = threading.RLock()
        self._halted = True

    def start(self, phi0: float, phi_dot0: float) -> dict[str, Any]:
        try:
            if self._link_failed:          # the cable may be back: start from a fresh handshake
                self.brick.close()
                self._link_failed = False
            if not self.brick.transport.connected:
                self.brick.open()
            if self.physics is not None:
                self.physics.reset(phi0, phi_dot0)
            time.sleep(0.03)              # the gyro port is valid ~20 ms after SETINPUTMODE
            cal = calibrate(self.brick.gyro_raw, samples=30, interval=0.002)
        except NxtError as exc:
            self.motors_off()
            raise HardwareError("calibration_failed", f"gyro calibration failed: {exc}") from exc
        # the offset wanders with temperature and battery: track it with the slow low-pass of working
        # balancers (NXTway-GS: a = 0.999 per 4 ms, a 4 s time constant), from the calibrated value on
        gyro = GyroEstimator(drift_alpha=offset_tracking_alpha(self.sample_time))
        gyro.offset, gyro.noise = cal.offset, cal.noise
        gyro.phi = phi0               # the person holding the robot knows its angle
        self.estimator = NxtStateEstimator(gyro)
        self.calibration = {"gyro_offset": cal.offset, "gyro_noise": cal.noise, "samples": cal.samples,
                            "battery_mv": self.brick.battery_mv}
        if self.physics is not None:
            self.physics.held = False
        with self.lock:
            self._halted = False
        return self.calibration

    def read(self) -> Measurement:
        try:
            with self.lock:
                sensors = self.brick.read_sensors()
        except NxtError as exc:
            self._link_failed = True
            raise HardwareError("link_lost", f"NXT link failed: {exc}") from exc
        tacho = sensors.tacho
        phi, rate, theta, theta_dot = self.estimator.update(time.perf_counter(), sensors.gyro_raw, tacho)
        theta_dot = 0.0 if math.isnan(theta_dot) else theta_dot
        self._state = np.array([phi, rate, theta, theta_dot])
        true = [float(v) for v in self.physics.x] if self.physics is not None else None
        return Measurement(phi, rate, theta, theta_dot, true, sensors.gyro_raw, tacho,
                           round_trip=sensors.round_trip_s, gyro_offset=self.estimator.gyro.offset)

    def write(self, u: float, volts: bool = False) -> None:
        v = u if volts or self.config.mode == "volts" else voltage_for_wheel_acceleration(self._state, u, self.params)
        power = volts_to_power(v, self.brick.battery_mv or 8000)
        try:
            with self.lock:
                if self._halted:
                    return
                self._last_volts = power / 100.0 * max_motor_voltage(self.brick.battery_mv or 8000)
                self.brick.drive(power)
        except NxtError as exc:
            self._link_failed = True
            raise HardwareError("link_lost", f"NXT link failed: {exc}") from exc

    @property
    def last_volts(self) -> float | None:
        return self._last_volts

    def wheel_acceleration(self, volts: float, m: Measurement) -> float:
        state = np.array([m.phi, m.phi_dot, m.theta, m.theta_dot])
        return float(nxt_dynamics(state, volts, self.params)[3])

    def disturb(self, phi_dot_change: float) -> None:
        if self.physics is None or self.emulated is None:
            raise HardwareError("not_supported", "a push can only be given to a simulated or emulated robot")
        with self.emulated.lock:
            self.physics.x = self.physics.x + np.array([0.0, phi_dot_change, 0.0, 0.0])

    def motors_off(self) -> None:
        with self.lock:
            self._halted = True
            self._last_volts = 0.0
            self.brick.motors_off_quietly()
        if self.physics is not None:
            self.physics.held = True

    def close(self) -> None:
        self.motors_off()
        self.brick.close()
