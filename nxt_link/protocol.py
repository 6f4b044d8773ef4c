"""NXT direct and system commands: byte-exact encoding and strict decoding.

Layout facts: ../shared/reference/nxt-direct-commands.md, sections 2-4.
All multi-byte fields little-endian; a request is [type][opcode][payload],
a reply is [0x02][opcode echo][status][payload].
"""
from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass

from .errors import InvalidRequest, ProtocolError, status_error

DIRECT_REPLY, DIRECT_NO_REPLY, SYSTEM_REPLY, SYSTEM_NO_REPLY, REPLY = 0x00, 0x80, 0x01, 0x81, 0x02
MAX_TELEGRAM = 64

PLAYTONE, SETOUTPUTSTATE, SETINPUTMODE, GETOUTPUTSTATE, GETINPUTVALUES = 0x03, 0x04, 0x05, 0x06, 0x07
RESETINPUTSCALEDVALUE, RESETMOTORPOSITION, GETBATTERYLEVEL, KEEPALIVE = 0x08, 0x0A, 0x0B, 0x0D
GETFIRMWAREVERSION, GETDEVICEINFO = 0x88, 0x9B

# reply lengths, whole telegram (section 3)
REPLY_LENGTH = {PLAYTONE: 3, SETOUTPUTSTATE: 3, SETINPUTMODE: 3, GETOUTPUTSTATE: 25, GETINPUTVALUES: 16,
                RESETINPUTSCALEDVALUE: 3, RESETMOTORPOSITION: 3, GETBATTERYLEVEL: 5, KEEPALIVE: 7,
                GETFIRMWAREVERSION: 7, GETDEVICEINFO: 33}
SYSTEM_OPCODES = {GETFIRMWAREVERSION, GETDEVICEINFO}

# output modes / regulation / run state (section 4)
MOTORON, BRAKE, REGULATED = 0x01, 0x02, 0x04
REGULATION_IDLE = 0
RUN_IDLE, RUN_RAMPUP, RUN_RUNNING, RUN_RAMPDOWN = 0x00, 0x10, 0x20, 0x40
PORT_A, PORT_B, PORT_C, PORT_ALL = 0, 1, 2, 0xFF
SENSOR_ANGLE, SENSOR_LIGHT_ACTIVE, SENSOR_LIGHT_INACTIVE, MODE_RAW = 0x04, 0x05, 0x06, 0x00


# --------------------------------------------------------------------------- requests
def _check_u8(name: str, v: int) -> None:
    if not isinstance(v, int) or not 0 <= v <= 0xFF:
        raise InvalidRequest(f"{name} must be an integer 0..255; got {v!r}")


def set_output_state(port: int, power: int, mode: int, regulation: int = REGULATION_IDLE, turn_ratio: int = 0,
                     run_state: int = RUN_RUNNING, tacho_limit: int = 0, reply: bool = False) -> bytes:
    _check_u8("port", port)
    if not -100 <= power <= 100:
        raise InvalidRequest(f"power must be within -100..100; got {power}")
    return struct.pack("<BBBbBBbBI", DIRECT_REPLY if reply else DIRECT_NO_REPLY, SETOUTPUTSTATE, port, power,
                       mode, regulation, turn_ratio, run_state, tacho_limit)


def set_input_mode(port: int, sensor_type: int, sensor_mode: int, reply: bool = True) -> bytes:
    return bytes([DIRECT_REPLY if reply else DIRECT_NO_REPLY, SETINPUTMODE, port, sensor_type, sensor_mode])


def get_output_state(port: int) -> bytes:
    return bytes([DIRECT_REPLY, GETOUTPUTSTATE, port])


def get_input_values(port: int) -> bytes:
    return bytes([DIRECT_REPLY, GETINPUTVALUES, port])


def reset_input_scaled_value(port: int, reply: bool = True) -> bytes:
    return bytes([DIRECT_REPLY if reply else DIRECT_NO_REPLY, RESETINPUTSCALEDVALUE, port])


def reset_motor_position(port: int, relative: bool, reply: bool = True) -> bytes:
    return bytes([DIRECT_REPLY if reply else DIRECT_NO_REPLY, RESETMOTORPOSITION, port, 1 if relative else 0])


def get_battery_level() -> bytes:
    return bytes([DIRECT_REPLY, GETBATTERYLEVEL])


def keep_alive(reply: bool = True) -> bytes:
    return bytes([DIRECT_REPLY if reply else DIRECT_NO_REPLY, KEEPALIVE])


def get_firmware_version() -> bytes:
    return bytes([SYSTEM_REPLY, GETFIRMWAREVERSION])


def get_device_info() -> bytes:
    return bytes([SYSTEM_REPLY, GETDEVICEINFO])


# --------------------------------------------------------------------------- replies
@dataclass(frozen=True)
class OutputState:
    port: int
    power: int
    mode: int
    regulation: int
    turn_ratio: int
    run_state: int
    tacho_limit: int
    tacho_count: int
    block_tacho_count: int
    rotation_count: int


@dataclass(frozen=True)
class InputValues:
    port: int
    valid: bool
    calibrated: bool
    sensor_type: int
    sensor_mode: int
    raw: int
    normalized: int
    scaled: int
    calibrated_value: int


@dataclass(frozen=True)
class FirmwareVersion:
    protocol: tuple[int, int]   # (major, minor)
    firmware: tuple[int, int]


@dataclass(frozen=True)
class DeviceInfo:
    name: str
    address: str
    signal_strength: int
    free_flash: int


def check_reply(data: bytes, opcode: int) -> bytes:
    """Strict framing checks; raises the brick's status as a typed error. Returns the payload."""
    data = bytes(data)
    expected = REPLY_LENGTH.get(opcode)
    if expected is None:
        raise ProtocolError(f"no reply layout known for opcode 0x{opcode:02X}")
    if len(data) < 3:
        raise ProtocolError(f"reply to opcode 0x{opcode:02X} is {len(data)} bytes; at least 3 expected")
    if data[0] != REPLY:
        raise ProtocolError(f"reply telegram type is 0x{data[0]:02X}; 0x02 expected")
    if data[1] != opcode:
        raise ProtocolError(f"reply echoes opcode 0x{data[1]:02X}; 0x{opcode:02X} expected")
    status = data[2]
    # the firmware pads error replies to full length, except 0xBE (3 bytes)
    if status != 0:
        if len(data) not in (3, expected):
            raise ProtocolError(f"reply to opcode 0x{opcode:02X} is {len(data)} bytes; {expected} expected")
        raise status_error(opcode, status, opcode in SYSTEM_OPCODES)
    if len(data) != expected:
        raise ProtocolError(f"reply to opcode 0x{opcode:02X} is {len(data)} bytes; {expected} expected")
    return data[3:]


def decode_status(data: bytes, opcode: int) -> None:
    check_reply(data, opcode)


def decode_output_state(data: bytes) -> OutputState:
    return OutputState(*struct.unpack("<BbBBbBIiii", check_reply(data, GETOUTPUTSTATE)))


def decode_input_values(data: bytes) -> InputValues:
    port, valid, cal, st, sm, raw, norm, scaled, calv = struct.unpack("<BBBBBHHhh", check_reply(data, GETINPUTVALUES))
    return InputValues(port, bool(valid), bool(cal), st, sm, raw, norm, scaled, calv)


def decode_battery_level(data: bytes) -> int:
    (mv,) = struct.unpack("<H", check_reply(data, GETBATTERYLEVEL))
    return int(mv)


def decode_keep_alive(data: bytes) -> int:
    (ms,) = struct.unpack("<I", check_reply(data, KEEPALIVE))
    return int(ms)


def decode_firmware_version(data: bytes) -> FirmwareVersion:
    pmin, pmaj, fmin, fmaj = check_reply(data, GETFIRMWAREVERSION)
    return FirmwareVersion((pmaj, pmin), (fmaj, fmin))


def decode_device_info(data: bytes) -> DeviceInfo:
    payload = check_reply(data, GETDEVICEINFO)
    name = payload[0:15].split(b"\0", 1)[0].decode("ascii", errors="replace")
    address = ":".join(f"{b:02X}" for b in payload[15:21])
    (signal,) = struct.unpack("<I", payload[22:26])
    (free,) = struct.unpack("<I", payload[26:30])
    return DeviceInfo(name, address, int(signal), int(free))


Decoded = OutputState | InputValues | FirmwareVersion | DeviceInfo | int | None
DECODERS: dict[int, Callable[[bytes], Decoded]] = {
    GETOUTPUTSTATE: decode_output_state, GETINPUTVALUES: decode_input_values,
    GETBATTERYLEVEL: decode_battery_level, KEEPALIVE: decode_keep_alive,
    GETFIRMWAREVERSION: decode_firmware_version, GETDEVICEINFO: decode_device_info}


def decode(data: bytes, opcode: int) -> Decoded:
    """Decode the reply to ``opcode``; status-only replies decode to None."""
    fn = DECODERS.get(opcode)
    if fn is None:
        decode_status(data, opcode)
        return None
    return fn(data)

