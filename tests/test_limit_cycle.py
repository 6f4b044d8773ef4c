"""The limit-cycle prediction (sim/studies/limit_cycle.py): the describing function of the play beside the
simulation."""
import math

import numpy as np
import pytest

from sim.control.balance import design_lqr
from sim.physics.nxt_host import offset_tracking_alpha
from sim.physics.params import table1
from sim.physics.plants import NxtConfig, make_plant
from sim.studies.limit_cycle import (
    amplitude_for_gain,
    backlash_describing_function,
    dead_zone_gain,
    loop_with_mesh,
    measured_oscillation,
)
from sim.studies.simulate import simulate_balance

P = table1()


def test_the_dead_zones_describing_function():
    assert dead_zone_gain(1.0) == 0.0 and dead_zone_gain(0.5) == 0.0
    gains = [dead_zone_gain(r) for r in (1.01, 1.5, 3.0, 10.0, 1000.0)]
    assert gains == sorted(gains) and 0 < gains[0] < 0.01 and gains[-1] == pytest.approx(1.0, abs=2e-3)
    # for A >> h, 1 - N ~ 4 h / (pi A) (the dead zone cuts 2h out of each half wave)
    assert 1 - dead_zone_gain(200.0) == pytest.approx(4 / (math.pi * 200.0), rel=1e-3)
    for g in (1e-4, 0.3, 0.9):
        assert dead_zone_gain(amplitude_for_gain(g)) == pytest.approx(g, rel=1e-9)


def test_a_stiff_mesh_gives_the_designs_own_loop_and_a_soft_one_lets_the_body_fall():
    d = design_lqr(P, gearbox=False)
    stiff = np.max(np.abs(np.linalg.eigvals(loop_with_mesh(P, d, 1e4)[0])))
    assert stiff == pytest.approx(max(abs(z) for z in d.closed_loop_poles), abs=1e-3)
    assert np.max(np.abs(np.linalg.eigvals(loop_with_mesh(P, d, 1e-3)[0]))) > 1.0


def test_the_describing_function_predicts_the_linear_laws_cycle_on_the_play():
    """Gear play alone (no dry friction, no sag), the linear balancer: the simulation's cycle and the
    describing function's agree in amplitude and frequency to within a third."""
    p = P.with_changes(coulomb=0.0, static=0.0, battery_resistance=0.0)
    d = design_lqr(p, gearbox=False)
    df = backlash_describing_function(p, d)
    assert df["applies"] and df["limit_cycle"]
    plant = make_plant("nxt", params=p, input_mode="volts",
                       nxt_config=NxtConfig(gyro_drift_alpha=offset_tracking_alpha(0.01)))
    tr = simulate_balance(plant, d, 12.0, phi0=math.radians(0.6))
    sim = measured_oscillation(tr.t, tr.phi, tr.sample_u, tr.sample_t)
    assert sim["measured"] and not tr.fell
    for key in ("phi_amplitude_deg", "u_amplitude_v", "frequency_hz"):
        assert df[key] == pytest.approx(sim[key], rel=0.35), key
    # half the play, half the cycle (the deflection spans the play; the loop is linear otherwise)
    half = backlash_describing_function(p.with_changes(gap_deg=2.0), design_lqr(p.with_changes(gap_deg=2.0),
                                                                                gearbox=False))
    assert half["phi_amplitude_deg"] == pytest.approx(df["phi_amplitude_deg"] / 2, rel=0.02)


def test_where_the_describing_function_does_not_apply_it_says_why():
    assert not backlash_describing_function(P.ideal_gearbox(), design_lqr(P.ideal_gearbox()))["applies"]
    with_part = backlash_describing_function(P, design_lqr(P))
    assert not with_part["applies"] and "gearbox part" in with_part["reason"]
    assert with_part["linear_law_alone"]["limit_cycle"]          # what the play would do without it


def test_measuring_an_oscillation():
    t = np.arange(0, 10, 0.001)
    phi = math.radians(0.5) * np.sin(2 * math.pi * 3.0 * t) + math.radians(0.1)
    u = 1.5 * np.sin(2 * math.pi * 3.0 * t + 0.3)
    m = measured_oscillation(t, phi, u)
    assert m["frequency_hz"] == pytest.approx(3.0, abs=0.15)
    assert m["phi_amplitude_deg"] == pytest.approx(0.5, rel=0.01) and m["u_amplitude_v"] == pytest.approx(1.5, rel=0.01)
    assert not measured_oscillation(t[:100], phi[:100], u[:100])["measured"]
