"""The balancing Monte Carlo on the vector units: robots stepped in blocks of lanes.

sim/kernels/batch_kernel.py's ``run_balance_batch`` runs one robot at a time through ``_balance_run``.  Here a block
of ``BLOCK`` robots advances in lockstep (their ticks are the same: every robot is calibrated for the same
number of ticks, then moves ``sub`` ticks a sample).  Per sample each lane's host (the gyro, the estimate,
the law, the PWM and its link queue) is sim/kernels/balance_host.py's, the scalar kernel's own code, lane by
lane: it branches on everything and is a tenth of the ticks.  The drivetrain tick, 1 ms of physics, is where the
time goes: there ``tick_lanes`` classifies each lane as sim/physics/drivetrain.py's ``robot_tick`` would start it
(sliding in contact, in the gap, held by static friction), moves them all one RK4 step of the whole tick
together over the block's arrays with libmvec's sin and cos (sim/physics/vector_math.py), checks whether an event
fell inside the tick, and hands those lanes (about 5 % of lane-ticks on the robustness robots) to ``robot_tick``
itself, from their unchanged state.  With the gearbox part, its law's phases (sim/control/balance/hybrid.py) run
lane by lane too, but its hypotheses move on lanes between them (``gearbox_samples``): the block's banks, up to
5 W drivetrain states, through the same ``tick_lanes`` over each stretch of a duty (a stretch is several ticks,
so more of them hold an event: about a third go to ``robot_tick``).  Every formula of the tick is drivetrain.py's
own (its ``_sc`` forms, inlined into these loops), and the sines are the same functions, so the two kernels agree
bit for bit by construction (tests/test_batch_lanes.py checks it; benchmarks/bench_robustness.py on 1,000 x 30 s).
"""
from __future__ import annotations

import math

import numpy as np
from numba import prange

from sim.control.balance import hybrid
from sim.jit import compiled, compiled_parallel
from sim.kernels.balance_host import (
    H_BATTERY,
    N_HOST,
    N_STATS,
    host_calibrate,
    host_read,
    host_record,
    host_samples,
    host_stats,
    host_ticks,
    host_write,
    law_bank,
    queue_depth,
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
    contact_psi,
    flank_margin,
    free_accelerations_sc,
    mesh_torque_sc,
    motor_volts,
    robot_tick,
    rotor_direction,
    rotor_motion,
    rotor_stop_time,
    slide_margin,
    sliding_friction,
    stick_margins,
    stuck_motion_sc,
    terminal_mv_sc,
)
from sim.physics.dynamics import Vector, nxt_accelerations_sc, rk4_sum
from sim.physics.vector_math import block_width, cos_block, sin_block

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
def _stage(PT: Matrix, S: Matrix, phi: Vector, phi_dot: Vector, theta_dot: Vector, out_phi: Vector,
           out_theta: Vector) -> None:
    """Each lane's accelerations for its regime, term for term as sim/physics/drivetrain.py computes them: SLIDE
    ``nxt_accelerations`` at the friction-reduced voltage, FREE ``free_accelerations``, STICK ``stuck_motion``
    (its out_theta 0; the friction torque it needs in S[_NEEDED]).  S[_S], S[_C] hold sin and cos of phi.
    All three computed, one kept: no branch, so the loops stay on the vector units.  In two loops: the held
    drivetrain's first (its acceleration parked in out_theta), then the other two and the choice; one loop
    holding all three formulas' values took 7.8-8.8 ns a lane against 5.0 (the same bits)."""
    s_, c_, regime, veff, volts, needed = S[_S], S[_C], S[_REGIME], S[_VEFF], S[_VOLTS], S[_NEEDED]
    for j in range(out_phi.shape[0]):
        stick_acc, needed[j] = stuck_motion_sc(PT[0, j], PT[1, j], PT[2, j], PT[3, j], PT[5, j], PT[7, j], s_[j],
                                               c_[j], phi_dot[j], volts[j])
        out_theta[j] = stick_acc
    for j in range(out_phi.shape[0]):
        a, b, c, mgl, jm2, alpha, beta, fw = (PT[0, j], PT[1, j], PT[2, j], PT[3, j], PT[4, j], PT[5, j], PT[6, j],
                                              PT[7, j])
        s, co = s_[j], c_[j]
        pd, td = phi_dot[j], theta_dot[j]
        free_phi, free_theta = free_accelerations_sc(a, b, c, mgl, fw, s, co, pd, td)
        nxt_phi, nxt_theta = nxt_accelerations_sc(a, b, c, mgl, jm2, alpha, beta, fw, s, co, pd, td, veff[j])
        mode = regime[j]
        stick, free = mode == STICK, mode == FREE
        out_phi[j] = out_theta[j] if stick else (free_phi if free else nxt_phi)
        out_theta[j] = 0.0 if stick else (free_theta if free else nxt_theta)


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
                    fr = sliding_friction(coulomb, static, omega)
                    friction[j] = fr
                    veff[j] = v - fr / alpha
        else:
            regime[j] = FREE
            d, stuck_new[j] = rotor_direction(alpha, static, dry, XT[STUCK, j], XT[OMEGA_M, j], v)
            direction[j] = d
            if rotor_stop_time(alpha, PT[6, j], coulomb, PT[ROTOR, j], dry, XT[OMEGA_M, j], v, d) < h:
                regime[j] = SCALAR                       # the rotor stops within the tick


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
        term = terminal_mv_sc(PT[R_BATTERY, j], PT[RM, j], PT[KB, j], PT[I_IDLE, j], voc[j], d, XT[OMEGA_M, j])
        terminal[j] = term
        volts[j] = motor_volts(d, term)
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
            slip0, pull0 = stick_margins(PT[STATIC, j], PT[5, j], volts[j], needed[j], XT[MODE, j])
            if slip0 < 0 or (PT[GAP, j] > 0 and pull0 < 0):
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
        f[j] = rk4_sum(phi[j], sixth, phi_dot[j], d2[j], d3[j], d4[j])
        t[j] = rk4_sum(theta[j], sixth, theta_dot[j], w2[j], w3[j], w4[j])
        fd[j] = rk4_sum(phi_dot[j], sixth, a1[j], a2[j], a3[j], a4[j])
    for j in range(W):
        td[j] = rk4_sum(theta_dot[j], sixth, b1[j], b2[j], b3[j], b4[j])
    _sincos(S, f)                                        # at the end: does the mesh still push, friction hold?
    _stage(PT, S, f, fd, td, a1, b1)
    direction, stuck_new = S[_DIRECTION], S[_STUCK_NEW]
    for j in range(W):
        mode = regime[j]
        if mode == SLIDE:
            if friction[j] != 0.0 and slide_margin(friction[j], fd[j], td[j]) <= 0:
                regime[j] = SCALAR                       # the relative motion stops within the tick
            elif PT[GAP, j] > 0:
                mesh = mesh_torque_sc(PT[5, j], PT[6, j], PT[ROTOR, j], volts[j], friction[j], fd[j], td[j], a1[j],
                                      b1[j])
                if XT[MODE, j] * mesh < 0:
                    regime[j] = SCALAR                   # the mesh would have to pull: the gap
        elif mode == STICK:
            slip, pull = stick_margins(PT[STATIC, j], PT[5, j], volts[j], needed[j], XT[MODE, j])
            if slip < 0:
                regime[j] = SCALAR                       # static friction gives way within the tick
            elif PT[GAP, j] > 0 and pull < 0:
                regime[j] = SCALAR
        elif mode == FREE:                               # the rotor alone (exact), then: does it meet a flank?
            psi, w = XT[PSI_M, j], 0.0
            if stuck_new[j] <= 0:
                w, turned = rotor_motion(PT[5, j], PT[6, j], PT[COULOMB, j], PT[ROTOR, j], XT[OMEGA_M, j], volts[j],
                                         direction[j], h)
                psi = psi + turned
            rel = t[j] - f[j]
            if flank_margin(PT[GAP, j], 1.0, psi, rel) <= 0 or flank_margin(PT[GAP, j], -1.0, psi, rel) <= 0:
                regime[j] = SCALAR                       # a flank within the tick: the impact
            else:
                needed[j] = psi                          # kept for the write below
                a2[j] = w
    for j in range(W):
        mode = regime[j]
        if mode == SLIDE:
            XT[PHI, j], XT[PHI_DOT, j], XT[THETA, j], XT[THETA_DOT, j] = f[j], fd[j], t[j], td[j]
            XT[PSI_M, j] = contact_psi(t[j], f[j], XT[MODE, j], PT[GAP, j])
            XT[OMEGA_M, j] = td[j] - fd[j]
        elif mode == STICK:
            XT[THETA, j] += f[j] - XT[PHI, j]
            XT[PHI, j], XT[PHI_DOT, j], XT[THETA_DOT, j] = f[j], fd[j], fd[j]
            XT[OMEGA_M, j] = 0.0
            XT[PSI_M, j] = contact_psi(XT[THETA, j], XT[PHI, j], XT[MODE, j], PT[GAP, j])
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


# the gearbox part's hypotheses moved on lanes: a job is one drivetrain state of a robot's bank (row ``row`` of
# its Z, the constants of row ``crow`` of its C) moved from tick ``start`` to the stretch's end; the buffers
# hold a block's jobs (5 a robot at most) as tick_lanes' arrays, whole vector registers wide
(_J_LANE, _J_ROW, _J_CROW, _J_START) = range(4)


@compiled
def bank_buffers(cap: int) -> tuple[Vector, Vector, Vector, Vector, np.ndarray, Vector, Vector, Vector, np.ndarray,
                                   np.ndarray]:
    """Room for ``cap`` jobs (rounded up to whole vector registers): the constants by columns, the states,
    duties, emfs, which job moves, the terminal voltages, tick_lanes' scratch, its scalar state, each job's row
    of the block's constants as rows (tick_lanes' idx) and the jobs themselves (4 x cap)."""
    cap = block_width(cap, cap)
    return (np.zeros(N_CONSTANTS * cap), np.zeros(N_STATE * cap), np.zeros(cap), np.zeros(cap),
            np.zeros(cap, dtype=np.bool_), np.zeros(cap), np.zeros(N_SCRATCH * cap), np.zeros(N_STATE),
            np.zeros(cap, dtype=np.int64), np.zeros((4, cap), dtype=np.int64))


@compiled
def move_bank(m: int, end: int, C: np.ndarray, Z: np.ndarray, mem: Matrix, voc_of: Vector, tick: float, sub: int,
              land: int, buffers: tuple[Vector, Vector, Vector, Vector, np.ndarray, Vector, Vector, Vector,
                                        np.ndarray, np.ndarray]) -> None:
    """The first m jobs of ``buffers`` moved to tick ``end`` on their robot's duties, stretch by stretch
    (hybrid.py ``advance_on_duties``: each stretch one robot_tick of its length, here tick_lanes on all the
    jobs at once).  A job joins at the stretch that starts at its ``start`` (the ends of the stretches are the
    same points whatever the start: hybrid.py ``duty_stretch``)."""
    if m == 0:
        return
    pt_buf, xt_buf, duty_buf, voc_buf, alive_buf, term_buf, s_buf, x_one, idx_buf, jobs = buffers
    w = block_width(m, m)                                # whole registers: the pad repeats the last job, idle
    rows = C.reshape((C.shape[0] * C.shape[1], N_CONSTANTS))   # the scalar fallback's constants: C as it is
    PT = pt_buf[:N_CONSTANTS * w].reshape((N_CONSTANTS, w))
    XT = xt_buf[:N_STATE * w].reshape((N_STATE, w))
    S = s_buf[:N_SCRATCH * w].reshape((N_SCRATCH, w))
    duty, voc, alive, terminal, idx = duty_buf[:w], voc_buf[:w], alive_buf[:w], term_buf[:w], idx_buf[:w]
    lane, row, crow, start = jobs[_J_LANE], jobs[_J_ROW], jobs[_J_CROW], jobs[_J_START]
    tau = end
    for c in range(w):
        q = min(c, m - 1)
        j, i, ci = lane[q], row[q], crow[q]
        idx[c] = j * C.shape[1] + ci
        for r in range(N_CONSTANTS):
            PT[r, c] = C[j, ci, r]
        for r in range(N_STATE):
            XT[r, c] = Z[j, i, r]
        voc[c] = voc_of[j]
        if c < m:
            tau = min(tau, start[c])
    while tau < end:
        stop, dj = hybrid.duty_stretch(tau, end, sub, land)
        for c in range(w):
            alive[c] = c < m and start[c] <= tau
            duty[c] = mem[lane[min(c, m - 1)], hybrid.M_DUTIES + dj]
        tick_lanes(rows, idx, PT, XT, duty, voc, alive, (stop - tau) * tick, terminal, S, x_one)
        tau = stop
    for c in range(m):
        j, i = lane[c], row[c]
        for r in range(N_STATE):
            Z[j, i, r] = XT[r, c]


@compiled
def gearbox_samples(H: Matrix, alive: np.ndarray, idx: np.ndarray, k: int, ticks: int, t: float, XT: Matrix,
                    gyro: Matrix, seeds: Vector, delay: Vector, drift_alpha: float, battery_period: float,
                    tick: float, K: Vector, T: float, g: Vector, Mc: Matrix, Mg: Matrix, base: Vector, land: int,
                    C: np.ndarray, Z: np.ndarray, B: Matrix, L: Matrix, mem: Matrix, history: Matrix,
                    arrive_q: Matrix, power_q: Matrix, depth: np.ndarray, volts_seen: Matrix, laws: Matrix,
                    buffers: tuple[Vector, Vector, Vector, Vector, np.ndarray, Vector, Vector, Vector, np.ndarray,
                                   np.ndarray]) -> None:
    """sim/kernels/balance_host.py ``host_samples`` with the gearbox part, its law's phases (hybrid.py
    ``quiet_balance_law``) robot by robot, and the moves of the hypotheses between them on lanes: the block's
    whole banks over the period, then each winner to when its command lands.  laws (W, 7): each robot's reading
    (phi, phi_dot, theta), hypotheses running, winner, linear-law volts, the emf its law sees (mV)."""
    W = H.shape[0]
    sub = max(1, int(round(T / tick)))
    jobs = buffers[9]
    voc_of = laws[:, 6]
    m = 0
    for j in range(W):
        if not alive[j]:
            continue
        laws[j, 0], laws[j, 1], laws[j, 2] = host_read(H, j, idx[j], k, ticks, t, XT, gyro, seeds, drift_alpha, tick)
        n, reuse, voc_of[j] = hybrid.law_predict_start(C[j], Z[j], mem[j], H[j, H_BATTERY], T, tick, land)
        laws[j, 3] = n
        if hybrid.law_started(mem[j]):
            for i in range(n):
                jobs[_J_LANE, m], jobs[_J_ROW, m], jobs[_J_CROW, m] = j, i, i
                jobs[_J_START, m] = land if i == reuse else 0
                m += 1
    move_bank(m, sub, C, Z, mem, voc_of, tick, sub, land, buffers)
    m = 0
    ahead = C.shape[1]
    for j in range(W):
        if not alive[j]:
            continue
        n = int(laws[j, 3])
        if hybrid.law_started(mem[j]):
            hybrid.law_predicted(Z[j], B[j], mem[j], g, T, n)
        winner, laws[j, 5] = hybrid.law_correct(K, T, g, Mc, Mg, base, C[j], Z[j], B[j], L[j], mem[j], history[j],
                                                laws[j, 0], laws[j, 1], laws[j, 2], n, 0.0, 0.0, 0.0, 0.0, 0.0)
        laws[j, 4] = winner
        if land > 0:                                     # the look-ahead: only a command that lands later needs it
            jobs[_J_LANE, m], jobs[_J_ROW, m], jobs[_J_CROW, m], jobs[_J_START, m] = j, ahead, winner, sub
            m += 1
    move_bank(m, sub + land, C, Z, mem, voc_of, tick, sub, land, buffers)   # each winner to when its command lands
    for j in range(W):
        if not alive[j]:
            continue
        u, _raw = hybrid.law_output(T, 0.0, g, C[j], Z[j], mem[j], history[j], H[j, H_BATTERY], land,
                                    int(laws[j, 4]), laws[j, 5], 0.0, 0.0)
        host_write(H, j, idx[j], k, ticks, u, delay, battery_period, tick, arrive_q, power_q, depth, volts_seen)


@compiled
def _block(first: int, W: int, robot: Matrix, battery_mv: Vector, delay: Vector, offset_error: Vector,
           gyro: Matrix, phi0: Vector, seeds: Vector, K: Vector, Phi: Matrix, Gamma0: Vector, Gamma1: Vector,
           M: Matrix, lag: int, T: float, tick: float, samples: int, calibration_samples: int, drift_alpha: float,
           battery_period: float, fall_limit: float, settle_after: float, gearbox: bool, g: Vector, Mc: Matrix,
           Mg: Matrix, base: Vector, land: int, fell_at: Vector, stats: Matrix, final: Matrix) -> None:
    """Robots first .. first + W - 1 (the last block repeats its last robot to fill the lanes): each lane's host
    sim/kernels/balance_host.py's (as sim/kernels/batch_kernel.py ``_balance_run`` runs it), the ticks through
    tick_lanes."""
    n = robot.shape[0]
    sub = max(1, int(round(T / tick)))
    idx = np.empty(W, dtype=np.int64)
    for j in range(W):
        idx[j] = min(first + j, n - 1)
    PT = np.empty((N_CONSTANTS, W))
    XT = np.zeros((N_STATE, W))
    H = np.zeros((W, N_HOST))
    voc, duty, terminal = np.empty(W), np.zeros(W), np.empty(W)
    alive = np.ones(W, dtype=np.bool_)
    fell = np.full(W, math.nan)
    depth = np.empty(W, dtype=np.int64)
    for j in range(W):
        depth[j] = queue_depth(delay[idx[j]], T)
    arrive_q, power_q = np.zeros((W, depth.max())), np.zeros((W, depth.max()))
    history = np.zeros((W, max(K.shape[0] - 5, lag, 1)))
    estimate = np.zeros((W, 5))
    C, Z, B, L, mem = law_bank(W, gearbox)
    phis = np.empty((W, max(samples, 1)))
    volts_seen = np.empty((W, max(samples, 1)))
    S = np.empty((N_SCRATCH, W))
    x_one = np.empty(N_STATE)
    laws = np.zeros((W, 7))
    buffers = bank_buffers(W * hybrid.HYPOTHESES if gearbox else 1)
    for j in range(W):                                   # the robot, held for calibration
        r = idx[j]
        c = robot[r]
        for q in range(N_CONSTANTS):
            PT[q, j] = c[q]
        XT[PHI, j], XT[PSI_M, j] = phi0[r], -phi0[r]
        XT[MODE, j] = 1.0 if c[GAP] <= 0 else 0.0
        voc[j] = battery_mv[r]
        terminal[j] = host_calibrate(H, j, c, voc[j], gyro[r], int(seeds[r]), offset_error[r], phi0[r],
                                     calibration_samples, tick, gearbox, g, base, C[j], Z[j], B[j], L[j], mem[j],
                                     history[j], estimate[j])
    ticks = ticks0 = calibration_samples
    t = 0.0
    standing = W
    for k in range(samples):
        if gearbox:                                      # read, update, write: each lane's host
            gearbox_samples(H, alive, idx, k, ticks, t, XT, gyro, seeds, delay, drift_alpha, battery_period, tick, K,
                            T, g, Mc, Mg, base, land, C, Z, B, L, mem, history, arrive_q, power_q, depth,
                            volts_seen, laws, buffers)
        else:
            host_samples(H, alive, idx, k, ticks, t, XT, gyro, seeds, delay, drift_alpha, battery_period, tick, K,
                         Phi, Gamma0, Gamma1, M, lag, T, gearbox, g, Mc, Mg, base, land, C, Z, B, L, mem, history,
                         estimate, arrive_q, power_q, depth, volts_seen)
        for step in range(sub + 1):                      # advance, one tick at a time
            host_ticks(H, alive, ticks, tick, terminal, step == sub, arrive_q, power_q, depth, duty)
            if step == sub:
                break
            tick_lanes(robot, idx, PT, XT, duty, voc, alive, tick, terminal, S, x_one)
            ticks += 1
        t = (ticks - ticks0) * tick
        for j in range(W):
            if alive[j]:
                host_record(H, j, k, t, XT[PHI, j], XT[THETA, j], settle_after, phis)
                if not abs(XT[PHI, j]) <= fall_limit:
                    fell[j] = t
                    alive[j] = False
                    standing -= 1
        if standing == 0:
            break
    for j in range(W):
        r = idx[j]
        if r == first + j:
            fell_at[r] = fell[j]
            host_stats(H[j], phis[j], volts_seen[j], gearbox, C[j], mem[j], stats[r])
            for q, row in enumerate((PHI, PHI_DOT, THETA, THETA_DOT)):
                final[r, q] = XT[row, j]


@compiled
def lane_width(n: int) -> int:
    """Robots per block for n robots: even blocks of at most BLOCK (sim/physics/vector_math.py ``block_width``)."""
    return block_width(n, BLOCK)


@compiled_parallel
def run_balance_lanes(robot: Matrix, battery_mv: Vector, delay: Vector, offset_error: Vector, gyro: Matrix,
                      phi0: Vector, seeds: Vector, K: Vector, Phi: Matrix, Gamma0: Vector, Gamma1: Vector,
                      M: Matrix, lag: int, T: float, tick: float, samples: int, calibration_samples: int,
                      drift_alpha: float, battery_period: float, fall_limit: float, settle_after: float,
                      gearbox: bool, g: Vector, Mc: Matrix, Mg: Matrix, base: Vector,
                      land: int) -> tuple[Vector, Matrix, Matrix]:
    """sim/kernels/batch_kernel.py ``run_balance_batch`` (the same arguments, the same results bit for bit) in
    blocks of lanes over the cores."""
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
