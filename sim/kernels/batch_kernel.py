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

from sim.control.laws import continuous_pid, pid_with_delay, saturate
from sim.jit import compiled, compiled_parallel
from sim.kernels import balance_host
from sim.physics.drivetrain import GAP, MODE, N_STATE, PHI, PHI_DOT, PSI_M, THETA, THETA_DOT, robot_tick
from sim.physics.dynamics import Vector, accelerations, rk4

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


@compiled_parallel
def run_balance_batch(robot: Matrix, battery_mv: Vector, delay: Vector, offset_error: Vector, gyro: Matrix,
                      phi0: Vector, seeds: Vector, K: Vector, Phi: Matrix, Gamma0: Vector, Gamma1: Vector,
                      M: Matrix, lag: int, T: float, tick: float, samples: int, calibration_samples: int,
                      drift_alpha: float, battery_period: float, fall_limit: float, settle_after: float,
                      gearbox: bool, g: Vector, Mc: Matrix, Mg: Matrix, base: Vector,
                      land: int) -> tuple[Vector, Matrix, Matrix]:
    """The balancing controller (sim/control/controllers.py's BalanceController: sim/control/laws.py
    ``balance_law``, or with ``gearbox`` sim/control/balance/hybrid.py ``quiet_balance_law``) on N `nxt` robots,
    step for step what sim/physics/plants.py's NxtPlant does inside sim/studies/simulate.py's sampled loop: the
    host of sim/kernels/balance_host.py, the drivetrain one tick at a time.  The forward motion only: no yaw
    (sim/physics/yaw.py), so the motors' mean strength (in the robot's constants) is all it sees of two unequal
    motors; NxtPlant with two equal motors is the same robot to 1e-9.

    robot (N, 16): sim/physics/drivetrain.py constants; battery_mv (N,): the cells' open-circuit voltage; gyro
    (N, 5): offset, counts per deg/s, sign, noise, drift (the robot's GyroConfig); seeds: each robot's noise
    seed.  Returns fell_at (nan: stayed up), stats (N, N_STATS): max and p95 |phi| after ``settle_after`` s,
    max |theta|, p99 |volts| commanded, and the play and Coulomb friction the gearbox search settled on (nan without
    it); and the final true state (N, 4).
    """
    n = robot.shape[0]
    fell_at = np.full(n, np.nan)
    stats = np.full((n, balance_host.N_STATS), np.nan)
    final = np.empty((n, 4))
    for i in prange(n):
        fell_at[i] = _balance_run(i, robot, battery_mv, delay, offset_error, gyro, phi0, seeds, K, Phi, Gamma0, Gamma1,
                                  M, lag, T, tick, samples, calibration_samples, drift_alpha, battery_period,
                                  fall_limit, settle_after, gearbox, g, Mc, Mg, base, land, stats[i], final[i])
    return fell_at, stats, final


@compiled
def _balance_run(i: int, robot: Matrix, battery_mv: Vector, delay: Vector, offset_error: Vector, gyro: Matrix,
                 phi0: Vector, seeds: Vector, K: Vector, Phi: Matrix, Gamma0: Vector, Gamma1: Vector, M: Matrix,
                 lag: int, T: float, tick: float, samples: int, calibration_samples: int, drift_alpha: float,
                 battery_period: float, fall_limit: float, settle_after: float, gearbox: bool, g: Vector,
                 Mc: Matrix, Mg: Matrix, base: Vector, land: int, stats: Vector, final: Vector) -> float:
    """Robot i of run_balance_batch; fills stats and final, returns the time it fell (nan: it stayed up).
    The host is sim/kernels/balance_host.py's on one robot (W = 1), the robot sim/physics/drivetrain.py's
    ``robot_tick``."""
    sub = max(1, int(round(T / tick)))
    c, voc = robot[i], battery_mv[i]
    x = np.zeros(N_STATE)                              # the robot (sim/physics/nxt_robot.py), held for calibration
    x[PHI], x[PSI_M] = phi0[i], -phi0[i]
    x[MODE] = 1.0 if c[GAP] <= 0 else 0.0
    XT = x.reshape((N_STATE, 1))                       # (the host reads it as a block of one)
    idx, alive = np.full(1, i), np.ones(1, dtype=np.bool_)
    H = np.zeros((1, balance_host.N_HOST))
    depth = np.full(1, balance_host.queue_depth(delay[i], T))
    arrive_q, power_q = np.zeros((1, depth[0])), np.zeros((1, depth[0]))
    terminal, duty = np.empty(1), np.zeros(1)
    history = np.zeros((1, max(K.shape[0] - 5, lag, 1)))
    estimate = np.zeros((1, 5))
    C, Z, B, L, mem = balance_host.law_bank(1, gearbox)
    terminal[0] = balance_host.host_calibrate(H, 0, c, voc, gyro[i], int(seeds[i]), offset_error[i], phi0[i],
                                              calibration_samples, tick, gearbox, g, base, C[0], Z[0], B[0], L[0],
                                              mem[0], history[0], estimate[0])
    ticks = ticks0 = calibration_samples
    t = 0.0
    phis = np.empty((1, samples))
    volts_seen = np.empty((1, samples))
    fell = math.nan
    for k in range(samples):
        balance_host.host_samples(H, alive, idx, k, ticks, t, XT, gyro, seeds, delay, drift_alpha, battery_period,
                                  tick, K, Phi, Gamma0, Gamma1, M, lag, T, gearbox, g, Mc, Mg, base, land, C, Z, B, L,
                                  mem, history, estimate, arrive_q, power_q, depth, volts_seen)
        for step in range(sub + 1):                    # advance (NxtRobot.step), one tick at a time
            balance_host.host_ticks(H, alive, ticks, tick, terminal, step == sub, arrive_q, power_q, depth, duty)
            if step == sub:
                break
            _applied, terminal[0] = robot_tick(c, x, duty[0], voc, tick)
            ticks += 1
        t = (ticks - ticks0) * tick
        balance_host.host_record(H, 0, k, t, x[PHI], x[THETA], settle_after, phis)
        if not abs(x[PHI]) <= fall_limit:
            fell = t
            break
    balance_host.host_stats(H[0], phis[0], volts_seen[0], gearbox, C[0], mem[0], stats)
    final[0], final[1], final[2], final[3] = x[PHI], x[PHI_DOT], x[THETA], x[THETA_DOT]
    return fell
