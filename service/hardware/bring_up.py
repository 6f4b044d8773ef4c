"""The bring-up check of a new robot, over the brick's direct commands (the problems NXT balancers hit first).

Three steps, each with the robot as the step needs it:

- ``motors`` (the robot on its back, wheels free): the battery; which sensor port has the gyro (a HiTechnic
  gyro reads its offset, ~600 counts, with noise; an empty port reads 1023); each output port driven
  alone for a moment: a port whose own tacho turns has a motor, and the way it turns is its polarity
  (a cable plugged the other way round turns the wheel backwards: the balancing cycle drives all ports
  with one telegram, so that motor must be plugged the right way round).
- ``gyro_sign`` (the robot held upright, then tilted forward by its user): the gyro's counts integrated
  over the tilt: rising counts on a forward tilt is the mounting the profile calls +1.
- ``gyro_scale`` (the robot held still, then turned by its user one full turn about its axle and held as it
  was): the counts integrated over the turn are 360 deg times the gyro's counts per deg/s.  The balancing
  experiments cannot give this: a body with its centre of mass, inertia and wheel all scaled together and a
  gyro scaled to match reads and moves exactly alike (docs/identification.md), so only a known angle can.
- ``directions`` (the robot upright on the floor, held lightly at the top): each wheel's motor pushed
  forward alone for a moment; a wheel pushed forward tips the body back (the reaction of its torque), so
  the gyro turning forward instead means the motor turns its wheel backwards.  A motor mounted the other way
  round counts its tacho in its own sense, so the wheels-free step cannot see this; only the body can.

Each finding is a value for the profile's wiring, or a reason the robot is not ready.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from nxt_link.brick import Brick

from .brick_checks import BATTERY_FIX, MOTOR_NAMES, battery_verdict, identify_inputs, spin_motors

TILT_SEEN_DEG = 5.0            # a forward tilt integrated to less than this was not a tilt


@dataclass
class MotorFindings:
    battery_mv: int
    gyro_port: int | None
    gyro_rest: float | None
    motors: dict[int, int] = field(default_factory=dict)        # output port -> polarity (+1 / -1)
    reasons: list[str] = field(default_factory=list)


def check_motors(brick: Brick, sleep: Callable[[float], None] = time.sleep) -> MotorFindings:
    """The battery, the gyro's port and each motor's port and polarity (the robot lying, wheels free)."""
    battery = brick.battery()
    reasons = []
    verdict, words = battery_verdict(battery)
    if verdict == "problem":
        reasons.append(f"the battery reads {words}: {BATTERY_FIX}")
    inputs = identify_inputs(brick, sleep=sleep)
    gyro = next((f for f in inputs.values() if f.kind == "gyro"), None)
    if gyro is None:
        reasons.append("no gyro found on S1-S4: " + "; ".join(f.describe() for f in inputs.values()))
    motors = spin_motors(brick, sleep)
    if len(motors) < 2:
        reasons.append(f"{len(motors)} motor(s) turned ({', '.join(MOTOR_NAMES[p] for p in motors) or 'none'}): the "
                       f"balancer needs both wheels' motors (on B and C), and the robot on its back, wheels free")
    for port, sign in motors.items():
        if sign < 0:
            reasons.append(f"motor {MOTOR_NAMES[port]}'s tacho counts backwards on positive power: its encoder is "
                           f"wired the other way round (the balancer reads it as the wheel's)")
    return MotorFindings(battery, gyro.port if gyro else None, gyro.mean if gyro else None, motors, reasons)


def _rest_offset(brick: Brick, gyro_port: int, readings: int) -> float:
    """The gyro's mean count with the body still: the zero its rates are counted from."""
    return sum(brick.raw_input(gyro_port) for _ in range(readings)) / readings


def check_gyro_sign(brick: Brick, gyro_port: int, seconds: float, on_ready: Callable[[], None] = lambda: None,
                    sleep: Callable[[float], None] = time.sleep) -> tuple[int | None, float]:
    """(+1 / -1 / None when no tilt was seen, the tilt integrated in counts x s): the rest offset over the
    first 0.3 s, then ``on_ready`` (the user is told to tilt now) and ``seconds`` of readings."""
    brick.setup_raw_input(gyro_port)
    sleep(0.03)
    offset = _rest_offset(brick, gyro_port, 30)
    on_ready()
    total, last = 0.0, time.perf_counter()
    end = last + seconds
    while time.perf_counter() < end:
        raw = brick.raw_input(gyro_port)
        now = time.perf_counter()
        total += (raw - offset) * (now - last)
        last = now
        sleep(0.005)
    if abs(total) < TILT_SEEN_DEG:
        return None, total
    return (1 if total > 0 else -1), total


FULL_TURN_DEG = 360.0
SCALE_RANGE = (0.2, 5.0)       # counts per deg/s the profile allows a gyro: a full turn integrates to 72..1800
GYRO_RAIL = (0, 1023)          # the ADC's ends: a reading there is a rate past the gyro's range


@dataclass
class TurnFindings:
    scale: float | None          # counts per deg/s, None when no full turn was read
    counts_s: float              # the turn integrated, counts x s
    offset: float                # the rest offset it was counted from
    offset_sd: float             # its readings' standard deviation
    seconds: float
    reasons: list[str] = field(default_factory=list)

    def interval(self) -> tuple[float, float]:
        """95 % of the scale: the user's turn within +-3 deg of a full one (the robot put back as it was) and the
        offset's error of the mean over the whole reading time."""
        if self.scale is None:
            return (0.0, 0.0)
        offset_error = 1.96 * self.offset_sd / math.sqrt(REST_READINGS) * self.seconds
        rel = math.hypot(3.0 / FULL_TURN_DEG, offset_error / max(abs(self.counts_s), 1e-9))
        return (self.scale * (1 - rel), self.scale * (1 + rel))


REST_READINGS = 60


def check_gyro_scale(brick: Brick, gyro_port: int, seconds: float, on_ready: Callable[[], None] = lambda: None,
                     sleep: Callable[[float], None] = time.sleep) -> TurnFindings:
    """The gyro's counts per deg/s from one full turn by hand: the rest offset first (the robot still), then
    ``on_ready`` (the user is told to turn it now) and ``seconds`` of readings integrated."""
    brick.setup_raw_input(gyro_port)
    sleep(0.03)
    rest = [brick.raw_input(gyro_port) for _ in range(REST_READINGS)]
    offset = sum(rest) / len(rest)
    sd = math.sqrt(sum((r - offset) ** 2 for r in rest) / max(len(rest) - 1, 1))
    on_ready()
    total, last, railed = 0.0, time.perf_counter(), False
    end = last + seconds
    while time.perf_counter() < end:
        raw = brick.raw_input(gyro_port)
        now = time.perf_counter()
        total += (raw - offset) * (now - last)
        railed = railed or raw in GYRO_RAIL
        last = now
        sleep(0.005)
    reasons = []
    if railed:
        reasons.append("the gyro read the end of its range during the turn: turn the robot more slowly (a full turn "
                       "in 3 s or more)")
    scale = abs(total) / FULL_TURN_DEG
    if not SCALE_RANGE[0] <= scale <= SCALE_RANGE[1]:
        reasons.append(f"no full turn seen on the gyro ({total:+.0f} counts s, {scale:.2f} counts per deg/s if it was "
                       f"one; a gyro gives {SCALE_RANGE[0]}-{SCALE_RANGE[1]}): turn the robot one full turn about its "
                       f"axle while the check reads, and put it back as it was")
    if reasons:
        return TurnFindings(None, total, offset, sd, seconds, reasons)
    return TurnFindings(scale, total, offset, sd, seconds)


PUSH_POWER = 30                # % PWM of a direction push (robot on the floor)
PUSH_TIME = 0.15               # s
REACTION_SEEN = 0.3            # counts x s (~deg) of body pitch a push must give to be read


def check_directions(brick: Brick, gyro_port: int, gyro_sign: int, motors: list[int],
                     release: Callable[[], None] = lambda: None, hold: Callable[[], None] = lambda: None,
                     sleep: Callable[[float], None] = time.sleep) -> tuple[dict[int, int | None], list[str]]:
    """Each motor's push's body reaction: port -> +1 (its wheel rolled forward), -1 (backwards), None (no
    reaction read), and the reasons the robot is not ready."""
    brick.setup_raw_input(gyro_port)
    sleep(0.03)
    out: dict[int, int | None] = {}
    reasons = []
    names = "ABC"
    for port in motors:
        hold()
        offset = _rest_offset(brick, gyro_port, 20)
        release()
        brick.set_power(PUSH_POWER, (port,))
        total, last = 0.0, time.perf_counter()
        end, off_at = last + PUSH_TIME + 0.1, last + PUSH_TIME
        while time.perf_counter() < end:
            if time.perf_counter() >= off_at:
                brick.coast_port(port)
            raw = brick.raw_input(gyro_port)
            now = time.perf_counter()
            total += gyro_sign * (raw - offset) * (now - last)
            last = now
            sleep(0.002)
        brick.coast_port(port)
        hold()
        if abs(total) < REACTION_SEEN:
            out[port] = None
            reasons.append(f"pushing motor {names[port]} did not move the body ({total:+.2f} counts s): is the robot "
                           f"on the floor, held lightly, and its wheel on that motor?")
        else:
            direction = 1 if total < 0 else -1         # the reaction tips the body back when the wheel goes forward
            out[port] = direction
            if direction < 0:
                reasons.append(f"motor {names[port]} turns its wheel backwards on positive power: mount it the other "
                               f"way round or swap it with a motor that turns forward (the balancing cycle drives "
                               f"every port with one telegram)")
    brick.coast()
    return out, reasons
