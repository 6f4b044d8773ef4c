"""`nxt-balance doctor`, `nxt info`, `nxt gyro` and `nxt udev-rule`: a brick on USB (real, or emulated with the
robot of sim/physics/nxt_robot.py)."""
from __future__ import annotations

import argparse
import json
import math
import sys
import textwrap
import time
from typing import Any

from nxt_link import usb_host
from nxt_link.brick import Brick
from nxt_link.errors import NxtError
from nxt_link.gyro import calibrate
from nxt_link.transport import UsbTransport, find_bricks
from nxt_link.usb_host import UDEV_INSTALL, UDEV_RULE, UDEV_RULE_FILE
from sim.errors import SimError
from sim.physics.nxt_host import NxtHostEstimator
from sim.physics.profile import profile_from_arguments

from ..hardware.doctor import Diagnosis, diagnose
from ..hardware.usb_rehearsals import REHEARSALS, rehearse

WIDTH = 100
MARK = {"ok": "ok", "warning": "warning", "problem": "PROBLEM", "skipped": "skipped", "unchecked": "-"}


def _backend(args: argparse.Namespace) -> Any:
    """None: the system's libusb (a real brick); with --emulated, a brick holding the simulated robot still."""
    if not args.emulated:
        return None
    from nxt_link.emulator import EmulatedBrick
    from nxt_link.usb_backend import EmulatedUsbBackend
    from sim.physics.nxt_robot import NxtRobot
    from sim.physics.params import table1
    return EmulatedUsbBackend([EmulatedBrick(NxtRobot(table1()))])


def cmd_doctor(args: argparse.Namespace) -> int:
    """The chain from this computer to the robot, link by link (service/hardware/doctor.py); exit 0 only when a run
    could start."""
    try:
        profile = profile_from_arguments(args.robot)
        host = rehearse(args.rehearse or "none", profile) if args.emulated else None
    except (SimError, ValueError) as exc:
        print(f"nxt-balance doctor: {exc}", file=sys.stderr)
        return 2
    if args.rehearse and not args.emulated:
        print("nxt-balance doctor: --rehearse needs --emulated (it plays a failure on the emulated brick)",
              file=sys.stderr)
        return 2
    if args.motors and not args.emulated:
        print("Each motor turns for a moment: the robot must lie on its back, wheels free.", flush=True)
    backend = host.backend if host is not None else usb_host.system_backend()
    d = diagnose(backend, profile.wiring, args.brick, motors=args.motors,
                 lay_down=host.lay_down if host is not None else (lambda: None))
    if args.json:
        print(json.dumps(d.as_dict(), indent=2))
    else:
        print(format_diagnosis(d, "emulated brick, rehearsing: " + REHEARSALS[args.rehearse or "none"]
                               if args.emulated else None))
    return 0 if d.ready else 1


def format_diagnosis(d: Diagnosis, note: str | None = None) -> str:
    """The diagnosis as a person reads it in a terminal: one line a link, then the cause and the fix of each
    problem, wrapped."""
    lines = ["nxt-balance doctor: from this computer to the robot, link by link"] + ([f"({note})"] if note else [])
    lines.append("")
    indent = " " * 24
    wrap = textwrap.TextWrapper(WIDTH, subsequent_indent=indent, break_on_hyphens=False, break_long_words=False)
    more = textwrap.TextWrapper(WIDTH, initial_indent=indent, subsequent_indent=indent + "  ", break_on_hyphens=False,
                                break_long_words=False)
    for c in d.checks:
        lines += wrap.wrap(f"  {MARK[c.state]:<8} {c.title:<12} {c.found}")
        for label, text in (("cause", c.cause), ("fix", c.fix), ("seen", c.detail)):
            if text and (c.state in ("problem", "warning") or label == "fix"):
                lines += more.wrap(f"{label}: {text}")
    if len(d.bricks) > 1:
        lines += ["", "NXTs on USB:"] + [f"  serial {b['serial'] or '?'} (bus {b['bus']}, device {b['address']})"
                                         for b in d.bricks]
    lines.append("")
    if d.ready:
        lines.append("A run can start: `nxt-balance serve --plant nxt`, then Start in the dashboard.")
    else:
        p = d.problem
        lines.append(f"No run can start yet: fix the {p.title if p else 'first'} problem above, then run "
                     f"`nxt-balance doctor` again.")
    return "\n".join(lines)


def cmd_udev_rule(_args: argparse.Namespace) -> int:
    """The udev rule that lets a user open the NXT on Linux, ready to install (its comment says how)."""
    sys.stdout.write(UDEV_RULE)
    print(f"# install it: {UDEV_INSTALL}", file=sys.stderr)
    print(f"# ({UDEV_RULE_FILE}; then unplug the brick and plug it in again)", file=sys.stderr)
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    backend = _backend(args)
    try:
        devices = find_bricks(backend)
    except (NxtError, OSError) as exc:  # no libusb on this machine
        print(f"nxt-balance: error: {exc}", file=sys.stderr)
        return 2
    print(f"{len(devices)} brick(s) found" + (" (emulated)" if args.emulated else ""))
    if not devices:
        print("  (`nxt-balance doctor` says why and what to do)")
        return 1
    try:
        with Brick(UsbTransport(backend, serial=args.serial)) as brick:
            info = brick.handshake()
    except NxtError as exc:
        print(f"nxt-balance: error: {exc}", file=sys.stderr)
        print("  (`nxt-balance doctor` walks the whole chain)", file=sys.stderr)
        return 2
    print(f"  name {info.device.name}, address {info.device.address}")
    print(f"  firmware {info.firmware.firmware[0]}.{info.firmware.firmware[1]:02d}, "
          f"protocol {info.firmware.protocol[0]}.{info.firmware.protocol[1]}")
    print(f"  battery {info.battery_mv} mV, sleep limit {info.sleep_limit_ms} ms")
    return 0


def cmd_gyro(args: argparse.Namespace) -> int:
    try:
        with Brick(UsbTransport(_backend(args), serial=args.serial)) as brick:
            time.sleep(0.1)
            cal = calibrate(brick.gyro_raw, samples=25)
            print(f"calibrated: offset {cal.offset:.2f} counts, noise {cal.noise:.2f} counts")
            host = NxtHostEstimator()                   # the rate as the balancing loop computes it
            host.start(cal.offset, cal.noise, 0.0)
            for _ in range(args.count):
                raw = brick.gyro_raw()
                print(f"raw {raw:4d}  rate {math.degrees(host.rate(raw)):8.2f} deg/s", flush=True)
                time.sleep(args.interval)
    except NxtError as exc:
        print(f"nxt-balance: error: {exc}", file=sys.stderr)
        return 2
    return 0
