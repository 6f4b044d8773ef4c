"""Excitation signals for identification experiments: what is added to (or replaces) the motor command.

Two experiments (issue 19), each a run recorded with its excitation in every state record:

- ``motor_test``: the robot lying on its back, wheels in the air; the command *is* the excitation (open
  loop): small voltage steps around the breakaway voltage (static friction), larger steps both ways (motor
  gain, back-EMF, Coulomb friction from the steady speeds and the time constants), then a PRBS that
  reverses the motors again and again (each reversal crosses the gear play: the backlash).
- ``balance_prbs``: the live balancer keeps the robot up and a small PRBS of ``amplitude`` volts is added
  to its command, from ``settle`` s on (what it can and cannot give: docs/identification.md).  The first
  seconds are the balancer's own (the release and its search for the gear play lean the
  robot past the loop's 3 deg pause three times within 4 s on every one of four robots drawn 25 % off Table 1,
  which used up the pauses an experiment is allowed before its PRBS had begun).

A PRBS here is a random binary sequence held for ``bit_time`` s, drawn from ``seed`` (numpy's PCG64): the
same seed gives the same signal, in the loop and in the fit.  Values in volts.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from sim.errors import ParameterError

KINDS = ("motor_test", "balance_prbs")
MAX_BALANCE_AMPLITUDE = 0.6     # V: on a balancing robot (0.6 V in 0.1 s bits tipped a robot 25 % off Table 1;
#                                 0.3 V in 0.05 s bits leaned it 6 deg at most; the loop adds nothing past 8 deg)
MAX_MOTOR_AMPLITUDE = 7.0       # V: wheels in the air (the battery gives ~7.9 V at full PWM)
BALANCE_SETTLE = 5.0            # s of balancing before the PRBS starts

# (volts, seconds) of the motor test's step part: near breakaway, then both ways at three levels
MOTOR_STEPS = ((0.25, 1.0), (0.0, 0.5), (0.5, 1.0), (0.0, 0.5), (-0.25, 1.0), (0.0, 0.5), (-0.5, 1.0), (0.0, 0.5),
               (0.3333, 1.5), (0.0, 1.0), (-0.3333, 1.5), (0.0, 1.0), (0.6667, 1.5), (0.0, 1.0), (-0.6667, 1.5),
               (0.0, 1.0), (1.0, 1.5), (0.0, 1.0), (-1.0, 1.5), (0.0, 1.0))     # x amplitude (the first four: V)


@dataclass(frozen=True)
class Excitation:
    kind: str = "balance_prbs"
    amplitude: float = 0.3          # V
    bit_time: float = 0.05          # s a PRBS value is held
    duration: float = 40.0          # s of the experiment
    seed: int = 1
    settle: float | None = None     # s before the excitation starts (default: BALANCE_SETTLE balancing, at most
    #                                 half the experiment; 0 lying)

    def __post_init__(self) -> None:
        if self.settle is None:
            default = 0.0 if self.kind == "motor_test" else min(BALANCE_SETTLE, self.duration / 2)
            object.__setattr__(self, "settle", default)
        if self.kind not in KINDS:
            raise ParameterError("experiment", f"must be one of {', '.join(KINDS)}; got {self.kind!r}")
        limit = MAX_MOTOR_AMPLITUDE if self.kind == "motor_test" else MAX_BALANCE_AMPLITUDE
        if not (0 < self.amplitude <= limit):
            raise ParameterError("amplitude", f"must be within (0, {limit}] V for {self.kind}; got {self.amplitude}")
        if not (0.01 <= self.bit_time <= 2.0):
            raise ParameterError("bit_time", f"must be within [0.01, 2] s; got {self.bit_time}")
        if not (5.0 <= self.duration <= 120.0):
            raise ParameterError("duration", f"must be within [5, 120] s; got {self.duration}")
        if not (0.0 <= self.start < self.duration):
            raise ParameterError("settle", f"must be within [0, duration) s; got {self.settle}")

    @property
    def start(self) -> float:
        """s since the run started when the excitation begins."""
        return float(self.settle or 0.0)

    @property
    def open_loop(self) -> bool:
        """The excitation is the whole command (no controller): the wheels-free motor test."""
        return self.kind == "motor_test"

    @cached_property
    def _bits(self) -> np.ndarray:
        """The PRBS's values, drawn once (not at every sample of the loop)."""
        n = int(math.ceil(self.duration / self.bit_time)) + 1
        return np.where(np.random.default_rng(self.seed).random(n) < 0.5, -1.0, 1.0)

    def value(self, t: float) -> float:
        """Volts at time t (s since the run started): what the loop adds at each sample."""
        if t < self.start or t >= self.duration:
            return 0.0
        start = self.start
        if self.kind == "motor_test":
            for i, (level, span) in enumerate(MOTOR_STEPS):
                if t < start + span:
                    return level if i < 8 else level * self.amplitude        # the first four pairs: fixed small volts
                start += span
        idx = min(int((t - start) / self.bit_time), self._bits.size - 1)
        scale = self.amplitude * (0.5 if self.kind == "motor_test" else 1.0)
        return float(scale * self._bits[idx])

    def signal(self, t: np.ndarray) -> np.ndarray:
        """Volts at times t (the fits' and tests' view of ``value``)."""
        return np.array([self.value(float(x)) for x in np.asarray(t, dtype=float).ravel()])

    def as_dict(self) -> dict[str, float | int | str]:
        return {"kind": self.kind, "amplitude": self.amplitude, "bit_time": self.bit_time, "duration": self.duration,
                "seed": self.seed, "settle": self.start}
