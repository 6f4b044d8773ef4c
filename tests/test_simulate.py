import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sim.design import PoleSpec, design_continuous, design_discrete
from sim.errors import ParameterError
from sim.params import model_preset, table1
from sim.plants import make_plant
from sim.simulate import Disturbance, continuous_closed_loop_rhs, simulate_continuous, simulate_sampled

P = table1()
M = model_preset("table1")
DISC = design_discrete(M, PoleSpec(zeta=0.707, wn=5.0)).gains
CONT = design_continuous(M, PoleSpec(zeta=0.707, wn=5.0)).gains


def test_continuous_rk4_matches_solve_ivp():
    traj = simulate_continuous("full", CONT, 3.0, params=P, phi0=0.05)
    rhs, _ = continuous_closed_loop_rhs("full", CONT, params=P)
    ref = solve_ivp(lambda t, x: rhs(tuple(x)), (0, 3.0), [0.05, 0, 0, 0, 0], rtol=1e-11, atol=1e-13)
    assert abs(traj.phi[-1] - ref.y[0, -1]) < 1e-9
    assert abs(traj.theta[-1] - ref.y[2, -1]) < 1e-8


def test_sampled_plant_integration_accuracy():
    """Between samples the plant is integrated by RK4 at 1 ms: compare one held interval with solve_ivp."""
    plant = make_plant("full", params=P)
    plant.reset(0.1, 0.3)
    plant.write(5.0)
    x0 = plant.x.copy()
    plant.advance(0.1)
    ref = solve_ivp(lambda t, x: plant._rhs(x), (0, 0.1), x0, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(plant.x, ref.y[:, -1], atol=1e-10)


def test_discrete_loop_on_full_equals_reduced_in_phi():
    full = simulate_sampled(make_plant("full", params=P), DISC, 0.1, 3.0, phi0=0.05)
    red = simulate_sampled(make_plant("reduced", model=M), DISC, 0.1, 3.0, phi0=0.05)
    np.testing.assert_allclose(full.phi, red.phi, atol=1e-10)
    assert not full.fell and full.metrics["settling_time"] < 3.0


def test_theta_drifts_while_phi_settles():
    traj = simulate_sampled(make_plant("full", params=P), DISC, 0.1, 5.0, phi0=0.05)
    assert abs(traj.phi[-1]) < 1e-4
    assert abs(traj.metrics["theta_drift_rate"]) > 0.01     # constant velocity, as the paper observes


def test_saturation_makes_large_start_fall():
    ok = simulate_sampled(make_plant("full", params=P), DISC, 0.1, 5.0, phi0=math.radians(0.5), u_limit=9)
    bad = simulate_sampled(make_plant("full", params=P), DISC, 0.1, 5.0, phi0=math.radians(5), u_limit=9)
    assert not ok.fell
    assert bad.fell and bad.fell_at < 5.0
    assert bad.metrics["peak_abs_u"] == 9.0


def test_push_is_rejected_by_the_controller():
    traj = simulate_sampled(make_plant("full", params=P), DISC, 0.1, 6.0, phi0=0.0,
                            disturbance=Disturbance(at=1.0, phi_dot_change=0.05))
    i = np.searchsorted(traj.t, 1.0)
    assert np.all(traj.phi[: i - 1] == 0.0) and np.max(np.abs(traj.phi)) > 1e-3
    assert abs(traj.phi[-1]) < 1e-4 and not traj.fell


def test_nxt_plant_sensors_are_quantized():
    plant = make_plant("nxt", params=P)
    plant.reset(0.02)
    r = plant.read()
    assert isinstance(r.gyro_raw, int) and 0 <= r.gyro_raw <= 1023
    assert isinstance(r.tacho_deg, int)
    plant.write(4.0)
    assert plant.power == round(100 * 4.0 / plant.v_max)
    assert plant.applied_volts == 0.0        # link delay: not yet at the motor
    plant.advance(0.01)
    assert plant.applied_volts == pytest.approx(plant.power / 100 * plant.v_max)


def test_nxt_plant_balances_at_10ms_with_v_through_motor_model():
    gains = design_discrete(M, PoleSpec(zeta=0.707, wn=5.0), sample_time=0.01).gains
    traj = simulate_sampled(make_plant("nxt", params=P, input_mode="v"), gains, 0.01, 3.0, phi0=0.01)
    assert not traj.fell
    assert np.max(np.abs(traj.phi[len(traj.phi) // 2:])) < math.radians(3)


@pytest.mark.parametrize("kwargs,field", [({"phi0": 2.0}, "phi0"), ({"u_limit": -1}, "u_limit")])
def test_bad_simulation_inputs(kwargs, field):
    with pytest.raises(ParameterError) as exc:
        simulate_sampled(make_plant("reduced", model=M), DISC, 0.1, 1.0, **kwargs)
    assert exc.value.field == field


def test_bad_plant_requests():
    with pytest.raises(ParameterError) as exc:
        make_plant("full", model=model_preset("published"))
    assert exc.value.field == "model"
    with pytest.raises(ParameterError) as exc:
        make_plant("reduced", model=M, input_mode="volts")
    assert exc.value.field == "input_mode"
