"""The model-trust fit's compiled part: one short window of a run, its start fitted (sim/studies/model_check/trust.py).

Over a window of n samples the profile's drivetrain (sim/physics/drivetrain.py ``robot_tick``) is driven by the
PWM the brick really got, each sample read and written at its own ticks (as sim/kernels/replay_kernels.py
replays a fit's recording), from a start q that Levenberg-Marquardt fits to the window's gyro counts and tachos:

    q = [phi (rad), phi_dot (rad/s), theta_dot (rad/s), play (rad: where the motor side sits in the gap,
         -gap/2 .. gap/2, beyond either end in contact on that flank), omega_m (rad/s: the rotor's rate in the
         gap), gyro offset (counts), tacho fraction (deg: the motor sides' mean angle above the first tachos'
         mean), yaw rate (rad/s), turn fraction (deg: the yaw's share of the motor sides, W/2R psi, above the
         first tachos' half difference)]

The robot is the whole of it on its wheels (sim/physics/yaw.py ``drive_tick``: each wheel's PWM, the
motors' strengths, the yaw and the frictions that leave the forward motion while the wheels counter-rotate,
which the balancer's steering does every few seconds), so both tachos are fitted, each at its own telegram.

A window's arguments travel as three tuples: the robot (forward constants, the same while counter-rotating,
the yaw's, the motors' strengths), the window (each wheel's PWM, whole percent; each sample's ticks, n x 5:
the gyro's read, the right and left tachos' reads, the first ticks the right and left motors' new duties act
in; the gyro counts and tachos, the open-circuit battery mV, the tick, the gyro's counts per deg/s) and the
work arrays a replay fills (path, yaw path, tachos).

The start is all a window leaves free, so what no start explains is what the model gets wrong (and the sensors'
noise).  Released from the GIL (sim/jit.py ``released``): it runs beside a live loop on a service thread.
"""
from __future__ import annotations

import math

import numpy as np

from sim.jit import released
from sim.kernels.replay_kernels import IntVector
from sim.physics.drivetrain import GAP, MODE, N_STATE, OMEGA_M, PHI, PHI_DOT, PSI_M, STUCK, THETA, THETA_DOT
from sim.physics.dynamics import Vector
from sim.physics.yaw import HALF_TRACK, YAW, YAW_RATE, drive_tick

N_START = 9          # fitted; a start also carries the drivetrain's stuck flag (column N_START: static friction holds)
# forward-difference steps, one per element of q (its units): a tenth of what the sensors resolve or less
STEPS = np.array([1e-5, 1e-4, 1e-4, 1e-5, 1e-4, 1e-3, 1e-3, 1e-4, 1e-3])
TACHO_SIGMA = 0.4     # deg: a tacho residual of this weighs as one gyro count (whole degrees, floored)
GYRO_READ, RIGHT_READ, LEFT_READ, RIGHT_WRITE, LEFT_WRITE = 0, 1, 2, 3, 4      # columns of a window's ticks


@released
def start_state(q: Vector, stuck: float, psi0: float, turn0: float, gap: float, yc: Vector) -> tuple[Vector, Vector]:
    """The drivetrain's and the yaw's states (sim/physics/drivetrain.py, yaw.py) for a window's start ``q`` and
    stuck flag; psi0 the first tachos' mean, turn0 their half difference, rad."""
    x = np.zeros(N_STATE)
    psi_m = psi0 + math.radians(q[6])
    play = min(max(q[3], -0.5 * gap), 0.5 * gap)
    mode = 1.0 if q[3] >= 0.5 * gap else (-1.0 if q[3] <= -0.5 * gap else 0.0)
    if gap <= 0.0:
        mode = 1.0
    x[PHI], x[PHI_DOT], x[THETA_DOT] = q[0], q[1], q[2]
    x[PSI_M] = psi_m
    x[THETA] = psi_m + q[0] - play
    x[OMEGA_M] = q[4] if mode == 0.0 else q[2] - q[1]
    x[MODE] = mode
    x[STUCK] = stuck
    y = np.zeros(2)
    y[YAW] = (turn0 + math.radians(q[8])) / yc[HALF_TRACK]
    y[YAW_RATE] = q[7]
    return x, y


@released
def start_from_state(x: Vector, y: Vector, psi0: float, turn0: float, gap: float, yc: Vector,
                     offset: float) -> Vector:
    """``start_state``'s inverse: the start of a window that begins where another's path is (q and the stuck flag)."""
    q = np.empty(N_START + 1)
    q[0], q[1], q[2], q[4], q[5] = x[PHI], x[PHI_DOT], x[THETA_DOT], x[OMEGA_M], offset
    play = x[PSI_M] + x[PHI] - x[THETA]
    q[3] = play if x[MODE] == 0.0 else x[MODE] * (0.5 * gap + 1e-4)
    q[6] = math.degrees(x[PSI_M] - psi0)
    q[7] = y[YAW_RATE]
    q[8] = math.degrees(yc[HALF_TRACK] * y[YAW] - turn0)
    q[N_START] = x[STUCK]
    return q


Robot = tuple[Vector, Vector, Vector, Vector]
Window = tuple[Vector, Vector, IntVector, Vector, Vector, float, float, float]
Work = tuple[Vector, Vector, Vector]


@released
def window_path(robot: Robot, window: Window, q: Vector, stuck: float, psi0: float, turn0: float,
                work: Work) -> None:
    """The window replayed from start q.  Fills work's path (n x N_STATE) and yaw path (n x 2) with the states at
    each sample's gyro read and its tachos (n x 2) with each wheel's motor side angle, deg, at its tacho's read.
    right[0], left[0]: the PWM in force before the window; right[k + 1], left[k + 1] sample k's, each acting
    from its wheel's write tick."""
    c, c_turning, yc, strengths = robot
    right, left, ticks_of, _gyro, _measured, voc_mv, tick, _scale = window
    path, yaw_path, tachos = work
    x, y = start_state(q, stuck, psi0, turn0, c[GAP], yc)
    d_right, d_left = right[0] / 100.0, left[0] / 100.0
    at_right, at_left = -1, -1
    next_right, next_left = 0.0, 0.0
    ticks = ticks_of[0, GYRO_READ]
    for k in range(path.shape[0]):
        for which in (GYRO_READ, RIGHT_READ, LEFT_READ):
            while ticks < ticks_of[k, which]:
                if at_right >= 0 and ticks >= at_right:
                    d_right, at_right = next_right, -1
                if at_left >= 0 and ticks >= at_left:
                    d_left, at_left = next_left, -1
                drive_tick(c, c_turning, yc, x, y, d_right, d_left, strengths[0], strengths[1], voc_mv, tick)
                ticks += 1
            turn = yc[HALF_TRACK] * y[YAW]
            if which == GYRO_READ:
                path[k, :] = x
                yaw_path[k, 0], yaw_path[k, 1] = y[0], y[1]
            elif which == RIGHT_READ:
                tachos[k, 0] = math.degrees(x[PSI_M] + turn)
            else:
                tachos[k, 1] = math.degrees(x[PSI_M] - turn)
        next_right, at_right = right[k + 1] / 100.0, ticks_of[k, RIGHT_WRITE]
        next_left, at_left = left[k + 1] / 100.0, ticks_of[k, LEFT_WRITE]


@released
def residuals(robot: Robot, window: Window, q: Vector, stuck: float, work: Work, r: Vector) -> float:
    """The window's residuals at start q into ``r`` (3n: gyro counts, then each tacho's over TACHO_SIGMA); their
    sum of squares.  The window's tachos: n x 2, each wheel's, whole degrees."""
    gyro, measured, gyro_scale = window[3], window[4], window[7]
    path, tachos = work[0], work[2]
    n = gyro.shape[0]
    psi0 = math.radians(0.5 * (measured[0, 0] + measured[0, 1]))
    turn0 = math.radians(0.5 * (measured[0, 0] - measured[0, 1]))
    window_path(robot, window, q, stuck, psi0, turn0, work)
    cost = 0.0
    for k in range(n):
        r[k] = gyro[k] - (q[5] + gyro_scale * math.degrees(path[k, PHI_DOT]))
        # (the brick floors each count: 0.5 deg low on average)
        r[n + k] = (measured[k, 0] - (tachos[k, 0] - 0.5)) / TACHO_SIGMA
        r[2 * n + k] = (measured[k, 1] - (tachos[k, 1] - 0.5)) / TACHO_SIGMA
        cost += r[k] * r[k] + r[n + k] * r[n + k] + r[2 * n + k] * r[2 * n + k]
    return cost


@released
def _improve(robot: Robot, window: Window, q: Vector, stuck: float, work: Work, max_iterations: int) -> tuple[
        Vector, float]:
    """Levenberg-Marquardt from start q (forward differences): the start it ends at and its cost."""
    m = 3 * window[3].shape[0]
    r, r_try = np.empty(m), np.empty(m)
    jac = np.empty((m, N_START))
    lam = 1e-3
    cost = residuals(robot, window, q, stuck, work, r)
    for _ in range(max_iterations):
        for j in range(N_START):
            qj = q.copy()
            qj[j] += STEPS[j]
            residuals(robot, window, qj, stuck, work, r_try)
            jac[:, j] = (r_try - r) / STEPS[j]
        jtj = jac.T @ jac
        g = jac.T @ r
        if not (np.all(np.isfinite(jtj)) and np.all(np.isfinite(g))):
            break                       # a replay that left the numbers: this start goes no further
        improved, converged = False, False
        while lam < 1e8:
            a = jtj.copy()
            for j in range(N_START):    # (the ridge keeps a start element the window does not see solvable)
                a[j, j] += lam * (jtj[j, j] + 1e-6)
            q_try = q + np.linalg.solve(a, -g)
            c_try = residuals(robot, window, q_try, stuck, work, r_try)
            if c_try < cost:
                converged = cost - c_try < 1e-6 * cost
                q, cost = q_try, c_try
                r[:] = r_try
                lam = max(lam / 3.0, 1e-9)
                improved = True
                break
            lam *= 4.0
        if not improved or converged:
            break
    return q, cost


@released
def fit_window(robot: Robot, window: Window, starts: Vector, good_enough: float,
               max_iterations: int) -> tuple[Vector, float, Vector, Vector]:
    """The window's best start over ``starts`` (m x N_START + 1: q and the stuck flag, tried in order until one's
    gyro residual RMS is under ``good_enough`` counts), each improved by ``_improve``.  Returns (best q, its gyro
    residual RMS in counts, its path n x N_STATE, its yaw path n x 2)."""
    n = window[3].shape[0]
    work = (np.empty((n, N_STATE)), np.empty((n, 2)), np.empty((n, 2)))
    r = np.empty(3 * n)
    best_q, best_stuck = starts[0, :N_START].copy(), 0.0
    best_rms, best_cost = math.inf, math.inf
    for s in range(starts.shape[0]):
        stuck = starts[s, N_START]
        q, cost = _improve(robot, window, starts[s, :N_START].copy(), stuck, work, max_iterations)
        if cost < best_cost:
            best_cost, best_q, best_stuck = cost, q, stuck
            residuals(robot, window, q, stuck, work, r)
            best_rms = math.sqrt(np.sum(r[:n] * r[:n]) / n)
        if best_rms < good_enough:
            break
    residuals(robot, window, best_q, best_stuck, work, r)
    return best_q, best_rms, work[0], work[1]
