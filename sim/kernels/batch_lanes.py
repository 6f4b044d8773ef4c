"""The PID batch kernel on the vector units: runs stepped in blocks of lanes (struct of arrays).

sim/kernels/batch_kernel.py's ``run_batch`` steps one run at a time: each RK4 stage is a sin, a cos and twenty-odd
flops on one lane of the CPU's vector unit.  Here a block of ``BLOCK`` runs advances
together: every stage is one loop over the block's arrays, which LLVM turns into 4-wide AVX2 arithmetic, and
its sin and cos go four lanes at a time through libmvec (sim/physics/vector_math.py); the blocks are spread over the
cores.  The arithmetic is ``run_batch``'s (sim/physics/dynamics.py's ``rk4`` for the REDUCED and FULL_V kinds,
sim/control/laws.py's law (68)) with the same sines, except that 1/b is taken once per run: the two agree to ~1e-11
(tests/test_batch_lanes.py holds them to 1e-9).

A run that falls is frozen at the sample it fell (its final state, fall time and peak as ``run_batch``
gives them); its lane computes on, unread, until its whole block has fallen or the samples are done.
"""
from __future__ import annotations

import numpy as np
from numba import prange

from sim.jit import compiled, compiled_parallel, inlined
from sim.physics.dynamics import REDUCED, Vector, rk4_sum
from sim.physics.vector_math import LANES, block_width, cos_block, sin_block

Matrix = Vector

BLOCK = 256                 # runs per block at most: 10,000 x 5 s took 0.80 s in blocks of 16, 0.60 in 64, 0.42 in
                            # 256, 0.41 in 512 (a block's ~30 arrays still in L2); fewer runs: one block of them all


@compiled
def _stage(kind: int, a: Vector, b: Vector, inv_b: Vector, c: Vector, mgl: Vector, s: Vector, co: Vector,
           phi_dot: Vector, v: Vector, out: Vector) -> None:
    """out = phi_ddot of every lane (sim/physics/dynamics.py ``accelerations`` for REDUCED or FULL_V, command v);
    inv_b = 1 / b, taken once per run: two of a stage's three divisions become products (a division is the
    costliest vector instruction here, ~3x a sin's share)."""
    if kind == REDUCED:
        for j in range(out.shape[0]):
            out[j] = a[j] * s[j] + b[j] * co[j] * v[j]
        return
    for j in range(out.shape[0]):
        aj, bj, cj, mj, sj, cos_j, dj = a[j], b[j], c[j], mgl[j], s[j], co[j], phi_dot[j]
        ib = inv_b[j]
        u = (aj - (cj * cos_j) ** 2 * ib) * v[j] - cj * sj * dj * dj + cj * mj * sj * cos_j * ib   # (24)
        delta = aj * bj - (cj * cos_j) ** 2                                                          # (17)
        forcing = u + cj * dj * dj * sj
        out[j] = (-cj * cos_j * forcing + mj * sj * aj) / delta


@inlined
def _stage_at(kind: int, a: Vector, b: Vector, inv_b: Vector, c: Vector, mgl: Vector, phi: Vector, s: Vector,
              co: Vector, phi_dot: Vector, v: Vector, out: Vector) -> None:
    """One RK4 stage at the lanes' angles ``phi``: their sines and cosines, then ``_stage``."""
    sin_block(phi, s)
    cos_block(phi, co)
    _stage(kind, a, b, inv_b, c, mgl, s, co, phi_dot, v, out)


@inlined
def _points(phi: Vector, phi_dot: Vector, step: float, rate: Vector, acc: Vector, phi_out: Vector,
            dot_out: Vector) -> None:
    """An RK4 stage's point, lane by lane: phi + step * rate, phi_dot + step * acc."""
    for j in range(phi.shape[0]):
        phi_out[j] = phi[j] + step * rate[j]
        dot_out[j] = phi_dot[j] + step * acc[j]


@compiled
def _block(kind: int, plant: Matrix, gains: Matrix, x0: Matrix, first: int, W: int, T: float, sub: int,
           u_limit: float, fall_limit: float, samples: int, final: Matrix, fell_at: Vector, peak: Vector) -> None:
    """Runs first .. first + W - 1 (the last block repeats its last run to fill the lanes)."""
    n = x0.shape[0]
    idx = np.empty(W, dtype=np.int64)
    for j in range(W):
        idx[j] = min(first + j, n - 1)
    a, b, c, mgl = np.empty(W), np.empty(W), np.empty(W), np.empty(W)
    q0, q1, q2, gm = np.empty(W), np.empty(W), np.empty(W), np.empty(W)
    phi, phi_dot, theta, theta_dot = np.empty(W), np.empty(W), np.zeros(W), np.zeros(W)
    u, u1, u2, e1, e2 = np.zeros(W), np.zeros(W), np.zeros(W), np.zeros(W), np.zeros(W)
    pk = np.zeros(W)
    alive = np.ones(W, dtype=np.bool_)
    for j in range(W):
        r = idx[j]
        a[j], b[j], c[j], mgl[j] = plant[r, 0], plant[r, 1], plant[r, 2], plant[r, 3]
        q0[j], q1[j], q2[j], gm[j] = gains[r, 0], gains[r, 1], gains[r, 2], gains[r, 3]
        phi[j], phi_dot[j] = x0[r, 0], x0[r, 1]
    inv_b = 1.0 / b
    arg, s, co = np.empty(W), np.empty(W), np.empty(W)
    a1, a2, a3, a4 = np.empty(W), np.empty(W), np.empty(W), np.empty(W)
    d2, d3, d4 = np.empty(W), np.empty(W), np.empty(W)
    h = T / sub
    half = 0.5 * h
    sixth = h / 6.0
    duration = h * sub
    standing = W
    for k in range(samples):
        for j in range(W):                                   # law (68), the command held over the sample
            e = -phi[j]
            v = (1.0 - gm[j]) * u1[j] + gm[j] * u2[j] + q0[j] * e + q1[j] * e1[j] + q2[j] * e2[j]
            if u_limit > 0:
                v = min(max(v, -u_limit), u_limit)
            u[j] = v
            if alive[j]:
                pk[j] = max(pk[j], abs(v))
            u2[j], u1[j], e2[j], e1[j] = u1[j], v, e1[j], e
        for _ in range(sub):                                 # sim/physics/dynamics.py rk4, REDUCED / FULL_V branch:
            _stage_at(kind, a, b, inv_b, c, mgl, phi, s, co, phi_dot, u, a1)   # its stages over the lanes
            _points(phi, phi_dot, half, phi_dot, a1, arg, d2)
            _stage_at(kind, a, b, inv_b, c, mgl, arg, s, co, d2, u, a2)
            _points(phi, phi_dot, half, d2, a2, arg, d3)
            _stage_at(kind, a, b, inv_b, c, mgl, arg, s, co, d3, u, a3)
            _points(phi, phi_dot, h, d3, a3, arg, d4)
            _stage_at(kind, a, b, inv_b, c, mgl, arg, s, co, d4, u, a4)
            for j in range(W):                               # ... and its rk4_sum
                phi[j] = rk4_sum(phi[j], sixth, phi_dot[j], d2[j], d3[j], d4[j])
                phi_dot[j] = rk4_sum(phi_dot[j], sixth, a1[j], a2[j], a3[j], a4[j])
        for j in range(W):                                   # theta in closed form, the command held
            theta[j] += theta_dot[j] * duration + 0.5 * u[j] * duration * duration
            theta_dot[j] += u[j] * duration
        for j in range(W):
            if alive[j] and not abs(phi[j]) <= fall_limit:
                alive[j] = False
                standing -= 1
                r = idx[j]
                if r == first + j:
                    fell_at[r] = (k + 1) * T
                    final[r, 0], final[r, 1], final[r, 2], final[r, 3] = phi[j], phi_dot[j], theta[j], theta_dot[j]
                    peak[r] = pk[j]
        if standing == 0:
            break
    for j in range(W):
        r = idx[j]
        if alive[j] and r == first + j:
            final[r, 0], final[r, 1], final[r, 2], final[r, 3] = phi[j], phi_dot[j], theta[j], theta_dot[j]
            peak[r] = pk[j]


@compiled
def lane_width(n: int) -> int:
    """Lanes per block for n runs: even blocks of at most BLOCK (sim/physics/vector_math.py ``block_width``)."""
    return block_width(n, BLOCK)


@compiled_parallel
def run_batch_lanes(kind: int, plant: Matrix, gains: Matrix, x0: Matrix, T: float, sub: int, u_limit: float,
                    fall_limit: float, samples: int) -> tuple[Matrix, Vector, Vector]:
    """sim/kernels/batch_kernel.py ``run_batch`` (same arguments, same results to a few ulp) for kinds REDUCED and
    FULL_V, in blocks of BLOCK lanes over the cores."""
    n = x0.shape[0]
    final = np.empty((n, 4))
    fell_at = np.full(n, np.nan)
    peak = np.zeros(n)
    width = lane_width(n)
    blocks = (n + width - 1) // width
    for blk in prange(blocks):
        _block(kind, plant, gains, x0, blk * width, width, T, sub, u_limit, fall_limit, samples, final, fell_at,
               peak)
    return final, fell_at, peak


assert BLOCK % LANES == 0
