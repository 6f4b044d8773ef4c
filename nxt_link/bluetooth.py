"""Bluetooth (RFCOMM/SPP) transport: the same telegrams, each prefixed by a 2-byte little-endian length.

It works over any connected byte stream with ``send``/``recv`` (an RFCOMM
socket: ``socket.socket(AF_BLUETOOTH, SOCK_STREAM, BTPROTO_RFCOMM)`` connected
to (address, 1)), so it needs no extra dependency.  Bluetooth round trips are
30-150 ms (reference, section 1): fine for `nxt info`, too slow to balance.
"""
from __future__ import annotations

import socket
import struct
import threading
from typing import TYPE_CHECKING

from .errors import LinkLost, LinkTimeout, ProtocolError
from .transport import MAX_TELEGRAM, check_outgoing

if TYPE_CHECKING:
    from .emulator import EmulatedBrick


class BluetoothTransport:
    def __init__(self, sock: socket.socket, timeout_s: float = 1.0) -> None:
        self.sock = sock
        self.sock.settimeout(timeout_s)
        self.lock = threading.Lock()
        self._open = True

    @property
    def connected(self) -> bool:
        return self._open

    @classmethod
    def connect_rfcomm(cls, address: str, channel: int = 1, timeout_s: float = 2.0) -> BluetoothTransport:
        if not hasattr(socket, "AF_BLUETOOTH"):
            raise LinkLost("this Python has no Bluetooth socket support")
        s = socket.socket(socket.AF_BLUETOOTH, socket.SOCK_STREAM, socket.BTPROTO_RFCOMM)
        s.settimeout(timeout_s)
        try:
            s.connect((address, channel))
        except OSError as exc:
            s.close()
            raise LinkLost(f"could not connect to {address}: {exc}") from exc
        return cls(s, timeout_s)

    def connect(self) -> None:
        if not self._open:
            raise LinkLost("the Bluetooth socket is closed")

    def close(self) -> None:
        if self._open:
            try:
                self.sock.close()
            except OSError:
                pass
        self._open = False

    def send(self, telegram: bytes) -> None:
        check_outgoing(telegram, self.sock if self._open else None)
        try:
            self.sock.sendall(struct.pack("<H", len(telegram)) + telegram)
        except TimeoutError as exc:
            raise LinkTimeout("Bluetooth write timed out") from exc
        except OSError as exc:
            raise LinkLost(f"Bluetooth link lost: {exc}") from exc

    def receive(self) -> bytes:
        (length,) = struct.unpack("<H", self._read_exactly(2))
        if not 3 <= length <= MAX_TELEGRAM:
            raise ProtocolError(f"Bluetooth length prefix {length} is outside 3..{MAX_TELEGRAM}")
        return self._read_exactly(length)

    def request(self, telegram: bytes) -> bytes:
        with self.lock:
            self.send(telegram)
            return self.receive()

    def _read_exactly(self, n: int) -> bytes:
        if not self._open:
            raise LinkLost("not connected")
        buf = b""
        while len(buf) < n:
            try:
                chunk = self.sock.recv(n - len(buf))
            except TimeoutError as exc:
                raise LinkTimeout("no reply over Bluetooth within the timeout") from exc
            except OSError as exc:
                raise LinkLost(f"Bluetooth link lost: {exc}") from exc
            if not chunk:
                raise LinkLost("the Bluetooth peer closed the link")
            buf += chunk
        return buf


def serve_emulated_brick(sock: socket.socket, brick: EmulatedBrick) -> None:
    """Answer length-prefixed telegrams from ``sock`` with ``brick`` until the peer closes (tests, demos)."""
    from .emulator import Unplugged
    try:
        while True:
            head = sock.recv(2)
            if len(head) < 2:
                return
            (length,) = struct.unpack("<H", head)
            body = b""
            while len(body) < length:
                chunk = sock.recv(length - len(body))
                if not chunk:
                    return
                body += chunk
            reply = brick.handle(body)
            if reply is not None:
                sock.sendall(struct.pack("<H", len(reply)) + reply)
    except (OSError, Unplugged):
        return
    finally:
        sock.close()
