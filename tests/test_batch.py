import math

import numpy as np

from sim.control.design import PoleSpec, design_discrete
from sim.physics.params import model_preset, table1
from sim.physics.plants import make_plant
from sim.studies.batch import region_of_attraction, simulate_batch
from sim.studies.simulate import simulate_sampled

P = table1()
M = model_preset("table1")
G = design_discrete(M, PoleSpec(zeta=0.707, wn=5.0)).gains


def test_batch_equals_single_runs():
    phi0 = np.array([0.01, 0.1, 0.3, 0.6])
    res = simulate_batch("full", G, phi0=phi0, params=P, duration=3.0)
    for i, p0 in enumerate(phi0):
        tr = simulate_sampled(make_plant("full", params=P), G, 0.1, 3.0, phi0=float(p0))
        assert res.fell[i] == tr.fell
        if not tr.fell:
            np.testing.assert_allclose(res.final_state[i], [tr.phi[-1], tr.phi_dot[-1], tr.theta[-1], tr.theta_dot[-1]],
                                       rtol=1e-9, atol=1e-9)


def test_batch_per_run_gains_and_plants():
    q0 = np.array([G.q0, G.q0 * 0.2])   # a much too weak q0 lets it fall
    res = simulate_batch("reduced", {"q0": q0, "q1": G.q1, "q2": G.q2, "gamma": G.gamma}, phi0=0.02, model=M)
    assert not res.fell[0] and res.fell[1]
    res = simulate_batch("reduced", G, phi0=0.02, a21=np.array([M.a21, M.a21]), b2=np.array([M.b2, M.b2 * 0.3]))
    assert not res.fell[0] and res.fell[1]


def test_region_of_attraction_shrinks_with_the_9V_limit():
    grid = np.linspace(-0.5, 0.5, 101)
    free = region_of_attraction("full", G, grid, params=P)
    limited = region_of_attraction("full", G, grid, params=P, u_limit=9.0)
    assert 0 < limited["max_abs_phi0"] < free["max_abs_phi0"]
    assert limited["max_abs_phi0"] < math.radians(2)
