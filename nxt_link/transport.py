"""The ``Transport`` interface, and the USB transport on pyusb: one telegram per bulk transfer,
lock-step replies.  (The Bluetooth transport is in bluetooth.py.)"""
from __future__ import annotations

import errno
import threading
from typing import Any, Protocol

import usb.core
import usb.util

from .errors import LinkLost, LinkTimeout, NotFound, ProtocolError

VENDOR_LEGO, PRODUCT_NXT = 0x0694, 0x0002
MAX_TELEGRAM = 64


class Transport(Protocol):
    """How a ``Brick`` reaches the firmware: whole telegrams out, whole replies in."""

    @property
    def connected(self) -> bool: ...
    def connect(self) -> None: ...
    def close(self) -> None: ...
    def send(self, telegram: bytes) -> None:
        """One telegram, no reply awaited (reply-less commands)."""
    def receive(self) -> bytes:
        """The next reply telegram."""
    def request(self, telegram: bytes) -> bytes:
        """Send and read its reply, lock-step: one reply-required telegram at a time."""


def find_bricks(backend: Any = None) -> list[Any]:
    """Every NXT on the bus (vendor 0x0694, product 0x0002)."""
    try:
        return list(usb.core.find(find_all=True, idVendor=VENDOR_LEGO, idProduct=PRODUCT_NXT, backend=backend) or [])
    except usb.core.NoBackendError as exc:
        raise NotFound("no USB backend: install libusb-1.0 to reach a real NXT") from exc


class UsbTransport:
    """Send and receive telegrams; ``serial`` picks a brick among several (its BT address)."""

    def __init__(self, backend: Any = None, serial: str | None = None, timeout_ms: int = 200,
                 reset: bool = True) -> None:
        self.backend = backend
        self.serial = serial
        self.timeout_ms = timeout_ms
        self.reset = reset
        self.dev: Any = None
        self.ep_out: Any = None
        self.ep_in: Any = None
        self.lock = threading.Lock()

    @property
    def connected(self) -> bool:
        return self.dev is not None

    def connect(self) -> None:
        bricks = find_bricks(self.backend)
        if self.serial is not None:
            bricks = [d for d in bricks if _serial(d) == self.serial.upper().replace(":", "")]
        if not bricks:
            raise NotFound("no NXT brick found on USB" + (f" with serial {self.serial}" if self.serial else ""))
        dev = bricks[0]
        try:
            if self.reset:
                dev.reset()
            dev.set_configuration()
            intf = dev.get_active_configuration()[(0, 0)]
            usb.util.claim_interface(dev, intf)
            self.ep_out, self.ep_in = intf.endpoints()[0], intf.endpoints()[1]
        except usb.core.USBError as exc:
            raise LinkLost(f"could not configure the brick: {exc}") from exc
        self.dev = dev

    def close(self) -> None:
        if self.dev is not None:
            try:
                usb.util.dispose_resources(self.dev)
            except usb.core.USBError:
                pass
        self.dev = None

    def reconnect(self) -> None:
        self.close()
        self.connect()

    def send(self, telegram: bytes) -> None:
        check_outgoing(telegram, self.dev)
        try:
            self.ep_out.write(telegram, self.timeout_ms)
        except usb.core.USBTimeoutError as exc:
            raise LinkTimeout(f"write timed out after {self.timeout_ms} ms") from exc
        except usb.core.USBError as exc:
            raise self._lost(exc) from exc

    def receive(self) -> bytes:
        if self.dev is None:
            raise LinkLost("not connected")
        try:
            return bytes(self.ep_in.read(MAX_TELEGRAM, self.timeout_ms))
        except usb.core.USBTimeoutError as exc:
            raise LinkTimeout(f"no reply within {self.timeout_ms} ms") from exc
        except usb.core.USBError as exc:
            raise self._lost(exc) from exc

    def request(self, telegram: bytes) -> bytes:
        """Send, then read the reply (lock-step: one reply-required telegram at a time)."""
        with self.lock:
            self.send(telegram)
            return self.receive()

    def _lost(self, exc: usb.core.USBError) -> LinkLost:
        if exc.errno in (errno.ENODEV, errno.EIO, errno.EPIPE) or exc.backend_error_code == -4:
            return LinkLost(f"brick lost: {exc}")
        return LinkLost(f"USB error: {exc}")


def check_outgoing(telegram: bytes, connection: object) -> None:
    """Shared by every transport: one telegram is at most 64 bytes, and needs a connection."""
    if len(telegram) > MAX_TELEGRAM:
        raise ProtocolError(f"telegram is {len(telegram)} bytes; the limit is {MAX_TELEGRAM}")
    if connection is None:
        raise LinkLost("not connected")


def _serial(dev: Any) -> str:
    try:
        return str(dev.serial_number or "").upper()
    except (usb.core.USBError, ValueError):
        return ""

