"""The ways a real host fails to reach an NXT, rehearsed on the emulated brick behind the emulated pyusb backend:
`nxt-balance doctor --emulated --rehearse NAME` shows what doctor says under each, and the tests check that it
names the cause and the fix.  Each is what nxt_link/usb_host.py says real hosts do, made with the emulated bus's
own means (UsbHostFaults, a brick's configuration, a second program's claim), so the real code path meets it."""
from __future__ import annotations

import errno
from dataclasses import dataclass, field, replace
from typing import Any

from nxt_link.usb_backend import EmulatedUsbBackend, UsbHostFaults
from sim.physics.profile import Provenance, RobotProfile, Wiring

from .emulated import LocalBrick

REHEARSALS = {
    "none": "all well: one NXT, LEGO's firmware, the gyro on S4, a full battery",
    "no-backend": "no libusb on this computer (pyusb has no backend)",
    "permission": "Linux without the udev rule: the brick is listed, opening it is refused (errno 13)",
    "busy": "another program holds the brick's interface (errno 16)",
    "bootloader": "the brick in firmware-update mode: Atmel's SAM-BA boot loader on the bus, no NXT",
    "other-firmware": "the brick runs nxtOSEK: no reply to any LEGO command",
    "windows-reset": "a USB reset re-enumerates the brick (Windows): the handle dies, the brick is found again",
    "no-driver": "no driver libusb can use (Windows without WinUSB: errno 38)",
    "off": "the brick turned itself off (its sleep timer)",
    "no-gyro": "nothing plugged into S4",
    "touch-sensor": "a pressed touch sensor on S4 where the gyro should be",
    "light-sensor": "a light sensor on S4 where the gyro should be",
    "gyro-on-s2": "the gyro plugged into S2, the profile says S4",
    "low-battery": "the battery at 6.3 V",
    "two-bricks": "two NXTs plugged in",
}


@dataclass
class RehearsedHost:
    backend: Any | None                       # None: no libusb
    bricks: list[LocalBrick] = field(default_factory=list)
    reset: bool | None = None                 # how the transport must reset (None: as on this OS)

    def lay_down(self) -> None:
        """The emulated person lays every robot on its back, wheels free (doctor --motors)."""
        for b in self.bricks:
            b.lie_down()


def rehearse(name: str, profile: RobotProfile | None = None) -> RehearsedHost:
    """The emulated host and bricks of rehearsal ``name`` (one of REHEARSALS), the robot ``profile`` describes."""
    if name not in REHEARSALS:
        raise ValueError(f"--rehearse must be one of {', '.join(REHEARSALS)}; got {name!r}")
    profile = profile or RobotProfile()
    if name == "no-backend":
        return RehearsedHost(None)
    if name == "bootloader":
        return RehearsedHost(EmulatedUsbBackend([], bootloaders=1))
    brick: dict[str, Any] = {}
    host = UsbHostFaults()
    robot = profile
    if name == "other-firmware":
        brick["other_firmware"] = "nxtOSEK"
    elif name == "no-gyro":
        brick["sensors"] = {profile.wiring.gyro_port: "none"}
    elif name == "touch-sensor":
        brick["sensors"] = {profile.wiring.gyro_port: "touch_pressed"}
    elif name == "light-sensor":
        brick["sensors"] = {profile.wiring.gyro_port: "light"}
    elif name == "gyro-on-s2":
        w = profile.wiring
        robot = replace(profile, wiring=Wiring(1, w.gyro_sign, w.right_motor, w.left_motor, w.right_sign, w.left_sign))
    elif name == "low-battery":
        robot = profile.with_values({"battery_mv": 6300.0}, Provenance("user", "the rehearsal's low battery"))
    elif name == "permission":
        host.open_errno = errno.EACCES
    elif name == "no-driver":
        host.open_errno = errno.ENOSYS
    elif name == "windows-reset":
        host.reset_reenumerates = True
    bricks = [LocalBrick(robot, **brick)]
    if name == "two-bricks":
        bricks.append(LocalBrick(robot, name="NXT-2", address=bytes.fromhex("00165300AB02")))
    if name == "busy":
        bricks[0].device.claim_usb("another program")
    if name == "off":
        bricks[0].device.asleep = True
    return RehearsedHost(EmulatedUsbBackend([b.device for b in bricks], host=host),
                         bricks, reset=True if name == "windows-reset" else None)
