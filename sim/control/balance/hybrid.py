"""The balancer on a gearbox with play and dry friction, compiled: one sample of it (sim/control/balance/gearbox.py
says what each piece is for; docs/balance.md, section 6).

``quiet_balance_law`` is what sim/control/controllers.py's BalanceController calls on such a robot and what the batch
kernel (sim/kernels/batch_kernel.py) calls in its robustness runs.  Its state lives in arrays the caller keeps:
- C (H, 16): each hypothesis' drivetrain constants (the design's robot with its own play and friction),
- Z (H + 1, 8): each one's sim/physics/drivetrain.py state (row H: scratch for the look-ahead),
- B (H,): each one's bias of the host's phi; L (H,): its log-likelihood this search period,
- mem (N_MEM,): the rest (wheel-angle integral, the duty timeline, the search's centre and steps, ...),
- history: the linear law's past commands, u(k-1), u(k-2), ...
"""
from __future__ import annotations

import math

import numpy as np

from sim.control.laws import saturate
from sim.jit import compiled
from sim.physics.drivetrain import (
    COULOMB,
    GAP,
    MODE,
    OMEGA_M,
    PHI,
    PHI_DOT,
    PSI_M,
    STATIC,
    STRENGTH,
    STUCK,
    THETA,
    THETA_DOT,
    open_circuit_mv,
    robot_tick,
)
from sim.physics.dynamics import Vector
from sim.physics.nxt_io import BATTERY_DEFAULT_MV, max_motor_voltage, power_for_volts

Matrix = Vector

# mem
M_XI, M_FLANK, M_COUNT, M_GAP, M_COULOMB, M_GAP_STEP, M_COULOMB_STEP = 0, 1, 2, 3, 4, 5, 6
M_STARTED, M_WINNER, M_VOC, M_BATTERY, M_ACTIVE, M_SETTLED = 7, 8, 9, 10, 11, 12
M_DUTIES = 13            # the duties written, newest first: the one written last sample, the one before, ...
DUTY_DEPTH = 7           # enough for a link delay of up to 5 sample times
HYPOTHESES = 5
M_RATE = M_DUTIES + DUTY_DEPTH     # each hypothesis' bias of the host's gyro rate, rad/s (its offset tracking's)
# the last look-ahead (row H of Z): which hypothesis it moved (index + 1; 0: none to reuse), on which emf and duty
M_AHEAD = M_RATE + HYPOTHESES
M_AHEAD_VOC, M_AHEAD_DUTY = M_AHEAD + 1, M_AHEAD + 2
N_MEM = M_AHEAD + 3
# the design's parameters (GearboxDesign.parameters())
G_START_GAP, G_START_COULOMB, G_GAP_STEP, G_COULOMB_STEP, G_MIN_GAP_STEP, G_MIN_COULOMB_STEP = 0, 1, 2, 3, 4, 5
G_STATIC_RATIO, G_PERIOD, G_CATCH_UP, G_RATE_SD, G_TACHO_SD, G_RECHECK, G_SWITCH = 6, 7, 8, 9, 10, 11, 12
G_MAX_GAP, G_BIAS_DECAY, G_GUARD = 13, 14, 15
N_G = 16
OFFSET_GAP = np.array([0.0, -1.0, 1.0, 0.0, 0.0])
OFFSET_COULOMB = np.array([0.0, 0.0, 0.0, -1.0, 1.0])
ONE_DEGREE = math.pi / 180.0
# V: while driving, a braking torque crosses the play to the back flank only when worth this much more than
# the switch: fourteen 30 s drives at 0.2 m/s on the simulated Table 1 robot (4.5 ms link) leaned up to 5.9
# deg without it (two over 5), up to 4.6 with 0.15 V at the same p95 (0.9 deg), up to 4.2 with 0.3 V at a
# higher p95 (1.1 deg); standing still (no drive) nothing changes
CRUISE_HYSTERESIS = 0.15


@compiled
def _sign(v: float) -> float:
    return 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)


@compiled
def place_hypotheses(C: Matrix, base: Vector, mem: Vector, static_ratio: float, max_gap: float = math.inf) -> None:
    """Each hypothesis' constants: the design's robot at the centre, or a step off it on one axis (within the
    plausible: no play below 0 nor above ``max_gap``, no friction below 0).  New constants: the last look-ahead
    is no longer any hypothesis' prediction."""
    mem[M_AHEAD] = 0.0
    for j in range(C.shape[0]):
        C[j, :] = base
        C[j, GAP] = min(max(mem[M_GAP] + OFFSET_GAP[j] * mem[M_GAP_STEP], 0.0), max_gap)
        C[j, COULOMB] = max(mem[M_COULOMB] + OFFSET_COULOMB[j] * mem[M_COULOMB_STEP], 0.0)
        C[j, STATIC] = static_ratio * C[j, COULOMB]


@compiled
def _consistent(z: Vector, gap: float) -> None:
    """A state taken over from another hypothesis, made consistent with this one's play: in contact the motor
    side sits on its flank; in the gap it stays within it; without play it is always in contact."""
    half = 0.5 * gap
    rel = z[THETA] - z[PHI]
    if gap <= 0.0:
        z[MODE] = 1.0 if z[MODE] >= 0 else -1.0
    if z[MODE] != 0.0:
        z[PSI_M] = rel + z[MODE] * half
        z[OMEGA_M] = z[THETA_DOT] - z[PHI_DOT]
    else:
        z[PSI_M] = min(max(z[PSI_M], rel - half), rel + half)


@compiled
def reset_law(C: Matrix, Z: Matrix, B: Vector, L: Vector, mem: Vector, base: Vector, g: Vector,
              history: Vector, phi0: float) -> None:
    """A robot held at phi0, at rest: every hypothesis there, the motor side in the middle of its play."""
    mem[:] = 0.0
    mem[M_GAP], mem[M_COULOMB] = g[G_START_GAP], g[G_START_COULOMB]
    mem[M_GAP_STEP], mem[M_COULOMB_STEP] = g[G_GAP_STEP], g[G_COULOMB_STEP]
    mem[M_FLANK] = 1.0
    mem[M_VOC] = BATTERY_DEFAULT_MV
    mem[M_BATTERY] = math.nan
    mem[M_ACTIVE] = C.shape[0]
    history[:] = 0.0
    place_hypotheses(C, base, mem, g[G_STATIC_RATIO], g[G_MAX_GAP])
    for j in range(C.shape[0]):
        Z[j, :] = 0.0
        Z[j, PHI] = phi0
        Z[j, PSI_M] = -phi0
        Z[j, MODE] = 1.0 if C[j, GAP] <= 0 else 0.0
        B[j] = 0.0
        L[j] = 0.0


@compiled
def take_over_law(C: Matrix, Z: Matrix, B: Vector, L: Vector, mem: Vector, base: Vector, g: Vector,
                  history: Vector, K: Vector, phi: float, phi_dot: float, theta: float, theta_dot: float,
                  volts: float, v_max: float) -> None:
    """Start from a running robot without a bump: every hypothesis at the measured state (in contact on the
    flank the voltage pushes), the history at the voltage now applied, and xi such that the linear law's
    first output is that voltage."""
    reset_law(C, Z, B, L, mem, base, g, history, phi)
    for j in range(C.shape[0]):
        Z[j, PHI], Z[j, PHI_DOT], Z[j, THETA], Z[j, THETA_DOT] = phi, phi_dot, theta, theta_dot
        Z[j, MODE] = 1.0 if volts >= 0 else -1.0
        _consistent(Z[j], C[j, GAP])
    history[:] = volts
    duty = power_for_volts(volts, v_max) / 100.0
    mem[M_DUTIES:M_DUTIES + DUTY_DEPTH] = duty
    mem[M_STARTED] = 1.0
    feedback = K[0] * phi + K[1] * phi_dot + K[2] * theta + K[3] * theta_dot
    for j in range(K.shape[0] - 5):
        feedback += K[5 + j] * volts
    mem[M_XI] = (-volts - feedback) / K[4] if K[4] != 0 else 0.0


@compiled
def predict_bias(z: Vector, b: float, r: float, a: float, T: float) -> tuple[float, float]:
    """The host's biases a sample on: its gyro offset, tracked by the slow low-pass (offset <- a offset + (1 - a)
    raw), leaves a rate bias r that decays by a and is fed by the body's own rate; its phi integrates it
    (trapezoid, as the host does).  Returns (b, r)."""
    r_new = a * r - (1.0 - a) * z[PHI_DOT]
    return b + 0.5 * T * (r + r_new), r_new


@compiled
def correct(c: Vector, z: Vector, b: float, r_bias: float, Mc: Matrix, Mg: Matrix, phi: float, phi_dot: float,
            tacho: float, rate_sd: float, tacho_sd: float) -> tuple[float, float, float]:
    """One hypothesis corrected by this sample's reading (the host's phi and rate, the tacho in whole degrees):
    returns (its new phi bias, its new rate bias, the reading's log-likelihood under it)."""
    half = 0.5 * c[GAP]
    e0 = phi - b - z[PHI]
    e1 = phi_dot - r_bias - z[PHI_DOT]
    e3 = min(max(z[PSI_M], tacho), tacho + ONE_DEGREE) - z[PSI_M]     # only what leaves the tacho's bin
    log_likelihood = -0.5 * (e1 * e1 / (rate_sd * rate_sd) + e3 * e3 / (tacho_sd * tacho_sd))
    if z[MODE] != 0.0 or half <= 0.0:            # in contact: the tacho measures the wheel too
        for r in range(4):
            z[r] += Mc[r, 0] * e0 + Mc[r, 1] * e1 + Mc[r, 2] * e3
        b += Mc[4, 0] * e0 + Mc[4, 1] * e1 + Mc[4, 2] * e3
        r_bias += Mc[5, 0] * e0 + Mc[5, 1] * e1 + Mc[5, 2] * e3
        if z[MODE] == 0.0:
            z[MODE] = 1.0
        z[PSI_M] = z[THETA] - z[PHI] + z[MODE] * half
        z[OMEGA_M] = z[THETA_DOT] - z[PHI_DOT]
        if z[OMEGA_M] != 0.0:
            z[STUCK] = 0.0
    else:                                        # in the gap: the body alone; the tacho says where the rotor is
        for r in range(4):
            z[r] += Mg[r, 0] * e0 + Mg[r, 1] * e1
        b += Mg[4, 0] * e0 + Mg[4, 1] * e1
        r_bias += Mg[5, 0] * e0 + Mg[5, 1] * e1
        z[PSI_M] = min(max(z[PSI_M], tacho), tacho + ONE_DEGREE)
        d = z[PSI_M] - (z[THETA] - z[PHI])
        if abs(d) > half:                        # then the wheel is at the flank the motor side is against
            z[THETA] = z[PSI_M] + z[PHI] - _sign(d) * half
    return b, r_bias, log_likelihood


@compiled
def compensated_volts(c: Vector, z: Vector, u: float, flank: float, T: float, catch_up: float,
                      switch: float, cruise: float = 0.0) -> tuple[float, float]:
    """The voltage that delivers the linear law's u through the gearbox, from the state ``z`` predicted for when
    it lands: (volts, the flank that must carry the torque).  The flank changes only for a torque worth
    crossing the play for (more than ``switch`` V of the motor's); a smaller one is carried where the gears are,
    or, in the gap, the motor side just follows the wheel.  In the gap the voltage stays within ``catch_up`` V
    of ``cruise`` (the steady voltage of the speed the robot is driven at, 0 balancing in place) beyond what the
    model's static friction takes to break away: a crossing spends no more than that beyond keeping up with the
    wheels (each crossing is a step of the voltage: its size is the chatter), and a torque against the drive is
    worth a crossing only beyond ``switch`` + CRUISE_HYSTERESIS V (the play's hunting grew with speed)."""
    alpha, beta, half = c[5], c[6], 0.5 * c[GAP]
    rho_dot = z[THETA_DOT] - z[PHI_DOT]
    torque = alpha * u - beta * rho_dot          # what the linear model's motor would pass to the wheel
    threshold = alpha * switch
    if torque * cruise < 0.0:                    # driving: braking torques cross the play only when worth more
        threshold += alpha * CRUISE_HYSTERESIS
    if abs(torque) > threshold:
        flank = _sign(torque)
    if z[MODE] == flank or half <= 0.0:          # on that flank: cancel the Coulomb friction
        w = z[OMEGA_M] if z[OMEGA_M] != 0.0 else flank
        return u + c[COULOMB] * _sign(w) / alpha, flank
    delta = z[PSI_M] - (z[THETA] - z[PHI])
    if abs(torque) <= threshold:                 # not worth crossing for: the motor side follows the wheel
        w = rho_dot
    else:
        w = rho_dot + (flank * half - delta) / T # reach that flank within a sample
    v = (beta * w + c[COULOMB] * _sign(w)) / alpha
    limit = catch_up + c[STATIC] / alpha
    return min(max(v, cruise - limit), cruise + limit), flank


@compiled
def _search_step(C: Matrix, Z: Matrix, B: Vector, L: Vector, mem: Vector, base: Vector, g: Vector,
                 winner: int) -> None:
    """End of a period.  Searching: the winner becomes the centre (the centre winning halves the steps), and
    once the centre wins at the finest steps only the centre runs on (settled).  Settled: every
    ``G_RECHECK`` periods the whole bank runs one period again, from the centre's state."""
    n = C.shape[0]
    if mem[M_ACTIVE] < n:                        # settled: time to look around again?
        mem[M_SETTLED] += 1.0
        if mem[M_SETTLED] < g[G_RECHECK]:
            L[0] = 0.0
            return
        mem[M_SETTLED] = 0.0
        mem[M_ACTIVE] = n
        winner = 0
    elif winner == 0:
        finest = mem[M_GAP_STEP] <= g[G_MIN_GAP_STEP] and mem[M_COULOMB_STEP] <= g[G_MIN_COULOMB_STEP]
        mem[M_GAP_STEP] = max(0.5 * mem[M_GAP_STEP], g[G_MIN_GAP_STEP])
        mem[M_COULOMB_STEP] = max(0.5 * mem[M_COULOMB_STEP], g[G_MIN_COULOMB_STEP])
        if finest:
            mem[M_ACTIVE] = 1.0
            mem[M_SETTLED] = 0.0
    else:
        mem[M_GAP], mem[M_COULOMB] = C[winner, GAP], C[winner, COULOMB]
    for j in range(n):
        if j != winner:
            Z[j, :] = Z[winner, :]
            B[j] = B[winner]
            mem[M_RATE + j] = mem[M_RATE + winner]
    if winner != 0:
        Z[0, :] = Z[winner, :]
        B[0] = B[winner]
        mem[M_RATE] = mem[M_RATE + winner]
    place_hypotheses(C, base, mem, g[G_STATIC_RATIO], g[G_MAX_GAP])
    for j in range(n):
        _consistent(Z[j], C[j, GAP])
        L[j] = 0.0


@compiled
def law_predict_start(C: Matrix, Z: Matrix, mem: Vector, battery_mv: float, T: float, tick: float,
                      land: int) -> tuple[int, int, float]:
    """A sample's first phase: a new battery reading gives the cells' emf; the hypotheses running now and the
    one whose first stretch the last sample's look-ahead already moved (its state taken from it: row H of Z).
    Returns (hypotheses running, that one's index or -1, the emf in mV).  Then, once started
    (``law_started``), each hypothesis is moved over the period (``advance_on_duties``: from 0, or for the
    reused one from ``land``, to ``sub`` ticks) and ``law_predicted`` carries its biases on."""
    n = int(mem[M_ACTIVE])                               # hypotheses running now (1 once settled)
    sub = max(1, int(round(T / tick)))
    if math.isfinite(battery_mv) and battery_mv != mem[M_BATTERY]:    # a new reading: the cells' emf
        w0 = int(mem[M_WINNER])
        mem[M_VOC] = open_circuit_mv(C[w0], battery_mv, mem[M_DUTIES] * C[w0, STRENGTH], Z[w0, OMEGA_M])
        mem[M_BATTERY] = battery_mv
    reuse = -1
    if mem[M_STARTED] > 0:
        # the last sample's look-ahead moved its winner over this period's first stretch already (from the same
        # state, constants, emf and duty: robot_tick is a function of them), so that stretch is taken from it
        # (a link delay within a period only: then the stretch is one robot_tick call either way)
        reuse = int(mem[M_AHEAD]) - 1
        if not (0 < land <= sub and mem[M_AHEAD_VOC] == mem[M_VOC] and mem[M_AHEAD_DUTY] == mem[M_DUTIES + 1]):
            reuse = -1
        if 0 <= reuse < n:
            Z[reuse, :] = Z[C.shape[0]]
    return n, reuse, mem[M_VOC]


@compiled
def law_started(mem: Vector) -> bool:
    """Whether a sample came before: then there is a period to predict the hypotheses over."""
    return bool(mem[M_STARTED] > 0)


@compiled
def advance_on_duties(c: Vector, z: Vector, mem: Vector, voc: float, tick: float, sub: int, land: int,
                      first: int, count: int) -> None:
    """Move z on ``count`` ticks, from ``first`` ticks after the last sample's read, on the duties that were on
    the motors then (``duty_stretch`` says which, over which ticks); a duty's whole stretch goes in one step."""
    tau, end = first, first + count
    while tau < end:
        stop, j = duty_stretch(tau, end, sub, land)
        robot_tick(c, z, mem[M_DUTIES + j], voc, (stop - tau) * tick)
        tau = stop


@compiled
def duty_stretch(tau: int, end: int, sub: int, land: int) -> tuple[int, int]:
    """The stretch of ticks from ``tau`` (ticks after the last sample's read) on one duty: (its end, before
    ``end``; the duty's place in mem[M_DUTIES:]).  The duty written j samples before the last one lands ``land -
    j sub`` ticks after that read (a link delay of ``land`` ticks).  Its ends are those points whatever the
    start: a walk from any of them is the tail of the walk from 0."""
    j = max(0, -((tau - land) // sub))                 # the newest duty landed by tick tau
    stop = end if j == 0 else min(end, land - (j - 1) * sub)
    return stop, min(j, DUTY_DEPTH - 1)


@compiled
def law_predicted(Z: Matrix, B: Vector, mem: Vector, g: Vector, T: float, n: int) -> None:
    """After the hypotheses moved over the period: their biases of the host's phi and rate a sample on."""
    for j in range(n):
        B[j], mem[M_RATE + j] = predict_bias(Z[j], B[j], mem[M_RATE + j], g[G_BIAS_DECAY], T)


@compiled
def law_correct(K: Vector, T: float, g: Vector, Mc: Matrix, Mg: Matrix, base: Vector, C: Matrix, Z: Matrix,
                B: Vector, L: Vector, mem: Vector, history: Vector, phi: float, phi_dot: float, theta: float,
                n: int, theta_ref: float, theta_dot_ref: float, u_ff: float, phi_ref: float,
                phi_dot_ref: float) -> tuple[int, float]:
    """Every hypothesis corrected by this sample's reading and weighed, the search moved, the linear law on the
    best estimate (driving: on its deviation from the wheels' reference); row H of Z gets the winner's state,
    for ``advance_on_duties`` to move on to when this sample's command lands (``land`` ticks, from ``sub``).
    Returns (the winner, the linear law's volts)."""
    mem[M_STARTED] = 1.0
    mem[M_AHEAD] = 0.0
    tacho = theta - phi                                  # the host's theta is tacho + phi
    best, winner = -math.inf, 0
    for j in range(n):
        B[j], mem[M_RATE + j], ll = correct(C[j], Z[j], B[j], mem[M_RATE + j], Mc, Mg, phi, phi_dot, tacho,
                                            g[G_RATE_SD], g[G_TACHO_SD])
        L[j] += ll
        if L[j] > best:
            best, winner = L[j], j
    mem[M_COUNT] += 1.0
    if mem[M_COUNT] >= g[G_PERIOD]:
        _search_step(C, Z, B, L, mem, base, g, winner)
        mem[M_COUNT] = 0.0
        winner = 0
    mem[M_WINNER] = winner
    z = Z[winner]
    s = (K[0] * (z[PHI] - phi_ref) + K[1] * (z[PHI_DOT] - phi_dot_ref) + K[2] * (z[THETA] - theta_ref)
         + K[3] * (z[THETA_DOT] - theta_dot_ref) + K[4] * mem[M_XI])
    for j in range(K.shape[0] - 5):
        s += K[5 + j] * (history[j] - u_ff)
    u = u_ff - s
    mem[M_XI] += T * (z[THETA] - theta_ref)
    Z[C.shape[0], :] = z
    return winner, u


@compiled
def law_output(T: float, limit: float, g: Vector, C: Matrix, Z: Matrix, mem: Vector, history: Vector,
               battery_mv: float, land: int, winner: int, u: float, u_ff: float,
               phi_ref: float) -> tuple[float, float]:
    """The last phase, once row H of Z is the winner's state when this sample's command lands: the voltage
    through the gearbox (far from upright the linear law's own), the duty it makes, the law's history.
    Returns (applied, unlimited) volts."""
    ahead = Z[C.shape[0]]
    voc = mem[M_VOC]
    v_max = max_motor_voltage(battery_mv if math.isfinite(battery_mv) else voc)
    if land > 0:
        mem[M_AHEAD], mem[M_AHEAD_VOC], mem[M_AHEAD_DUTY] = winner + 1.0, voc, mem[M_DUTIES]
    volts, mem[M_FLANK] = compensated_volts(C[winner], ahead, u, mem[M_FLANK], T, g[G_CATCH_UP], g[G_SWITCH],
                                            u_ff)
    # far from upright: the linear law's own voltage (the compensator is for quiet near upright; out there it is
    # what throws a robot)
    if abs(Z[winner, PHI] - phi_ref) > g[G_GUARD]:
        volts = u
    applied = saturate(volts, limit)
    for j in range(DUTY_DEPTH - 1, 0, -1):
        mem[M_DUTIES + j] = mem[M_DUTIES + j - 1]
    mem[M_DUTIES] = power_for_volts(applied, v_max) / 100.0
    for j in range(history.shape[0] - 1, 0, -1):
        history[j] = history[j - 1]
    history[0] = saturate(u, limit)
    return applied, volts


@compiled
def quiet_balance_law(K: Vector, T: float, limit: float, g: Vector, Mc: Matrix, Mg: Matrix, base: Vector,
                      C: Matrix, Z: Matrix, B: Vector, L: Vector, mem: Vector, history: Vector, phi: float,
                      phi_dot: float, theta: float, battery_mv: float, tick: float,
                      land: int, theta_ref: float = 0.0, theta_dot_ref: float = 0.0,
                      u_ff: float = 0.0, phi_ref: float = 0.0, phi_dot_ref: float = 0.0) -> tuple[float, float]:
    """One sample: predict every hypothesis with the duties that were on the motors (the last one landed
    ``land`` ticks into the period), correct it, weigh it, move the search; the linear law on the best
    estimate (driving: on its deviation from the wheels' reference, as sim/control/laws.py's balance_law); the voltage
    through the gearbox.  Returns (applied, unlimited) volts.  Its phases one after the other, each
    hypothesis moved by robot_tick; sim/kernels/balance_lanes.py runs the same phases with a block's
    hypotheses moved together on its lanes."""
    sub = max(1, int(round(T / tick)))
    n, reuse, voc = law_predict_start(C, Z, mem, battery_mv, T, tick, land)
    if law_started(mem):                                 # from the last read to this one
        for j in range(n):
            first = land if j == reuse else 0
            advance_on_duties(C[j], Z[j], mem, voc, tick, sub, land, first, sub - first)
        law_predicted(Z, B, mem, g, T, n)
    winner, u = law_correct(K, T, g, Mc, Mg, base, C, Z, B, L, mem, history, phi, phi_dot, theta, n, theta_ref,
                            theta_dot_ref, u_ff, phi_ref, phi_dot_ref)
    if land > 0:                                         # to when this sample's command lands
        advance_on_duties(C[winner], Z[C.shape[0]], mem, voc, tick, sub, land, sub, land)
    return law_output(T, limit, g, C, Z, mem, history, battery_mv, land, winner, u, u_ff, phi_ref)
