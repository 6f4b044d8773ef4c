import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sim.control.design import PoleSpec, design_continuous, design_discrete
from sim.errors import ParameterError
from sim.physics.params import model_preset, table1
from sim.physics.plants import make_plant
from sim.studies.simulate import Disturbance, simulate_continuous, simulate_sampled
from tests import reference_models

P = table1()
M = model_preset("table1")
DISC = design_discrete(M, PoleSpec(zeta=0.707, wn=5.0)).gains
CONT = design_continuous(M, PoleSpec(zeta=0.707, wn=5.0)).gains


def _continuous_reference(fidelity, mode, gains, limit):
    """Closed loop (55)-(56) around the independently written plant of tests/reference_models.py."""
    def rhs(_t, x):
        e, e_dot, xi = -x[0], -x[1], x[4]
        cmd, xi_rate = reference_models.continuous_pid(gains.kp, gains.ki, gains.kd, limit, e, e_dot, xi)
        if fidelity == "reduced":
            dx = reference_models.reduced_rhs(x[:4], cmd, M.a21, M.b2)
        else:
            u = cmd if mode == "u" else reference_models.force_for_wheel_acceleration(x[:4], cmd, P)
            dx = reference_models.full_rhs(x[:4], u, P)
        return [*dx, xi_rate]
    return rhs


@pytest.mark.parametrize("fidelity,mode,limit", [("reduced", "v", None), ("full", "v", None), ("full", "u", None),
                                                 ("full", "v", 9.0)])
def test_continuous_loop_matches_solve_ivp_on_independent_equations(fidelity, mode, limit):
    """Every branch of the compiled continuous loop against scipy on equations written apart from it.

    The 9 V case starts far enough out that the output saturates and the anti-windup clamp acts.
    """
    phi0 = 0.2 if limit else 0.05
    duration = 0.5 if mode == "u" else 3.0       # the u loop is stiff: short, or the reference takes long
    traj = simulate_continuous(fidelity, CONT, duration, model=M, params=P, input_mode=mode, phi0=phi0,
                               u_limit=limit)
    if limit:
        assert np.max(np.abs(traj.u)) == limit
    end = float(traj.t[-1])              # the v-designed gains fed in as a force (u) fall: compare until then
    ref = solve_ivp(_continuous_reference(fidelity, mode, CONT, limit), (0, end), [phi0, 0, 0, 0, 0],
                    rtol=1e-11, atol=1e-13, method="DOP853")
    tol = 1e-6 if limit else 1e-9         # the clamp switches inside a step: RK4 is first order there
    scale = max(1.0, abs(ref.y[0, -1]))
    assert abs(traj.phi[-1] - ref.y[0, -1]) < tol * scale
    assert abs(traj.theta[-1] - ref.y[2, -1]) < 100 * tol * scale


@pytest.mark.parametrize("fidelity,mode", [("reduced", "v"), ("full", "v"), ("full", "u"), ("nxt", "volts")])
def test_held_interval_matches_solve_ivp_on_independent_equations(fidelity, mode):
    """Between samples each plant kind integrates (RK4, 1 ms) what tests/reference_models.py says (the nxt
    plant on an ideal gearbox: its play, friction and sag are tests/test_drivetrain.py's)."""
    plant = make_plant(fidelity, model=M, params=P.ideal_gearbox() if fidelity == "nxt" else P, input_mode=mode)
    plant.reset(0.1, 0.3)
    command = 0.02 if mode == "u" else 5.0          # N m on the wheels; else rad/s^2 or V
    plant.write(command)
    if fidelity == "nxt":
        plant.advance(0.01)                  # let the command through the link delay first
        volts = plant.applied_volts
        assert volts != 0.0
        rhs = lambda _t, x: reference_models.nxt_rhs(x, volts, P.ideal_gearbox())   # noqa: E731
    elif fidelity == "reduced":
        rhs = lambda _t, x: reference_models.reduced_rhs(x, command, M.a21, M.b2)   # noqa: E731
    elif mode == "u":
        rhs = lambda _t, x: reference_models.full_rhs(x, command, P)   # noqa: E731
    else:
        rhs = lambda _t, x: reference_models.full_rhs(   # noqa: E731
            x, reference_models.force_for_wheel_acceleration(x, command, P), P)
    x0 = plant.x.copy()
    plant.advance(0.1)
    ref = solve_ivp(rhs, (0, 0.1), x0, rtol=1e-12, atol=1e-14, method="DOP853")
    np.testing.assert_allclose(plant.x, ref.y[:, -1], atol=1e-9)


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
    plant = make_plant("nxt", params=P.with_changes(battery_resistance=0.0))
    plant.reset(0.02)
    r = plant.read()
    assert isinstance(r.gyro_raw, int) and 0 <= r.gyro_raw <= 1023
    assert isinstance(r.tacho_deg, int)
    assert r.battery_mv == pytest.approx(8000 - 13.848, abs=13.848)     # the brick's ADC steps
    plant.write(4.0)
    assert plant.power == round(100 * 4.0 / plant.v_max)
    assert plant.applied_volts == 0.0        # link delay: not yet at the motor
    plant.advance(0.01)
    # V_max of the cells' 8000 mV, at the motors' mean strength (the left one 4 % weaker)
    assert plant.applied_volts == pytest.approx(plant.power / 100 * 8.087 * 0.98)


def test_the_battery_sags_under_the_motors_and_the_host_reads_it_during_the_run():
    plant = make_plant("nxt", params=P)
    plant.reset(0.0)
    at_rest = plant.read().battery_mv
    assert at_rest < 8000 - 1000 * P.battery_resistance * P.idle_current + 14       # the brick's own draw
    plant.write(6.0)
    plant.advance(0.01)
    stalled = plant.applied_volts
    assert 0 < stalled < plant.power / 100 * plant.v_max - 0.3     # 2 x 0.9 A through 0.9 ohm
    for _ in range(100):                                            # a second on: the host reads it again
        plant.read()
        plant.write(6.0)
        plant.advance(0.01)
    assert plant.read().battery_mv < at_rest - 100                  # under load, read again


def test_nxt_plant_balances_at_10ms_with_v_through_motor_model():
    gains = design_discrete(M, PoleSpec(zeta=0.707, wn=5.0), sample_time=0.01).gains
    traj = simulate_sampled(make_plant("nxt", params=P.ideal_gearbox(), input_mode="v"), gains, 0.01, 3.0, phi0=0.01)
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
