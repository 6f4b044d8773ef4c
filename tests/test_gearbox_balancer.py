"""The balancer on the robot as it is (sim/control/balance/gearbox.py, hybrid.py): quiet where the linear law chatters,
and it finds the gear play and friction it was not told exactly."""
import math

import numpy as np
import pytest

from sim.control.balance import design_lqr
from sim.control.controllers import BalanceController
from sim.physics.nxt_host import offset_tracking_alpha
from sim.physics.params import table1
from sim.physics.plants import NxtConfig, NxtPlant

P = table1()


def run(p, design, seconds=20.0, seed=0, push_at=None):
    """NxtPlant + BalanceController, as sim/studies/simulate.py's loop runs them; (true |phi| deg after 5 s, |volts|
    commanded, the controller)."""
    plant = NxtPlant(p, "volts", config=NxtConfig(seed=seed, gyro_drift_alpha=offset_tracking_alpha(0.01)))
    phi0 = math.radians(0.6)
    plant.reset(phi0)
    law = BalanceController(design)
    law.reset(phi0)
    phis, volts = [], []
    for k in range(int(seconds / 0.01)):
        r = plant.read()
        u = law.step(r.phi, r.phi_dot, r.theta, r.battery_mv)
        plant.write(u, in_volts=True)
        if push_at is not None and k == int(push_at / 0.01):
            plant.push(0.3)
        plant.advance(0.01)
        assert abs(plant.x[0]) < 0.8, f"fell at {k * 0.01:.2f} s"
        if k * 0.01 > 5:
            phis.append(abs(math.degrees(plant.x[0])))
        volts.append(abs(plant.last_volts))
    return np.array(phis), np.array(volts), law


def test_on_play_and_friction_the_gearbox_part_quiets_the_loop_the_linear_law_chatters_in():
    quiet_phi, quiet_v, law = run(P, design_lqr(P))
    loud_phi, loud_v, _ = run(P, design_lqr(P, gearbox=False))
    assert np.percentile(quiet_phi, 95) < 0.7 and np.percentile(quiet_v, 99) <= 2.0
    assert np.percentile(loud_phi, 95) > 1.2 and np.percentile(loud_v, 99) > 3.0
    found = law.gearbox_found()
    assert found["gap_deg"] == pytest.approx(P.gap_deg, abs=0.5)


@pytest.mark.parametrize("gap_deg,coulomb", [(1.0, 0.006), (3.0, 0.018)])
def test_the_search_finds_play_and_friction_it_was_not_told(gap_deg, coulomb):
    """The design is the default robot's (4 deg, 0.012 N m); the robot has other ones."""
    robot = P.with_changes(gap_deg=gap_deg, coulomb=coulomb, static=1.5 * coulomb)
    phi, volts, law = run(robot, design_lqr(P), seconds=25.0, seed=3)
    found = law.gearbox_found()
    assert found["gap_deg"] == pytest.approx(gap_deg, abs=0.5)
    assert found["coulomb"] == pytest.approx(coulomb, abs=0.004)
    assert np.percentile(phi, 95) < 1.0


def test_an_ideal_gearbox_gets_todays_linear_law_and_a_push_is_caught_on_the_truer_one():
    assert design_lqr(P.ideal_gearbox()).gearbox is None and design_lqr(P, gearbox=False).gearbox is None
    phi, volts, _ = run(P, design_lqr(P), seconds=12.0, push_at=8.0)
    assert phi.max() < 2.5                            # a 0.3 rad/s push, caught through the play


def test_switching_between_the_linear_and_the_gearbox_law_mid_run_is_bumpless():
    plant = NxtPlant(P, "volts", config=NxtConfig(seed=1, gyro_drift_alpha=offset_tracking_alpha(0.01)))
    plant.reset(math.radians(0.6))
    law = BalanceController(design_lqr(P))
    law.reset(math.radians(0.6))
    outputs = []
    for k in range(800):
        if k == 400:
            law.set_design(design_lqr(P, gearbox=False))
        r = plant.read()
        outputs.append(law.step(r.phi, r.phi_dot, r.theta, r.battery_mv))
        plant.write(outputs[-1], in_volts=True)
        plant.advance(0.01)
        assert abs(plant.x[0]) < 0.8
    assert law.gearbox_found() is None and abs(outputs[400] - outputs[399]) < 2.0


@pytest.mark.parametrize("spread", [
    {"gap_deg": (0.0, 0.0), "coulomb": (0.0, 0.0)},              # the case: 71.5 % once stayed up
    {"gap_deg": (0.0, 0.0)},                                     # no play, the friction spread
    {},                                                          # the whole extended spread
], ids=["no play or friction", "no play", "extended"])
def test_the_gearbox_part_never_drops_a_robot_the_linear_law_holds(spread):
    """The same robots (the default spread with ``spread`` over it) under the default balancer and under its
    linear law alone: every robot the linear law holds for 20 s, the balancer holds too; with no play, all.
    (Issue 30's trial of events located on the RK4 step's dense output moved each tick by <= 2e-7 rad, and then
    robot 211 here, an ordinary one, fell at 11.6 s, as 1 of 2,702 more did: 0 of 2,710 on this physics. The
    property holds on this physics, not with a margin against chaos at that level.)"""
    from sim.studies import robustness
    whole = robustness.Spread(**spread)
    conditions = robustness.draw(250, whole, design_lqr(P), np.random.default_rng(5))
    quiet = robustness.run(design_lqr(P), conditions, 20.0)[0]
    linear = robustness.run(design_lqr(P, gearbox=False), conditions, 20.0)[0]
    held_by_linear = ~np.isfinite(linear)
    assert held_by_linear.mean() > 0.9
    dropped = held_by_linear & np.isfinite(quiet)
    assert not dropped.any(), f"{dropped.sum()} robots the linear law holds fell"
    if whole.gap_deg == (0.0, 0.0):
        assert not np.isfinite(quiet).any()


def test_the_look_ahead_reused_as_the_next_prediction_changes_no_bit():
    """hybrid.quiet_balance_law takes the winner's first stretch of each period from the last sample's look-ahead
    (the same robot_tick call on the same state): two controllers on the same readings, one of them made to
    predict every stretch afresh, agree bit for bit in every command and every hypothesis' state."""
    from sim.control.balance import hybrid
    plant = NxtPlant(P, "volts", config=NxtConfig(seed=4, gyro_drift_alpha=offset_tracking_alpha(0.01)))
    phi0 = math.radians(0.6)
    plant.reset(phi0)
    reusing, afresh = BalanceController(design_lqr(P)), BalanceController(design_lqr(P))
    reusing.reset(phi0)
    afresh.reset(phi0)
    reused = 0
    for k in range(2000):
        r = plant.read()
        reused += reusing._bank[4][hybrid.M_AHEAD] > 0
        afresh._bank[4][hybrid.M_AHEAD] = 0.0
        u = reusing.step(r.phi, r.phi_dot, r.theta, r.battery_mv)
        assert afresh.step(r.phi, r.phi_dot, r.theta, r.battery_mv) == u, f"sample {k}"
        for a, b in zip(reusing._bank, afresh._bank, strict=True):     # (C, Z, B, L, mem: each look-ahead marked anew)
            assert np.array_equal(a, b), f"sample {k}"
        plant.write(u, in_volts=True)
        plant.advance(0.01)
    assert abs(plant.x[0]) < 0.2 and reused > 1500      # it balanced, and nearly every sample reused its look-ahead
