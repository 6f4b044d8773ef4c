"""The chain from this computer to the robot, link by link: each ``ok`` or its problem, with the cause and the
fix in words.  `nxt-balance doctor` prints it; the service shows the same diagnosis in GET /api/plant, the
dashboard's plant card, a refused run and its log (service/domain/link_watch.py keeps it for an idle brick).

The links, in order; a link that fails leaves those after it unchecked:
backend (a libusb for pyusb), bus (NXTs on USB, bricks in firmware-update mode, which one of several), open
(permissions, drivers), claim (another program holding it), firmware (LEGO's, its protocol), battery (the levels
balancing needs), gyro (which sensor port reads a gyro at rest), motors (each output port, the robot on its
back: they turn, so only when asked).  Exit 0 only when a run could start: no link is a problem.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from nxt_link.brick import Brick
from nxt_link.errors import NxtError
from nxt_link.transport import UsbTransport, looks_like_serial, normal_serial
from nxt_link.usb_host import (
    BusDevice,
    UsbProblem,
    describe_backend,
    find_bootloaders,
    find_nxts,
    no_backend,
    nothing_on_the_bus,
)
from sim.physics.profile import SENSOR_NAMES, Wiring

from .brick_checks import BATTERY_FIX, MOTOR_NAMES, battery_verdict, identify_inputs, spin_motors

LINKS = {"backend": "USB library", "bus": "bus", "open": "open", "claim": "claim", "firmware": "firmware",
         "battery": "battery", "gyro": "gyro", "motors": "motors"}
STATES = ("ok", "warning", "problem", "skipped", "unchecked")


@dataclass
class Check:
    name: str                 # one of LINKS
    state: str                # one of STATES
    found: str                # what was seen, in words
    cause: str = ""
    fix: str = ""
    detail: str = ""          # the host's own words (libusb's message)

    @property
    def title(self) -> str:
        return LINKS[self.name]

    @classmethod
    def failed(cls, problem: UsbProblem) -> Check:
        return cls(problem.link, "problem", problem.summary, problem.cause, problem.fix, problem.detail)

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "title": self.title, "state": self.state, "found": self.found,
                "cause": self.cause, "fix": self.fix, "detail": self.detail}


@dataclass
class Diagnosis:
    checks: list[Check] = field(default_factory=list)
    bricks: list[dict[str, Any]] = field(default_factory=list)     # every NXT on the bus
    brick: dict[str, Any] | None = None                            # the one checked: name, address, firmware
    battery_mv: float | None = None
    checked_at: float = field(default_factory=time.time)

    def add(self, check: Check) -> Check:
        """A link's finding (replacing an earlier one of the same link)."""
        self.checks = [c for c in self.checks if c.name != check.name] + [check]
        return check

    def finish(self) -> Diagnosis:
        """The links not reached are listed as unchecked, so every diagnosis names all of them."""
        seen = {c.name for c in self.checks}
        for name in LINKS:
            if name not in seen:
                self.checks.append(Check(name, "unchecked", "not checked: a link before it failed"))
        order = list(LINKS)
        self.checks.sort(key=lambda c: order.index(c.name))
        return self

    @property
    def problem(self) -> Check | None:
        return next((c for c in self.checks if c.state == "problem"), None)

    @property
    def ready(self) -> bool:
        """A run could start: no problem, and the chain reached the battery (the brick answered)."""
        return self.problem is None and any(c.name == "battery" and c.state in ("ok", "warning") for c in self.checks)

    def words(self) -> str:
        """One line a person can act on: the first problem, its cause and its fix."""
        p = self.problem
        if p is None:
            return "the NXT is ready" if self.ready else "the NXT has not been checked yet"
        return f"{p.found}: {p.cause} Fix: {p.fix}"

    def as_dict(self) -> dict[str, Any]:
        p = self.problem
        return {"ready": self.ready, "state": "ready" if self.ready else ("problem" if p else "unknown"),
                "problem": p.as_dict() if p else None, "words": self.words(),
                "checks": [c.as_dict() for c in self.checks], "bricks": self.bricks, "brick": self.brick,
                "battery_mv": self.battery_mv}


# ------------------------------------------------------------------------------------------ backend and bus
def check_bus(d: Diagnosis, backend: Any, wanted: str | None = None) -> BusDevice | None:
    """The backend and the bus: the brick to check (chosen by serial, else the only one), or None (a problem
    recorded).  A brick wanted by name is chosen later, once the bricks can be asked (``choose_by_name``)."""
    if backend is None:
        d.add(Check.failed(no_backend()))
        return None
    d.add(Check("backend", "ok", describe_backend(backend)))
    try:
        nxts = [BusDevice.of(dev) for dev in find_nxts(backend)]
        boot = len(find_bootloaders(backend))
    except UsbProblem as problem:
        d.add(Check.failed(problem))
        return None
    d.bricks = [b.as_dict() for b in nxts]
    if not nxts:
        d.add(Check.failed(nothing_on_the_bus(boot)))
        return None
    listing = "; ".join(_where(b) for b in nxts)
    extra = f" (and {boot} brick(s) in firmware-update mode)" if boot else ""
    if wanted is not None and looks_like_serial(wanted):
        match = [b for b in nxts if b.serial == normal_serial(wanted)]
        if not match:
            d.add(Check.failed(nothing_on_the_bus(0, wanted)))
            return None
        d.add(Check("bus", "ok", f"{len(nxts)} NXT(s): {listing}{extra}; checking serial {match[0].serial}"))
        return match[0]
    if len(nxts) > 1 and wanted is None:
        d.add(Check("bus", "problem", f"{len(nxts)} NXTs on USB: {listing}",
                    "with several bricks plugged in, the service will not guess which robot to drive.",
                    "pick one by its name or serial: `nxt-balance doctor --brick NAME` and `nxt-balance serve "
                    "--plant nxt --brick NAME` (NXT_BALANCE_BRICK); or unplug the others."))
        return None
    d.add(Check("bus", "ok", f"{len(nxts)} NXT(s): {listing}{extra}"))
    return nxts[0] if wanted is None else None


def bus_only(backend: Any) -> Diagnosis:
    """The backend and the bus, nothing opened: whether a real NXT is there to switch to (a simulated plant's
    service, whose brick nobody has claimed)."""
    d = Diagnosis()
    check_bus(d, backend)
    return d


def _where(b: BusDevice) -> str:
    at = f"bus {b.bus:03d} device {b.address:03d}" if b.bus is not None and b.address is not None else "on USB"
    return f"serial {b.serial} ({at})" if b.serial else at


def choose_by_name(backend: Any, name: str, timeout_ms: int = 200) -> str | None:
    """The serial of the brick whose name (set on the brick, GETDEVICEINFO) is ``name``: each one on the bus
    opened in turn and asked; None when none is."""
    for dev in find_nxts(backend):
        serial = BusDevice.of(dev).serial
        if not serial:
            continue
        brick = Brick(UsbTransport(backend, serial=serial, timeout_ms=timeout_ms))
        try:
            brick.connect()
            if brick.handshake().device.name == name:
                return serial
        except NxtError:
            continue
        finally:
            brick.close()
    return None


# ------------------------------------------------------------------------------------------ the brick itself
def check_brick(d: Diagnosis, brick: Brick, wiring: Wiring, gyro: bool = True,
                sleep: Callable[[float], None] = time.sleep) -> bool:
    """Open, claim, firmware, battery and (``gyro``) the gyro's port, on ``brick`` (its transport not yet
    connected); True when the link is up and usable (it stays connected; the caller closes it)."""
    try:
        brick.connect()
    except UsbProblem as problem:       # (a bus problem: the brick went between the listing and now)
        if problem.link == "claim":
            d.add(Check("open", "ok", "opened"))
        d.add(Check.failed(problem))
        return False
    d.add(Check("open", "ok", "opened and configured"))
    d.add(Check("claim", "ok", "interface 0 claimed: this program holds the brick"))
    try:
        info = brick.handshake()
    except UsbProblem as problem:
        d.add(Check.failed(problem))
        return False
    except NxtError as exc:
        d.add(Check("firmware", "problem", "the brick's reply made no sense", f"{exc}.",
                    "turn the brick off and on (the orange button, then the dark grey one to turn off), and try "
                    "again."))
        return False
    fw, dev = info.firmware, info.device
    d.brick = {"name": dev.name, "address": dev.address, "firmware": f"{fw.firmware[0]}.{fw.firmware[1]:02d}",
               "protocol": f"{fw.protocol[0]}.{fw.protocol[1]}", "sleep_limit_ms": info.sleep_limit_ms}
    d.add(Check("firmware", "ok", f"LEGO firmware {fw.firmware[0]}.{fw.firmware[1]:02d}, protocol "
                                  f"{fw.protocol[0]}.{fw.protocol[1]}; brick '{dev.name}', {dev.address}"))
    check_battery(d, info.battery_mv)
    if gyro:
        try:
            check_gyro(d, brick, wiring, sleep)
        except NxtError as exc:
            d.add(Check("gyro", "problem", "the sensor ports could not be read", f"{exc}.",
                        "check the USB cable and try again."))
            return False
    return True


def check_battery(d: Diagnosis, mv: float) -> None:
    d.battery_mv = mv
    verdict, words = battery_verdict(mv)
    fix = f"{BATTERY_FIX}, then check again." if verdict != "ok" else ""
    d.add(Check("battery", verdict, words, fix=fix))


def check_gyro(d: Diagnosis, brick: Brick, wiring: Wiring, sleep: Callable[[float], None] = time.sleep) -> None:
    """The profile's gyro port reads a gyro at rest; else what it holds and where a gyro-like reading is."""
    found = identify_inputs(brick, sleep=sleep)
    mine = found[wiring.gyro_port]
    if mine.kind == "gyro":
        d.add(Check("gyro", "ok", mine.describe()))
        return
    if mine.kind == "moving":
        d.add(Check("gyro", "warning", mine.describe(), "the robot moved while its gyro was read.",
                    "hold the robot still (or lay it down) for a moment; a run calibrates the gyro at rest."))
        return
    elsewhere = [f for f in found.values() if f.kind == "gyro" and f.port != wiring.gyro_port]
    profile_port = SENSOR_NAMES[wiring.gyro_port]
    if elsewhere:
        other = elsewhere[0].name
        fix = (f"move the gyro's cable to {profile_port}, or tell the profile the gyro is on {other}: `gyro = "
               f"\"{other}\"` under [wiring] in the robot file (serve --robot FILE), or run the bring-up check "
               f"(POST /api/robot/bring-up {{\"step\": \"motors\"}}), which finds the port.")
        cause = f"the profile has the gyro on {profile_port}, but {elsewhere[0].describe()}."
    else:
        fix = (f"plug the HiTechnic gyro into {profile_port} (the robot still while it is checked), or set the "
               f"port the gyro is on in the profile ([wiring] gyro = \"S1\"..\"S4\").")
        empty = [f.name for f in found.values() if f.kind == "empty"]
        others = [f.describe() for f in found.values() if f.kind != "empty"]
        cause = "no port reads what a gyro reads at rest: " + "; ".join(
            others + ([f"{', '.join(empty)}: nothing plugged in"] if empty else [])) + "."
    d.add(Check("gyro", "problem", f"no gyro on {profile_port}: {mine.describe()}", cause, fix))


def check_motors(d: Diagnosis, brick: Brick, wiring: Wiring, sleep: Callable[[float], None] = time.sleep) -> None:
    """Each output port driven alone for a moment (the robot on its back, wheels free): the profile's two wheel
    motors must turn, each counting forward on positive power."""
    turned = spin_motors(brick, sleep)
    want = {wiring.right_motor: "right", wiring.left_motor: "left"}
    listing = ", ".join(f"{MOTOR_NAMES[p]} ({'+' if s > 0 else '-'})" for p, s in sorted(turned.items())) or "none"
    missing = [f"{side} wheel's on {MOTOR_NAMES[p]}" for p, side in want.items() if p not in turned]
    backwards = [MOTOR_NAMES[p] for p, s in turned.items() if s < 0]
    if missing:
        d.add(Check("motors", "problem", f"motors that turned: {listing}; not the {' and the '.join(missing)}",
                    "a port whose tacho did not move has no motor, a loose cable, or its wheel blocked.",
                    "lay the robot on its back with both wheels free, check the cables (right wheel on B, left on "
                    "C, or as the profile's [wiring] says), and run `nxt-balance doctor --motors` again."))
    elif backwards:
        d.add(Check("motors", "problem", f"motors that turned: {listing}",
                    f"motor {', '.join(backwards)}'s tacho counts backwards on positive power.",
                    "the bring-up check (POST /api/robot/bring-up) records each motor's sense in the profile; a "
                    "wheel that turns backwards must be mounted the other way round."))
    else:
        d.add(Check("motors", "ok", f"motors that turned: {listing} (right wheel {MOTOR_NAMES[wiring.right_motor]}, "
                                    f"left {MOTOR_NAMES[wiring.left_motor]})"))


# ------------------------------------------------------------------------------------------ the whole chain
def diagnose(backend: Any, wiring: Wiring | None = None, wanted: str | None = None, motors: bool = False,
             lay_down: Callable[[], None] = lambda: None, timeout_ms: int = 200,
             sleep: Callable[[float], None] = time.sleep) -> Diagnosis:
    """Every link, from ``backend`` (None: no libusb) to the motors (``motors``: the robot is on its back, wheels
    free; ``lay_down`` puts it there where software can, the emulated brick).  ``wanted``: a brick's serial or
    name.  The brick is left coasting and closed."""
    wiring = wiring or Wiring()
    d = Diagnosis()
    chosen = check_bus(d, backend, wanted)
    serial = chosen.serial if chosen is not None else None
    if chosen is None and wanted is not None and d.problem is None:
        serial = choose_by_name(backend, wanted, timeout_ms)
        if serial is None:
            d.add(Check("bus", "problem", f"no NXT named '{wanted}' on USB",
                        f"the bricks there ({', '.join(_where(BusDevice(**b)) for b in d.bricks)}) have other names "
                        f"(or could not be asked theirs: see `nxt-balance doctor --brick SERIAL`).",
                        "pick one of them by its serial, as listed, or unplug the others."))
    if d.problem is not None or (chosen is None and serial is None):
        return d.finish()
    brick = Brick(UsbTransport(backend, serial=serial or None, timeout_ms=timeout_ms), gyro_port=wiring.gyro_port,
                  wheel_ports=(wiring.right_motor, wiring.left_motor), fast_cycle=False)
    try:
        if check_brick(d, brick, wiring, sleep=sleep):
            if motors:
                lay_down()
                check_motors(d, brick, wiring, sleep)
            else:
                d.add(Check("motors", "skipped", "not turned: lay the robot on its back, wheels free, and run "
                                                 "`nxt-balance doctor --motors` (each motor turns for a moment)"))
    finally:
        brick.close()
    return d.finish()
