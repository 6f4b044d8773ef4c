"""An NXT brick through nxt_link: phi integrated from the gyro, theta from the tachos.

Each sample is the brick's control cycle split at the controller: ``read`` is
``Brick.read_sensors`` (the gyro and both wheels' tachos), ``write`` is
``Brick.drive_wheels`` (one telegram per wheel: the yaw loop drives them apart),
five telegrams that benchmarks/bench_link.py times.  The host's estimate is sim/physics/nxt_host.py's, the one
the simulated `nxt` plant runs.  With the default pyusb backend it talks to a real
NXT; service/hardware/emulated.py gives it an emulated brick.
"""
from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np

from nxt_link.brick import Brick
from nxt_link.errors import NxtError
from nxt_link.gyro import calibrate
from nxt_link.transport import UsbTransport, looks_like_serial
from nxt_link.usb_host import UsbProblem
from sim.models.chain import nxt_dynamics, voltage_for_wheel_acceleration
from sim.physics.nxt_host import NxtHostEstimator, offset_tracking_alpha
from sim.physics.nxt_io import max_motor_voltage, mean_tacho, power_for_volts, volts_for_power
from sim.physics.odometry import Odometry
from sim.physics.params import table1

from .config import PlantConfig
from .faults import FaultSpec
from .interface import HardwareError, Measurement

CALIBRATION_SAMPLES = 30
CALIBRATION_INTERVAL = 0.002      # s between the calibration readings
BATTERY_UNKNOWN_MV = 8000.0
BATTERY_PERIOD = 1.0              # s between battery readings during a run (one telegram, after a write)
TAKE_OVER_WAIT = 1.0              # s the service tries to claim a brick a dead loop's process still held
KEEPALIVE_PERIOD = 30.0           # s between KEEPALIVEs during a run at most (reply-less, after a write): the brick's
#                                   sleep timer counts down whatever else it is told, and turns it off mid-run


class NxtHardware:
    def __init__(self, config: PlantConfig, sample_time: float, backend: Any = None) -> None:
        self.config = config
        self.kind = config.kind
        self.sample_time = sample_time
        w = config.wiring            # where the profile says the gyro and the wheels' motors are
        # both wheels read and driven each sample (the yaw loop needs both): five telegrams, not three
        serial = config.brick if config.brick is not None and looks_like_serial(config.brick) else None
        self.brick = Brick(UsbTransport(backend, serial=serial, timeout_ms=max(20, int(sample_time * 1000))),
                           gyro_port=w.gyro_port, wheel_ports=(w.right_motor, w.left_motor), fast_cycle=False)
        self.tacho_signs = (w.right_sign, w.left_sign)
        self.params = config.params() or table1()        # the model of the robot (v -> volts on a v-mode plant)
        self.host = self._estimator()
        self.odometry = Odometry(self.params.R, self.params.W)
        self._state = np.zeros(4)
        self.calibration: dict[str, Any] = {}
        self._link_failed = False
        self._last_volts = 0.0
        self._battery_read_at = -math.inf
        self._keepalive_at = -math.inf
        # the loop reads and writes from its thread, an emergency stop turns the motors off from another:
        # one lock orders them on the link, and ``_halted`` (set by motors_off, cleared by start) makes
        # the stop final: a write the loop computed before the stop never reaches the brick after it
        self.lock = threading.RLock()
        self._halted = True

    def _estimator(self, drift_alpha: float | None = None) -> NxtHostEstimator:
        """The host's estimate with the profile's gyro: its scale and which way round it is mounted."""
        return NxtHostEstimator(self.config.profile.values["gyro_scale"], float(self.config.wiring.gyro_sign),
                                drift_alpha)

    # -- what an emulated brick adds (service/hardware/emulated.py) -----------------------------------
    def _hold(self, phi0: float, phi_dot0: float, lying: bool = False) -> None:
        """Before calibrating: a real robot is held still by its user (or lies on its back, wheels free)."""

    def _release(self) -> None:
        """After calibrating: the user lets go."""

    def _true_state(self) -> list[float] | None:
        return None

    # -- the interface ---------------------------------------------------------------------------------
    @property
    def battery_mv(self) -> float:
        return float(self.brick.battery_mv or BATTERY_UNKNOWN_MV)

    def start(self, phi0: float, phi_dot0: float, lying: bool = False) -> dict[str, Any]:
        try:
            if self._link_failed:          # the cable may be back: start from a fresh handshake
                self.brick.close()
                self._link_failed = False
            if not self.brick.transport.connected:
                self._choose_by_name()
                self.brick.open()
            else:                          # (the service's watch had it: its ports as the gyro's again)
                self.brick.setup_gyro()
            self._hold(phi0, phi_dot0, lying)
            time.sleep(0.03)              # the gyro port is valid ~20 ms after SETINPUTMODE
            cal = calibrate(self.brick.gyro_raw, samples=CALIBRATION_SAMPLES, interval=CALIBRATION_INTERVAL)
            self.brick.battery()                # the run's first volts -> PWM uses the battery as it is now
            self._battery_read_at = time.perf_counter()
        except UsbProblem as problem:
            self.motors_off()
            raise HardwareError("nxt_not_ready", f"the NXT is not ready: {problem}") from problem
        except NxtError as exc:
            self.motors_off()
            raise HardwareError("calibration_failed", f"gyro calibration failed: {exc}") from exc
        # the offset wanders with temperature and battery: track it with the slow low-pass of working
        # balancers (NXTway-GS: a = 0.999 per 4 ms, a 4 s time constant), from the calibrated value on
        self.host = self._estimator(offset_tracking_alpha(self.sample_time))
        self.host.start(cal.offset, cal.noise, phi0)         # the person holding the robot knows its angle
        self.odometry = Odometry(self.params.R, self.params.W)
        self.calibration = {"gyro_offset": cal.offset, "gyro_noise": cal.noise, "samples": cal.samples,
                            "battery_mv": self.brick.battery_mv}
        self._release()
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
        right = self.tacho_signs[0] * sensors.tacho_right
        left = self.tacho_signs[1] * (sensors.tacho_left if sensors.tacho_left is not None else sensors.tacho_right)
        tacho = mean_tacho(right, left)
        phi, rate, theta, theta_dot = self.host.update(time.perf_counter(), sensors.gyro_raw, tacho)
        theta_dot = 0.0 if math.isnan(theta_dot) else theta_dot
        self._state = np.array([phi, rate, theta, theta_dot])
        x, y, heading = self.odometry.update(right, left, phi)
        return Measurement(phi, rate, theta, theta_dot, self._true_state(), sensors.gyro_raw, tacho,
                           round_trip=sensors.round_trip_s, gyro_offset=self.host.offset, battery_mv=self.battery_mv,
                           tachos=(right, left), heading=heading, x=x, y=y)

    def write(self, u: float, volts: bool = False, steer: float = 0.0) -> None:
        v = u if volts or self.config.mode == "volts" else voltage_for_wheel_acceleration(self._state, u, self.params)
        v_max = max_motor_voltage(self.battery_mv)
        right, left = power_for_volts(v + steer, v_max), power_for_volts(v - steer, v_max)
        try:
            with self.lock:
                if self._halted:
                    return
                self._last_volts = 0.5 * (volts_for_power(right, v_max) + volts_for_power(left, v_max))
                # each wheel's motor as its cable turns it (power > 0 rolls it forward)
                self.brick.drive_wheels(self.tacho_signs[0] * right, self.tacho_signs[1] * left)
                # the battery sags with the load and runs down: read it again now and then, after the motor
                # telegram so that the read-to-write latency does not grow; the next conversion uses it
                now = time.perf_counter()
                if now - self._battery_read_at >= BATTERY_PERIOD:
                    self.brick.battery()
                    self._battery_read_at = now
                if now - self._keepalive_at >= self.brick.keep_alive_every(KEEPALIVE_PERIOD):
                    self.brick.keep_awake()
                    self._keepalive_at = now
        except NxtError as exc:
            self._link_failed = True
            raise HardwareError("link_lost", f"NXT link failed: {exc}") from exc

    def _choose_by_name(self) -> None:
        """A brick asked for by name (``--brick``): its serial, from the bricks on the bus."""
        name, transport = self.config.brick, self.brick.transport
        if name is None or looks_like_serial(name) or not isinstance(transport, UsbTransport):
            return
        from .doctor import choose_by_name
        transport.serial = choose_by_name(transport.backend, name) or name      # (none: the bus problem says so)

    @property
    def last_volts(self) -> float | None:
        return self._last_volts

    def wheel_acceleration(self, volts: float, m: Measurement) -> float:
        state = np.array([m.phi, m.phi_dot, m.theta, m.theta_dot])
        return float(nxt_dynamics(state, volts, self.params)[3])

    def disturb(self, phi_dot_change: float) -> None:
        raise HardwareError("not_supported", "a push can only be given to a simulated or emulated robot")

    def apply_faults(self, spec: FaultSpec) -> None:
        raise HardwareError("not_supported", "faults are injected into the emulated brick, not a real one")

    def motors_off(self) -> None:
        with self.lock:
            self._halted = True
            self._last_volts = 0.0
            self.brick.motors_off_quietly()

    def take_over_motors_off(self) -> None:
        """Turn the motors off over this process's own link, opening it if it is not (the loop's process,
        which had it, died); never raises.  The dead process's claim on the brick goes with it, but not always
        before this: a claim refused as busy is tried again for ``TAKE_OVER_WAIT`` s."""
        with self.lock:
            deadline = time.monotonic() + TAKE_OVER_WAIT
            while not self.brick.transport.connected:
                try:
                    self.brick.connect()
                except UsbProblem as problem:
                    if problem.link != "claim" or time.monotonic() >= deadline:
                        break
                    time.sleep(0.01)
                except Exception:  # noqa: BLE001 - a link that is gone: nothing more to do from here
                    break
            self.motors_off()
            self.brick.close()

    def close(self) -> None:
        self.motors_off()
        self.brick.close()
