"""Sensor models of the `nxt` plant: HiTechnic gyro counts and the NXT tacho.

Facts from the project reference (nxt-direct-commands.md, section 5): the gyro
is a 10-bit analog value, ~600 counts at rest, ~1 count per deg/s, clipped at
the ADC ends; the tacho counts whole degrees of the motor shaft relative to
the body (theta - phi).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

RAD_TO_DEG = 180.0 / math.pi


@dataclass
class GyroConfig:
    offset: float = 600.0          # counts at rest
    counts_per_deg_s: float = 1.0
    noise_counts: float = 0.5      # standard deviation, counts
    drift_counts_per_sqrt_s: float = 0.05   # random walk of the offset
    sign: float = 1.0              # +1: positive counts when the body pitches forward


class GyroSensor:
    """True pitch rate (rad/s) in, integer raw counts 0..1023 out."""

    def __init__(self, config: GyroConfig | None = None, rng: np.random.Generator | None = None) -> None:
        self.config = config or GyroConfig()
        self.rng = rng or np.random.default_rng(0)
        self.offset = self.config.offset

    def drift(self, dt: float) -> None:
        if self.config.drift_counts_per_sqrt_s > 0 and dt > 0:
            self.offset += self.rng.normal(0.0, self.config.drift_counts_per_sqrt_s * math.sqrt(dt))

    def read(self, rate_rad_s: float) -> int:
        c = self.config
        value = self.offset + c.sign * c.counts_per_deg_s * rate_rad_s * RAD_TO_DEG
        if c.noise_counts > 0:
            value += self.rng.normal(0.0, c.noise_counts)
        return int(min(max(round(value), 0), 1023))


class GyroEstimator:
    """Counts -> rate (rad/s) with a calibrated offset; phi by integrating the rate.

    Calibration is the mean of samples taken at rest.  Optional drift tracking
    is the slow low-pass used on real balancers: offset <- a offset + (1-a) raw.
    """

    def __init__(self, counts_per_deg_s: float = 1.0, sign: float = 1.0, drift_alpha: float | None = None) -> None:
        self.counts_per_deg_s = counts_per_deg_s
        self.sign = sign
        self.drift_alpha = drift_alpha
        self.offset: float | None = None
        self.noise: float | None = None
        self.phi = 0.0
        self._last_rate: float | None = None

    def calibrate(self, samples: list[int]) -> tuple[float, float]:
        if len(samples) < 2:
            raise ValueError("calibration needs at least 2 samples")
        arr = np.asarray(samples, dtype=float)
        self.offset, self.noise = float(arr.mean()), float(arr.std(ddof=1))
        return self.offset, self.noise

    def rate(self, raw: int) -> float:
        if self.offset is None:
            raise RuntimeError("gyro not calibrated")
        if self.drift_alpha is not None:
            self.offset = self.drift_alpha * self.offset + (1 - self.drift_alpha) * raw
        return self.sign * (raw - self.offset) / self.counts_per_deg_s / RAD_TO_DEG

    def integrate(self, rate: float, dt: float) -> float:
        """Trapezoidal: at a 0.1 s period a rectangle rule errs by ~50 % while the body falls."""
        previous = rate if self._last_rate is None else self._last_rate
        self.phi += 0.5 * (rate + previous) * dt
        self._last_rate = rate
        return self.phi


class NxtStateEstimator:
    """What the host knows from one gyro count and one tacho count per sample.

    phi integrates the gyro rate; theta = tacho + phi (the tacho measures the
    wheel relative to the body); theta_dot differences the tacho (nan on the
    first sample).  Used by the simulated `nxt` plant and by the service's
    NXT plant alike.
    """

    def __init__(self, gyro: GyroEstimator) -> None:
        self.gyro = gyro
        self._last: tuple[float, int] | None = None     # (time, tacho) of the previous sample

    def update(self, t: float, raw: int, tacho_deg: int) -> tuple[float, float, float, float]:
        rate = self.gyro.rate(raw)
        dt = 0.0 if self._last is None else t - self._last[0]
        phi = self.gyro.integrate(rate, dt)
        theta_dot = math.nan
        if self._last is not None and dt > 0:
            theta_dot = math.radians(tacho_deg - self._last[1]) / dt + rate
        self._last = (t, tacho_deg)
        return phi, rate, math.radians(tacho_deg) + phi, theta_dot


def tacho_degrees(relative_angle_rad: float) -> int:
    """Whole degrees, truncated toward minus infinity as an incremental encoder counts."""
    return math.floor(relative_angle_rad * RAD_TO_DEG)
