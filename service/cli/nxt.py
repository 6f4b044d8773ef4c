"""`nxt-balance nxt info` and `nxt gyro`: a brick on USB (real, or emulated with the robot of sim/nxt_robot.py)."""
from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any

from nxt_link.brick import Brick
from nxt_link.errors import NxtError
from nxt_link.gyro import calibrate
from nxt_link.transport import UsbTransport, find_bricks
from sim.nxt_host import NxtHostEstimator


def _backend(args: argparse.Namespace) -> Any:
    """None: the system's libusb (a real brick); with --emulated, a brick holding the simulated robot still."""
    if not args.emulated:
        return None
    from nxt_link.emulator import EmulatedBrick
    from nxt_link.usb_backend import EmulatedUsbBackend
    from sim.nxt_robot import NxtRobot
    from sim.params import table1
    return EmulatedUsbBackend([EmulatedBrick(NxtRobot(table1()))])


def cmd_info(args: argparse.Namespace) -> int:
    backend = _backend(args)
    try:
        devices = find_bricks(backend)
    except (NxtError, OSError) as exc:  # no libusb on this machine, permissions
        print(f"nxt-balance: error: USB unavailable: {exc}", file=sys.stderr)
        return 2
    print(f"{len(devices)} brick(s) found" + (" (emulated)" if args.emulated else ""))
    if not devices:
        return 1
    try:
        with Brick(UsbTransport(backend, serial=args.serial)) as brick:
            info = brick.handshake()
    except NxtError as exc:
        print(f"nxt-balance: error: {exc}", file=sys.stderr)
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
