"""The bring-up check run on the plant's own link (service/hardware/bring_up.py has the steps), its findings
as a change of the robot profile.

The check drives the motors outside any run, so stopping must reach it as it reaches a run: every brick
call takes the hardware's lock for that call only (an emergency stop's motors-off waits for one telegram,
not for the check), and an emergency stop since the check began ends it at its next call, motors off.
"""
from __future__ import annotations

import datetime
import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from nxt_link.errors import NxtError
from sim.physics.profile import Provenance, RobotProfile

from ..errors import Conflict, Unprocessable
from ..hardware import NxtHardware, PlantConfig
from ..hardware import bring_up as check
from ..records import RunRequest

REQUIRED = ("motors", "gyro_sign", "directions")     # a robot must pass these before it runs
STEPS = REQUIRED + ("gyro_scale",)                   # a calibration for identification, not a condition
TILT_RATE = 0.35            # rad/s (~20 deg/s): how the service tilts the emulated robot, as a hand would
TURN_TIME = 3.0             # s the service takes to turn the emulated robot over, as a hand would (peak 240 deg/s)


class Stopped(Exception):
    """An emergency stop arrived during the check."""


class GuardedBrick:
    """The brick, one call at a time under the hardware's lock; refused once ``stopped()``."""

    def __init__(self, hw: NxtHardware, stopped: Callable[[], bool]) -> None:
        self._hw, self._stopped = hw, stopped

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._hw.brick, name)
        if not callable(attr):
            return attr

        def call(*args: Any, **kwargs: Any) -> Any:
            if self._stopped():
                raise Stopped()
            with self._hw.lock:
                return attr(*args, **kwargs)
        return call


def refuse_failed(config: PlantConfig) -> None:
    """A run on a robot whose bring-up check failed is refused, saying why (sim plants have no wiring)."""
    b = config.profile.bring_up
    if config.kind != "sim" and b.checked and not b.passed:
        raise Conflict("the robot failed its bring-up check: " + "; ".join(b.reasons)
                       + " (fix it and run the check again: POST /api/robot/bring-up, or the setup)")


def refuse_unwired(config: PlantConfig, request: RunRequest) -> None:
    """On a real NXT balancing is refused until the wiring steps passed (a motor wired backwards throws the robot
    at full power): only the wheels-free motor test may run before.  After the link's own checks (a brick that
    is not there is the first thing to say)."""
    b = config.profile.bring_up
    open_loop = request.excitation is not None and request.excitation.open_loop
    if config.kind == "nxt" and not b.passed and not open_loop:
        missing = [s for s in REQUIRED if s not in b.done]
        raise Conflict(f"balancing is refused until the wiring has passed its checks ({', '.join(missing)} not yet): "
                       f"run the setup (POST /api/robot/setup, or the dashboard's Setup panel)")


def run_step(step: str, hw: NxtHardware, profile: RobotProfile, seconds: float, stopped: Callable[[], bool],
             on_ready: Callable[[], None] = lambda: None) -> tuple[RobotProfile, dict[str, Any]]:
    """One step on ``hw``'s brick: (the profile with its findings, what was found).  The caller closes the link
    afterwards (motors off); on the emulated brick the service lays the robot down, tilts it and lets it stand
    as the user of a real one would."""
    if step not in STEPS:
        raise Unprocessable("step", f"must be one of {', '.join(STEPS)}; got {step!r}")
    emulated = getattr(hw, "brick_endpoint", None)
    brick: Any = GuardedBrick(hw, stopped)
    try:
        with hw.lock:
            if not hw.brick.transport.connected:
                hw.brick.open()
        if step == "motors":
            if emulated is not None:
                emulated.lie_down()
            found = check.check_motors(brick)
            return _with_motor_findings(profile, found), {
                "battery_mv": found.battery_mv, "gyro_port": found.gyro_port,
                "motors": {"ABC"[p]: s for p, s in found.motors.items()}, "reasons": found.reasons}
        if step == "directions":
            w = profile.wiring
            release = emulated.release if emulated is not None else (lambda: None)
            hold = (lambda: emulated.hold(0.0, 0.0)) if emulated is not None else (lambda: None)
            directions, reasons = check.check_directions(brick, w.gyro_port, w.gyro_sign,
                                                         [w.right_motor, w.left_motor], release, hold)
            return _with_directions(profile, directions, reasons), {
                "directions": {"ABC"[p]: s for p, s in directions.items()}, "reasons": reasons}

        if step == "gyro_scale":
            def turn() -> None:
                on_ready()
                if emulated is not None:
                    emulated.turn_over(TURN_TIME)
            if emulated is not None:
                emulated.tilt(0.0)            # picked up and held still
            turned = check.check_gyro_scale(brick, profile.wiring.gyro_port, seconds, turn)
            return _with_gyro_scale(profile, turned), {
                "gyro_scale": turned.scale, "interval": list(turned.interval()) if turned.scale else None,
                "turn_counts_s": turned.counts_s, "reasons": turned.reasons}

        def ready() -> None:
            on_ready()
            if emulated is not None:
                emulated.tilt(TILT_RATE)
        if emulated is not None:
            emulated.tilt(0.0)
        try:
            sign, total = check.check_gyro_sign(brick, profile.wiring.gyro_port, seconds, ready)
        finally:
            if emulated is not None:
                emulated.tilt(0.0)
        return _with_gyro_sign(profile, sign, total), {"gyro_sign": sign, "tilt_counts_s": total}
    except Stopped:
        raise Conflict("an emergency stop ended the bring-up check (motors off); nothing was recorded") from None
    except NxtError as exc:
        raise Conflict(f"the bring-up check lost the brick: {exc}") from None


def _with_motor_findings(profile: RobotProfile, found: check.MotorFindings) -> RobotProfile:
    """The wiring the motors step found; its reasons replace the earlier ones of that step."""
    w = profile.wiring
    motors = sorted(found.motors)
    if len(motors) >= 2:
        right, left = (w.right_motor, w.left_motor) if {w.right_motor, w.left_motor} <= set(motors) else motors[:2]
        w = replace(w, right_motor=right, left_motor=left)
    if found.gyro_port is not None:
        w = replace(w, gyro_port=found.gyro_port)
    return _with_step(replace(profile, wiring=w), "motors", tuple(found.reasons), float(found.battery_mv))


def _with_directions(profile: RobotProfile, directions: dict[int, int | None], reasons: list[str]) -> RobotProfile:
    w = profile.wiring
    right, left = directions.get(w.right_motor), directions.get(w.left_motor)
    w = replace(w, right_sign=right if right is not None else w.right_sign,
                left_sign=left if left is not None else w.left_sign)
    return _with_step(replace(profile, wiring=w), "directions", tuple(reasons))


def _with_gyro_sign(profile: RobotProfile, sign: int | None, total: float) -> RobotProfile:
    if sign is None:
        return _with_step(profile, "gyro_sign", (f"no forward tilt seen on the gyro ({total:+.1f} counts s): tilt the "
                                                 f"robot forward, nose down, while the check reads",))
    return _with_step(replace(profile, wiring=replace(profile.wiring, gyro_sign=sign)), "gyro_sign", ())


def _with_gyro_scale(profile: RobotProfile, turned: check.TurnFindings) -> RobotProfile:
    """The scale the turn gave, marked identified with its interval, the step done; a turn not read changes
    nothing (the answer says why).  A calibration, not a condition: it neither passes nor fails the robot."""
    if turned.scale is None:
        return profile
    # the readings at rest before the turn: their spread, less the ADC's rounding, is the gyro's noise (the floor
    # of the model-trust figure, sim/studies/model_check/trust.py)
    noise = math.sqrt(max(turned.offset_sd ** 2 - 1.0 / 12.0, 0.0))
    profile = profile.with_entries({
        "gyro_scale": (turned.scale, Provenance("identified", "bring-up: one full turn by hand", None,
                                                turned.interval())),
        "gyro_noise": (noise, Provenance("identified", f"bring-up: {check.REST_READINGS} readings at rest"))})
    b = profile.bring_up
    return replace(profile, bring_up=replace(b, done=tuple(sorted(set(b.done) | {"gyro_scale"}))))


def _with_step(profile: RobotProfile, step: str, reasons: tuple[str, ...], battery: float | None = None
               ) -> RobotProfile:
    b = profile.bring_up
    done = tuple(sorted(set(b.done) | {step}))
    kept = tuple(r for r in b.reasons if not r.startswith(f"[{step}]"))
    all_reasons = kept + tuple(f"[{step}] {r}" for r in reasons)
    passed = set(done) >= set(REQUIRED) and not all_reasons
    return replace(profile, bring_up=replace(b, checked=True, passed=passed, reasons=all_reasons, done=done,
                                             battery_mv=battery if battery is not None else b.battery_mv,
                                             at=datetime.datetime.now(datetime.UTC).isoformat(
                                                 timespec="seconds")))
