"""Compiled replays of recorded commands on the `nxt` physics (sim/physics/drivetrain.py), for the grey-box fits.

They take the PWM the brick applied at each sample (whole percent, from the recorded volts and battery
reading) and return what the sensors would have read.  Time is the brick's 1 ms tick (reference, section 6:
the firmware handles one telegram per tick, and nxt_link/emulator.py paces them so): the cycle's first
telegram reads the gyro at tick ``gyro_tick[k]`` (the state after that many ticks), the second the tacho
one tick later (``TACHO_TICK``), the third sets the motors, whose duty acts from tick ``write_tick[k]``.
Both come from when each sample's read really started and how long it took to the write (the recorded
loop timing, sim/studies/identify.py ``Recording.ticks``): a read a tick late or a motor telegram a tick later is
1 ms of a motor that accelerates the body by ~200 rad/s^2 per volt, which a replay on a fixed grid got
wrong (a fit's values 10 % off on 10 % of such samples, against 1-5 % with them right).
"""
from __future__ import annotations

import math

import numpy as np
from numba import prange

from sim.jit import compiled, compiled_parallel
from sim.physics.drivetrain import (
    GAP,
    MODE,
    N_STATE,
    OMEGA_M,
    PHI,
    PHI_DOT,
    PSI_M,
    STUCK,
    THETA,
    THETA_DOT,
    robot_tick,
)
from sim.physics.dynamics import Vector

TACHO_TICK = 1          # the tacho's telegram is handled one tick after the gyro's
IntVector = Vector      # (int64 arrays: numba takes them as they come)


@compiled
def _run_to(c: Vector, x: Vector, until: int, ticks: int, duty: float, pending: float, pending_at: int,
            voc_mv: float, tick: float) -> tuple[int, float, int]:
    """Tick the state on to tick ``until``, the pending duty taking over from its tick on: (ticks, duty,
    pending_at), -1 once the pending duty has landed."""
    while ticks < until:
        if pending_at >= 0 and ticks >= pending_at:
            duty, pending_at = pending, -1
        robot_tick(c, x, duty, voc_mv, tick)
        ticks += 1
    return ticks, duty, pending_at


@compiled
def lying_motor_angles(c: Vector, power: Vector, gyro_tick: IntVector, write_tick: IntVector, voc_mv: float,
                       tick: float) -> Vector:
    """The wheels-free motor test replayed: one wheel turned by its motor alone (sim/physics/drivetrain.py
    lying_constants), from rest with the gear play centred.  Returns the motor side's angle, deg, at each
    sample's tacho telegram (what the tacho counts, before the brick floors it)."""
    n = power.shape[0]
    out = np.empty(n)
    x = np.zeros(N_STATE)
    x[MODE] = 1.0 if c[GAP] <= 0 else 0.0
    duty = 0.0
    pending, pending_at = 0.0, -1
    ticks = gyro_tick[0]
    for k in range(n):
        ticks, duty, pending_at = _run_to(c, x, gyro_tick[k] + TACHO_TICK, ticks, duty, pending, pending_at, voc_mv,
                                          tick)
        out[k] = math.degrees(x[PSI_M])
        pending, pending_at = power[k] / 100.0, write_tick[k]
    return out


@compiled
def balance_innovations(c: Vector, power: Vector, gyro_tick: IntVector, write_tick: IntVector, voc_mv: float,
                        tick: float, gyro: Vector, tacho: Vector, gain: Vector, gyro_scale: float) -> Vector:
    """A balancing run replayed as a one-step-ahead predictor: the `nxt` physics driven by the recorded PWM,
    corrected after each sample by the sensors (``gain``: 5 x 2, rows phi, phi_dot, theta, theta_dot, gyro
    bias; columns the gyro's and the tacho's innovation), so an unstable robot's replay stays on the record.
    ``gyro``: counts less the host's offset, in the robot's sense; ``tacho``: whole degrees.  Returns the
    innovations (n x 2: gyro counts, tacho degrees), what the model did not predict one sample ahead."""
    n = power.shape[0]
    out = np.empty((n, 2))
    x = np.zeros(N_STATE)                      # upright at rest, where the run starts; the first second settles it
    x[PSI_M] = math.radians(tacho[0] + 0.5)
    x[THETA] = x[PSI_M]
    x[MODE] = 1.0 if c[GAP] <= 0 else 0.0
    bias = 0.0
    duty = 0.0
    pending, pending_at = 0.0, -1
    ticks = gyro_tick[0]
    for k in range(n):
        ticks, duty, pending_at = _run_to(c, x, gyro_tick[k], ticks, duty, pending, pending_at, voc_mv, tick)
        e_g = gyro[k] - (gyro_scale * math.degrees(x[PHI_DOT]) + bias)
        ticks, duty, pending_at = _run_to(c, x, gyro_tick[k] + TACHO_TICK, ticks, duty, pending, pending_at, voc_mv,
                                          tick)
        e_t = tacho[k] - (math.degrees(x[PSI_M]) - 0.5)      # the brick floors the count: 0.5 deg low on average
        out[k, 0], out[k, 1] = e_g, e_t
        d_phi = gain[0, 0] * e_g + gain[0, 1] * e_t
        d_phi_dot = gain[1, 0] * e_g + gain[1, 1] * e_t
        d_theta = gain[2, 0] * e_g + gain[2, 1] * e_t
        d_theta_dot = gain[3, 0] * e_g + gain[3, 1] * e_t
        bias += gain[4, 0] * e_g + gain[4, 1] * e_t
        x[PHI] += d_phi
        x[PHI_DOT] += d_phi_dot
        x[THETA] += d_theta
        x[THETA_DOT] += d_theta_dot
        x[PSI_M] += d_theta - d_phi                # the motor side keeps its place against the wheel
        x[OMEGA_M] += d_theta_dot - d_phi_dot
        x[STUCK] = 0.0                             # (re-decided at the next tick from the corrected state)
        pending, pending_at = power[k] / 100.0, write_tick[k]
    return out


@compiled_parallel
def balance_innovations_many(c: Vector, power: Vector, gyro_tick: IntVector, write_tick: IntVector, voc_mv: float,
                             tick: float, gyro: Vector, tacho: Vector, gains: Vector, gyro_scale: float) -> Vector:
    """``balance_innovations`` for each of several predictors' gains (m x 5 x 2), on the cores: m x n x 2."""
    m = gains.shape[0]
    out = np.empty((m, power.shape[0], 2))
    for i in prange(m):
        out[i] = balance_innovations(c, power, gyro_tick, write_tick, voc_mv, tick, gyro, tacho, gains[i],
                                     gyro_scale)
    return out


ENGAGE_WIDTH = 0.005    # rad: the play's drag comes in over this much travel (a ramp: a cost continuous in gap)


@compiled
def _swing_acc(d: float, w: float, w2: float, c: float, coulomb: float, engaged: float) -> float:
    return -w2 * math.sin(d) - engaged * (c * w + coulomb * math.tanh(w / 0.02))


@compiled
def _engaged(d: float, turned_at: float, gap: float) -> float:
    return min(max((abs(d - turned_at) - gap) / ENGAGE_WIDTH + 0.5, 0.0), 1.0)


@compiled
def swing_rates(t: Vector, w2: float, visc_float: float, coulomb: float, gap: float, delta0: float, rate0: float,
                step: float) -> Vector:
    """The body test's free swing (sim/studies/body/swings.py): the body hanging below a held axle with the
    motors' outputs floating, delta rad from hanging, delta'' = -w2 sin(delta) - c delta' - coulomb
    tanh(delta' / 0.02), c = ``visc_float``.  The drag acts once the body has moved ``gap`` rad since it last
    turned back (the gear play crossed: until then the rotors are not dragged; a ramp over ENGAGE_WIDTH).  RK4
    on ``step`` s (at most), from (delta0, rate0) at t[0], the play just crossed.  Returns delta' (rad/s) at
    each t[k].  (The pushes that follow: ``push_rates``.)"""
    n = t.shape[0]
    out = np.empty(n)
    d, w = delta0, rate0
    turned_at, sense = delta0 - (gap if rate0 >= 0 else -gap), 1.0 if rate0 >= 0 else -1.0
    out[0] = w
    c = visc_float
    for k in range(n - 1):
        span = t[k + 1] - t[k]
        m = max(1, int(math.ceil(span / step)))
        h = span / m
        for _ in range(m):
            a1 = _swing_acc(d, w, w2, c, coulomb, _engaged(d, turned_at, gap))
            d2, w2_ = d + 0.5 * h * w, w + 0.5 * h * a1
            a2 = _swing_acc(d2, w2_, w2, c, coulomb, _engaged(d2, turned_at, gap))
            d3, w3 = d + 0.5 * h * w2_, w + 0.5 * h * a2
            a3 = _swing_acc(d3, w3, w2, c, coulomb, _engaged(d3, turned_at, gap))
            d4, w4 = d + h * w3, w + h * a3
            a4 = _swing_acc(d4, w4, w2, c, coulomb, _engaged(d4, turned_at, gap))
            d += h / 6.0 * (w + 2 * w2_ + 2 * w3 + w4)
            w += h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
            if w * sense < 0.0:                 # turned back: the play to cross again
                sense, turned_at = -sense, d
        out[k + 1] = w
    return out


@compiled
def _push_drag(w: float, c: float, coulomb: float, u: float) -> float:
    """The drivetrain's pull on the body (rad/s^2, against it), engaged: its viscous and dry drag and the push."""
    return c * w + coulomb * math.tanh(w / 0.02) + u


@compiled
def _shaft_rate(c: float, coulomb: float, u: float) -> float:
    """The motor side's rate (rad/s, in the body's terms) where, free in the play, nothing loads it: the push
    against its back-EMF and dry drag (the rotor's inertia, ~0.5 % of J1, left out: it spins up in < 1 ms)."""
    if abs(u) <= coulomb or c <= 0.0:
        return 0.0
    return -(u - math.copysign(coulomb, u)) / c


@compiled
def _flank(s: float, w: float, gap: float, c: float, coulomb: float, u: float) -> float:
    """How far the motor side bears on a flank (0..1, a ramp over ENGAGE_WIDTH): on the front one only while it
    pushes the body forward, on the back one only while it pushes it back."""
    drag = _push_drag(w, c, coulomb, u)
    if drag < 0.0:
        return min(max((s - 0.5 * gap) / ENGAGE_WIDTH + 0.5, 0.0), 1.0)
    if drag > 0.0:
        return min(max((-s - 0.5 * gap) / ENGAGE_WIDTH + 0.5, 0.0), 1.0)
    return 0.0


@compiled
def _push_derivs(d: float, w: float, s: float, w2: float, c: float, coulomb: float, u: float, gap: float,
                 shaft: float) -> tuple[float, float]:
    e = _flank(s, w, gap, c, coulomb, u)
    return -w2 * math.sin(d) - e * _push_drag(w, c, coulomb, u), (1.0 - e) * (shaft - w)


@compiled
def push_rates(t: Vector, volts: Vector, w2: float, visc_brake: float, coulomb: float, motor: float, gap: float,
               delta0: float, rate0: float, side0: float, step: float) -> Vector:
    """The body test's pushes (sim/studies/body/swings.py): the hanging body driven by the motors in brake mode,
    delta'' = -w2 sin(delta) - e (c delta' + coulomb tanh(delta' / 0.02) + motor V), c = ``visc_brake``.
    The push reaches the body only once the motor side has crossed the gear play (e = 1 on a flank): s, where
    the motor side sits in the play relative to the body's side (rad of the body's angle, -gap/2..gap/2 from
    ``side0``), moves at the unloaded motor side's rate minus the body's while free.  Each push and each
    reversal crosses the play first: a motor whose back-EMF is large crosses it slowly (random:8's 2.75 deg at
    ~5 rad/s: ~10 ms of a 150 ms push), which, left out, read the torque per volt 10 % low.
    ``volts[k]`` holds from sample k to k + 1; RK4 on ``step`` s at most.  Returns delta' (rad/s) at each t[k]."""
    n = t.shape[0]
    out = np.empty(n)
    d, w, s = delta0, rate0, side0
    out[0] = w
    c = visc_brake
    for k in range(n - 1):
        span = t[k + 1] - t[k]
        m = max(1, int(math.ceil(span / step)))
        h = span / m
        u = motor * volts[k]
        shaft = _shaft_rate(c, coulomb, u)
        for _ in range(m):
            a1, v1 = _push_derivs(d, w, s, w2, c, coulomb, u, gap, shaft)
            w2_ = w + 0.5 * h * a1
            a2, v2 = _push_derivs(d + 0.5 * h * w, w2_, s + 0.5 * h * v1, w2, c, coulomb, u, gap, shaft)
            w3 = w + 0.5 * h * a2
            a3, v3 = _push_derivs(d + 0.5 * h * w2_, w3, s + 0.5 * h * v2, w2, c, coulomb, u, gap, shaft)
            w4 = w + h * a3
            a4, v4 = _push_derivs(d + h * w3, w4, s + h * v3, w2, c, coulomb, u, gap, shaft)
            d += h / 6.0 * (w + 2 * w2_ + 2 * w3 + w4)
            w += h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
            s += h / 6.0 * (v1 + 2 * v2 + 2 * v3 + v4)
        out[k + 1] = w
    return out
