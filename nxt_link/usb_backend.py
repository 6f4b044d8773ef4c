"""A pyusb backend whose devices are emulated NXT bricks.

``usb.core.find(idVendor=0x0694, idProduct=0x0002, backend=EmulatedUsbBackend([brick]))``
finds them, and the real transport code runs unchanged on top: descriptors,
configuration, interface claim, bulk OUT 0x01 / bulk IN 0x82 with 64-byte
packets, string descriptors (the serial number is the Bluetooth address), and
timeouts raised as ``usb.core.USBTimeoutError``.  A dropped reply becomes a
timeout; an unplugged (or asleep) brick is off the bus and fails every call with
``USBError`` (errno ENODEV).

One program at a time holds a brick's interface, as the host's kernel enforces:
``set_configuration`` and ``claim_interface`` fail BUSY (errno 16) while another
holds it.  ``UsbHostFaults`` adds what a real host does that an emulated bus
would not (nxt_link/usb_host.py lists them): a device file this user may not
open (EACCES), Windows without a WinUSB driver (ENOSYS), a reset that
re-enumerates the device (Windows); and ``bootloaders`` puts bricks in
firmware-update mode on the bus (Atmel's SAM-BA, 03eb:6124).
"""
from __future__ import annotations

import array
import collections
import errno
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import usb.backend
import usb.core

from .emulator import EmulatedBrick, Unplugged
from .usb_host import PRODUCT_NXT, PRODUCT_SAMBA, VENDOR_ATMEL, VENDOR_LEGO

EP_OUT, EP_IN = 0x01, 0x82
_LIBUSB_CODE = {errno.EACCES: (-3, "Access denied (insufficient permissions)"), errno.EBUSY: (-6, "Resource busy"),
                errno.ENOSYS: (-12, "Operation not supported or unimplemented on this platform"),
                errno.ENODEV: (-4, "No such device (it may have been disconnected)")}


def _usb_error(code: int) -> usb.core.USBError:
    """The USBError libusb-1.0's pyusb backend raises for errno ``code`` (its message and libusb error code)."""
    libusb, text = _LIBUSB_CODE[code]
    return usb.core.USBError(text, libusb, code)


@dataclass
class UsbHostFaults:
    """What a real host does to a brick that the emulated bus would not."""

    open_errno: int | None = None          # EACCES: Linux without the udev rule; ENOSYS: Windows without WinUSB
    reset_reenumerates: bool = False       # Windows: a reset makes the device come back as a new one
    reenumerate_delay: float = 0.3         # s before it is back on the bus


class _Desc:
    def __init__(self, **fields: Any) -> None:
        self.__dict__.update(fields)


class _Handle:
    def __init__(self, dev: _EmulatedDevice) -> None:
        self.dev = dev


class _EmulatedDevice:
    def __init__(self, brick: EmulatedBrick | None, address: int, visible_from: float = 0.0) -> None:
        self.brick = brick                  # None: a brick in firmware-update mode (the SAM-BA boot loader)
        self.address = address
        self.replies: collections.deque[bytes] = collections.deque()
        self.cond = threading.Condition()
        self.configuration = 0
        self.claimed: set[int] = set()
        self.open = False
        self.stale = False                  # re-enumerated: this device object (and its handle) is dead
        self.visible_from = visible_from    # time.monotonic() from which it is on the bus


def _no_device() -> usb.core.USBError:
    return _usb_error(errno.ENODEV)


class EmulatedUsbBackend(usb.backend.IBackend):  # type: ignore[misc, unused-ignore]  # pyusb is untyped
    """pyusb ``IBackend`` over a list of ``EmulatedBrick``s (and ``bootloaders`` bricks in firmware-update mode)."""

    description = "an emulated USB bus (nxt_link.usb_backend: the brick and its robot are simulated)"

    def __init__(self, bricks: list[EmulatedBrick], host: UsbHostFaults | None = None, bootloaders: int = 0) -> None:
        self.devices = [_EmulatedDevice(b, i + 2) for i, b in enumerate(bricks)]
        self.devices += [_EmulatedDevice(None, len(bricks) + i + 2) for i in range(bootloaders)]
        self.host = host or UsbHostFaults()
        self._lock = threading.Lock()

    # -- enumeration and descriptors ------------------------------------------
    def enumerate_devices(self) -> Iterator[_EmulatedDevice]:
        now = time.monotonic()
        with self._lock:
            devices = list(self.devices)
        return iter([d for d in devices if not d.stale and now >= d.visible_from
                     and (d.brick is None or _present(d.brick))])

    def get_parent(self, dev: Any) -> Any:
        return None

    def get_device_descriptor(self, dev: Any) -> Any:
        if dev.brick is None:              # the SAM-BA boot loader: a CDC serial device of Atmel's
            return _Desc(bLength=18, bDescriptorType=1, bcdUSB=0x0200, bDeviceClass=2, bDeviceSubClass=0,
                         bDeviceProtocol=0, bMaxPacketSize0=8, idVendor=VENDOR_ATMEL, idProduct=PRODUCT_SAMBA,
                         bcdDevice=0x0110, iManufacturer=0, iProduct=0, iSerialNumber=0, bNumConfigurations=1,
                         address=dev.address, bus=1, port_number=dev.address, port_numbers=(dev.address,), speed=2)
        return _Desc(bLength=18, bDescriptorType=1, bcdUSB=0x0200, bDeviceClass=0, bDeviceSubClass=0,
                     bDeviceProtocol=0, bMaxPacketSize0=8, idVendor=VENDOR_LEGO, idProduct=PRODUCT_NXT,
                     bcdDevice=0x0000, iManufacturer=1, iProduct=2, iSerialNumber=3, bNumConfigurations=1,
                     address=dev.address, bus=1, port_number=dev.address, port_numbers=(dev.address,), speed=2)

    def get_configuration_descriptor(self, dev: Any, config: Any) -> Any:
        if config != 0:
            raise IndexError("configuration index out of range")
        return _Desc(bLength=9, bDescriptorType=2, wTotalLength=32, bNumInterfaces=1, bConfigurationValue=1,
                     iConfiguration=0, bmAttributes=0xC0, bMaxPower=0, extra_descriptors=[])

    def get_interface_descriptor(self, dev: Any, intf: Any, alt: Any, config: Any) -> Any:
        if (intf, alt, config) != (0, 0, 0):
            raise IndexError("interface index out of range")
        return _Desc(bLength=9, bDescriptorType=4, bInterfaceNumber=0, bAlternateSetting=0, bNumEndpoints=2,
                     bInterfaceClass=0xFF, bInterfaceSubClass=0xFF, bInterfaceProtocol=0xFF, iInterface=0,
                     extra_descriptors=[])

    def get_endpoint_descriptor(self, dev: Any, ep: Any, intf: Any, alt: Any, config: Any) -> Any:
        if ep not in (0, 1) or (intf, alt, config) != (0, 0, 0):
            raise IndexError("endpoint index out of range")
        return _Desc(bLength=7, bDescriptorType=5, bEndpointAddress=(EP_OUT, EP_IN)[ep], bmAttributes=0x02,
                     wMaxPacketSize=64, bInterval=0, bRefresh=0, bSynchAddress=0, extra_descriptors=[])

    # -- device handle ----------------------------------------------------------
    def _live(self, dev: _EmulatedDevice) -> None:
        if dev.stale or dev.brick is None or dev.brick.unplugged:
            raise _no_device()

    def open_device(self, dev: _EmulatedDevice) -> _Handle:
        if dev.stale or (dev.brick is not None and not _present(dev.brick)):
            raise _no_device()
        if self.host.open_errno is not None:
            raise _usb_error(self.host.open_errno)
        if dev.brick is None:                  # (the boot loader is a serial device: not ours to open)
            raise _usb_error(errno.EBUSY)
        dev.open = True
        return _Handle(dev)

    def close_device(self, dev_handle: _Handle) -> None:
        self._release(dev_handle.dev)
        dev_handle.dev.open = False

    def set_configuration(self, dev_handle: _Handle, config_value: Any) -> None:
        self._live(dev_handle.dev)
        if _held_by_another(dev_handle.dev):   # the kernel refuses a new configuration while another claims it
            raise _usb_error(errno.EBUSY)
        dev_handle.dev.configuration = config_value

    def get_configuration(self, dev_handle: _Handle) -> int:
        self._live(dev_handle.dev)
        return dev_handle.dev.configuration

    def set_interface_altsetting(self, dev_handle: _Handle, intf: Any, altsetting: Any) -> None:
        self._live(dev_handle.dev)

    def claim_interface(self, dev_handle: _Handle, intf: Any) -> None:
        dev = dev_handle.dev
        self._live(dev)
        assert dev.brick is not None
        if not _claim(dev.brick, dev):
            raise _usb_error(errno.EBUSY)
        dev.claimed.add(intf)

    def release_interface(self, dev_handle: _Handle, intf: Any) -> None:
        dev_handle.dev.claimed.discard(intf)
        if not dev_handle.dev.claimed:
            self._release(dev_handle.dev)

    def _release(self, dev: _EmulatedDevice) -> None:
        if dev.brick is not None:
            try:
                _unclaim(dev.brick, dev)
            except Unplugged:
                pass

    def reset_device(self, dev_handle: _Handle) -> None:
        dev = dev_handle.dev
        self._live(dev)
        dev.replies.clear()
        if self.host.reset_reenumerates:       # Windows: the device comes back as a new one; this one is dead
            with self._lock:
                dev.stale = True
                self._release(dev)
                self.devices.append(_EmulatedDevice(dev.brick, max(d.address for d in self.devices) + 1,
                                                    time.monotonic() + self.host.reenumerate_delay))

    def clear_halt(self, dev_handle: _Handle, ep: Any) -> None:
        self._live(dev_handle.dev)

    def is_kernel_driver_active(self, dev_handle: _Handle, intf: Any) -> bool:
        return False

    def detach_kernel_driver(self, dev_handle: _Handle, intf: Any) -> None:
        pass

    def attach_kernel_driver(self, dev_handle: _Handle, intf: Any) -> None:
        pass

    # -- transfers ----------------------------------------------------------------
    def bulk_write(self, dev_handle: _Handle, ep: Any, intf: Any, data: Any, timeout: Any) -> int:
        dev = dev_handle.dev
        self._live(dev)
        assert dev.brick is not None
        if ep != EP_OUT:
            raise usb.core.USBError("Pipe error", -9, errno.EPIPE)
        if intf not in dev.claimed:
            raise usb.core.USBError("interface not claimed", -6, errno.EBUSY)
        telegram = bytes(data)
        if len(telegram) > 64:
            raise usb.core.USBError("Overflow: a telegram is one 64-byte packet", -8, errno.EOVERFLOW)
        try:
            reply = dev.brick.handle(telegram)
        except Unplugged:
            raise _no_device() from None
        if reply is not None:
            with dev.cond:
                dev.replies.append(reply)
                dev.cond.notify_all()
        return len(telegram)

    def bulk_read(self, dev_handle: _Handle, ep: Any, intf: Any, buff: Any, timeout: Any) -> int:
        dev = dev_handle.dev
        self._live(dev)
        if ep != EP_IN:
            raise usb.core.USBError("Pipe error", -9, errno.EPIPE)
        deadline = time.monotonic() + (timeout or 1000) / 1000.0
        with dev.cond:
            while not dev.replies:
                remaining = deadline - time.monotonic()
                if dev.stale or dev.brick is None or dev.brick.unplugged:
                    raise _no_device()
                if remaining <= 0:
                    raise usb.core.USBTimeoutError("Operation timed out", -7, errno.ETIMEDOUT)
                dev.cond.wait(min(remaining, 0.05))
            reply = dev.replies.popleft()
        n = min(len(reply), len(buff) * int(buff.itemsize))
        buff[:n] = array.array("B", reply[:n])
        return n

    def ctrl_transfer(self, dev_handle: _Handle, bmRequestType: int, bRequest: int, wValue: int, wIndex: int,
                      data: Any, timeout: int) -> int:
        """Only GET_DESCRIPTOR(STRING): language ids and the three strings."""
        dev = dev_handle.dev
        self._live(dev)
        if bRequest != 0x06 or (wValue >> 8) != 0x03:
            raise usb.core.USBError("Pipe error", -9, errno.EPIPE)
        index = wValue & 0xFF
        assert dev.brick is not None
        if index == 0:
            payload = bytes([4, 3, 0x09, 0x04])
        else:
            text = {1: "LEGO", 2: "NXT", 3: dev.brick.config.address.hex().upper()}.get(index, "")
            enc = text.encode("utf-16-le")
            payload = bytes([2 + len(enc), 3]) + enc
        n = min(len(payload), len(data))
        data[:n] = array.array("B", payload[:n])
        return n


# -- the brick's side of being on the bus: an EmulatedBrick here (its claims held by a device object of a backend:
# one per program), or a RemoteBrick (the brick's own process, which counts claims per connection, as the kernel
# counts them per open device file)
def _present(brick: Any) -> bool:
    present = getattr(brick, "present", None)
    return bool(present()) if present is not None else not brick.unplugged


def _claim(brick: Any, owner: _EmulatedDevice) -> bool:
    claim = getattr(brick, "claim_usb", None)
    return bool(claim(owner)) if claim is not None else True


def _unclaim(brick: Any, owner: _EmulatedDevice) -> None:
    release = getattr(brick, "release_usb", None)
    if release is not None:
        release(owner)


def _held_by_another(dev: _EmulatedDevice) -> bool:
    held = getattr(dev.brick, "usb_held_by_another", None)
    return bool(held(dev)) if held is not None else False

