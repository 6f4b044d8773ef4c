"""Compiled loops over many runs and over one continuous run (numba).

Pure numpy spent ~85 % of its time in np.sin/np.cos (~8 ns an element on
these CPUs, no SIMD) plus temporaries; the compiled loop keeps each run's
state in registers and spreads runs over the cores.  The plant equations and
the control laws are those of sim/physics/dynamics.py and sim/control/laws.py, the same ones
the step-by-step plants and controllers use.
"""
from __future__ import annotations

import math

import numpy as np
from numba import prange

from sim.control.balance import hybrid
from sim.control.laws import balance_law, continuous_pid, pid_with_delay, saturate
from sim.jit import compiled, compiled_parallel
from sim.physics.drivetrain import (
    COULOMB,
    GAP,
    MODE,
    N_CONSTANTS,
    N_STATE,
    PHI,
    PHI_DOT,
    PSI_M,
    THETA,
    THETA_DOT,
    battery_terminal_mv,
    robot_tick,
)
from sim.physics.dynamics import Vector, accelerations, rk4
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


@compiled_parallel
def run_batch(kind: int, plant: Matrix, gains: Matrix, x0: Matrix, T: float, sub: int, u_limit: float,
              fall_limit: float, samples: int) -> tuple[Matrix, Vector, Vector]:
    """The discrete law (68) on N plants: plant (N, k) constants of ``kind`` (sim/physics/dynamics.py),
    gains (N, 4) = q0 q1 q2 gamma, x0 (N, 2) = phi0, phi_dot0; u_limit <= 0 means none.

    Returns final (N, 4), fell_at (N,) (nan if it stayed up), peak |u| (N,).
    """
    n = x0.shape[0]
    final = np.empty((n, 4))
    fell_at = np.full(n, np.nan)
    peak = np.zeros(n)
    h = T / sub
    for i in prange(n):
        p = plant[i]
        q0, q1, q2, gm = gains[i, 0], gains[i, 1], gains[i, 2], gains[i, 3]
        phi, phi_dot, theta, theta_dot = x0[i, 0], x0[i, 1], 0.0, 0.0
        u1 = u2 = e1 = e2 = 0.0
        pk = 0.0
        for k in range(samples):
            e = -phi
            u = saturate(pid_with_delay(q0, q1, q2, gm, u1, u2, e, e1, e2), u_limit)
            pk = max(pk, abs(u))
            u2, u1, e2, e1 = u1, u, e1, e
            phi, phi_dot, theta, theta_dot = rk4(kind, p, phi, phi_dot, theta, theta_dot, u, h, sub)
            if not abs(phi) <= fall_limit:
                fell_at[i] = (k + 1) * T
                break
        final[i, 0], final[i, 1], final[i, 2], final[i, 3] = phi, phi_dot, theta, theta_dot
        peak[i] = pk
    return final, fell_at, peak


# --------------------------------------------------------------------------- continuous loop
@compiled
def closed_loop_rhs(kind: int, p: Vector, kp: float, ki: float, kd: float, lim: float, x: Vector) -> Vector:
    """Continuous PID (55)-(56) around plant ``kind``: x = [phi, phi_dot, theta, theta_dot, xi], e = -phi."""
    cmd, xi_rate = continuous_pid(kp, ki, kd, lim, -x[0], -x[1], x[4])
    phi_ddot, theta_ddot = accelerations(kind, p, x[0], x[1], x[3], cmd)
    out = np.empty(5)
    out[0], out[1], out[2], out[3], out[4] = x[1], phi_ddot, x[3], theta_ddot, xi_rate
    return out


@compiled
def run_continuous(kind: int, p: Vector, kp: float, ki: float, kd: float, lim: float, x0: Vector, h: float,
                   sub: int, steps: int, fall_limit: float) -> tuple[Matrix, int]:
    """RK4 with ``sub`` inner steps per recorded step of ``h`` s; stops after the step where |phi|
    passes fall_limit.  Returns (states at every recorded step, steps done)."""
    X = np.empty((steps + 1, 5))
    X[0] = x0
    x = x0.copy()
    g = h / sub
    for i in range(steps):
        for _ in range(sub):
            k1 = closed_loop_rhs(kind, p, kp, ki, kd, lim, x)
            k2 = closed_loop_rhs(kind, p, kp, ki, kd, lim, x + 0.5 * g * k1)
            k3 = closed_loop_rhs(kind, p, kp, ki, kd, lim, x + 0.5 * g * k2)
            k4 = closed_loop_rhs(kind, p, kp, ki, kd, lim, x + g * k3)
            x = x + g / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
        X[i + 1] = x
        if not abs(x[0]) <= fall_limit:
            return X[: i + 2], i + 1
    return X, steps


# --------------------------------------------------------------------------- the balancing controller on the nxt plant
STAT_MAX_PHI, STAT_P95_PHI, STAT_MAX_THETA, STAT_P99_VOLTS, STAT_GAP, STAT_COULOMB = 0, 1, 2, 3, 4, 5
N_STATS = 6


@compiled_parallel
def run_balance_batch(robot: Matrix, battery_mv: Vector, delay: Vector, offset_error: Vector, gyro: Matrix,
                      phi0: Vector, seeds: Vector, K: Vector, Phi: Matrix, Gamma0: Vector, Gamma1: Vector,
                      M: Matrix, lag: int, T: float, tick: float, samples: int, calibration_samples: int,
                      drift_alpha: float, battery_period: float, fall_limit: float, settle_after: float,
                      gearbox: bool, g: Vector, Mc: Matrix, Mg: Matrix, base: Vector,
                      land: int) -> tuple[Vector, Matrix, Matrix]:
    """The balancing controller (sim/control/controllers.py's BalanceController: sim/control/laws.py
    ``balance_law``, or with
    ``gearbox`` sim/control/balance/hybrid.py ``quiet_balance_law``) on N `nxt` robots, step for step what
    sim/physics/plants.py's NxtPlant does inside sim/studies/simulate.py's sampled loop, through the same compiled chain
    (sim/physics/nxt_io.py, sim/physics/drivetrain.py): the robot held while the host averages
    ``calibration_samples`` gyro
    readings (one per tick; ``offset_error`` is added to that mean: a calibration made off) and reads the
    battery; then per sample the gyro counts (offset random walk, noise) and the tacho (the motor side of
    the gear play), the host's offset tracking, trapezoid and wheel angle, the law, whole-percent PWM of the
    battery as last read landing a link delay later at the next tick, the battery read again every
    ``battery_period`` s in a telegram that follows a motor command, and the drivetrain one tick at a time.
    The forward motion only: no yaw (sim/physics/yaw.py), so the motors' mean strength (in the robot's constants) is
    all it sees of two unequal motors; NxtPlant with two equal motors is the same robot to 1e-9.

    robot (N, 16): sim/physics/drivetrain.py constants; battery_mv (N,): the cells' open-circuit voltage; gyro
    (N, 5): offset, counts per deg/s, sign, noise, drift (the robot's GyroConfig); seeds: each robot's noise
    seed.  Returns fell_at (nan: stayed up), stats (N, N_STATS): max and p95 |phi| after ``settle_after`` s,
    max |theta|, p99 |volts| commanded, and the play and Coulomb friction the gearbox search settled on (nan without
    it); and the final true state (N, 4).
    """
    n = robot.shape[0]
    fell_at = np.full(n, np.nan)
    stats = np.full((n, N_STATS), np.nan)
    final = np.empty((n, 4))
    for i in prange(n):
        fell_at[i] = _balance_run(robot[i], battery_mv[i], delay[i], offset_error[i], gyro[i], phi0[i],
                                  int(seeds[i]), K, Phi, Gamma0, Gamma1, M, lag, T, tick, samples,
                                  calibration_samples, drift_alpha, battery_period, fall_limit, settle_after,
                                  gearbox, g, Mc, Mg, base, land, stats[i], final[i])
    return fell_at, stats, final


@compiled
def _balance_run(c: Vector, voc: float, delay: float, offset_error: float, gyro: Vector, phi0: float, seed: int,
                 K: Vector, Phi: Matrix, Gamma0: Vector, Gamma1: Vector, M: Matrix, lag: int, T: float,
                 tick: float, samples: int, calibration_samples: int, drift_alpha: float, battery_period: float,
                 fall_limit: float, settle_after: float, gearbox: bool, g: Vector, Mc: Matrix, Mg: Matrix,
                 base: Vector, land: int, stats: Vector, final: Vector) -> float:
    """One robot of run_balance_batch; fills stats and final, returns the time it fell (nan: it stayed up)."""
    sub = max(1, int(round(T / tick)))
    depth = int(math.ceil(delay / T)) + 2
    g_offset, g_scale, g_sign, g_noise, g_drift = gyro[0], gyro[1], gyro[2], gyro[3], gyro[4]
    # the robot (sim/physics/nxt_robot.py), held for calibration
    x = np.zeros(N_STATE)
    x[PHI], x[PSI_M] = phi0, -phi0
    x[MODE] = 1.0 if c[GAP] <= 0 else 0.0
    ticks = 0
    true_offset, offset_tick = g_offset, 0
    total = 0.0
    for _ in range(calibration_samples):
        true_offset = drifted_offset(true_offset, g_drift, (ticks - offset_tick) * tick, seed, ticks)
        offset_tick = ticks
        total += gyro_counts(true_offset, g_scale, g_sign, 0.0, g_noise, seed, ticks)
        ticks += 1
    terminal = battery_terminal_mv(c, voc, 0.0, 0.0)
    ticks0 = ticks
    # the host (sim/physics/nxt_host.py), and the battery as it reads it (sim/physics/plants.py NxtPlant._read_battery)
    offset = total / calibration_samples + offset_error
    battery = battery_reading_mv(terminal)
    v_max = max_motor_voltage(battery)
    battery_tick = ticks
    battery_at = -1.0                                  # s: when a battery reading is due (< 0: none)
    phi_hat, last_rate, last_t = phi0, 0.0, 0.0
    history = np.zeros(max(K.shape[0] - 5, lag, 1))
    estimate = np.array([phi0, 0.0, 0.0, 0.0, 0.0])
    n_hyp = hybrid.HYPOTHESES if gearbox else 1
    C = np.zeros((n_hyp, N_CONSTANTS))
    Z = np.zeros((n_hyp + 1, N_STATE))
    B = np.zeros(n_hyp)
    L = np.zeros(n_hyp)
    mem = np.zeros(hybrid.N_MEM)
    if gearbox:
        hybrid.reset_law(C, Z, B, L, mem, base, g, history, phi0)
    arrive_q = np.zeros(depth)
    power_q = np.zeros(depth)
    queued = 0
    duty = 0.0
    t = 0.0
    kept = 0
    phis = np.empty(samples)
    volts_seen = np.empty(samples)
    max_phi = 0.0
    max_theta = 0.0
    fell = math.nan
    for k in range(samples):
        # read (NxtPlant.read): the robot's sample at this tick, the host's estimate from it
        true_offset = drifted_offset(true_offset, g_drift, (ticks - offset_tick) * tick, seed, ticks)
        offset_tick = ticks
        raw = gyro_counts(true_offset, g_scale, g_sign, x[PHI_DOT], g_noise, seed, ticks)
        tacho = tacho_count(x[PSI_M])
        offset = track_offset(offset, raw, drift_alpha)
        rate = counts_to_rate(raw, offset, g_scale, g_sign)
        if k == 0:
            phi_hat = trapezoid(phi_hat, rate, rate, 0.0)
        else:
            phi_hat = trapezoid(phi_hat, rate, last_rate, t - last_t)
        last_rate, last_t = rate, t
        # update
        if gearbox:
            u, _raw = hybrid.quiet_balance_law(K, T, 0.0, g, Mc, Mg, base, C, Z, B, L, mem, history, phi_hat,
                                               rate, wheel_angle(float(tacho), phi_hat), battery, tick, land,
                                               0.0, 0.0, 0.0)
        else:
            u, _raw = balance_law(K, M, Phi, Gamma0, Gamma1, lag, T, 0.0, estimate, history, phi_hat, rate,
                                  wheel_angle(float(tacho), phi_hat), 0.0, 0.0, 0.0)
        # write (NxtPlant.write): whole-percent PWM, arriving a link delay later; the battery read now and then
        power = power_for_volts(u, v_max)
        volts_seen[k] = abs(power) / 100.0 * v_max
        queued = queue_push(arrive_q, power_q, queued, first_tick_at_or_after(ticks * tick + delay, tick), power)
        if battery_at < 0 and (ticks - battery_tick) * tick >= battery_period - 1e-9:
            battery_at = ticks * tick + delay          # its telegram follows the motor command's
        # advance (NxtRobot.step), one tick at a time
        for step in range(sub + 1):
            if battery_at >= 0 and (ticks + 1) * tick > battery_at + 1e-12:
                battery = battery_reading_mv(terminal)
                v_max = max_motor_voltage(battery)
                battery_tick = ticks
                battery_at = -1.0
            if step == sub:
                break
            while queued > 0 and arrive_q[0] <= ticks:
                duty = power_q[0]
                queued = queue_pop(arrive_q, power_q, queued)
            _applied, terminal = robot_tick(c, x, duty / 100.0, voc, tick)
            ticks += 1
        t = (ticks - ticks0) * tick
        if t > settle_after:
            phis[kept] = abs(x[PHI])
            kept += 1
            max_phi = max(max_phi, abs(x[PHI]))
        max_theta = max(max_theta, abs(x[THETA]))
        if not abs(x[PHI]) <= fall_limit:
            fell = t
            break
    done = k + 1 if samples > 0 else 0
    stats[STAT_MAX_PHI] = max_phi
    stats[STAT_MAX_THETA] = max_theta
    if kept > 0:
        stats[STAT_P95_PHI] = np.percentile(phis[:kept], 95.0)
    if done > 0:
        stats[STAT_P99_VOLTS] = np.percentile(volts_seen[:done], 99.0)
    if gearbox:
        w = int(mem[hybrid.M_WINNER])
        stats[STAT_GAP], stats[STAT_COULOMB] = C[w, GAP], C[w, COULOMB]
    final[0], final[1], final[2], final[3] = x[PHI], x[PHI_DOT], x[THETA], x[THETA_DOT]
    return fell
