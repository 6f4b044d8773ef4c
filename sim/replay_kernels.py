"""Compiled replays of recorded commands on the `nxt` physics (sim/drivetrain.py), for the grey-box fits.

It takes the PWM the brick applied at each sample (whole percent, from the recorded volts and battery
reading), landing ``delay_ticks`` 1 ms ticks after the sample's read, as the link delivers it, and return
what the sensors would have read at each sample (the last tick's state, as the brick samples it).
"""
from __future__ import annotations

import math

import numpy as np

from .drivetrain import GAP, MODE, N_STATE, PSI_M, robot_tick
from .dynamics import Vector
from .jit import compiled


@compiled
def lying_motor_angles(c: Vector, power: Vector, delay_ticks: int, sub: int, voc_mv: float,
                       tick: float) -> Vector:
    """The wheels-free motor test replayed: one wheel turned by its motor alone (sim/drivetrain.py
    lying_constants), from rest with the gear play centred.  Returns the motor side's angle, deg, at each
    sample's read (what the tacho counts, before the brick floors it)."""
    n = power.shape[0]
    out = np.empty(n)
    x = np.zeros(N_STATE)
    x[MODE] = 1.0 if c[GAP] <= 0 else 0.0
    duty = 0.0
    for k in range(n):
        out[k] = math.degrees(x[PSI_M])
        for s in range(sub):
            if s == delay_ticks:
                duty = power[k] / 100.0
            robot_tick(c, x, duty, voc_mv, tick)
    return out

