"""What the brick tells of the robot's electrics over direct commands: the battery against the levels balancing
needs, what is plugged into each sensor port, and which output ports turn a motor.  Shared by `doctor`
(service/hardware/doctor.py) and the bring-up check (service/hardware/bring_up.py).

Telling sensors apart by their analog pin, read unpowered (LIGHT_INACTIVE, RAW), as the gyro is read:
- nothing plugged in reads the ADC's top, 1023 (pin 1's pull-up); so does a touch sensor that is not pressed;
- a pressed touch sensor pulls the pin down (~180);
- a HiTechnic gyro at rest reads its offset, ~600 counts (300-900 unit to unit), with a count or two of noise;
- a light sensor in a lit room can read near 600 too, but it has an LED, lit on type LIGHT_ACTIVE, which changes
  its reading (the floor reflects it); the gyro has none, so the same switch leaves it as it was.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from nxt_link import protocol as P
from nxt_link.brick import Brick
from sim.studies.robustness import Spread

BATTERY_REFUSE_MV = 6500      # below this the motors lose a fifth of their voltage: balancing is refused
BATTERY_WARN_MV = int(Spread().battery_mv[0])   # the low end of the spread the default design is checked on
GYRO_REST_RANGE = (300, 900)  # raw counts a HiTechnic gyro reads at rest (its offset; the reference: ~600)
EMPTY_ABOVE = 1010            # an empty port (or a touch sensor not pressed): the ADC's top
PRESSED_BELOW = 300           # a pressed touch sensor (or a short to ground)
LED_CHANGE = 20               # counts a light sensor's reading moves when its LED lights; a gyro's does not
MOVING_NOISE = 4.0            # counts of spread above which a mid-range reading is a gyro on a robot being moved
READINGS = 20
PORT_NAMES = ("S1", "S2", "S3", "S4")
MOTOR_NAMES = "ABC"
SPIN_POWER = 40               # % PWM of a motor's spin (wheels free)
SPIN_TIME = 0.4               # s
MOTOR_MOVED_DEG = 20          # a tacho that turned less did not have its motor driven


BATTERY_FIX = "charge the pack, or put in six fresh AA batteries"


def battery_verdict(mv: float) -> tuple[str, str]:
    """("ok" | "warning" | "problem", what it means) for an idle battery reading (the fix: BATTERY_FIX)."""
    if mv < BATTERY_REFUSE_MV:
        return "problem", (f"{mv:.0f} mV, below {BATTERY_REFUSE_MV} mV: balancing is refused (the motors would "
                           f"lose a fifth of their voltage)")
    if mv < BATTERY_WARN_MV:
        return "warning", (f"{mv:.0f} mV, below {BATTERY_WARN_MV} mV: the balancer was checked on "
                           f"{BATTERY_WARN_MV / 1000:.1f}-8.4 V; it may balance, but not for long")
    return "ok", (f"{mv:.0f} mV (balancing is refused below {BATTERY_REFUSE_MV} mV, a warning below "
                  f"{BATTERY_WARN_MV} mV)")


@dataclass(frozen=True)
class InputFinding:
    port: int
    kind: str            # gyro | moving | empty | pressed | light | unknown
    mean: float
    noise: float         # the readings' standard deviation, counts

    @property
    def name(self) -> str:
        return PORT_NAMES[self.port]

    def describe(self) -> str:
        what = {"gyro": "a HiTechnic gyro at rest",
                "moving": "a reading that moves: a gyro on a robot being handled? (checked again at rest)",
                "empty": "nothing plugged in (or a touch sensor, not pressed)",
                "pressed": "a pressed touch sensor (or a short to ground), not a gyro",
                "light": "a light sensor (its LED changes the reading), not a gyro",
                "unknown": f"a value no HiTechnic gyro gives at rest ({GYRO_REST_RANGE[0]}-{GYRO_REST_RANGE[1]})"}
        return f"{self.name} reads {self.mean:.0f} counts (noise {self.noise:.1f}): {what[self.kind]}"


def _read(brick: Brick, port: int, n: int) -> tuple[float, float]:
    raw = [brick.raw_input(port) for _ in range(n)]
    mean = sum(raw) / n
    return mean, math.sqrt(sum((r - mean) ** 2 for r in raw) / max(n - 1, 1))


def identify_inputs(brick: Brick, ports: tuple[int, ...] = (0, 1, 2, 3),
                    sleep: Callable[[float], None] = time.sleep) -> dict[int, InputFinding]:
    """What each sensor port holds, told by its reading at rest and by its answer to a lit LED; every port read as
    the gyro is (LIGHT_INACTIVE, RAW) again at the end."""
    for port in ports:
        brick.setup_raw_input(port)
    sleep(0.03)                                        # an input port is valid ~20 ms after SETINPUTMODE
    found: dict[int, InputFinding] = {}
    for port in ports:
        mean, noise = _read(brick, port, READINGS)
        if mean >= EMPTY_ABOVE:
            kind = "empty"
        elif mean <= PRESSED_BELOW:
            kind = "pressed"
        elif noise > MOVING_NOISE:
            kind = "moving"
        else:
            brick.setup_raw_input(port, P.SENSOR_LIGHT_ACTIVE)          # a light sensor's LED on
            sleep(0.03)
            lit, _ = _read(brick, port, READINGS // 2)
            brick.setup_raw_input(port)
            sleep(0.03)
            if abs(lit - mean) > LED_CHANGE:
                kind = "light"
            else:
                kind = "gyro" if GYRO_REST_RANGE[0] <= mean <= GYRO_REST_RANGE[1] else "unknown"
        found[port] = InputFinding(port, kind, mean, noise)
    return found


def spin_motors(brick: Brick, sleep: Callable[[float], None] = time.sleep) -> dict[int, int]:
    """Each output port driven alone for a moment (the robot on its back, wheels free): port -> the polarity of
    its own tacho (+1 counts forward on positive power, -1 backwards) for every port whose motor turned."""
    motors: dict[int, int] = {}
    try:
        for port in range(3):
            before = [brick.tacho(p) for p in range(3)]
            brick.set_power(SPIN_POWER, (port,))
            sleep(SPIN_TIME)
            brick.coast_port(port)
            sleep(0.3)
            moved = brick.tacho(port) - before[port]
            if abs(moved) >= MOTOR_MOVED_DEG:
                motors[port] = 1 if moved > 0 else -1
    finally:
        brick.coast()
    return motors
