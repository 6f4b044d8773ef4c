"""The NXT's sensor and actuator chain, once, compiled: every `nxt` integration calls these.

Facts (../shared/reference/nxt-direct-commands.md, sections 5-7):
- HiTechnic gyro: a 10-bit analog value, ~600 counts at rest, ~1 count per deg/s, clipped at the
  ADC ends; the brick samples its inputs and counters every 1 ms tick and a read returns the
  latest sample (sample-and-hold).
- Tacho: whole degrees of the motor shaft relative to the body, floored as an incremental encoder
  counts.
- Motors: the power byte is the PWM duty in whole percent, applied on the next 1 ms tick;
  volts = power / 100 * V_max with NXTway-GS's empirical V_max = 0.001089 V_B[mV] - 0.625, V_B the
  battery's terminal voltage, which sags under the motors' current (sim/physics/drivetrain.py); the host
  reads it (GETBATTERYLEVEL, whole steps of 13.848 mV) before a run and once a second during it.
- Host: counts -> rad/s with a calibrated offset, tracked by the slow low-pass of working balancers
  (offset <- a offset + (1 - a) raw), phi integrated by the trapezoid rule.

The simulated `nxt` plant (sim/physics/plants.py), the robot inside the emulated brick (sim/physics/nxt_robot.py),
the host side of the service's NXT plant (sim/physics/nxt_host.py) and the batch kernel
(sim/kernels/batch_kernel.py) all call these functions, so no second copy can drift apart.

Noise is counter-based: draw ``index`` of stream ``stream`` under ``seed`` is a pure function of
the three (splitmix64 hashing, Box-Muller), so the same robot gives the same counts whichever
integrator asks and in whatever order, and a batch's result does not depend on how it is split.
"""
from __future__ import annotations

import math

import numpy as np

from sim.jit import compiled

RAD_TO_DEG = 180.0 / math.pi
ADC_MAX = 1023
TICK = 1e-3                       # s: the brick's scheduler tick (sensors sampled, outputs applied)

# noise streams of one robot
GYRO_NOISE_STREAM = 1
GYRO_DRIFT_STREAM = 2

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_TO_UNIT = 1.0 / 9007199254740992.0          # 2^-53


@compiled
def _splitmix(x: np.uint64) -> np.uint64:
    z = x + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


@compiled
def _unit(seed: int, stream: int, index: int) -> float:
    """A uniform draw in (0, 1), a pure function of (seed, stream, index)."""
    base = _splitmix(np.uint64(seed) * _GOLDEN + np.uint64(stream))
    k = _splitmix(base ^ _splitmix(np.uint64(index)))
    return (float(k >> np.uint64(11)) + 0.5) * _TO_UNIT


@compiled
def normal(seed: int, stream: int, index: int) -> float:
    """A standard normal draw, a pure function of (seed, stream, index) (Box-Muller)."""
    u1 = _unit(seed, stream, 2 * index)
    u2 = _unit(seed, stream, 2 * index + 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


# --------------------------------------------------------------------------- the robot's side
@compiled
def gyro_counts(offset: float, counts_per_deg_s: float, sign: float, rate: float, noise_counts: float,
                seed: int, tick: int) -> int:
    """The gyro's raw value at ``tick`` for the true pitch rate ``rate`` (rad/s): rounded, clipped 0..1023."""
    value = offset + sign * counts_per_deg_s * rate * RAD_TO_DEG
    if noise_counts > 0:
        value += noise_counts * normal(seed, GYRO_NOISE_STREAM, tick)
    return int(min(max(round(value), 0), ADC_MAX))


@compiled
def drifted_offset(offset: float, drift_counts_per_sqrt_s: float, elapsed: float, seed: int, tick: int) -> float:
    """The gyro offset's random walk from one read to the next, ``elapsed`` s later (read at ``tick``):
    a Brownian motion seen at the read times is exactly N(0, sigma^2 elapsed) per interval."""
    if drift_counts_per_sqrt_s > 0 and elapsed > 0:
        return offset + drift_counts_per_sqrt_s * math.sqrt(elapsed) * normal(seed, GYRO_DRIFT_STREAM, tick)
    return offset


@compiled
def tacho_count(relative_angle: float) -> int:
    """Whole degrees of the motor shaft relative to the body, floored as an incremental encoder counts."""
    return int(math.floor(relative_angle * RAD_TO_DEG))


@compiled
def max_motor_voltage(battery_mv: float) -> float:
    """NXTway-GS empirical full-PWM voltage, V: 0.001089 V_B[mV] - 0.625.  (nxt_link/brick.py has its
    own copy: nxt_link imports nothing of sim/; tests/test_nxt_io.py pins the two together.)"""
    return 0.001089 * battery_mv - 0.625


BATTERY_DEFAULT_MV = 8000.0       # a fresh pack of six AA cells: what the host assumes before the first reading


@compiled
def volts_available(battery_mv: float) -> float:
    """The full-PWM voltage, V, the host counts on: from the battery's last reading, or from BATTERY_DEFAULT_MV
    while none has come (nan)."""
    return max_motor_voltage(battery_mv if math.isfinite(battery_mv) else BATTERY_DEFAULT_MV)


BATTERY_ADC_STEP_MV = 13.848      # GETBATTERYLEVEL reports whole steps of the brick's ADC


@compiled
def battery_reading_mv(terminal_mv: float) -> float:
    """What GETBATTERYLEVEL reports for the battery's terminal voltage, mV: whole ADC steps.  (nxt_link's
    emulator has its own copy; tests/test_nxt_io.py pins the two together.)"""
    return float(int(int(terminal_mv / BATTERY_ADC_STEP_MV) * BATTERY_ADC_STEP_MV))


@compiled
def power_for_volts(volts: float, v_max: float) -> int:
    """A voltage as whole-percent PWM of the battery-limited maximum, clipped to +-100 (0 if not finite)."""
    if not math.isfinite(volts) or v_max <= 0:
        return 0
    return int(max(-100, min(100, round(100.0 * volts / v_max))))


@compiled
def volts_for_power(power: float, v_max: float) -> float:
    """What a PWM power gives at the motor, V."""
    return power / 100.0 * v_max


@compiled
def first_tick_at_or_after(t: float, tick: float) -> int:
    """The tick at which something arriving at time ``t`` takes effect (the firmware applies outputs on
    the next 1 ms tick; an arrival exactly on a tick takes effect there)."""
    return int(math.ceil(t / tick - 1e-9))


# --------------------------------------------------------------------------- the host's side
@compiled
def counts_to_rate(raw: float, offset: float, counts_per_deg_s: float, sign: float) -> float:
    """Gyro counts -> pitch rate, rad/s."""
    return sign * (raw - offset) / counts_per_deg_s / RAD_TO_DEG


@compiled
def track_offset(offset: float, raw: float, alpha: float) -> float:
    """The slow low-pass of working balancers (offset <- a offset + (1 - a) raw); alpha <= 0: off."""
    if alpha > 0:
        return alpha * offset + (1.0 - alpha) * raw
    return offset


@compiled
def trapezoid(phi: float, rate: float, last_rate: float, dt: float) -> float:
    """phi integrated from the rate by the trapezoid rule (a rectangle errs by ~50 % at 0.1 s while the
    body falls)."""
    return phi + 0.5 * (rate + last_rate) * dt


def mean_tacho(right: int, left: int) -> float:
    """The wheels' mean tacho, deg, as theta is made of (whole degrees while they agree, else halves)."""
    return right if right == left else 0.5 * (right + left)


@compiled
def wheel_angle(tacho_deg: float, phi: float) -> float:
    """theta from the tacho (motor shaft relative to the body) and phi: theta = tacho + phi."""
    return math.radians(tacho_deg) + phi


# --------------------------------------------------------------------------- the link's delay queue
@compiled
def queue_push(lands: np.ndarray, values: np.ndarray, count: int, at: float, value: float) -> int:
    """Append (at, value) to a fixed-size queue in arrival order; returns the new count (a full queue
    drops the oldest: the link cannot hold more commands than its depth)."""
    if count == lands.shape[0]:
        for j in range(count - 1):
            lands[j], values[j] = lands[j + 1], values[j + 1]
        count -= 1
    lands[count], values[count] = at, value
    return count + 1


@compiled
def queue_pop(lands: np.ndarray, values: np.ndarray, count: int) -> int:
    """Remove the oldest entry; returns the new count."""
    for j in range(count - 1):
        lands[j], values[j] = lands[j + 1], values[j + 1]
    return count - 1
