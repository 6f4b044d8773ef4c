"""The body test on the brick: the robot held up by its wheels, the body let go to swing below the axle, then
pushed by the motors (sim/studies/body/swings.py fits what it records).

Over the brick's direct commands, outside any run (as the bring-up steps): the motors' outputs float (coast)
while the body swings freely, so that only the gearbox's friction slows it, then a few pushes in brake mode
(the balancer's own way of driving), the battery read during each push (the voltage sags under the load).
The gyro is read as fast as the link answers (a telegram a millisecond at best, each reading's time kept).
"""
from __future__ import annotations

import datetime
import time
from collections.abc import Callable

from nxt_link.brick import Brick
from sim.studies.body.swings import SwingRecording

REST_READINGS = 60
FREE_SECONDS = 6.0            # s of free swing recorded after the prompt (a swing from 45 deg dies in ~3 s)
PUSH_POWER = 35               # % PWM of each push (forward, then back)
PUSHES = ((PUSH_POWER, 0.25), (0, 0.6), (-PUSH_POWER, 0.25), (0, 0.6), (PUSH_POWER, 0.15), (0, 0.5),
          (-PUSH_POWER, 0.15), (0, 0.8))
READ_PAUSE = 0.002            # s between readings (the link's pace sets the rest)


def record_swing(brick: Brick, gyro_port: int, wheels: list[tuple[int, int]], gyro_scale: float, gyro_sign: int,
                 added_mass: float = 0.0, added_height: float = 0.0, let_go: Callable[[], None] = lambda: None,
                 progress: Callable[[float], None] = lambda _f: None, free_seconds: float = FREE_SECONDS,
                 sleep: Callable[[float], None] = time.sleep) -> SwingRecording:
    """One body test on ``brick``: the rest offset (the body hanging still), then ``let_go`` (the person is told to
    lift the body and let go), ``free_seconds`` of free swing, then the pushes.  ``wheels``: (port, sign) of each
    wheel's motor (the wiring: sign +1 drives that wheel forward on positive power).  The motors coast at the
    end; the caller's motors-off follows whatever happens."""
    brick.setup_raw_input(gyro_port)
    brick.coast()
    sleep(0.03)
    rest = [brick.raw_input(gyro_port) for _ in range(REST_READINGS)]
    offset = sum(rest) / len(rest)
    battery = float(brick.battery())
    t_out: list[float] = []
    raw: list[float] = []
    duty: list[float] = []
    braked: list[bool] = []
    volts_mv: list[float] = []
    total = free_seconds + sum(s for _p, s in PUSHES)
    let_go()
    start = time.perf_counter()
    try:
        def read_for(seconds: float, power: float, brake: bool) -> None:
            end = time.perf_counter() + seconds
            while True:
                now = time.perf_counter()
                if now >= end:
                    return
                value = brick.raw_input(gyro_port)
                t_out.append(time.perf_counter() - start)
                raw.append(float(value))
                duty.append(float(power))
                braked.append(brake)
                volts_mv.append(battery)
                progress(min(1.0, t_out[-1] / total))
                sleep(READ_PAUSE)

        read_for(free_seconds, 0.0, False)
        for power, seconds in PUSHES:
            _drive_ports(brick, wheels, power)
            if power != 0:
                battery = float(brick.battery())          # under the load: what the PWM switches now
            read_for(seconds, float(power), True)
    finally:
        brick.coast()
    return SwingRecording(t_out, raw, duty, braked, offset, volts_mv, added_mass, added_height, gyro_scale,
                          gyro_sign, datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"))


def _drive_ports(brick: Brick, wheels: list[tuple[int, int]], power: float) -> None:
    for port, sign in wheels:
        brick.set_power(int(sign * power), (port,))
