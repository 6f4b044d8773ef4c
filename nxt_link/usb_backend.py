"""A pyusb backend whose devices are emulated NXT bricks.

``usb.core.find(idVendor=0x0694, idProduct=0x0002, backend=EmulatedUsbBackend([brick]))``
finds them, and the real transport code runs unchanged on top: descriptors,
configuration, interface claim, bulk OUT 0x01 / bulk IN 0x82 with 64-byte
packets, string descriptors (the serial number is the Bluetooth address), and
timeouts raised as ``usb.core.USBTimeoutError``.  A dropped reply becomes a
timeout; an unplugged brick fails every call with ``USBError`` (errno ENODEV).
"""
from __future__ import annotations

import array
import collections
import errno
import threading
import time
from collections.abc import Iterator
from typing import Any

import usb.backend
import usb.core

from .emulator import EmulatedBrick, Unplugged

VENDOR_LEGO, PRODUCT_NXT = 0x0694, 0x0002
EP_OUT, EP_IN = 0x01, 0x82


class _Desc:
    def __init__(self, **fields: Any) -> None:
        self.__dict__.update(fields)


class _Handle:
    def __init__(self, dev: _EmulatedDevice) -> None:
        self.dev = dev


class _EmulatedDevice:
    def __init__(self, brick: EmulatedBrick, address: int) -> None:
        self.brick = brick
        self.address = address
        self.replies: collections.deque[bytes] = collections.deque()
        self.cond = threading.Condition()
        self.configuration = 0
        self.claimed: set[int] = set()
        self.open = False


def _no_device() -> usb.core.USBError:
    return usb.core.USBError("No such device (it may have been disconnected)", -4, errno.ENODEV)


class EmulatedUsbBackend(usb.backend.IBackend):  # type: ignore[misc, unused-ignore]  # pyusb is untyped
    """pyusb ``IBackend`` over a list of ``EmulatedBrick``s."""

    def __init__(self, bricks: list[EmulatedBrick]) -> None:
        self.devices = [_EmulatedDevice(b, i + 2) for i, b in enumerate(bricks)]

    # -- enumeration and descriptors ------------------------------------------
    def enumerate_devices(self) -> Iterator[_EmulatedDevice]:
        return iter([d for d in self.devices if not d.brick.unplugged])

    def get_parent(self, dev: Any) -> Any:
        return None

    def get_device_descriptor(self, dev: Any) -> Any:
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
        if dev.brick.unplugged:
            raise _no_device()

    def open_device(self, dev: _EmulatedDevice) -> _Handle:
        self._live(dev)
        dev.open = True
        return _Handle(dev)

    def close_device(self, dev_handle: _Handle) -> None:
        dev_handle.dev.open = False

    def set_configuration(self, dev_handle: _Handle, config_value: Any) -> None:
        self._live(dev_handle.dev)
        dev_handle.dev.configuration = config_value

    def get_configuration(self, dev_handle: _Handle) -> int:
        self._live(dev_handle.dev)
        return dev_handle.dev.configuration

    def set_interface_altsetting(self, dev_handle: _Handle, intf: Any, altsetting: Any) -> None:
        self._live(dev_handle.dev)

    def claim_interface(self, dev_handle: _Handle, intf: Any) -> None:
        self._live(dev_handle.dev)
        dev_handle.dev.claimed.add(intf)

    def release_interface(self, dev_handle: _Handle, intf: Any) -> None:
        dev_handle.dev.claimed.discard(intf)

    def reset_device(self, dev_handle: _Handle) -> None:
        self._live(dev_handle.dev)
        dev_handle.dev.replies.clear()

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
                if dev.brick.unplugged:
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
        if index == 0:
            payload = bytes([4, 3, 0x09, 0x04])
        else:
            text = {1: "LEGO", 2: "NXT", 3: dev.brick.config.address.hex().upper()}.get(index, "")
            enc = text.encode("utf-16-le")
            payload = bytes([2 + len(enc), 3]) + enc
        n = min(len(payload), len(data))
        data[:n] = array.array("B", payload[:n])
        return n
