"""The ``Transport`` interface, and the USB transport on pyusb: one telegram per bulk transfer,
lock-step replies.  (The Bluetooth transport is in bluetooth.py; what real hosts do wrong, usb_host.py.)"""
from __future__ import annotations

import errno
import os
import threading
import time
from typing import Any, Protocol

import usb.core
import usb.util

from .errors import LinkLost, LinkTimeout, ProtocolError
from .usb_host import find_bootloaders, find_nxts, gone, nothing_on_the_bus, serial_of, usb_problem

MAX_TELEGRAM = 64
REFIND_WAIT = 3.0         # s a brick that re-enumerated after a reset has to come back on the bus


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
    """Every NXT on the bus (vendor 0x0694, product 0x0002); ``UsbProblem`` when there is no libusb."""
    return find_nxts(backend)


def normal_serial(serial: str) -> str:
    """A brick's serial as its USB descriptor gives it: its Bluetooth address in upper-case hex, no colons."""
    return serial.upper().replace(":", "").replace("-", "")


def looks_like_serial(text: str) -> bool:
    """A brick's serial (12 hex digits, colons or not), not its name."""
    digits = normal_serial(text)
    return len(digits) == 12 and all(ch in "0123456789ABCDEF" for ch in digits)


class UsbTransport:
    """Send and receive telegrams; ``serial`` picks a brick among several (its BT address).

    ``reset``: reset the device before claiming it, as nxt-python does, to clear a half-done transfer a
    crashed program left; None (the default) resets everywhere but on Windows, where a reset re-enumerates the
    device and kills the handle (libusb-win32, WinUSB).  Where a reset did re-enumerate it anyway, the brick is
    found again on the bus and opened without one."""

    def __init__(self, backend: Any = None, serial: str | None = None, timeout_ms: int = 200,
                 reset: bool | None = None) -> None:
        self.backend = backend
        self.serial = serial
        self.timeout_ms = timeout_ms
        self.reset = (os.name != "nt") if reset is None else reset
        self.dev: Any = None
        self.ep_out: Any = None
        self.ep_in: Any = None
        self.lock = threading.Lock()

    @property
    def connected(self) -> bool:
        return self.dev is not None

    def connect(self) -> None:
        """Find the brick, open, configure and claim it; ``UsbProblem`` saying why not and what to do.

        The configuration is set before the reset: it fails BUSY while another program holds the brick, and
        then nothing resets a device another program is using."""
        dev = self._find()
        serial = serial_of(dev)
        try:
            dev.set_configuration()
            if self.reset:
                dev = self._reset(dev, serial)
                dev.set_configuration()
            intf = dev.get_active_configuration()[(0, 0)]
            usb.util.claim_interface(dev, intf)
            self.ep_out, self.ep_in = intf.endpoints()[0], intf.endpoints()[1]
        except usb.core.USBError as exc:
            usb.util.dispose_resources(dev)
            raise usb_problem(exc, dev) from exc
        self.dev = dev

    def _find(self) -> Any:
        bricks = find_bricks(self.backend)
        if self.serial is not None:
            bricks = [d for d in bricks if serial_of(d) == normal_serial(self.serial)]
        if not bricks:
            raise nothing_on_the_bus(len(find_bootloaders(self.backend)), self.serial)
        return bricks[0]

    def _reset(self, dev: Any, serial: str) -> Any:
        """Reset the device: the same device if its handle still answers after, else the brick as it came back
        on the bus (a reset that re-enumerated it: the old device object is dead)."""
        try:
            dev.reset()
            dev.get_active_configuration()
            return dev
        except usb.core.USBError as exc:
            if gone(exc):
                return self._find_again(serial)
            if exc.errno is None and exc.backend_error_code is None:     # pyusb's "Configuration not set"
                return dev
            raise

    def _find_again(self, serial: str) -> Any:
        """The brick re-enumerated: wait for it on the bus (by its serial, else the only NXT there)."""
        deadline = time.monotonic() + REFIND_WAIT
        while True:
            bricks = find_bricks(self.backend)
            if serial:
                bricks = [d for d in bricks if serial_of(d) == serial]
            if len(bricks) == 1 or (serial and bricks):
                return bricks[0]
            if time.monotonic() >= deadline:
                raise nothing_on_the_bus(len(find_bootloaders(self.backend)), serial or self.serial)
            time.sleep(0.05)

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
