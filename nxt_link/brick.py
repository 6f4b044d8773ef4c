"""A small brick API: handshake, gyro, motors, tacho, battery, keep-alive, and one control cycle.

Safety first: ``close()``, leaving the context manager (also on an exception
or KeyboardInterrupt) and interpreter exit (atexit) all send a motors-off
telegram.  The firmware has no watchdog: the last duty persists until told.
"""
from __future__ import annotations

import atexit
import math
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from . import protocol as P
from .errors import LinkTimeout, NxtError, ProtocolError
from .transport import Transport
from .usb_host import no_lego_firmware, unsupported_protocol

RIGHT_WHEEL, LEFT_WHEEL = P.PORT_B, P.PORT_C      # nxtOSEK wiring
GYRO_PORT = 3                                     # S4
ALL_COAST = P.set_output_state(P.PORT_ALL, 0, 0, run_state=P.RUN_IDLE)


@dataclass
class HandshakeInfo:
    firmware: P.FirmwareVersion
    device: P.DeviceInfo
    battery_mv: int
    sleep_limit_ms: int


@dataclass
class SensorSnapshot:
    """One reading of the balancing sensors: gyro counts and the tacho(s), whole degrees."""

    gyro_raw: int
    tacho_right: int
    tacho_left: int | None   # None when only one wheel is read (the fast cycle)
    round_trip_s: float      # time from the first request to the last reply

    @property
    def tacho(self) -> int:
        """The wheel angle the balancer uses: the mean of both tachos, or the one read."""
        return self.tacho_right if self.tacho_left is None else (self.tacho_right + self.tacho_left) // 2


@dataclass
class CycleResult:
    sensors: SensorSnapshot
    power: int
    read_to_write_s: float   # from the first request to the motor command leaving the host


def max_motor_voltage(battery_mv: float) -> float:
    """NXTway-GS: full-PWM voltage, V = 0.001089 V_B[mV] - 0.625."""
    return 0.001089 * battery_mv - 0.625


def volts_to_power(volts: float, battery_mv: float) -> int:
    """A voltage command as whole-percent PWM, clipped to +-100."""
    v_max = max_motor_voltage(battery_mv)
    if not math.isfinite(volts) or v_max <= 0:
        return 0
    return int(max(-100, min(100, round(100.0 * volts / v_max))))


T = TypeVar("T")

_open_bricks: weakref.WeakSet[Brick] = weakref.WeakSet()


@atexit.register
def _stop_all_at_exit() -> None:
    for brick in list(_open_bricks):
        brick.motors_off_quietly()


class Brick:
    def __init__(self, transport: Transport, gyro_port: int = GYRO_PORT,
                 wheel_ports: tuple[int, int] = (RIGHT_WHEEL, LEFT_WHEEL), fast_cycle: bool = True) -> None:
        """``fast_cycle``: the balancing cycle reads one tacho and drives with one telegram to all
        output ports, three telegrams instead of five (the firmware handles one per ms).  It assumes
        the NXTway-GS wiring: wheels on B and C, nothing on A (port A gets the same power)."""
        self.transport = transport
        self.gyro_port = gyro_port
        self.wheel_ports = wheel_ports
        self.fast_cycle = fast_cycle
        self.battery_mv: int | None = None
        self.sleep_limit_ms: int | None = None     # the brick's sleep timer, as its last KEEPALIVE said (0: never)
        self.last_round_trip: float | None = None

    # -- lifecycle ------------------------------------------------------------
    def connect(self) -> None:
        """The transport connected, and this brick among those whose motors go off at interpreter exit."""
        self.transport.connect()
        _open_bricks.add(self)

    def open(self) -> HandshakeInfo:
        self.connect()
        try:
            info = self.handshake()
            self.setup_gyro()
            self.coast()
        except BaseException:
            self.close()
            raise
        return info

    def close(self) -> None:
        self.motors_off_quietly()
        _open_bricks.discard(self)
        self.transport.close()

    def __enter__(self) -> Brick:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def motors_off_quietly(self) -> None:
        """Best effort: coast all motors; never raises (used on every exit path)."""
        try:
            if self.transport.connected:
                self.transport.send(ALL_COAST)
        except (NxtError, OSError):
            pass

    # -- commands ---------------------------------------------------------------
    def _call(self, telegram: bytes) -> Any:
        try:
            return P.decode(self.transport.request(telegram), telegram[1])
        except BaseException:
            # any failure mid-conversation: stop the wheels before the caller hears of it
            self.motors_off_quietly()
            raise

    def handshake(self) -> HandshakeInfo:
        """GETFIRMWAREVERSION first: a brick that answers it nothing LEGO's protocol knows runs other firmware
        (``UsbProblem`` with the way to put LEGO's back)."""
        try:
            fw = self._call(P.get_firmware_version())
        except (LinkTimeout, ProtocolError) as exc:
            raise no_lego_firmware(str(exc)) from exc
        if fw.protocol[0] != 1:
            raise unsupported_protocol(fw.protocol)
        dev = self._call(P.get_device_info())
        self.battery_mv = self.battery()
        return HandshakeInfo(fw, dev, self.battery_mv, self.keep_alive())

    def setup_gyro(self) -> None:
        """HiTechnic gyro: LIGHT_INACTIVE keeps pin 1 unpowered; RAW mode."""
        self._call(P.set_input_mode(self.gyro_port, P.SENSOR_LIGHT_INACTIVE, P.MODE_RAW))

    def setup_raw_input(self, port: int, sensor_type: int = P.SENSOR_LIGHT_INACTIVE) -> None:
        """Any sensor port as the gyro's is set (unpowered, RAW): what the bring-up check reads each port with;
        ``sensor_type`` LIGHT_ACTIVE lights a light sensor's LED (how a light sensor is told from a gyro)."""
        self._call(P.set_input_mode(port, sensor_type, P.MODE_RAW))

    def raw_input(self, port: int) -> int:
        return self._typed_call(P.get_input_values(port), P.InputValues).raw

    def coast_port(self, port: int) -> None:
        self.transport.send(P.set_output_state(port, 0, 0, run_state=P.RUN_IDLE))

    def _typed_call(self, telegram: bytes, kind: type[T]) -> T:
        reply = self._call(telegram)
        if not isinstance(reply, kind):
            raise ProtocolError(f"reply to opcode 0x{telegram[1]:02X} decoded to {type(reply).__name__}, "
                                f"not {kind.__name__}")
        return reply

    def gyro_values(self) -> P.InputValues:
        return self._typed_call(P.get_input_values(self.gyro_port), P.InputValues)

    def gyro_raw(self) -> int:
        return self.gyro_values().raw

    def battery(self) -> int:
        self.battery_mv = self._typed_call(P.get_battery_level(), int)
        return self.battery_mv

    def keep_alive(self) -> int:
        """Resets the brick's sleep timer (nothing else does but its buttons); its sleep limit, ms (0: never)."""
        self.sleep_limit_ms = self._typed_call(P.keep_alive(), int)
        return self.sleep_limit_ms

    def keep_alive_every(self, longest: float = 30.0) -> float:
        """s between KEEPALIVEs that keep this brick awake: a third of its sleep limit, at most ``longest``."""
        limit = self.sleep_limit_ms
        return longest if not limit else min(longest, limit / 3000.0)

    def keep_awake(self) -> None:
        """KEEPALIVE without a reply: the sleep timer reset at the cost of one telegram, nothing to wait for
        (what the control loop sends now and then during a run)."""
        self.transport.send(P.keep_alive(reply=False))

    def tacho(self, port: int) -> int:
        """RotationCount, whole degrees of the motor shaft relative to the body."""
        return self._typed_call(P.get_output_state(port), P.OutputState).rotation_count

    def reset_tacho(self, port: int) -> None:
        self._call(P.reset_motor_position(port, relative=False))

    def set_power(self, power: int, ports: tuple[int, ...] | None = None) -> None:
        """Unregulated, running, brake mode; power clipped to +-100; no reply."""
        p = int(max(-100, min(100, power)))
        for port in ports or self.wheel_ports:
            self.transport.send(P.set_output_state(port, p, P.MOTORON | P.BRAKE))

    def set_voltage(self, volts: float) -> int:
        power = volts_to_power(volts, self.battery_mv or 8000)
        self.set_power(power)
        return power

    def coast(self) -> None:
        self.transport.send(ALL_COAST)

    def brake(self) -> None:
        self.transport.send(P.set_output_state(P.PORT_ALL, 0, P.MOTORON | P.BRAKE))

    # -- the balancing cycle: read -> (the caller's update) -> write ------------------------
    def read_sensors(self) -> SensorSnapshot:
        """Gyro and the tacho(s): two reply-required telegrams (three without ``fast_cycle``), lock-step.
        Both wheels get the same command, so one tacho gives theta for the 2-D balancing model."""
        t0 = time.perf_counter()
        raw = self.gyro_raw()
        right = self.tacho(self.wheel_ports[0])
        left = None if self.fast_cycle else self.tacho(self.wheel_ports[1])
        snapshot = SensorSnapshot(raw, right, left, time.perf_counter() - t0)
        self.last_round_trip = snapshot.round_trip_s
        return snapshot

    def drive_wheels(self, right: int, left: int) -> None:
        """Each wheel at its own power (whole percent PWM), reply-less: one telegram per wheel's port."""
        for port, power in zip(self.wheel_ports, (right, left), strict=True):
            self.transport.send(P.set_output_state(port, int(max(-100, min(100, power))), P.MOTORON | P.BRAKE))

    def drive(self, power: int) -> None:
        """Both wheels at ``power`` (whole percent PWM), reply-less: one telegram to all output ports
        with ``fast_cycle`` (the firmware applies it to A, B and C alike), else one per wheel."""
        if self.fast_cycle:
            self.set_power(power, (P.PORT_ALL,))
        else:
            self.set_power(power)

    def control_cycle(self, power_for: Callable[[SensorSnapshot], int]) -> CycleResult:
        """One read -> update -> write cycle: what the service's NXT plant does every sample
        (3 telegrams with ``fast_cycle``: GETINPUTVALUES, GETOUTPUTSTATE, SETOUTPUTSTATE to all ports)."""
        t0 = time.perf_counter()
        sensors = self.read_sensors()
        power = power_for(sensors)
        self.drive(power)
        return CycleResult(sensors, power, time.perf_counter() - t0)
