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
RAD_TO_DEG = 180.0 / math.pi


@compiled_parallel
def run_balance_batch(plant: Matrix, v_max: Vector, delay: Vector, offset_error: Vector, gyro_noise: Vector,
                      gyro_drift: Vector, phi0: Vector, seeds: Vector, K: Vector, Phi: Matrix, Gamma0: Vector,
                      Gamma1: Vector, M: Matrix, lag: int, T: float, inner_step: float, samples: int,
                      drift_alpha: float, fall_limit: float,
                      settle_after: float) -> tuple[Vector, Vector, Vector, Matrix]:
    """The balancing controller (sim/laws.py ``balance_law``, as sim/controllers.py's BalanceController
    calls it) on N `nxt` plants, step for step what sim/plants.py's NxtPlant does inside
    sim/simulate.py's sampled loop: gyro counts rounded and clipped (offset 600, noise, a random-walk
    drift), the offset tracked from the calibrated value, phi integrated (trapezoid), the tacho in
    whole degrees, PWM in whole percent of the battery's voltage, every command landing a link delay
    after the read at the first inner step, RK4 of sim/dynamics.py one inner step at a time.

    plant (N, 8): nxt constants; K as ``balance_law`` takes it.  Returns fell_at (nan: stayed up),
    max |phi| after ``settle_after`` s, max |theta| (rad), and the final true state (N, 4).
    """
    n = plant.shape[0]
    fell_at = np.full(n, np.nan)
    max_phi = np.zeros(n)
    max_theta = np.zeros(n)
    final = np.empty((n, 4))
    sub = max(1, int(round(T / inner_step)))
    depth = int(math.ceil(np.max(delay) / T)) + 2 if n else 2
    for i in prange(n):
        np.random.seed(int(seeds[i]))
        p = plant[i]
        phi, phi_dot, theta, theta_dot = phi0[i], 0.0, 0.0, 0.0
        true_offset = 600.0
        offset = 600.0 + offset_error[i]
        phi_hat, last_rate, last_t = phi0[i], 0.0, 0.0
        estimate = np.array([phi0[i], 0.0, 0.0, 0.0, 0.0])
        history = np.zeros(max(K.shape[0] - 5, lag, 1))
        lands_q = np.zeros(depth)
        volts_q = np.zeros(depth)
        queued = 0
        applied = 0.0
        t = 0.0
        for k in range(samples):
            # read (NxtPlant.read): the sensors as the NXT gives them, the host's estimate from them
            value = true_offset + 1.0 * 1.0 * phi_dot * RAD_TO_DEG
            if gyro_noise[i] > 0:
                value += np.random.normal(0.0, gyro_noise[i])
            raw = min(max(round(value), 0), 1023)
            tacho = math.floor((theta - phi) * RAD_TO_DEG)
            if drift_alpha > 0:
                offset = drift_alpha * offset + (1 - drift_alpha) * raw
            rate = 1.0 * (raw - offset) / 1.0 / RAD_TO_DEG
            previous = rate if k == 0 else last_rate
            phi_hat += 0.5 * (rate + previous) * (0.0 if k == 0 else t - last_t)
            last_rate, last_t = rate, t
            theta_meas = math.radians(tacho) + phi_hat
            # update
            u, _raw = balance_law(K, M, Phi, Gamma0, Gamma1, lag, T, 0.0, estimate, history, phi_hat, rate,
                                  theta_meas)
            # write (NxtPlant.write): whole-percent PWM, on its way for the link delay
            power = int(max(-100, min(100, round(100.0 * u / v_max[i]))))
            lands_q[queued], volts_q[queued] = t + delay[i], power / 100.0 * v_max[i]
            queued += 1
            # advance, one inner step at a time (NxtPlant.advance(inner_step), sub times)
            for _ in range(sub):
                end = t + inner_step
                while queued > 0:
                    before = max(0, math.ceil((lands_q[0] - t - 1e-12) / inner_step)) * inner_step
                    if before >= end - t - 1e-12:
                        break
                    applied = volts_q[0]
                    for j in range(queued - 1):
                        lands_q[j], volts_q[j] = lands_q[j + 1], volts_q[j + 1]
                    queued -= 1
                duration = end - t
                if duration > 1e-12:
                    steps = max(1, int(math.ceil(duration / inner_step - 1e-9)))
                    phi, phi_dot, theta, theta_dot = rk4(3, p, phi, phi_dot, theta, theta_dot, applied,
                                                         duration / steps, steps)
                t = end
                if gyro_drift[i] > 0 and inner_step > 0:
                    true_offset += np.random.normal(0.0, gyro_drift[i] * math.sqrt(inner_step))
            if t > settle_after:
                max_phi[i] = max(max_phi[i], abs(phi))
            max_theta[i] = max(max_theta[i], abs(theta))
            if not abs(phi) <= fall_limit:
                fell_at[i] = t
                break
        final[i, 0], final[i, 1], final[i, 2], final[i, 3] = phi, phi_dot, theta, theta_dot
    return fell_at, max_phi, max_theta, final
