"""The kernels on the vector units (sim/kernels/batch_lanes.py, sim/kernels/balance_lanes.py) against the scalar
ones they
replace (sim/kernels/batch_kernel.py), on the same inputs: issue 21's 1e-9."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim.control.balance import design_lqr
from sim.control.design import PoleSpec, design_discrete
from sim.kernels.balance_lanes import run_balance_lanes
from sim.kernels.batch_kernel import run_balance_batch, run_batch
from sim.kernels.batch_lanes import BLOCK, run_batch_lanes
from sim.physics import vector_math
from sim.physics.dynamics import FULL_V, REDUCED
from sim.physics.params import model_preset, table1
from sim.studies import robustness

P = table1()


def test_the_lanes_sine_and_cosine_are_libms_to_a_few_ulp_and_one_function_everywhere():
    x = np.concatenate([np.linspace(-7.0, 7.0, 4001), np.random.default_rng(0).normal(0, 0.1, 4000)])
    x = x[: len(x) // 4 * 4]
    s, c = np.empty_like(x), np.empty_like(x)
    vector_math.sin_block(x, s)
    vector_math.cos_block(x, c)
    assert np.max(np.abs(s - np.sin(x))) <= 4e-16 and np.max(np.abs(c - np.cos(x))) <= 4e-16
    # the one-value functions the plants use are the same function: bit for bit, lane or not
    assert all(vector_math.sin(float(v)) == s[i] and vector_math.cos(float(v)) == c[i] for i, v in enumerate(x[:200]))


@pytest.mark.parametrize("kind", [REDUCED, FULL_V])
@pytest.mark.parametrize("u_limit", [-1.0, 15.0])
def test_the_pid_lanes_match_the_scalar_kernel_to_1e9_falls_included(kind, u_limit):
    m = model_preset("table1")
    g = design_discrete(m, PoleSpec(zeta=0.707, wn=5.0)).gains
    n = 2 * BLOCK + 37                                     # whole blocks and a partial one
    rng = np.random.default_rng(3)
    x0 = np.column_stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-1.0, 1.0, n)])
    gains = np.tile([g.q0, g.q1, g.q2, g.gamma], (n, 1)) * rng.uniform(0.8, 1.2, (n, 4))
    row = [m.a21, m.b2, 0.0, 0.0] if kind == REDUCED else [P.wheel_inertia_term, P.body_inertia_term, P.coupling,
                                                          P.M * P.g * P.L]
    plant = np.tile(row, (n, 1)) * rng.uniform(0.9, 1.1, (n, 4))
    args = (kind, plant, gains, x0, 0.1, 100, u_limit, 0.6, 30)
    final, fell_at, peak = run_batch_lanes(*args)
    ref_final, ref_fell, ref_peak = run_batch(*args)
    fell = np.isfinite(ref_fell)
    assert 0 < fell.sum() < n                              # some fall, some are caught: both paths are checked
    np.testing.assert_array_equal(np.isfinite(fell_at), fell)
    np.testing.assert_array_equal(fell_at[fell], ref_fell[fell])
    np.testing.assert_allclose(final, ref_final, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(peak, ref_peak, rtol=1e-9, atol=1e-12)
    one = run_batch_lanes(kind, plant[:5], gains[:5], x0[:5], 0.1, 100, u_limit, 0.6, 30)   # a block of 8 lanes
    np.testing.assert_allclose(one[0], ref_final[:5], rtol=1e-9, atol=1e-9)


# the gearbox balancer holds every robot of this spread from 14 deg: it is started further out so some fall
@pytest.mark.parametrize("gearbox, phi0_deg", [(True, 34.0), (False, 14.0)])
def test_the_balancing_lanes_match_the_scalar_kernel_on_the_truer_robot(gearbox, phi0_deg):
    """Play, dry friction, battery, delay and gyro spread as the robustness estimate draws them: every regime
    of the drivetrain (sliding, in the gap, held, events) and robots that fall."""
    design = design_lqr(P, gearbox=gearbox)
    spread = robustness.Spread(gap_deg=(0.0, 6.0), coulomb=(0.0, 0.03), phi0_deg=phi0_deg)
    conditions = robustness.draw(70, spread, design, np.random.default_rng(11))
    lanes = robustness.run(design, conditions, 3.0, kernel=run_balance_lanes)
    scalar = robustness.run(design, conditions, 3.0, kernel=run_balance_batch)
    fell = np.isfinite(scalar[0])
    assert fell.any() and not fell.all()
    np.testing.assert_array_equal(np.isfinite(lanes[0]), fell)
    np.testing.assert_allclose(lanes[0][fell], scalar[0][fell], rtol=1e-9)
    np.testing.assert_allclose(lanes[1], scalar[1], rtol=1e-9, atol=1e-12, equal_nan=True)
    np.testing.assert_allclose(lanes[2], scalar[2], rtol=1e-9, atol=1e-9)
    assert math.isfinite(float(np.nanmax(lanes[1])))


def test_the_blocks_are_even_and_a_robots_result_does_not_depend_on_its_block():
    """n robots go in as few blocks of at most BLOCK lanes as fit, of even size (100: two of 52, where they were
    64 + 36 padded to 64, 128 lanes' work for 100 robots), and a robot's result is the same bit for bit in a
    block of 4 lanes, of 36 (65 robots) or of 52 (100)."""
    from sim.kernels.balance_lanes import BLOCK as ROBOTS_BLOCK
    from sim.kernels.balance_lanes import lane_width
    for n in (1, 4, 5, 63, 64, 65, 100, 250, 1000, 10_000):
        width = vector_math.block_width(n, ROBOTS_BLOCK)
        blocks = -(-n // width)
        assert width % vector_math.LANES == 0 and width <= ROBOTS_BLOCK and lane_width(n) == width
        assert blocks == -(-n // ROBOTS_BLOCK) and blocks * width - n < blocks * vector_math.LANES
    assert lane_width(100) == 52 and lane_width(1000) == 64
    design = design_lqr(P)
    spread = robustness.Spread(gap_deg=(0.0, 6.0), coulomb=(0.0, 0.03), phi0_deg=14.0)
    conditions = robustness.draw(100, spread, design, np.random.default_rng(3))
    every = robustness.run(design, conditions, 2.0)
    for n in (4, 65):
        some = robustness.run(design, {k: v[:n] for k, v in conditions.items()}, 2.0)
        for part, whole in zip(some, every, strict=True):
            np.testing.assert_array_equal(part, whole[:n])


def test_no_runs_is_an_empty_answer_not_a_crash():
    final, fell_at, peak = run_batch_lanes(FULL_V, np.zeros((0, 4)), np.zeros((0, 4)), np.zeros((0, 2)), 0.1, 10,
                                           -1.0, 0.6, 5)
    assert final.shape == (0, 4) and fell_at.shape == (0,) and peak.shape == (0,)
