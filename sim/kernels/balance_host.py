"""The host's side of a balancing Monte Carlo robot, written once: the scalar kernel (sim/kernels/batch_kernel.py
``_balance_run``) runs it on one robot, the lane kernel (sim/kernels/balance_lanes.py) on each lane of a block.

Step for step what sim/physics/plants.py's NxtPlant does inside sim/studies/simulate.py's sampled loop, through the
same compiled chain (sim/physics/nxt_io.py): the gyro calibrated while the robot is held, then per sample the
gyro counts (offset random walk, noise) and the tacho, the host's offset tracking, trapezoid and wheel angle,
the law (sim/control/laws.py ``balance_law`` or, with the gearbox part, sim/control/balance/hybrid.py
``quiet_balance_law``), whole-percent PWM of the battery as last read, landing a link delay later at the next
tick, and the battery read again every ``battery_period`` s in a telegram that follows a motor command.

W robots' hosts at once, the scalar kernel's W being 1: robot j's scalars are row j of H (W x N_HOST floats;
counts and ticks are whole numbers there, exact in a float64), its link queue row j of two (W x depth)
arrays (the first depth[j] its own), its law's arrays row j of the bank's.  One call a sample and one a tick
for all of them: a call per robot per tick (with its row views, each a reference count taken and given back)
cost the ideal gearbox's Monte Carlo 15 % more than the same code written inline.
"""
from __future__ import annotations

import math

import numpy as np

from sim.control.balance import hybrid
from sim.control.laws import balance_law
from sim.jit import compiled, inlined
from sim.physics.drivetrain import COULOMB, GAP, N_CONSTANTS, N_STATE, PHI_DOT, PSI_M, battery_terminal_mv
from sim.physics.dynamics import Vector
from sim.physics.nxt_io import (
    battery_reading_mv,
    counts_to_rate,
    drifted_offset,
    first_tick_at_or_after,
    gyro_counts,
    max_motor_voltage,
    power_for_volts,
    queue_pop,
    queue_push,
    tacho_count,
    track_offset,
    trapezoid,
    wheel_angle,
)

Matrix = Vector

# the host's scalars, one row of N_HOST
(H_TRUE_OFFSET, H_OFFSET_TICK, H_OFFSET, H_BATTERY, H_VMAX, H_BATTERY_TICK, H_BATTERY_AT, H_PHI_HAT,
 H_LAST_RATE, H_LAST_T, H_QUEUED, H_DUTY, H_KEPT, H_MAX_PHI, H_MAX_THETA, H_DONE) = range(16)
N_HOST = 16

# what a robot's run reports (run_balance_batch's stats)
STAT_MAX_PHI, STAT_P95_PHI, STAT_MAX_THETA, STAT_P99_VOLTS, STAT_GAP, STAT_COULOMB = 0, 1, 2, 3, 4, 5
N_STATS = 6


@compiled
def queue_depth(delay: float, T: float) -> int:
    """Motor commands that may be on their way at once over a link of ``delay`` s at T0 = T."""
    return int(math.ceil(delay / T)) + 2


@compiled
def law_bank(W: int, gearbox: bool) -> tuple[np.ndarray, np.ndarray, Matrix, Matrix, Matrix]:
    """W robots' banks of the gearbox part's drivetrain hypotheses (C, Z, B, L, mem); one unused row without it."""
    n_hyp = hybrid.HYPOTHESES if gearbox else 1
    return (np.zeros((W, n_hyp, N_CONSTANTS)), np.zeros((W, n_hyp + 1, N_STATE)), np.zeros((W, n_hyp)),
            np.zeros((W, n_hyp)), np.zeros((W, hybrid.N_MEM)))


@compiled
def host_calibrate(H: Matrix, j: int, c: Vector, voc: float, gyro: Vector, seed: int, offset_error: float, phi0: float,
                   calibration_samples: int, tick: float, gearbox: bool, g: Vector, base: Vector, C: Matrix,
                   Z: Matrix, B: Vector, L: Vector, mem: Vector, history: Vector, estimate: Vector) -> float:
    """The robot held while the host averages ``calibration_samples`` gyro readings (one a tick; ``offset_error``
    added to the mean: a calibration made off) and reads the battery; the law reset.  Returns the battery's
    terminal voltage (mV) with the motors off."""
    g_offset, g_scale, g_sign, g_noise, g_drift = gyro[0], gyro[1], gyro[2], gyro[3], gyro[4]
    true_offset, offset_tick, total = g_offset, 0, 0.0
    for q in range(calibration_samples):
        true_offset = drifted_offset(true_offset, g_drift, (q - offset_tick) * tick, seed, q)
        offset_tick = q
        total += gyro_counts(true_offset, g_scale, g_sign, 0.0, g_noise, seed, q)
    terminal = battery_terminal_mv(c, voc, 0.0, 0.0)
    hs = H[j]
    hs[H_TRUE_OFFSET], hs[H_OFFSET_TICK] = true_offset, offset_tick
    hs[H_OFFSET] = total / calibration_samples + offset_error
    hs[H_BATTERY] = battery_reading_mv(terminal)
    hs[H_VMAX] = max_motor_voltage(hs[H_BATTERY])
    hs[H_BATTERY_TICK] = calibration_samples
    hs[H_BATTERY_AT] = -1.0                           # s: when a battery reading is due (< 0: none)
    hs[H_PHI_HAT] = phi0
    estimate[0] = phi0
    if gearbox:
        hybrid.reset_law(C, Z, B, L, mem, base, g, history, phi0)
    return terminal


@inlined
def host_read(H: Matrix, j: int, r: int, k: int, ticks: int, t: float, XT: Matrix, gyro: Matrix, seeds: Vector,
              drift_alpha: float, tick: float) -> tuple[float, float, float]:
    """Sample k's reading on robot j (robot r of the draw, its state column j of XT), as the host makes it: its
    gyro counts (the offset's random walk, noise) and tacho, the offset tracking, the trapezoid.  Returns the
    host's (phi, phi_dot, theta)."""
    seed = int(seeds[r])
    hs = H[j]
    true_offset = drifted_offset(hs[H_TRUE_OFFSET], gyro[r, 4], (ticks - hs[H_OFFSET_TICK]) * tick, seed, ticks)
    hs[H_TRUE_OFFSET], hs[H_OFFSET_TICK] = true_offset, ticks
    raw = gyro_counts(true_offset, gyro[r, 1], gyro[r, 2], XT[PHI_DOT, j], gyro[r, 3], seed, ticks)
    tacho = tacho_count(XT[PSI_M, j])
    offset = track_offset(hs[H_OFFSET], raw, drift_alpha)
    hs[H_OFFSET] = offset
    rate = counts_to_rate(raw, offset, gyro[r, 1], gyro[r, 2])
    if k == 0:
        phi_hat = trapezoid(hs[H_PHI_HAT], rate, rate, 0.0)
    else:
        phi_hat = trapezoid(hs[H_PHI_HAT], rate, hs[H_LAST_RATE], t - hs[H_LAST_T])
    hs[H_PHI_HAT], hs[H_LAST_RATE], hs[H_LAST_T] = phi_hat, rate, t
    return phi_hat, rate, wheel_angle(float(tacho), phi_hat)


@inlined
def host_write(H: Matrix, j: int, r: int, k: int, ticks: int, u: float, delay: Vector, battery_period: float,
               tick: float, arrive_q: Matrix, power_q: Matrix, depth: np.ndarray, volts_seen: Matrix) -> None:
    """The law's u (V) on robot j: whole-percent PWM of the battery as last read, queued to land a link delay
    later; a battery reading asked for when due.  volts_seen[j, k] gets the |volts| commanded."""
    hs = H[j]
    v_max = hs[H_VMAX]
    power = power_for_volts(u, v_max)
    volts_seen[j, k] = abs(power) / 100.0 * v_max
    hs[H_QUEUED] = queue_push(arrive_q[j, :depth[j]], power_q[j, :depth[j]], int(hs[H_QUEUED]),
                              first_tick_at_or_after(ticks * tick + delay[r], tick), power)
    if hs[H_BATTERY_AT] < 0 and (ticks - hs[H_BATTERY_TICK]) * tick >= battery_period - 1e-9:
        hs[H_BATTERY_AT] = ticks * tick + delay[r]      # its telegram follows the motor command's


@compiled
def host_samples(H: Matrix, alive: np.ndarray, idx: np.ndarray, k: int, ticks: int, t: float, XT: Matrix,
                 gyro: Matrix, seeds: Vector, delay: Vector, drift_alpha: float, battery_period: float, tick: float,
                 K: Vector, Phi: Matrix, Gamma0: Vector, Gamma1: Vector, M: Matrix, lag: int, T: float,
                 gearbox: bool, g: Vector, Mc: Matrix, Mg: Matrix, base: Vector, land: int, C: np.ndarray,
                 Z: np.ndarray, B: Matrix, L: Matrix, mem: Matrix, history: Matrix, estimate: Matrix,
                 arrive_q: Matrix, power_q: Matrix, depth: np.ndarray, volts_seen: Matrix) -> None:
    """Sample k at tick ``ticks`` (t s into the run) on every standing robot j (robot idx[j] of the draw, its
    state column j of XT): read it, estimate, run the law, queue the PWM; volts_seen[j, k] gets the |volts|
    commanded."""
    for j in range(H.shape[0]):
        if not alive[j]:
            continue
        r = idx[j]
        phi_hat, rate, theta = host_read(H, j, r, k, ticks, t, XT, gyro, seeds, drift_alpha, tick)
        if gearbox:
            u, _raw = hybrid.quiet_balance_law(K, T, 0.0, g, Mc, Mg, base, C[j], Z[j], B[j], L[j], mem[j], history[j],
                                               phi_hat, rate, theta, H[j, H_BATTERY], tick, land, 0.0, 0.0, 0.0)
        else:
            u, _raw = balance_law(K, M, Phi, Gamma0, Gamma1, lag, T, 0.0, estimate[j], history[j], phi_hat, rate,
                                  theta, 0.0, 0.0, 0.0)
        host_write(H, j, r, k, ticks, u, delay, battery_period, tick, arrive_q, power_q, depth, volts_seen)


@compiled
def host_ticks(H: Matrix, alive: np.ndarray, ticks: int, tick: float, terminal: Vector, last: bool,
               arrive_q: Matrix, power_q: Matrix, depth: np.ndarray, duty: Vector) -> None:
    """Before tick ``ticks``, on every standing robot (``last``: the sample's end, no tick follows): a battery
    reading that is due lands, and the motor commands that arrived take hold; ``duty`` gets the duty each
    robot's motors run at (-1..1)."""
    for j in range(H.shape[0]):
        if not alive[j]:
            continue
        at = H[j, H_BATTERY_AT]
        if at >= 0 and (ticks + 1) * tick > at + 1e-12:
            H[j, H_BATTERY] = battery_reading_mv(terminal[j])
            H[j, H_VMAX] = max_motor_voltage(H[j, H_BATTERY])
            H[j, H_BATTERY_TICK] = ticks
            H[j, H_BATTERY_AT] = -1.0
        if not last:
            queued = int(H[j, H_QUEUED])
            while queued > 0 and arrive_q[j, 0] <= ticks:
                H[j, H_DUTY] = power_q[j, 0]
                queued = queue_pop(arrive_q[j, :depth[j]], power_q[j, :depth[j]], queued)
            H[j, H_QUEUED] = queued
        duty[j] = H[j, H_DUTY] / 100.0


@inlined
def host_record(H: Matrix, j: int, k: int, t: float, phi: float, theta: float, settle_after: float,
                phis: Matrix) -> None:
    """What sample k's end shows: |phi| kept for the percentile after ``settle_after`` s, the maxima."""
    if t > settle_after:
        kept = int(H[j, H_KEPT])
        phis[j, kept] = abs(phi)
        H[j, H_KEPT] = kept + 1
        H[j, H_MAX_PHI] = max(H[j, H_MAX_PHI], abs(phi))
    H[j, H_MAX_THETA] = max(H[j, H_MAX_THETA], abs(theta))
    H[j, H_DONE] = k + 1


@compiled
def host_stats(hs: Vector, phis: Vector, volts_seen: Vector, gearbox: bool, C: Matrix, mem: Vector,
               stats: Vector) -> None:
    """The run's stats: max and p95 |phi| after the settling time, max |theta|, p99 |volts| commanded, and the
    play and Coulomb friction the gearbox search settled on (nan without it)."""
    stats[STAT_MAX_PHI] = hs[H_MAX_PHI]
    stats[STAT_MAX_THETA] = hs[H_MAX_THETA]
    kept, done = int(hs[H_KEPT]), int(hs[H_DONE])
    if kept > 0:
        stats[STAT_P95_PHI] = np.percentile(phis[:kept], 95.0)
    if done > 0:
        stats[STAT_P99_VOLTS] = np.percentile(volts_seen[:done], 99.0)
    if gearbox:
        w = int(mem[hybrid.M_WINNER])
        stats[STAT_GAP], stats[STAT_COULOMB] = C[w, GAP], C[w, COULOMB]
