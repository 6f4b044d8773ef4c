"""An emulated NXT brick that answers telegrams as firmware 1.29/1.31 does.

Checklist followed: reference section 8.  Replies only to 0x00/0x01
telegrams; nothing for 0x80/0x81, incoming 0x02 or unknown types; exact reply
lengths, zero-filled on errors; 0xC0 for bad ports, 0xBE (3 bytes) for an
unknown direct opcode; unknown system opcodes get no reply.  The last motor
command persists (no watchdog).

Deliberate deviation: ``strict_length=True`` (the default) answers a direct
telegram of the wrong length with 0xBF "insane packet"; the real firmware
reads stale bytes instead.  Set it False to get the firmware's behaviour
(short telegrams read as zero-padded).

Physics are injected: anything with ``advance(t)``, ``gyro_counts()`` (the
gyro's raw ADC value at the last tick), ``motor_angle_deg(port)``,
``set_duty(port, duty)`` (duty -100..100, the PWM actually applied) and
``battery_level_mv()`` (the battery's terminal voltage at the last tick, which
sags under the motors' current; GETBATTERYLEVEL reports it through the brick's
ADC, in steps of 13.848 mV).  The sensor
itself is part of the physics: the robot's gyro (its offset, noise and drift) is
the caller's (sim/physics/nxt_robot.py for the service's emulated plant).
``BenchPhysics`` is a body standing still on a bench with free-spinning wheels
and an ideal gyro, for the protocol's own tests.
"""
from __future__ import annotations

import collections
import math
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from . import protocol as P


class BrickPhysics(Protocol):
    def advance(self, t: float) -> None: ...
    def gyro_counts(self) -> int: ...
    def motor_angle_deg(self, port: int) -> float: ...
    def set_duty(self, port: int, duty: float) -> None: ...
    def battery_level_mv(self) -> float: ...


BATTERY_ADC_STEP_MV = 13.848      # the firmware's battery reading: whole ADC steps (sim/physics/nxt_io.py has a copy)


def battery_reading_mv(terminal_mv: float) -> int:
    """What GETBATTERYLEVEL reports for a terminal voltage: whole ADC steps, in mV."""
    return int(int(terminal_mv / BATTERY_ADC_STEP_MV) * BATTERY_ADC_STEP_MV)


class BenchPhysics:
    """Body held still; each wheel a first-order motor (speed ~ duty, tau 50 ms); an ideal gyro (600 counts
    at rest, 1 count per deg/s, no noise)."""

    MAX_SPEED_DEG_S = 900.0
    TAU = 0.05
    GYRO_AT_REST = 600

    def __init__(self, battery_mv: float = 8000.0) -> None:
        self.battery_mv = battery_mv                # a bench supply: no sag
        self.t: float | None = None
        self.duty = [0.0, 0.0, 0.0]
        self.speed = [0.0, 0.0, 0.0]
        self.angle = [0.0, 0.0, 0.0]
        self.rate = 0.0

    def advance(self, t: float) -> None:
        dt = 0.0 if self.t is None else t - self.t
        self.t = t
        if dt <= 0:
            return
        k = 1 - math.exp(-dt / self.TAU)
        for i in range(3):
            target = self.duty[i] / 100 * self.MAX_SPEED_DEG_S
            old = self.speed[i]
            self.speed[i] += (target - old) * k
            self.angle[i] += 0.5 * (old + self.speed[i]) * dt

    def gyro_counts(self) -> int:
        return int(min(max(round(self.GYRO_AT_REST + self.rate), 0), 1023))

    def motor_angle_deg(self, port: int) -> float:
        return self.angle[port]

    def set_duty(self, port: int, duty: float) -> None:
        self.duty[port] = duty

    def battery_level_mv(self) -> float:
        return self.battery_mv


@dataclass
class Faults:
    """Fault injection.  Times are brick clock seconds; counts are telegrams handled."""

    latency: float = 0.0                 # s added before each reply
    drop_reply_every: int | None = None  # drop every Nth reply (timeout at the host)
    drop_next_replies: int = 0
    corrupt_next_replies: int = 0        # flip the opcode echo
    wrong_status_next: int | None = None  # the next reply carries this status
    unplug_after_commands: int | None = None
    unplug_at: float | None = None


@dataclass
class _Output:
    power: int = 0
    mode: int = 0
    regulation: int = 0
    turn_ratio: int = 0
    run_state: int = 0
    tacho_limit: int = 0
    base_tacho: float = 0.0       # angle at which TachoCount was zero
    base_block: float = 0.0
    base_rotation: float = 0.0


@dataclass
class _Input:
    sensor_type: int = 0
    sensor_mode: int = 0
    valid_at: float = 0.0
    scaled_offset: int = 0


SENSOR_KINDS = ("gyro", "none", "touch", "touch_pressed", "light")
EMPTY_PORT_RAW = 1023          # an input with nothing plugged in: pin 1's pull-up reads the ADC's top
TOUCH_PRESSED_RAW = 183        # the touch sensor's switch pulls pin 1 down (released it reads as an empty port)
LIGHT_AMBIENT_RAW = 620        # a light sensor, LED off, in a lit room: close to a gyro's rest (~600)
LIGHT_LED_RAW = 480            # the same with its LED on (type LIGHT_ACTIVE): the floor reflects it


@dataclass
class BrickConfig:
    name: str = "NXT"
    address: bytes = bytes([0x00, 0x16, 0x53, 0x0A, 0x0B, 0x0C])
    firmware: tuple[int, int] = (1, 31)
    protocol: tuple[int, int] = (1, 124)
    sleep_limit_ms: int = 600_000  # the brick's sleep timer (its menu: 2, 5, 10, 30, 60 min or never = 0)
    gyro_port: int = 3
    strict_length: bool = True
    telegram_period: float = 0.0   # s; 0.001 = the firmware's one telegram per 1 ms tick
    other_firmware: str | None = None      # "nxtOSEK", "leJOS NXJ": not LEGO's; it answers no LEGO telegram
    sensors: dict[int, str] = field(default_factory=dict)   # input port -> what is plugged in (SENSOR_KINDS);
    #                                                         unlisted ports: the gyro on gyro_port, else none


REQUEST_LENGTH = {P.PLAYTONE: 6, P.SETOUTPUTSTATE: 12, P.SETINPUTMODE: 5, P.GETOUTPUTSTATE: 3,
                  P.GETINPUTVALUES: 3, P.RESETINPUTSCALEDVALUE: 3, P.RESETMOTORPOSITION: 4,
                  P.GETBATTERYLEVEL: 2, 0x0C: 2, P.KEEPALIVE: 2, 0x21: 3}


LOG_KEPT = 100_000      # telegrams; a list would grow by 300 a second for as long as a run lasts


class Unplugged(Exception):
    """Raised by the emulator while it is off the bus: its cable out, or the brick asleep (its sleep timer)."""


class EmulatedBrick:
    """The brick: ``handle(telegram) -> reply bytes or None``."""

    def __init__(self, physics: BrickPhysics | None = None, config: BrickConfig | None = None,
                 faults: Faults | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.physics = physics or BenchPhysics()
        self.config = config or BrickConfig()
        self.faults = faults or Faults()
        self.clock = clock
        self.t0 = clock()
        self.outputs = [_Output() for _ in range(3)]
        self.inputs = [_Input() for _ in range(4)]
        self.handled = 0
        self._last_handled = -1.0
        self.unplugged = False          # the USB cable is out (the brick runs on, its motors as they were)
        self.asleep = False             # the sleep timer turned the brick off: off the bus, motors off
        self._awake_from = 0.0          # brick seconds: the sleep timer's last reset (start, KEEPALIVE, button)
        self.claimed_by: object | None = None     # who holds its USB interface (one program at a time)
        self.lock = threading.Lock()
        self.log: collections.deque[bytes] = collections.deque(maxlen=LOG_KEPT)   # newest telegrams

    # -- time and physics ---------------------------------------------------
    def now(self) -> float:
        return self.clock() - self.t0

    def _sync(self) -> float:
        t = self.now()
        self.physics.advance(t)
        return t

    def sync(self) -> float:
        """Bring the physics to now (the caller holds ``lock``): before something outside the telegrams changes
        it (the robot held or let go), the time since the last telegram is the old condition's."""
        return self._sync()

    def _apply_outputs(self) -> None:
        set_floating = getattr(self.physics, "set_floating", None)   # a physics that tells coast from brake
        for port in range(3):
            self.physics.set_duty(port, self.motor_duty(port))
            if set_floating is not None:
                set_floating(port, self.output_floats(port))

    def _driven(self, port: int) -> bool:
        """The firmware's rule: an output drives only with MOTORON and a running state."""
        o = self.outputs[port]
        return bool(o.mode & P.MOTORON) and o.run_state in (P.RUN_RUNNING, P.RUN_RAMPUP, P.RUN_RAMPDOWN)

    def output_floats(self, port: int) -> bool:
        """The H-bridge open (coast): not driven, or driven at power 0 without BRAKE (reference section 4: BRAKE
        makes the PWM's off-phase short the motor instead of letting it float)."""
        o = self.outputs[port]
        return not self._driven(port) or (o.power == 0 and not o.mode & P.BRAKE)

    def motor_duty(self, port: int) -> float:
        """The PWM applied: power only while driven."""
        return float(max(-100, min(100, self.outputs[port].power))) if self._driven(port) else 0.0

    def motors_off(self) -> bool:
        return all(self.motor_duty(p) == 0.0 for p in range(3))

    # -- on the bus or not ----------------------------------------------------
    def unplug(self) -> None:
        """The cable out: off the bus (every handle to it dead, its claim gone); the motors run on as they were."""
        self.unplugged = True
        self.claimed_by = None

    def plug_in(self) -> None:
        """The cable back in: the brick (which ran on) is on the bus again, as it was."""
        with self.lock:
            self.unplugged = False
            self.claimed_by = None
            self.faults.unplug_at = self.faults.unplug_after_commands = None

    def wake(self) -> None:
        """The orange button: an asleep (or running) brick starts afresh, its motors off and counters at 0."""
        with self.lock:
            t = self._sync()
            self.asleep = False
            self._awake_from = t
            self.outputs = [_Output(base_tacho=a, base_block=a, base_rotation=a)
                            for a in (self.physics.motor_angle_deg(p) for p in range(3))]
            self.inputs = [_Input() for _ in range(4)]
            self.claimed_by = None
            self._apply_outputs()

    def present(self) -> bool:
        """On the bus: plugged in and awake (the sleep timer checked now)."""
        with self.lock:
            self._check_sleep(self._sync())
            return not (self.unplugged or self.asleep)

    def _check_sleep(self, t: float) -> None:
        """The firmware's sleep timer: no KEEPALIVE (nor button) for the sleep limit and the brick turns itself
        off (reference section 6: only those reset it, not other commands)."""
        limit = self.config.sleep_limit_ms
        if limit > 0 and not self.asleep and t - self._awake_from >= limit / 1000.0:
            self.asleep = True
            for o in self.outputs:          # powered off: nothing drives the motors any more
                o.mode, o.run_state = 0, P.RUN_IDLE
            self.claimed_by = None
            self._apply_outputs()

    def claim_usb(self, owner: object) -> bool:
        """One program at a time holds the brick's interface (the host's kernel enforces it); False when another
        does."""
        with self.lock:
            if self.claimed_by is not None and self.claimed_by is not owner:
                return False
            self.claimed_by = owner
            return True

    def release_usb(self, owner: object) -> None:
        with self.lock:
            if self.claimed_by is owner:
                self.claimed_by = None

    def usb_held_by_another(self, owner: object) -> bool:
        with self.lock:
            return self.claimed_by is not None and self.claimed_by is not owner

    # -- the telegram interface ----------------------------------------------
    def handle(self, telegram: bytes) -> bytes | None:
        with self.lock:
            f = self.faults
            if self.config.telegram_period > 0:      # the comm module reads one packet per tick
                wait = self._last_handled + self.config.telegram_period - self.now()
                if wait > 0:
                    time.sleep(wait)
            t = self._sync()
            self._last_handled = t
            self._check_sleep(t)
            if self.unplugged or self.asleep or (f.unplug_at is not None and t >= f.unplug_at) or (
                    f.unplug_after_commands is not None and self.handled >= f.unplug_after_commands):
                if not self.asleep:
                    self.unplug()
                raise Unplugged()
            self.handled += 1
            self.log.append(bytes(telegram))
            if self.config.other_firmware is not None:
                return None            # another firmware reads USB its own way: no LEGO reply ever comes
            if len(telegram) >= 2 and telegram[0] in (P.DIRECT_REPLY, P.DIRECT_NO_REPLY) and \
                    telegram[1] == P.KEEPALIVE:
                self._awake_from = t
            reply = self._dispatch(bytes(telegram), t)
            self._apply_outputs()
            if reply is None:
                return None
            if f.drop_next_replies > 0:
                f.drop_next_replies -= 1
                return None
            if f.drop_reply_every and self.handled % f.drop_reply_every == 0:
                return None
            if f.wrong_status_next is not None:
                reply = reply[:2] + bytes([f.wrong_status_next]) + reply[3:]
                f.wrong_status_next = None
            if f.corrupt_next_replies > 0:
                f.corrupt_next_replies -= 1
                reply = reply[:1] + bytes([reply[1] ^ 0x5A]) + reply[2:]
        if f.latency > 0:
            time.sleep(f.latency)
        return reply

    def _dispatch(self, tg: bytes, t: float) -> bytes | None:
        if len(tg) < 2:
            return None
        kind, op = tg[0], tg[1]
        if kind in (P.SYSTEM_REPLY, P.SYSTEM_NO_REPLY):
            reply = self._system(op)
            return reply if kind == P.SYSTEM_REPLY else None
        if kind not in (P.DIRECT_REPLY, P.DIRECT_NO_REPLY):
            return None            # 0x02 sent to the brick, or an unknown type: ignored
        wants = kind == P.DIRECT_REPLY
        if op not in REQUEST_LENGTH:
            return bytes([P.REPLY, op, 0xBE]) if wants else None
        need = REQUEST_LENGTH[op]
        if len(tg) != need:
            if self.config.strict_length:
                return self._error(op, 0xBF) if wants else None
            tg = (tg + bytes(need))[:need]
        reply = self._direct(op, tg, t)
        return reply if wants else None

    def _error(self, op: int, status: int) -> bytes:
        length = P.REPLY_LENGTH.get(op, 3)
        return bytes([P.REPLY, op, status]) + bytes(length - 3)

    def _ok(self, op: int, payload: bytes = b"") -> bytes:
        return bytes([P.REPLY, op, 0]) + payload

    def _system(self, op: int) -> bytes | None:
        c = self.config
        if op == P.GETFIRMWAREVERSION:
            return self._ok(op, bytes([c.protocol[1], c.protocol[0], c.firmware[1], c.firmware[0]]))
        if op == P.GETDEVICEINFO:
            name = c.name.encode("ascii")[:14].ljust(15, b"\0")
            return self._ok(op, name + c.address + b"\0" + bytes(4) + struct.pack("<I", 42_000))
        return None                # unknown system opcode: no reply (documented choice)

    def _direct(self, op: int, tg: bytes, t: float) -> bytes:
        if op == P.SETOUTPUTSTATE:
            port, power, mode, reg, turn, run, limit = struct.unpack("<BbBBbBI", tg[2:12])
            ports = range(3) if port == P.PORT_ALL else [port]
            if port != P.PORT_ALL and port >= 3:
                return self._error(op, 0xC0)
            for p in ports:
                o = self.outputs[p]
                o.power, o.mode, o.regulation, o.turn_ratio, o.run_state, o.tacho_limit = \
                    power, mode, reg, turn, run, limit
            return self._ok(op)
        if op == P.SETINPUTMODE:
            port, stype, smode = tg[2], tg[3], tg[4]
            if port >= 4:
                return self._error(op, 0xC0)
            i = self.inputs[port]
            i.valid_at = t + (0.020 if stype != i.sensor_type else 0.001)
            i.sensor_type, i.sensor_mode = stype, smode
            return self._ok(op)
        if op == P.GETOUTPUTSTATE:
            port = tg[2]
            if port >= 3:
                return self._error(op, 0xC0)
            o = self.outputs[port]
            a = self.physics.motor_angle_deg(port)
            return self._ok(op, struct.pack("<BbBBbBIiii", port, o.power, o.mode, o.regulation, o.turn_ratio,
                                            o.run_state, o.tacho_limit, math.floor(a - o.base_tacho),
                                            math.floor(a - o.base_block), math.floor(a - o.base_rotation)))
        if op == P.GETINPUTVALUES:
            port = tg[2]
            if port >= 4:
                return self._error(op, 0xC0)
            return self._ok(op, self._input_payload(port, t))
        if op == P.RESETINPUTSCALEDVALUE:
            port = tg[2]
            if port >= 4:
                return self._error(op, 0xC0)
            self.inputs[port].scaled_offset = self._values(port, t)[1]
            return self._ok(op)
        if op == P.RESETMOTORPOSITION:
            port, relative = tg[2], tg[3]
            if port >= 3:
                return self._error(op, 0xC0)
            a = self.physics.motor_angle_deg(port)
            if relative:
                self.outputs[port].base_block = a
            else:
                self.outputs[port].base_rotation = a
            return self._ok(op)
        if op == 0x21:                      # UPDATERESETCOUNT
            port = tg[2]
            if port >= 3:
                return self._error(op, 0xC0)
            self.outputs[port].base_tacho = self.physics.motor_angle_deg(port)
            return self._ok(op)
        if op == P.GETBATTERYLEVEL:
            return self._ok(op, struct.pack("<H", battery_reading_mv(self.physics.battery_level_mv())))
        if op == P.KEEPALIVE:
            return self._ok(op, struct.pack("<I", self.config.sleep_limit_ms))
        return self._ok(op)                 # PLAYTONE, STOPSOUNDPLAYBACK

    # -- sensors ----------------------------------------------------------------
    def sensor_on(self, port: int) -> str:
        """What is plugged into input ``port`` (SENSOR_KINDS)."""
        return self.config.sensors.get(port, "gyro" if port == self.config.gyro_port else "none")

    def _raw(self, port: int) -> int:
        i, kind = self.inputs[port], self.sensor_on(port)
        if kind == "gyro":      # the HiTechnic gyro's analog pin: read as a light sensor (its LED pin lit or not:
            #                     the gyro has no LED) or as ANGLE (nxt-python's choice)
            return self.physics.gyro_counts() if i.sensor_type in (
                P.SENSOR_LIGHT_INACTIVE, P.SENSOR_LIGHT_ACTIVE, P.SENSOR_ANGLE) else EMPTY_PORT_RAW
        if kind == "touch_pressed":
            return TOUCH_PRESSED_RAW
        if kind == "light":     # the LED on pin 5 lights with type LIGHT_ACTIVE only
            return LIGHT_LED_RAW if i.sensor_type == P.SENSOR_LIGHT_ACTIVE else LIGHT_AMBIENT_RAW
        return EMPTY_PORT_RAW   # nothing, or a touch sensor not pressed

    def _values(self, port: int, t: float) -> tuple[int, int]:
        i = self.inputs[port]
        raw = self._raw(port)
        if i.sensor_type in (P.SENSOR_LIGHT_INACTIVE, P.SENSOR_LIGHT_ACTIVE):
            normalized = int(min(1023, max(0, 1023 - (raw - 200) * 100 / 68)))
        else:
            normalized = raw
        return raw, normalized

    def _input_payload(self, port: int, t: float) -> bytes:
        i = self.inputs[port]
        raw, normalized = self._values(port, t)
        scaled = normalized - i.scaled_offset
        return struct.pack("<BBBBBHHhh", port, 1 if t >= i.valid_at else 0, 0, i.sensor_type, i.sensor_mode,
                           raw, normalized, max(-32768, min(32767, scaled)), normalized)
