"""HiTechnic gyro: calibration at rest, optional slow drift tracking, counts to rad/s."""
from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

from .errors import InvalidRequest, NxtError

DEG = math.pi / 180.0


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


class GyroRate:
    """raw counts -> rad/s, with ``drift_alpha`` (e.g. 0.999 per sample) tracking the offset."""

    def __init__(self, calibration: Calibration, counts_per_deg_s: float = 1.0, sign: float = 1.0,
                 drift_alpha: float | None = None) -> None:
        self.offset = calibration.offset
        self.counts_per_deg_s = counts_per_deg_s
        self.sign = sign
        self.drift_alpha = drift_alpha

    def __call__(self, raw: int) -> float:
        if self.drift_alpha is not None:
            self.offset = self.drift_alpha * self.offset + (1 - self.drift_alpha) * raw
        return self.sign * (raw - self.offset) / self.counts_per_deg_s * DEG
