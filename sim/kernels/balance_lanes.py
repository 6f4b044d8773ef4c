"""The balancing Monte Carlo on the vector units: robots stepped in blocks of lanes.

sim/kernels/batch_kernel.py's ``run_balance_batch`` runs one robot at a time through ``_balance_run``.  Here a block
of ``BLOCK`` robots advances in lockstep (their ticks are the same: every robot is calibrated for the same
number of ticks, then moves ``sub`` ticks a sample).  Per sample each lane's host (the gyro, the estimate,
the law, the PWM and its link queue) runs as in ``_balance_run``, lane by lane: it branches on everything
and is a tenth of the ticks.  The drivetrain tick, 1 ms of physics, is where the time goes: there
``tick_lanes`` classifies each lane as sim/physics/drivetrain.py's ``robot_tick`` would start it (sliding in contact,
in the gap, held by static friction), moves them all one RK4 step of the whole tick together over the block's
arrays with libmvec's sin and cos (sim/physics/vector_math.py), checks whether an event fell inside the tick, and hands
those lanes (about 5 % of lane-ticks on the robustness robots) to ``robot_tick`` itself, from their unchanged
state.  The arithmetic is the scalar kernel's term for term and the sines are the same functions, so the two
kernels agree bit for bit (tests/test_batch_lanes.py; benchmarks/bench_robustness.py on 1,000 x 30 s).
"""
from __future__ import annotations

import math

import numpy as np
from numba import prange

from sim.control.balance import hybrid
from sim.control.laws import balance_law
from sim.jit import compiled, compiled_parallel
from sim.kernels.batch_kernel import (
    N_STATS,
    STAT_COULOMB,
    STAT_GAP,
    STAT_MAX_PHI,
    STAT_MAX_THETA,
    STAT_P95_PHI,
    STAT_P99_VOLTS,
)
from sim.physics.drivetrain import (
    COULOMB,
    GAP,
    I_IDLE,
    KB,
    MODE,
    N_CONSTANTS,
    N_STATE,
    OMEGA_M,
    PHI,
    PHI_DOT,
    PSI_M,
    R_BATTERY,
    RM,
    ROTOR,
    STATIC,
    STRENGTH,
    STUCK,
    THETA,
    THETA_DOT,
    battery_terminal_mv,
    robot_tick,
)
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
from sim.physics.vector_math import LANES, cos_block, sin_block

Matrix = Vector

BLOCK = 64                  # robots per block at most (each keeps 3,000 samples x 2 for its percentiles)

# the scratch rows of tick_lanes (one array of (N_SCRATCH, W))
(_VOLTS, _FRICTION, _VEFF, _REGIME, _DIRECTION, _STUCK_NEW, _S, _C, _P2, _D2, _W2, _P3, _D3, _W3, _P4, _D4, _W4,
 _A1, _B1, _A2, _B2, _A3, _B3, _A4, _B4, _DOT, _NEEDED) = range(27)
N_SCRATCH = 27
# what a lane does this tick: the scalar step, or one segment of the whole tick in contact sliding, in the
# gap, or held by static friction (sim/physics/drivetrain.py _slide, _gap, _stick with no event before its end)
SCALAR, SLIDE, FREE, STICK = 0.0, 1.0, 2.0, 3.0


@compiled
def _sign(v: float) -> float:
    return 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)


@compiled
def _stage(PT: Matrix, S: Matrix, phi: Vector, phi_dot: Vector, theta_dot: Vector, out_phi: Vector,
           out_theta: Vector) -> None:
    """Each lane's accelerations for its regime, term for term as sim/physics/drivetrain.py computes them: SLIDE
    ``nxt_accelerations`` at the friction-reduced voltage, FREE ``free_accelerations``, STICK ``stuck_motion``
    (out_theta unused; the friction torque it needs in S[_NEEDED]).  S[_S], S[_C] hold sin and cos of phi."""
    s_, c_, regime, veff, volts, needed = S[_S], S[_C], S[_REGIME], S[_VEFF], S[_VOLTS], S[_NEEDED]
    for j in range(out_phi.shape[0]):
        a, b, c, mgl, jm2, alpha, beta, fw = (PT[0, j], PT[1, j], PT[2, j], PT[3, j], PT[4, j], PT[5, j], PT[6, j],
                                              PT[7, j])
        s, co = s_[j], c_[j]
        pd, td = phi_dot[j], theta_dot[j]
        v, ve = volts[j], veff[j]
        # all three computed, one kept: no branch, so the loop stays on the vector units
        r1 = 2 * alpha * v - 2 * fw * pd + c * pd * pd * s                       # stuck_motion
        r2 = -2 * alpha * v + mgl * s
        stick_acc = (r1 + r2) / (a + b + 2 * c * co)
        stick_needed = 0.5 * (r1 - (a + c * co) * stick_acc)
        q1 = -2 * fw * td + c * pd * pd * s                                       # free_accelerations
        q2 = mgl * s
        det_free = a * b - (c * co) * (c * co)
        free_phi = (a * q2 - (c * co) * q1) / det_free
        free_theta = (b * q1 - (c * co) * q2) / det_free
        m11, m12, m22 = a + jm2, c * co - jm2, b + jm2                            # nxt_accelerations
        f_th = 2 * alpha * ve - 2 * (beta + fw) * td + 2 * beta * pd
        f_phi = -2 * alpha * ve + 2 * beta * td - 2 * beta * pd
        n1 = f_th + c * pd * pd * s
        n2 = f_phi + mgl * s
        det = m11 * m22 - m12 * m12
        nxt_phi = (m11 * n2 - m12 * n1) / det
        nxt_theta = (m22 * n1 - m12 * n2) / det
        mode = regime[j]
        stick, free = mode == STICK, mode == FREE
        out_phi[j] = stick_acc if stick else (free_phi if free else nxt_phi)
        out_theta[j] = 0.0 if stick else (free_theta if free else nxt_theta)
        needed[j] = stick_needed


@compiled
def _sincos(S: Matrix, phi: Vector) -> None:
    sin_block(phi, S[_S])
    cos_block(phi, S[_C])


@compiled
def _classify(PT: Matrix, XT: Matrix, S: Matrix, alive: np.ndarray, h: float) -> None:
    """Each lane's regime this tick, as robot_tick's first segment would choose it (no trigonometry needed):
    its friction and voltage in contact; in the gap the rotor's direction and whether it stops within the
    tick (then SCALAR: an event)."""
    volts, friction, veff, regime = S[_VOLTS], S[_FRICTION], S[_VEFF], S[_REGIME]
    direction, stuck_new = S[_DIRECTION], S[_STUCK_NEW]
    for j in range(volts.shape[0]):
        alpha, static, coulomb = PT[5, j], PT[STATIC, j], PT[COULOMB, j]
        dry = coulomb > 0 or static > 0
        v = volts[j]
        friction[j], veff[j], direction[j], stuck_new[j] = 0.0, v, 0.0, XT[STUCK, j]
        if not alive[j]:
            regime[j] = SCALAR
        elif XT[MODE, j] != 0.0:
            if XT[STUCK, j] > 0:
                regime[j] = STICK                        # checked once its friction torque is known
            else:
                omega = XT[THETA_DOT, j] - XT[PHI_DOT, j]
                if dry and omega == 0.0:
                    regime[j] = SCALAR                   # static friction decides: _slide's own business
                else:
                    regime[j] = SLIDE
                    fr = coulomb * _sign(omega) if dry else 0.0
                    friction[j] = fr
                    veff[j] = v - fr / alpha
        else:
            regime[j] = FREE
            d = 0.0
            omega_m = XT[OMEGA_M, j]
            if XT[STUCK, j] > 0:
                if abs(alpha * v) > static:
                    d = _sign(v)
                    stuck_new[j] = 0.0
            elif dry:
                if omega_m != 0.0:
                    d = _sign(omega_m)
                elif abs(alpha * v) > static:
                    d = _sign(v)
                else:
                    stuck_new[j] = 1.0
            direction[j] = d
            if dry and d != 0.0:
                final = (alpha * v - coulomb * d) / PT[6, j]
                if final * d < 0:
                    stop = (PT[ROTOR, j] / PT[6, j]) * math.log((omega_m - final) / -final)
                    if stop < h:
                        regime[j] = SCALAR               # the rotor stops within the tick


@compiled
def tick_lanes(robot: Matrix, idx: np.ndarray, PT: Matrix, XT: Matrix, duty: Vector, voc: Vector,
               alive: np.ndarray, h: float, terminal: Vector, S: Matrix, x_one: Vector) -> None:
    """One tick of ``h`` s on every alive lane (sim/physics/drivetrain.py ``robot_tick``): PT (N_CONSTANTS, W) the
    lanes' constants (robot[idx[j]] in columns), XT (N_STATE, W) their states, moved in place; terminal gets
    each lane's battery terminal voltage (mV)."""
    W = duty.shape[0]
    volts, friction, regime, needed = S[_VOLTS], S[_FRICTION], S[_REGIME], S[_NEEDED]
    for j in range(W):                                   # battery_terminal_mv, then the motor voltage
        d = duty[j] * PT[STRENGTH, j]
        r, rm, kb = PT[R_BATTERY, j], PT[RM, j], PT[KB, j]
        numerator = voc[j] - 1000.0 * r * (PT[I_IDLE, j] + 2.0 * d * (-0.625 * d - kb * XT[OMEGA_M, j]) / rm)
        term = numerator / (1.0 + r * 1.089 * 2.0 * d * d / rm)
        terminal[j] = term
        volts[j] = d * (0.001089 * term - 0.625)
    _classify(PT, XT, S, alive, h)
    phi, phi_dot, theta, theta_dot = XT[PHI], XT[PHI_DOT], XT[THETA], XT[THETA_DOT]
    p2, d2, w2, p3, d3, w3 = S[_P2], S[_D2], S[_W2], S[_P3], S[_D3], S[_W3]
    p4, d4, w4 = S[_P4], S[_D4], S[_W4]
    a1, b1, a2, b2, a3, b3, a4, b4 = S[_A1], S[_B1], S[_A2], S[_B2], S[_A3], S[_B3], S[_A4], S[_B4]
    half = 0.5 * h
    _sincos(S, phi)                                      # RK4, one step of h (sim/physics/dynamics.py rk4, _free_rk4,
    _stage(PT, S, phi, phi_dot, theta_dot, a1, b1)       # _stuck_rk4: one skeleton)
    for j in range(W):
        if regime[j] == STICK:                           # _stick's start: still held, still pushing?
            gap = PT[GAP, j] > 0
            slip0 = PT[STATIC, j] - abs(needed[j])
            pull0 = XT[MODE, j] * (PT[5, j] * volts[j] - needed[j]) if gap else 1.0
            if slip0 < 0 or pull0 < 0:
                regime[j] = SCALAR
    for j in range(W):
        p2[j], d2[j], w2[j] = phi[j] + half * phi_dot[j], phi_dot[j] + half * a1[j], theta_dot[j] + half * b1[j]
    _sincos(S, p2)
    _stage(PT, S, p2, d2, w2, a2, b2)
    for j in range(W):
        p3[j], d3[j], w3[j] = phi[j] + half * d2[j], phi_dot[j] + half * a2[j], theta_dot[j] + half * b2[j]
    _sincos(S, p3)
    _stage(PT, S, p3, d3, w3, a3, b3)
    for j in range(W):
        p4[j], d4[j], w4[j] = phi[j] + h * d3[j], phi_dot[j] + h * a3[j], theta_dot[j] + h * b3[j]
    _sincos(S, p4)
    _stage(PT, S, p4, d4, w4, a4, b4)
    f, fd, t, td = p2, d2, w2, S[_DOT]                   # the end states (the stage rows are free again)
    sixth = h / 6.0
    for j in range(W):
        f[j] = phi[j] + sixth * (phi_dot[j] + 2.0 * (d2[j] + d3[j]) + d4[j])
        t[j] = theta[j] + sixth * (theta_dot[j] + 2.0 * (w2[j] + w3[j]) + w4[j])
        fd[j] = phi_dot[j] + sixth * (a1[j] + 2.0 * (a2[j] + a3[j]) + a4[j])
    for j in range(W):
        td[j] = theta_dot[j] + sixth * (b1[j] + 2.0 * (b2[j] + b3[j]) + b4[j])
    _sincos(S, f)                                        # at the end: does the mesh still push, friction hold?
    _stage(PT, S, f, fd, td, a1, b1)
    direction, stuck_new = S[_DIRECTION], S[_STUCK_NEW]
    for j in range(W):
        mode = regime[j]
        if mode == SLIDE:
            if friction[j] != 0.0 and (td[j] - fd[j]) * _sign(friction[j]) <= 0:
                regime[j] = SCALAR                       # the relative motion stops within the tick
            elif PT[GAP, j] > 0:
                alpha, beta, rotor = PT[5, j], PT[6, j], PT[ROTOR, j]
                mesh = alpha * volts[j] - beta * (td[j] - fd[j]) - friction[j] - rotor * (b1[j] - a1[j])
                if XT[MODE, j] * mesh < 0:
                    regime[j] = SCALAR                   # the mesh would have to pull: the gap
        elif mode == STICK:
            if PT[STATIC, j] - abs(needed[j]) < 0:
                regime[j] = SCALAR                       # static friction gives way within the tick
            elif PT[GAP, j] > 0 and XT[MODE, j] * (PT[5, j] * volts[j] - needed[j]) < 0:
                regime[j] = SCALAR
        elif mode == FREE:                               # the rotor alone (exact), then: does it meet a flank?
            psi, w = XT[PSI_M, j], 0.0
            if stuck_new[j] <= 0:
                alpha, beta, coulomb, rotor = PT[5, j], PT[6, j], PT[COULOMB, j], PT[ROTOR, j]
                final = (alpha * volts[j] - coulomb * direction[j]) / beta
                k = math.exp(-h * beta / rotor)
                omega0 = XT[OMEGA_M, j]
                w = final + (omega0 - final) * k
                psi = psi + (final * h + (omega0 - final) * (rotor / beta) * (1.0 - k))
            rel = t[j] - f[j]
            if 0.5 * PT[GAP, j] - (psi - rel) <= 0 or 0.5 * PT[GAP, j] + (psi - rel) <= 0:
                regime[j] = SCALAR                       # a flank within the tick: the impact
            else:
                needed[j] = psi                          # kept for the write below
                a2[j] = w
    for j in range(W):
        mode = regime[j]
        if mode == SLIDE:
            XT[PHI, j], XT[PHI_DOT, j], XT[THETA, j], XT[THETA_DOT, j] = f[j], fd[j], t[j], td[j]
            XT[PSI_M, j] = t[j] - f[j] + XT[MODE, j] * 0.5 * PT[GAP, j]
            XT[OMEGA_M, j] = td[j] - fd[j]
        elif mode == STICK:
            XT[THETA, j] += f[j] - XT[PHI, j]
            XT[PHI, j], XT[PHI_DOT, j], XT[THETA_DOT, j] = f[j], fd[j], fd[j]
            XT[OMEGA_M, j] = 0.0
            XT[PSI_M, j] = XT[THETA, j] - XT[PHI, j] + XT[MODE, j] * 0.5 * PT[GAP, j]
        elif mode == FREE:
            XT[PHI, j], XT[PHI_DOT, j], XT[THETA, j], XT[THETA_DOT, j] = f[j], fd[j], t[j], td[j]
            XT[PSI_M, j], XT[OMEGA_M, j] = needed[j], a2[j]
            XT[STUCK, j] = stuck_new[j]
        elif alive[j]:                                   # everything else: the scalar step, from the same state
            for r in range(N_STATE):
                x_one[r] = XT[r, j]
            _v, terminal[j] = robot_tick(robot[idx[j]], x_one, duty[j], voc[j], h)
            for r in range(N_STATE):
                XT[r, j] = x_one[r]


# per-lane scalars of the host (one row each of an (N_HOST, W) array)
(H_TRUE_OFFSET, H_OFFSET_TICK, H_OFFSET, H_BATTERY, H_VMAX, H_BATTERY_TICK, H_BATTERY_AT, H_PHI_HAT,
 H_LAST_RATE, H_LAST_T, H_QUEUED, H_DUTY, H_KEPT, H_MAX_PHI, H_MAX_THETA, H_DONE) = range(16)
N_HOST = 16


@compiled
def _block(first: int, W: int, robot: Matrix, battery_mv: Vector, delay: Vector, offset_error: Vector,
           gyro: Matrix, phi0: Vector, seeds: Vector, K: Vector, Phi: Matrix, Gamma0: Vector, Gamma1: Vector,
           M: Matrix, lag: int, T: float, tick: float, samples: int, calibration_samples: int, drift_alpha: float,
           battery_period: float, fall_limit: float, settle_after: float, gearbox: bool, g: Vector, Mc: Matrix,
           Mg: Matrix, base: Vector, land: int, fell_at: Vector, stats: Matrix, final: Matrix) -> None:
    """Robots first .. first + W - 1 (the last block repeats its last robot to fill the lanes):
    sim/kernels/batch_kernel.py
    ``_balance_run`` on each, the ticks through tick_lanes."""
    n = robot.shape[0]
    sub = max(1, int(round(T / tick)))
    idx = np.empty(W, dtype=np.int64)
    for j in range(W):
        idx[j] = min(first + j, n - 1)
    PT = np.empty((N_CONSTANTS, W))
    XT = np.zeros((N_STATE, W))
    H = np.zeros((N_HOST, W))
    voc, duty, duty_fraction, terminal = np.empty(W), np.zeros(W), np.zeros(W), np.empty(W)
    alive = np.ones(W, dtype=np.bool_)
    fell = np.full(W, math.nan)
    depth_max = 2
    for j in range(W):
        depth_max = max(depth_max, int(math.ceil(delay[idx[j]] / T)) + 2)
    depth = np.empty(W, dtype=np.int64)
    arrive_q, power_q = np.zeros((W, depth_max)), np.zeros((W, depth_max))
    n_hist = max(K.shape[0] - 5, lag, 1)
    history = np.zeros((W, n_hist))
    estimate = np.zeros((W, 5))
    n_hyp = hybrid.HYPOTHESES if gearbox else 1
    C = np.zeros((W, n_hyp, N_CONSTANTS))
    Z = np.zeros((W, n_hyp + 1, N_STATE))
    B = np.zeros((W, n_hyp))
    L = np.zeros((W, n_hyp))
    mem = np.zeros((W, hybrid.N_MEM))
    phis = np.empty((W, max(samples, 1)))
    volts_seen = np.empty((W, max(samples, 1)))
    S = np.empty((N_SCRATCH, W))
    x_one = np.empty(N_STATE)
    ticks = 0
    for j in range(W):                                   # the robot, held for calibration
        r = idx[j]
        c = robot[r]
        for q in range(N_CONSTANTS):
            PT[q, j] = c[q]
        XT[PHI, j], XT[PSI_M, j] = phi0[r], -phi0[r]
        XT[MODE, j] = 1.0 if c[GAP] <= 0 else 0.0
        depth[j] = int(math.ceil(delay[r] / T)) + 2
        voc[j] = battery_mv[r]
        seed = int(seeds[r])
        g_offset, g_scale, g_sign, g_noise, g_drift = gyro[r, 0], gyro[r, 1], gyro[r, 2], gyro[r, 3], gyro[r, 4]
        true_offset, offset_tick, total = g_offset, 0, 0.0
        for q in range(calibration_samples):
            true_offset = drifted_offset(true_offset, g_drift, (q - offset_tick) * tick, seed, q)
            offset_tick = q
            total += gyro_counts(true_offset, g_scale, g_sign, 0.0, g_noise, seed, q)
        term = battery_terminal_mv(c, voc[j], 0.0, 0.0)
        terminal[j] = term
        H[H_TRUE_OFFSET, j], H[H_OFFSET_TICK, j] = true_offset, offset_tick
        H[H_OFFSET, j] = total / calibration_samples + offset_error[r]
        H[H_BATTERY, j] = battery_reading_mv(term)
        H[H_VMAX, j] = max_motor_voltage(H[H_BATTERY, j])
        H[H_BATTERY_TICK, j] = calibration_samples
        H[H_BATTERY_AT, j] = -1.0
        H[H_PHI_HAT, j] = phi0[r]
        estimate[j, 0] = phi0[r]
        if gearbox:
            hybrid.reset_law(C[j], Z[j], B[j], L[j], mem[j], base, g, history[j], phi0[r])
    ticks = calibration_samples
    ticks0 = ticks
    t = 0.0
    standing = W
    for k in range(samples):
        for j in range(W):                               # read, update, write: each lane's host
            if not alive[j]:
                continue
            r = idx[j]
            seed = int(seeds[r])
            true_offset = drifted_offset(H[H_TRUE_OFFSET, j], gyro[r, 4], (ticks - H[H_OFFSET_TICK, j]) * tick,
                                         seed, ticks)
            H[H_TRUE_OFFSET, j], H[H_OFFSET_TICK, j] = true_offset, ticks
            raw = gyro_counts(true_offset, gyro[r, 1], gyro[r, 2], XT[PHI_DOT, j], gyro[r, 3], seed, ticks)
            tacho = tacho_count(XT[PSI_M, j])
            offset = track_offset(H[H_OFFSET, j], raw, drift_alpha)
            H[H_OFFSET, j] = offset
            rate = counts_to_rate(raw, offset, gyro[r, 1], gyro[r, 2])
            if k == 0:
                phi_hat = trapezoid(H[H_PHI_HAT, j], rate, rate, 0.0)
            else:
                phi_hat = trapezoid(H[H_PHI_HAT, j], rate, H[H_LAST_RATE, j], t - H[H_LAST_T, j])
            H[H_PHI_HAT, j], H[H_LAST_RATE, j], H[H_LAST_T, j] = phi_hat, rate, t
            battery = H[H_BATTERY, j]
            if gearbox:
                u, _raw = hybrid.quiet_balance_law(K, T, 0.0, g, Mc, Mg, base, C[j], Z[j], B[j], L[j], mem[j],
                                                   history[j], phi_hat, rate,
                                                   wheel_angle(float(tacho), phi_hat), battery, tick, land,
                                                   0.0, 0.0, 0.0)
            else:
                u, _raw = balance_law(K, M, Phi, Gamma0, Gamma1, lag, T, 0.0, estimate[j], history[j], phi_hat,
                                      rate, wheel_angle(float(tacho), phi_hat), 0.0, 0.0, 0.0)
            v_max = H[H_VMAX, j]
            power = power_for_volts(u, v_max)
            volts_seen[j, k] = abs(power) / 100.0 * v_max
            H[H_QUEUED, j] = queue_push(arrive_q[j, :depth[j]], power_q[j, :depth[j]], int(H[H_QUEUED, j]),
                                        first_tick_at_or_after(ticks * tick + delay[r], tick), power)
            if H[H_BATTERY_AT, j] < 0 and (ticks - H[H_BATTERY_TICK, j]) * tick >= battery_period - 1e-9:
                H[H_BATTERY_AT, j] = ticks * tick + delay[r]
        for step in range(sub + 1):                      # advance, one tick at a time
            for j in range(W):
                if not alive[j]:
                    continue
                at = H[H_BATTERY_AT, j]
                if at >= 0 and (ticks + 1) * tick > at + 1e-12:
                    H[H_BATTERY, j] = battery_reading_mv(terminal[j])
                    H[H_VMAX, j] = max_motor_voltage(H[H_BATTERY, j])
                    H[H_BATTERY_TICK, j] = ticks
                    H[H_BATTERY_AT, j] = -1.0
                if step == sub:
                    continue
                queued = int(H[H_QUEUED, j])
                while queued > 0 and arrive_q[j, 0] <= ticks:
                    duty[j] = power_q[j, 0]
                    queued = queue_pop(arrive_q[j, :depth[j]], power_q[j, :depth[j]], queued)
                H[H_QUEUED, j] = queued
            if step == sub:
                break
            for j in range(W):
                duty_fraction[j] = duty[j] / 100.0
            tick_lanes(robot, idx, PT, XT, duty_fraction, voc, alive, tick, terminal, S, x_one)
            ticks += 1
        t = (ticks - ticks0) * tick
        for j in range(W):
            if not alive[j]:
                continue
            if t > settle_after:
                kept = int(H[H_KEPT, j])
                phis[j, kept] = abs(XT[PHI, j])
                H[H_KEPT, j] = kept + 1
                H[H_MAX_PHI, j] = max(H[H_MAX_PHI, j], abs(XT[PHI, j]))
            H[H_MAX_THETA, j] = max(H[H_MAX_THETA, j], abs(XT[THETA, j]))
            H[H_DONE, j] = k + 1
            if not abs(XT[PHI, j]) <= fall_limit:
                fell[j] = t
                alive[j] = False
                standing -= 1
        if standing == 0:
            break
    for j in range(W):
        r = idx[j]
        if r != first + j:
            continue
        fell_at[r] = fell[j]
        st = stats[r]
        st[STAT_MAX_PHI] = H[H_MAX_PHI, j]
        st[STAT_MAX_THETA] = H[H_MAX_THETA, j]
        kept, done = int(H[H_KEPT, j]), int(H[H_DONE, j])
        if kept > 0:
            st[STAT_P95_PHI] = np.percentile(phis[j, :kept], 95.0)
        if done > 0:
            st[STAT_P99_VOLTS] = np.percentile(volts_seen[j, :done], 99.0)
        if gearbox:
            w = int(mem[j, hybrid.M_WINNER])
            st[STAT_GAP], st[STAT_COULOMB] = C[j, w, GAP], C[j, w, COULOMB]
        final[r, 0], final[r, 1], final[r, 2], final[r, 3] = XT[PHI, j], XT[PHI_DOT, j], XT[THETA, j], XT[THETA_DOT, j]


@compiled
def lane_width(n: int) -> int:
    """Robots per block for n robots: BLOCK, or all n rounded up to whole vector registers when fewer."""
    return min(BLOCK, max(1, (n + LANES - 1) // LANES) * LANES)


@compiled_parallel
def run_balance_lanes(robot: Matrix, battery_mv: Vector, delay: Vector, offset_error: Vector, gyro: Matrix,
                      phi0: Vector, seeds: Vector, K: Vector, Phi: Matrix, Gamma0: Vector, Gamma1: Vector,
                      M: Matrix, lag: int, T: float, tick: float, samples: int, calibration_samples: int,
                      drift_alpha: float, battery_period: float, fall_limit: float, settle_after: float,
                      gearbox: bool, g: Vector, Mc: Matrix, Mg: Matrix, base: Vector,
                      land: int) -> tuple[Vector, Matrix, Matrix]:
    """sim/kernels/batch_kernel.py ``run_balance_batch`` (same arguments and results, to a few ulp) in blocks of lanes
    over the cores."""
    n = robot.shape[0]
    fell_at = np.full(n, np.nan)
    stats = np.full((n, N_STATS), np.nan)
    final = np.empty((n, 4))
    width = lane_width(n)
    blocks = (n + width - 1) // width
    for blk in prange(blocks):
        _block(blk * width, width, robot, battery_mv, delay, offset_error, gyro, phi0, seeds, K, Phi, Gamma0,
               Gamma1, M, lag, T, tick, samples, calibration_samples, drift_alpha, battery_period, fall_limit,
               settle_after, gearbox, g, Mc, Mg, base, land, fell_at, stats, final)
    return fell_at, stats, final
