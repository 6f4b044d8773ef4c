"""The balancing controller of sim/control/balance.py: its model, its delay, its design, and the robot it holds up."""
import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from sim.control.balance import closed_loop_poles, design_lqr, design_poles
from sim.control.design import PoleSpec, design_discrete
from sim.errors import SimError
from sim.models.delayed import augment, discretize_with_delay
from sim.models.nxt_linear import nxt_linear_model
from sim.physics import dynamics
from sim.physics.nxt_host import offset_tracking_alpha
from sim.physics.params import linear_model_from_params, table1
from sim.physics.plants import NxtConfig, make_plant
from sim.studies.simulate import Disturbance, simulate_balance, simulate_sampled

P = table1()


def test_linear_model_is_the_jacobian_of_the_compiled_nxt_equations():
    A, B = nxt_linear_model(P)
    c = dynamics.nxt_constants(P)

    def f(x, volts):
        phi_ddot, theta_ddot = dynamics.nxt_accelerations(c, x[0], x[1], x[3], volts)
        return np.array([x[1], phi_ddot, x[3], theta_ddot])
    eps = 1e-6
    J = np.column_stack([(f(e, 0.0) - f(-e, 0.0)) / (2 * eps) for e in np.eye(4) * eps])
    np.testing.assert_allclose(A, J, rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(B[:, 0], (f(np.zeros(4), eps) - f(np.zeros(4), -eps)) / (2 * eps), rtol=1e-7)
    assert max(np.linalg.eigvals(A).real) > 0            # upright is unstable


def _delayed_step_response(A, B, T, d, u_prev, u_now):
    """One period from x(0) = 0 with u_prev held until d, then u_now: integrated finely."""
    x = np.zeros(4)
    for t0, t1, u in ((0.0, d, u_prev), (d, T, u_now)):
        if t1 > t0:
            Phi, Gam = scipy.signal.cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), t1 - t0)[:2]
            x = Phi @ x + Gam[:, 0] * u
    return x


@pytest.mark.parametrize("delay", [0.0, 0.003, 0.0099])
def test_delayed_zoh_matches_integration_with_the_command_landing_late(delay):
    A, B = nxt_linear_model(P)
    T = 0.01
    m = discretize_with_delay(A, B, T, delay)
    assert m.lag == (0 if delay == 0 else 1)
    expected = _delayed_step_response(A, B, T, delay, u_prev=2.0, u_now=-1.0)
    got = m.Gamma0[:, 0] * -1.0 + m.Gamma1[:, 0] * 2.0
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(m.Phi, scipy.linalg.expm(A * T), rtol=1e-12)


def test_delay_longer_than_a_period_keeps_two_commands():
    A, B = nxt_linear_model(P)
    m = discretize_with_delay(A, B, 0.01, 0.013)
    assert m.lag == 2
    Pa, Ga = augment(m)
    assert Pa.shape == (7, 7) and Ga[6, 0] == 1.0 and Pa[5, 6] == 1.0      # u(k-1) ages into u(k-2)
    # u(k) reaches x only two samples later
    z = Ga[:, 0] * 1.0
    assert np.allclose(z[:4], 0) and not np.allclose((Pa @ Pa @ z)[:4], 0)


def test_lqr_design_is_stable_and_the_running_loop_has_the_controller_and_estimator_poles():
    d = design_lqr(P)
    assert d.stable and len(d.gains.k_u) == 1
    running = sorted(d.closed_loop_poles, key=lambda z: (abs(z), z.imag))
    separated = sorted(d.design_poles + d.estimator.poles, key=lambda z: (abs(z), z.imag))
    np.testing.assert_allclose(running, separated, atol=1e-9)         # separation principle, checked
    # the law leans into a lean: positive phi, positive volts (wheels forward, under the body)
    assert d.gains.k_phi < 0 and d.gains.k_i < 0
    # checked against the measured delay: still stable at twice the nominal
    assert max(abs(z) for z in closed_loop_poles(P, d.gains, d.estimator, delay=0.006)) < 1


def test_pole_placement_achieves_every_requested_pole():
    desired = [0.95, 0.9, 0.85 + 0.1j, 0.85 - 0.1j, 0.6, 0.2]
    d = design_poles(P, desired)
    np.testing.assert_allclose(sorted(d.design_poles, key=lambda z: (z.real, z.imag)),
                               sorted(desired, key=lambda z: (complex(z).real, complex(z).imag)), atol=1e-8)
    assert d.stable


@pytest.mark.parametrize("call,field", [
    (lambda: design_poles(P, [0.9] * 5), "poles"),
    (lambda: design_poles(P, [1.2, 0.9, 0.8, 0.7, 0.6, 0.5]), "poles"),
    (lambda: design_lqr(P, weights={"phi": -1.0}), "weights.phi"),
    (lambda: design_lqr(P, weights={"psi": 1.0}), "weights"),
    (lambda: design_lqr(P, r=0.0), "r"),
    (lambda: design_lqr(P, delay=1.0), "delay"),
    (lambda: design_lqr(P, noise={"theta": 0.0}), "noise.theta"),
    (lambda: design_lqr(P, weights={"theta": 0.0, "theta_integral": 0.0}), "weights"),
])
def test_bad_design_requests_name_the_field(call, field):
    with pytest.raises(SimError) as exc:
        call()
    assert exc.value.field == field


def nxt(seed=0, **config):
    return make_plant("nxt", params=P, input_mode="volts",
                      nxt_config=NxtConfig(seed=seed, gyro_drift_alpha=offset_tracking_alpha(0.01), **config))


@pytest.mark.parametrize("seed", [0, 1])
def test_it_holds_the_robot_up_and_in_place_for_60_s_and_catches_a_push(seed):
    tr = simulate_balance(nxt(seed), design_lqr(P), 60.0, phi0=math.radians(2),
                          disturbance=Disturbance(30.0, 0.3))
    assert not tr.fell
    t, phi = tr.t, np.degrees(np.abs(tr.phi))
    assert phi[(t > 2) & (t < 30)].max() < 2.0                       # |phi| < 2 deg after the first 2 s
    assert phi[t > 33].max() < 2.0                                   # the push caught within 3 s
    assert phi[(t > 30) & (t < 33)].max() > 0.5                      # and it was a real push
    assert np.abs(tr.theta).max() * P.R < 0.3                        # wheel travel < 0.3 m
    assert np.abs(tr.sample_u).max() < 0.9 * 8.09                    # never at the battery's limit


def test_the_papers_pid_on_the_same_robot_falls():
    """What the balancing controller is for: the body-angle-only PID lets the wheels run away."""
    gains = design_discrete(linear_model_from_params(P), PoleSpec(zeta=0.707, wn=5.0), 0.01).gains
    tr = simulate_sampled(make_plant("nxt", params=P, input_mode="v", nxt_config=NxtConfig(seed=0)), gains, 0.01,
                          30.0, phi0=math.radians(2))
    assert tr.fell or np.abs(tr.theta).max() * P.R > 1.0


def test_balance_needs_a_plant_that_takes_volts():
    with pytest.raises(SimError) as exc:
        simulate_balance(make_plant("nxt", params=P, input_mode="v"), design_lqr(P), 1.0)
    assert exc.value.field == "input_mode"


def test_a_mismatched_delay_is_seen_by_the_stability_check():
    d = design_lqr(P, delay=0.0)
    nominal = max(abs(z) for z in d.closed_loop_poles)
    late = max(abs(z) for z in closed_loop_poles(P, d.gains, d.estimator, delay=0.02))
    assert nominal < 1 and late > nominal
    g = dataclasses.replace(d.gains, k_phi=-d.gains.k_phi)             # pushing the wrong way
    assert max(abs(z) for z in closed_loop_poles(P, g, d.estimator)) > 1


@pytest.mark.parametrize("robot", ["ideal gearbox", "play and friction"])
@pytest.mark.parametrize("noisy", [False, True])
def test_the_batch_kernel_runs_the_same_robot_as_the_step_by_step_plant(noisy, robot):
    """One copy of the physics and of the NXT chain: kernel and NxtPlant + BalanceController agree to 1e-9,
    with the gyro's noise and drift on too (the same counter-based draws, sim/physics/nxt_io.py); on the truer
    robot the balancer's gearbox part runs in both.  The kernel has no yaw (it steps the forward motion alone),
    so the robot here has two equal motors: with the default 4 % weaker one the plant's yaw loop steers it."""
    from sim.kernels.balance_host import STAT_MAX_PHI, STAT_MAX_THETA
    from sim.physics import drivetrain
    from sim.physics.nxt_robot import GyroConfig
    from sim.studies import robustness
    p = P.ideal_gearbox() if robot == "ideal gearbox" else P.with_changes(left_motor_strength=1.0)
    d = design_lqr(p)
    assert (d.gearbox is None) == (robot == "ideal gearbox")
    gyro = GyroConfig() if noisy else GyroConfig(noise_counts=0, drift_counts_per_sqrt_s=0)
    for seed, (phi0, delay) in enumerate(((math.radians(2), 0.003), (math.radians(-1), 0.0),
                                          (math.radians(1), 0.017))):
        design = d if delay == 0.003 else design_lqr(p, delay=delay)
        plant = make_plant("nxt", params=p, input_mode="volts", nxt_config=NxtConfig(
            link_delay=delay, gyro=gyro, gyro_drift_alpha=offset_tracking_alpha(0.01), seed=seed))
        tr = simulate_balance(plant, design, 5.0, phi0=phi0)
        conditions = {"robot": drivetrain.robot_constants(p)[None, :], "battery_mv": np.array([8000.0]),
                      "delay": np.array([delay]), "offset_error": np.zeros(1),
                      "gyro": robustness.gyro_matrix(1, gyro), "phi0": np.array([phi0]),
                      "seeds": np.array([float(seed)])}
        fell, stats, final = robustness.run(design, conditions, 5.0)
        assert not tr.fell and not np.isfinite(fell[0])
        np.testing.assert_allclose(final[0], [tr.phi[-1], tr.phi_dot[-1], tr.theta[-1], tr.theta_dot[-1]],
                                   rtol=1e-9, atol=1e-9)
        ends = slice(10, None, 10)                   # the state at the end of every sample (1 ms inner steps)
        assert stats[0, STAT_MAX_THETA] == pytest.approx(np.abs(tr.theta[ends]).max(), rel=1e-9, abs=1e-12)
        t_end, phi_end = tr.t[ends], tr.phi[ends]
        assert stats[0, STAT_MAX_PHI] == pytest.approx(np.abs(phi_end[t_end > 2.0 + 1e-9]).max(), rel=1e-9)


def test_robustness_estimate_of_the_default_design_and_of_a_poor_one():
    from sim.studies import robustness
    good = robustness.estimate(design_lqr(P), runs=60, duration=10.0, seed=1)
    assert good.stayed_up >= 0.95 and good.p95_abs_phi_deg < 2 and good.p95_travel_m < 0.3
    # the same design with a tenth of its lean feedback (linearly unstable, |z| 1.01): it falls
    d = design_lqr(P)
    weak = dataclasses.replace(d, gains=dataclasses.replace(d.gains, k_phi=0.1 * d.gains.k_phi))
    assert max(abs(z) for z in closed_loop_poles(P, weak.gains, weak.estimator)) > 1
    assert robustness.estimate(weak, runs=60, duration=10.0, seed=1).stayed_up < 0.5
    with pytest.raises(SimError) as exc:
        robustness.estimate(design_lqr(P), runs=0)
    assert exc.value.field == "runs"
