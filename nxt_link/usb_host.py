"""The host's side of USB for an NXT: which libusb pyusb uses, what is on the bus, who holds a brick, and every
failure a real host gives, as a ``UsbProblem`` that says its cause and its fix in words for this operating system.

What real hosts do (nxt-python's and pyusb's issue trackers):
- no libusb at all: pyusb's ``NoBackendError`` (nxt-python #203, #178: Windows and macOS ship none);
- Linux lists the brick but refuses to open it without a udev rule: libusb's ACCESS, errno 13;
- another program holding the interface makes ``set_configuration`` and ``claim_interface`` fail BUSY, errno 16
  (the Linux kernel refuses a configuration change while another process has an interface claimed);
- Windows without a WinUSB (or libusbK) driver bound to the brick: NOT_SUPPORTED, errno 38 ("Operation not
  supported or unimplemented on this platform"): LEGO's own Fantom driver is not one libusb can use;
- a USB reset on Windows re-enumerates the device and the handle is dead (nxt-python #33, #182: it skips the
  reset there);
- a brick in firmware-update mode ticks and is Atmel's SAM-BA boot loader on the bus (03eb:6124), not an NXT.
"""
from __future__ import annotations

import errno
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import usb.core

from .errors import NotFound, NxtError

VENDOR_LEGO, PRODUCT_NXT = 0x0694, 0x0002
VENDOR_ATMEL, PRODUCT_SAMBA = 0x03EB, 0x6124      # the AT91SAM7's boot loader: an NXT in firmware-update mode

UDEV_RULE_FILE = "/etc/udev/rules.d/70-nxt-balance.rules"   # before 73-seat-late.rules, which applies uaccess
UDEV_RULE = (
    "# nxt-balance: a LEGO Mindstorms NXT on USB may be opened by the user logged in at the machine (uaccess)\n"
    "# and by the members of the plugdev group (a login over SSH has no seat: add yourself to plugdev)\n"
    f'SUBSYSTEM=="usb", ATTR{{idVendor}}=="{VENDOR_LEGO:04x}", ATTR{{idProduct}}=="{PRODUCT_NXT:04x}", '
    'MODE="0660", GROUP="plugdev", TAG+="uaccess"\n'
)
UDEV_INSTALL = (f"nxt-balance nxt udev-rule | sudo tee {UDEV_RULE_FILE} && sudo udevadm control --reload-rules "
                "&& sudo udevadm trigger")

HOLDERS = ("BricxCC, NeXTTool, LEGO MINDSTORMS NXT (NXT-G), an nxt-python script or nxt-server, NBC/NXC's "
           "t2n, or a second nxt-balance serve")


class UsbProblem(NxtError):
    """A link of the USB chain that fails: ``link`` names it (backend, bus, open, claim, firmware), ``summary``
    what is seen, ``cause`` why, ``fix`` what to do; ``detail`` the host's own words (libusb's message)."""

    def __init__(self, link: str, summary: str, cause: str, fix: str, detail: str = "") -> None:
        self.link, self.summary, self.cause, self.fix, self.detail = link, summary, cause, fix, detail
        super().__init__(f"{summary}: {cause} Fix: {fix}" + (f" ({detail})" if detail else ""))

    def as_dict(self) -> dict[str, str]:
        return {"link": self.link, "problem": self.summary, "cause": self.cause, "fix": self.fix,
                "detail": self.detail}

    def __reduce__(self) -> tuple[type[UsbProblem], tuple[str, str, str, str, str]]:
        return type(self), (self.link, self.summary, self.cause, self.fix, self.detail)   # crosses processes


class BrickNotFound(UsbProblem, NotFound):
    """No NXT on the bus (or none with the serial asked for)."""


def host_platform() -> str:
    """linux, macos or windows: the words of a fix depend on it."""
    if sys.platform.startswith("win"):
        return "windows"
    return "macos" if sys.platform == "darwin" else "linux"


# -------------------------------------------------------------------------------------------- the backend
def system_backend() -> Any | None:
    """The pyusb backend for a real brick: the system's libusb-1.0 (or libusb-0.1, OpenUSB), else the copy the
    libusb-package wheel carries (a dependency on Windows and macOS, which ship none); None when there is none."""
    import usb.backend.libusb0
    import usb.backend.libusb1
    import usb.backend.openusb
    for module in (usb.backend.libusb1, usb.backend.libusb0, usb.backend.openusb):
        backend = module.get_backend()
        if backend is not None:
            return backend
    try:
        import libusb_package  # type: ignore[import-not-found, unused-ignore]
    except ImportError:
        return None
    found: Any = libusb_package.get_libusb1_backend()
    return found


def describe_backend(backend: Any) -> str:
    """Which libusb a backend is, in words."""
    own = getattr(backend, "description", None)
    if isinstance(own, str):
        return own
    module = type(backend).__module__
    known = {"usb.backend.libusb1": "libusb-1.0 (pyusb's libusb1 backend)",
             "usb.backend.libusb0": "libusb-0.1 / libusb-win32 (pyusb's libusb0 backend)",
             "usb.backend.openusb": "OpenUSB (pyusb's openusb backend)"}
    return known.get(module, f"{module}.{type(backend).__name__}")


def no_backend(platform: str | None = None) -> UsbProblem:
    way = {
        "linux": "install libusb-1.0 from your distribution: `sudo apt install libusb-1.0-0` (Debian, Ubuntu, "
                 "Raspberry Pi OS), `sudo dnf install libusb1` (Fedora) or `sudo pacman -S libusb` (Arch)",
        "macos": "`brew install libusb` (Homebrew), or `pip install libusb-package` into nxt-balance's environment",
        "windows": "`pip install libusb-package` into nxt-balance's environment (it carries libusb-1.0's DLL), and "
                   "give the brick a driver libusb can use (see the open step: Zadig, WinUSB)",
    }[platform or host_platform()]
    return UsbProblem("backend", "no USB library", "pyusb found no libusb to talk to USB devices with.", way + ".")


# -------------------------------------------------------------------------------------------- the bus
def find_nxts(backend: Any) -> list[Any]:
    """Every NXT on the bus (LEGO's vendor id, the NXT's product id); ``UsbProblem`` when there is no libusb."""
    return _find(backend, VENDOR_LEGO, PRODUCT_NXT)


def find_bootloaders(backend: Any) -> list[Any]:
    """Every brick in firmware-update mode: the SAM-BA boot loader of its processor, ticking."""
    return _find(backend, VENDOR_ATMEL, PRODUCT_SAMBA)


def _find(backend: Any, vendor: int, product: int) -> list[Any]:
    if backend is None:
        backend = system_backend()
        if backend is None:
            raise no_backend()
    try:
        return list(usb.core.find(find_all=True, idVendor=vendor, idProduct=product, backend=backend) or [])
    except usb.core.NoBackendError as exc:
        raise no_backend() from exc


def nothing_on_the_bus(bootloaders: int, serial: str | None = None) -> BrickNotFound:
    if bootloaders:
        return BrickNotFound(
            "bus", "a brick in firmware-update mode",
            f"{bootloaders} device(s) on USB are the NXT's boot loader (Atmel SAM-BA, 03eb:6124), not an NXT: the "
            "brick ticks and its screen is blank when its firmware was erased or the reset button was held.",
            "flash LEGO's firmware again (1.31): the LEGO MINDSTORMS NXT software (Tools > Update NXT Firmware), "
            "NeXTTool (`NeXTTool /COM=usb -firmware=LEGO_MINDSTORMS_NXT_Firmware_V1.31.rfw`), or libnxt's "
            "`fwflash LEGO_MINDSTORMS_NXT_Firmware_V1.31.rfw` on Linux; then the brick starts as an NXT.")
    which = f" with serial {serial}" if serial else ""
    return BrickNotFound(
        "bus", f"no NXT on USB{which}",
        "no device with LEGO's NXT ids (0694:0002) is on the bus" + (" with that serial (its Bluetooth address)"
                                                                     if serial else "") + ".",
        "plug the brick in with its USB cable (the port at its top), turn it on with the orange button, and wait "
        "for its menu; a brick that turned itself off (its sleep timer) needs the orange button again"
        + ("; `nxt-balance doctor` lists the bricks it sees" if serial else "") + ".")


# -------------------------------------------------------------------------------------------- open and claim
_GONE = (errno.ENODEV, errno.ENOENT)     # libusb's NO_DEVICE and NOT_FOUND: unplugged, or re-enumerated


def gone(exc: usb.core.USBError) -> bool:
    """The device the handle was for is no longer there (unplugged, or re-enumerated after a reset)."""
    return exc.errno in _GONE or exc.backend_error_code in (-4, -5)


def usb_problem(exc: usb.core.USBError, device: Any = None, platform: str | None = None) -> UsbProblem:
    """What a libusb error while opening or claiming a brick means, and what to do."""
    platform = platform or host_platform()
    detail = f"[Errno {exc.errno}] {exc.strerror}" if exc.errno is not None else str(exc)
    if exc.errno == errno.EACCES or exc.backend_error_code == -3:
        return permission(platform, detail, device)
    if exc.errno == errno.EBUSY or exc.backend_error_code == -6:
        return busy(detail, device)
    if exc.errno == errno.ENOSYS or exc.backend_error_code == -12 or (
            platform == "windows" and exc.errno is None):      # libusb-win32's "could not set config 1"
        return no_driver(platform, detail)
    if gone(exc):
        return UsbProblem("open", "the brick went away while connecting",
                          "it was unplugged, turned off, or came back as a new device after a reset.",
                          "check the cable and that the brick is on, then try again.", detail)
    return UsbProblem("open", "the brick could not be opened", "libusb refused it with an error of its own.",
                      "unplug the brick, turn it off and on, plug it in again and try again.", detail)


def permission(platform: str, detail: str = "", device: Any = None) -> UsbProblem:
    where = f" (bus {device.bus:03d} device {device.address:03d})" if _located(device) else ""
    if platform == "linux":
        return UsbProblem(
            "open", f"not allowed to open the NXT{where}",
            "Linux lists the brick but gives its device file to root only: no udev rule grants it to you.",
            f"install the udev rule (`nxt-balance nxt udev-rule` prints it): `{UDEV_INSTALL}`, then unplug the "
            "brick and plug it in again; logged in over SSH, also `sudo usermod -aG plugdev $USER` and log in "
            "again (the rule's uaccess is for the user at the machine).", detail)
    if platform == "macos":
        return UsbProblem("open", f"not allowed to open the NXT{where}",
                          "macOS refused this program the device (another driver or a security setting).",
                          "quit the LEGO software if it runs, unplug and plug in the brick, and allow the terminal "
                          "USB access if macOS asks.", detail)
    return no_driver(platform, detail)


def no_driver(platform: str, detail: str = "") -> UsbProblem:
    if platform != "windows":
        return UsbProblem("open", "libusb cannot drive the NXT", "the operating system gives libusb no access to "
                          "this device.", "unplug the brick and plug it in again; check that no driver of "
                          "another program is bound to it.", detail)
    return UsbProblem(
        "open", "Windows has no driver for the NXT that libusb can use",
        "the brick has LEGO's Fantom driver (or none); libusb needs WinUSB.",
        "install WinUSB for it with Zadig (https://zadig.akeo.ie): Options > List All Devices, choose 'LEGO "
        "MINDSTORMS NXT', driver WinUSB, Replace Driver. (The LEGO software will not see the brick until its "
        "driver is put back in Device Manager.)", detail)


def busy(detail: str = "", device: Any = None) -> UsbProblem:
    found = holders(device.bus, device.address) if _located(device) else []
    who = ("; it is held by " + ", ".join(f"{cmd} (pid {pid})" for pid, cmd in found)) if found else ""
    ours = any("nxt-balance" in cmd or "service.cli" in cmd for _pid, cmd in found)
    fix = ("that is nxt-balance's own service: it owns the brick while it runs and shows this same diagnosis (GET "
           "/api/plant, the dashboard's plant card); stop it (Ctrl-C) to check from here. " if ours else "") + \
        ("close that program (or stop the other nxt-balance serve), then try again; unplugging the brick frees it "
         "too.")
    return UsbProblem(
        "claim", "another program holds the NXT",
        f"the brick's USB interface is claimed by another program{who}. Programs that usually hold it: {HOLDERS}.",
        fix, detail)


def _located(device: Any) -> bool:
    return device is not None and isinstance(getattr(device, "bus", None), int) and \
        isinstance(getattr(device, "address", None), int)


def holders(bus: int, address: int, dev_root: str = "/dev/bus/usb", proc: str = "/proc") -> list[tuple[int, str]]:
    """(pid, command line) of every process this user can see that has the brick's device file open (Linux:
    libusb opens /dev/bus/usb/BBB/DDD); empty elsewhere, or when the holder belongs to another user."""
    node = os.path.realpath(f"{dev_root}/{bus:03d}/{address:03d}")
    found: list[tuple[int, str]] = []
    root = Path(proc)
    if not root.is_dir():
        return found
    for entry in root.iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            fds = list((entry / "fd").iterdir())
            if any(os.path.realpath(fd) == node for fd in fds):
                cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
                found.append((int(entry.name), cmd or entry.name))
        except OSError:                  # gone meanwhile, or another user's
            continue
    return found


# -------------------------------------------------------------------------------------------- the firmware
def no_lego_firmware(detail: str = "") -> UsbProblem:
    return UsbProblem(
        "firmware", "the brick answers no LEGO direct command",
        "it runs other firmware (nxtOSEK, which NXTway-GS owners flash to balance on the brick, or leJOS NXJ), or "
        "a program on it has taken over USB.",
        "put LEGO's firmware back (1.31): the LEGO MINDSTORMS NXT software (Tools > Update NXT Firmware), "
        "NeXTTool (`NeXTTool /COM=usb -firmware=LEGO_MINDSTORMS_NXT_Firmware_V1.31.rfw`) or libnxt's `fwflash` on "
        "Linux (a brick running leJOS: `nxjflash` puts leJOS, not LEGO's, so use one of these); if it runs LEGO's "
        "firmware already, stop the program on its screen and try again.", detail)


def unsupported_protocol(protocol: tuple[int, int]) -> UsbProblem:
    return UsbProblem(
        "firmware", f"NXT protocol {protocol[0]}.{protocol[1]} is not LEGO's 1.x",
        "the firmware answers GETFIRMWAREVERSION, but with a protocol this service does not speak.",
        "flash LEGO's firmware 1.31 (the LEGO MINDSTORMS NXT software: Tools > Update NXT Firmware).")


@dataclass(frozen=True)
class BusDevice:
    """One brick on the bus as listed before it is opened: where it is and, when it could be read, its serial
    (the brick's Bluetooth address, from its USB string descriptor)."""

    bus: int | None
    address: int | None
    serial: str

    @classmethod
    def of(cls, device: Any) -> BusDevice:
        return cls(getattr(device, "bus", None), getattr(device, "address", None), serial_of(device))

    def as_dict(self) -> dict[str, Any]:
        return {"bus": self.bus, "address": self.address, "serial": self.serial or None}


def serial_of(device: Any) -> str:
    """The USB serial (its Bluetooth address, hex, upper case), or "" when the device cannot be asked (reading it
    opens the device: without permission it fails)."""
    try:
        return str(device.serial_number or "").upper()
    except (usb.core.USBError, ValueError, NotImplementedError):
        return ""
