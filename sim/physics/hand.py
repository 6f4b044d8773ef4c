"""A person's hand holding the robot by its wheels: not perfectly still (the body test's emulated person).

A hand held out still moves in two ways (Elble & Koller, *Tremor*, 1990; Raethjen et al., J. Neurophysiol.
84, 2000): physiological tremor, a narrow band at 8-12 Hz whose acceleration is a few hundredths of a
metre per second squared rms in healthy adults (0.01-0.1 m/s^2 reported), and a slow postural sway of a
few millimetres at 0.2-1 Hz.  Both move the axle the body hangs from; a pivot accelerating at a(t)
horizontally puts a torque - m_body L a(t) cos(phi) on a body hanging from it.  Drawn from a seed, the
same seed the same hand.
"""
from __future__ import annotations

import math

import numpy as np

TREMOR_BAND = (8.0, 12.0)          # Hz
TREMOR_RMS = 0.05                  # m/s^2 of the axle's horizontal acceleration
SWAY_BAND = (0.2, 1.0)             # Hz
SWAY_AMPLITUDE = 0.0015            # m each of the sway's components moves the axle
COMPONENTS = 8                     # sinusoids of the tremor's band (3 of the sway)


class Hand:
    """The axle's horizontal acceleration, m/s^2, at time t (s): a sum of sinusoids drawn from ``seed``."""

    def __init__(self, seed: int = 0, tremor_rms: float = TREMOR_RMS, sway_amplitude: float = SWAY_AMPLITUDE) -> None:
        rng = np.random.default_rng([int(seed), 0x4A4D])
        f_t = rng.uniform(*TREMOR_BAND, COMPONENTS)
        f_s = rng.uniform(*SWAY_BAND, 3)
        amp_t = np.full(COMPONENTS, tremor_rms * math.sqrt(2.0 / COMPONENTS))   # their sum has that rms
        amp_s = sway_amplitude * (2 * math.pi * f_s) ** 2                          # x'' of a sway of that size
        self.omega = 2 * math.pi * np.concatenate([f_t, f_s])
        self.amplitude = np.concatenate([amp_t, amp_s])
        self.phase = rng.uniform(0.0, 2 * math.pi, self.omega.size)

    def acceleration(self, t: float) -> float:
        return float(np.dot(self.amplitude, np.sin(self.omega * t + self.phase)))
