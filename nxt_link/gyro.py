"""HiTechnic gyro: calibration at rest (the readings' mean, refused when the robot moves).

Counts -> rad/s and the offset tracking are the host's estimate, not the link's: sim/physics/nxt_host.py.
"""
from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

from .errors import InvalidRequest, NxtError


class RobotMoving(NxtError):
    """Calibration refused: the readings spread too much for a robot at rest."""


@dataclass
class Calibration:
    offset: float      # counts at rest
    noise: float       # standard deviation, counts
    samples: int


def calibrate(read_raw: Callable[[], int], samples: int = 50, interval: float = 0.01,
              max_noise_counts: float = 3.0, max_span_counts: int = 12,
              sleep: Callable[[float], None] = time.sleep) -> Calibration:
    """Mean of ``samples`` readings after discarding the first; refuses if the robot moves."""
    if samples < 2:
        raise InvalidRequest("calibration needs at least 2 samples")
    read_raw()                      # the first reading after a mode change can be stale
    values = []
    for _ in range(samples):
        values.append(read_raw())
        sleep(interval)
    noise = statistics.stdev(values)
    span = max(values) - min(values)
    if noise > max_noise_counts or span > max_span_counts:
        raise RobotMoving(f"gyro readings spread {span} counts (std {noise:.2f}) while calibrating: "
                          "hold the robot still")
    return Calibration(statistics.fmean(values), noise, samples)
