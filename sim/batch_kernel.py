"""Compiled loops over many runs and over one continuous run (numba).

Pure numpy spent ~85 % of its time in np.sin/np.cos (~8 ns an element on
these CPUs, no SIMD) plus temporaries; the compiled loop keeps each run's
state in registers and spreads runs over the cores.  The plant equations and
the control laws are those of sim/dynamics.py and sim/laws.py, the same ones
the step-by-step plants and controllers use.
"""
from __future__ import annotations

import math

import numpy as np
from numba import prange

from .dynamics import Vector, accelerations, rk4
from .jit import compiled, compiled_parallel
from .laws import balance_law, continuous_pid, pid_with_delay, saturate
from .nxt_io import (
    counts_to_rate,
    drifted_offset,
    first_tick_at_or_after,
    gyro_counts,
    power_for_volts,
    queue_pop,
    queue_push,
    tacho_count,
    track_offset,
    trapezoid,
    volts_for_power,
    wheel_angle,
)

Matrix = Vector


@compiled_parallel
def run_batch(kind: int, plant: Matrix, gains: Matrix, x0: Matrix, T: float, sub: int, u_limit: float,
              fall_limit: float, samples: int) -> tuple[Matrix, Vector, Vector]:
    """The discrete law (68) on N plants: plant (N, k) constants of ``kind`` (sim/dynamics.py),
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
def run_balance_batch(plant: Matrix, v_max: Vector, delay: Vector, offset_error: Vector, gyro: Matrix,
                      phi0: Vector, seeds: Vector, K: Vector, Phi: Matrix, Gamma0: Vector, Gamma1: Vector,
                      M: Matrix, lag: int, T: float, tick: float, samples: int, calibration_samples: int,
                      drift_alpha: float, fall_limit: float,
                      settle_after: float) -> tuple[Vector, Vector, Vector, Matrix]:
    """The balancing controller (sim/laws.py ``balance_law``, as sim/controllers.py's BalanceController
    calls it) on N `nxt` robots, step for step what sim/plants.py's NxtPlant does inside
    sim/simulate.py's sampled loop, through the same compiled chain (sim/nxt_io.py): the robot held
    while the host averages ``calibration_samples`` gyro readings (one per tick; ``offset_error`` is
    added to that mean: a calibration made off), then per sample the gyro counts (offset random walk,
    noise) and the tacho, the host's offset tracking, trapezoid and wheel angle, the law, whole-percent
    PWM landing a link delay later at the next tick, and RK4 of sim/dynamics.py one tick at a time.

    plant (N, 8): nxt constants; gyro (N, 5): offset, counts per deg/s, sign, noise, drift (the robot's
    GyroConfig); seeds: each robot's noise seed.  Returns fell_at (nan: stayed up), max |phi| after
    ``settle_after`` s, max |theta| (rad), and the final true state (N, 4).
    """
    n = plant.shape[0]
    fell_at = np.full(n, np.nan)
    max_phi = np.zeros(n)
    max_theta = np.zeros(n)
    final = np.empty((n, 4))
    sub = max(1, int(round(T / tick)))
    depth = int(math.ceil(np.max(delay) / T)) + 2 if n else 2
    for i in prange(n):
        p = plant[i]
        seed = int(seeds[i])
        g_offset, g_scale, g_sign, g_noise, g_drift = gyro[i, 0], gyro[i, 1], gyro[i, 2], gyro[i, 3], gyro[i, 4]
        # the robot (sim/nxt_robot.py), held for calibration
        phi, phi_dot, theta, theta_dot = phi0[i], 0.0, 0.0, 0.0
        ticks = 0
        true_offset, offset_tick = g_offset, 0
        total = 0.0
        for _ in range(calibration_samples):
            true_offset = drifted_offset(true_offset, g_drift, (ticks - offset_tick) * tick, seed, ticks)
            offset_tick = ticks
            total += gyro_counts(true_offset, g_scale, g_sign, 0.0, g_noise, seed, ticks)
            ticks += 1
        ticks0 = ticks
        # the host (sim/nxt_host.py)
        offset = total / calibration_samples + offset_error[i]
        phi_hat, last_rate, last_t = phi0[i], 0.0, 0.0
        estimate = np.array([phi0[i], 0.0, 0.0, 0.0, 0.0])
        history = np.zeros(max(K.shape[0] - 5, lag, 1))
        arrive_q = np.zeros(depth)
        power_q = np.zeros(depth)
        queued = 0
        duty = 0.0
        t = 0.0
        for k in range(samples):
            # read (NxtPlant.read): the robot's sample at this tick, the host's estimate from it
            true_offset = drifted_offset(true_offset, g_drift, (ticks - offset_tick) * tick, seed, ticks)
            offset_tick = ticks
            raw = gyro_counts(true_offset, g_scale, g_sign, phi_dot, g_noise, seed, ticks)
            tacho = tacho_count(theta - phi)
            offset = track_offset(offset, raw, drift_alpha)
            rate = counts_to_rate(raw, offset, g_scale, g_sign)
            if k == 0:
                phi_hat = trapezoid(phi_hat, rate, rate, 0.0)
            else:
                phi_hat = trapezoid(phi_hat, rate, last_rate, t - last_t)
            last_rate, last_t = rate, t
            # update
            u, _raw = balance_law(K, M, Phi, Gamma0, Gamma1, lag, T, 0.0, estimate, history, phi_hat, rate,
                                  wheel_angle(tacho, phi_hat))
            # write (NxtPlant.write): whole-percent PWM, arriving a link delay later
            queued = queue_push(arrive_q, power_q, queued, first_tick_at_or_after(ticks * tick + delay[i], tick),
                                power_for_volts(u, v_max[i]))
            # advance (NxtRobot.step), one tick at a time
            for _ in range(sub):
                while queued > 0 and arrive_q[0] <= ticks:
                    duty = power_q[0]
                    queued = queue_pop(arrive_q, power_q, queued)
                phi, phi_dot, theta, theta_dot = rk4(3, p, phi, phi_dot, theta, theta_dot,
                                                     volts_for_power(duty, v_max[i]), tick, 1)
                ticks += 1
            t = (ticks - ticks0) * tick
            if t > settle_after:
                max_phi[i] = max(max_phi[i], abs(phi))
            max_theta[i] = max(max_theta[i], abs(theta))
            if not abs(phi) <= fall_limit:
                fell_at[i] = t
                break
        final[i, 0], final[i, 1], final[i, 2], final[i, 3] = phi, phi_dot, theta, theta_dot
    return fell_at, max_phi, max_theta, final
