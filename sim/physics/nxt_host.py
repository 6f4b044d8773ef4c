"""The host's side of the NXT chain: what it knows from one gyro count and one tacho count per sample.

Calibration is the mean of readings at rest; the offset is then tracked by the slow low-pass of
working balancers; phi integrates the rate (trapezoid); theta = tacho + phi (the tacho measures the
wheel relative to the body; with two wheels, the mean of their tachos: half degrees); theta_dot
differences the tacho (nan on the first sample).  The
simulated `nxt` plant (sim/physics/plants.py) and the service's NXT plant (service/hardware/nxt.py) both
run this class; the batch kernel calls the same compiled steps (sim/physics/nxt_io.py) in the same order.
"""
from __future__ import annotations

import math

import numpy as np

from sim.physics.nxt_io import counts_to_rate, track_offset, trapezoid, wheel_angle


def offset_tracking_alpha(sample_time: float) -> float:
    """The slow low-pass of the gyro offset that working balancers run (offset <- a offset + (1 - a) raw),
    at this sample time with NXTway-GS's time constant (a = 0.999 per 4 ms)."""
    return float(0.999 ** (sample_time / 0.004))


class NxtHostEstimator:
    """Counts in, (phi, phi_dot, theta, theta_dot) out; ``drift_alpha`` None: the offset is not tracked."""

    def __init__(self, counts_per_deg_s: float = 1.0, sign: float = 1.0, drift_alpha: float | None = None) -> None:
        self.counts_per_deg_s = counts_per_deg_s
        self.sign = sign
        self.alpha = -1.0 if drift_alpha is None else float(drift_alpha)
        self.offset: float | None = None
        self.noise: float | None = None
        self.phi = 0.0
        self._last: tuple[float, float, float] | None = None      # (time, tacho, rate) of the previous sample

    def calibrate(self, samples: list[int]) -> tuple[float, float]:
        """Offset and noise (counts) from readings at rest."""
        if len(samples) < 2:
            raise ValueError("calibration needs at least 2 samples")
        arr = np.asarray(samples, dtype=float)
        self.offset, self.noise = float(arr.mean()), float(arr.std(ddof=1))
        return self.offset, self.noise

    def start(self, offset: float, noise: float, phi0: float) -> None:
        """A run starts from a calibration made elsewhere (the brick's) and the angle the robot is held at."""
        self.offset, self.noise, self.phi, self._last = float(offset), float(noise), float(phi0), None

    def rate(self, raw: int) -> float:
        """One gyro count -> rad/s, the offset tracked first (as the balancers do)."""
        if self.offset is None:
            raise RuntimeError("gyro not calibrated")
        self.offset = track_offset(self.offset, float(raw), self.alpha)
        return counts_to_rate(float(raw), self.offset, self.counts_per_deg_s, self.sign)

    def update(self, t: float, raw: int, tacho_deg: float) -> tuple[float, float, float, float]:
        rate = self.rate(raw)
        if self._last is None:
            dt, last_rate = 0.0, rate
        else:
            dt, last_rate = t - self._last[0], self._last[2]
        self.phi = trapezoid(self.phi, rate, last_rate, dt)
        theta_dot = math.nan
        if self._last is not None and dt > 0:
            theta_dot = math.radians(tacho_deg - self._last[1]) / dt + rate
        self._last = (t, tacho_deg, rate)
        return self.phi, rate, wheel_angle(float(tacho_deg), self.phi), theta_dot
