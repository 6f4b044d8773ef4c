"""Typed errors of the NXT link.  Every error the link raises is an ``NxtError``."""
from __future__ import annotations

DIRECT_STATUS = {
    0x20: "pending communication transaction in progress",
    0x40: "specified mailbox queue is empty",
    0xBD: "request failed (i.e. specified file not found)",
    0xBE: "unknown command opcode",
    0xBF: "insane packet",
    0xC0: "data contains out-of-range values",
    0xDD: "communication bus error",
    0xDE: "no free memory in communication buffer",
    0xDF: "specified channel/connection is not valid",
    0xE0: "specified channel/connection not configured or busy",
    0xEC: "no active program",
    0xED: "illegal size specified",
    0xEE: "illegal mailbox queue ID specified",
    0xEF: "attempted to access invalid field of a structure",
    0xF0: "bad input or output specified",
    0xFB: "insufficient memory available",
    0xFF: "bad arguments",
}
SYSTEM_STATUS = {
    0x81: "no more handles", 0x82: "no space", 0x83: "no more files", 0x84: "end of file expected",
    0x85: "end of file", 0x86: "not a linear file", 0x87: "file not found", 0x88: "handle already closed",
    0x89: "no linear space", 0x8A: "undefined error", 0x8B: "file is busy", 0x8C: "no write buffers",
    0x8D: "append not possible", 0x8E: "file is full", 0x8F: "file exists", 0x90: "module not found",
    0x91: "out of boundary", 0x92: "illegal file name", 0x93: "illegal handle",
}


class NxtError(Exception):
    """Base of every error of nxt_link."""


class InvalidRequest(NxtError, ValueError):
    """A request refused before it is sent: a port, power or count outside what the protocol allows."""


class ProtocolError(NxtError):
    """A telegram that does not decode: wrong length, wrong type or opcode echo, unknown status."""


class BrickStatusError(NxtError):
    """The brick answered with a non-zero status; ``code`` and ``meaning`` say which."""

    def __init__(self, opcode: int, code: int, meaning: str) -> None:
        self.opcode, self.code, self.meaning = opcode, code, meaning
        super().__init__(f"brick refused opcode 0x{opcode:02X}: status 0x{code:02X} ({meaning})")


class OutOfRangeError(BrickStatusError):
    """Status 0xC0: a bad port or value."""


class UnknownOpcodeError(BrickStatusError):
    """Status 0xBE: the firmware does not know the opcode."""


class LinkTimeout(NxtError):
    """No reply within the timeout (a dropped reply, a stalled brick)."""


class LinkLost(NxtError):
    """The brick is gone (unplugged, or the USB device failed)."""


class NotFound(NxtError):
    """No brick matches."""


def status_error(opcode: int, code: int, system: bool) -> BrickStatusError:
    table = SYSTEM_STATUS if system else DIRECT_STATUS
    if code not in table:
        raise ProtocolError(f"reply to opcode 0x{opcode:02X} has unknown status 0x{code:02X}")
    cls = {0xC0: OutOfRangeError, 0xBE: UnknownOpcodeError}.get(code, BrickStatusError) if not system \
        else BrickStatusError
    return cls(opcode, code, table[code])
