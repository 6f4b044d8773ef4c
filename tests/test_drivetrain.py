"""The truer drivetrain (sim/physics/drivetrain.py): today's model exactly without play, dry friction and sag; each
effect checked against tests/reference_models.py's formulation written apart (a stiff spring-damper on the
gear play, regularized friction, the battery solved by iteration), integrated by scipy's implicit solver."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sim.physics import drivetrain as dt
from sim.physics.dynamics import NXT, nxt_constants, rk4
from sim.physics.params import table1

from .reference_models import battery_volts, drivetrain_rhs, full_rhs, nxt_rhs

# two equal motors: the references here are about the play, friction and sag (a motor's strength is a duty
# scale: test_a_weaker_motor_drives_as_a_lower_duty)
P = table1().with_changes(left_motor_strength=1.0)
VOC = 8000.0
TICKS = 250


def duties(n: int, seed: int = 1) -> np.ndarray:
    """A balancing robot's kind of command: small, changing sign, in whole-percent PWM."""
    rng = np.random.default_rng(seed)
    return np.round(12 * np.sin(np.arange(n) * 0.021) + rng.normal(0, 6, n)) / 100.0


def test_without_play_dry_friction_and_sag_it_is_todays_model_bit_for_bit():
    p = P.ideal_gearbox()
    c, old = dt.robot_constants(p), nxt_constants(p)
    x = dt.initial_state(0.02, 0.1, 0.0)
    y = (0.02, 0.1, 0.0, 0.0)
    v_max = 0.001089 * VOC - 0.625
    for duty in duties(400):
        volts, terminal = dt.robot_tick(c, x, duty, VOC, 1e-3)
        assert terminal == VOC and volts == duty * v_max
        y = rk4(NXT, old, *y, duty * v_max, 1e-3, 1)
        assert tuple(x[:4]) == y
    assert x[dt.MODE] == 1.0 and x[dt.PSI_M] == x[dt.THETA] - x[dt.PHI]      # the tacho sees the wheel


def reference_run(p, ticks: int, phi0: float = 0.01, **stiff):
    """The reference ODE, the duty held per tick and the sagging battery solved at each tick's start (as the
    hybrid model does), psi started in the middle of the gap."""
    y = np.array([phi0, 0.0, 0.0, 0.0, -phi0, 0.0])
    out = []
    for duty in duties(ticks):
        volts = battery_volts(duty, p, VOC, y[5]) if p.battery_resistance else duty * (0.001089 * VOC - 0.625)
        sol = solve_ivp(lambda _t, s, v=volts: drivetrain_rhs(s, v, p, **stiff), (0.0, 1e-3), y, method="LSODA",
                        rtol=1e-9, atol=1e-12)
        y = sol.y[:, -1]
        out.append(y.copy())
    return np.array(out)


def hybrid_run(p, ticks: int, phi0: float = 0.01):
    c = dt.robot_constants(p)
    x = dt.initial_state(phi0, 0.0, c[dt.GAP])
    out = []
    for duty in duties(ticks):
        dt.robot_tick(c, x, duty, VOC, 1e-3)
        out.append(x.copy())
    return np.array(out)


def errors(hyb, ref):
    """Worst |difference| of phi, theta and the motor side's angle, rad."""
    return np.max(np.abs(hyb[:, [dt.PHI, dt.THETA, dt.PSI_M]] - ref[:, [0, 2, 4]]), axis=0)


def test_backlash_follows_a_stiff_spring_damper_on_the_play():
    """The reference's contact is a one-sided spring-damper (1e5 N m/rad, damped 1.5 x critically): its impacts
    last ~0.1 ms and lose nearly all the relative motion, as the hybrid model's plastic impacts do at once."""
    p = P.with_changes(coulomb=0.0, static=0.0, battery_resistance=0.0)
    hyb = hybrid_run(p, TICKS)
    assert {0.0, 1.0, -1.0} <= set(hyb[:, dt.MODE])              # both flanks and the gap between
    assert np.all(errors(hyb, reference_run(p, TICKS, stiffness=1e5)) < 1e-4)


def test_dry_friction_is_the_smooth_frictions_limit():
    """Friction smoothed over a narrower band of speeds comes closer to exact sticking and Coulomb sliding."""
    p = P.with_changes(gap_deg=0.0, battery_resistance=0.0)
    hyb = hybrid_run(p, TICKS)
    assert np.any(hyb[:, dt.STUCK] == 1) and np.any(hyb[:, dt.STUCK] == 0)
    loose, sharp = errors(hyb, reference_run(p, TICKS, eps=1e-3)), errors(hyb, reference_run(p, TICKS, eps=3e-4))
    assert np.all(sharp < 3e-4) and np.all(sharp < 0.8 * loose)


def test_battery_sag_matches_the_rigid_model_on_the_iterated_voltage():
    p = P.with_changes(gap_deg=0.0, coulomb=0.0, static=0.0)
    hyb = hybrid_run(p, TICKS)
    y = np.array([0.01, 0.0, 0.0, 0.0])
    worst = 0.0
    for duty, row in zip(duties(TICKS), hyb, strict=True):
        volts = battery_volts(duty, p, VOC, y[3] - y[1])
        y = solve_ivp(lambda _t, s, v=volts: nxt_rhs(s, v, p), (0.0, 1e-3), y, rtol=1e-10, atol=1e-13).y[:, -1]
        worst = max(worst, abs(row[dt.PHI] - y[0]), abs(row[dt.THETA] - y[2]))
    assert worst < 1e-6                                   # RK4 at 1 ms; a 1 % error of the volts is ~1e-5


def test_all_of_it_together_follows_the_reference():
    hyb = hybrid_run(P, TICKS)
    assert np.all(errors(hyb, reference_run(P, TICKS, stiffness=1e4, eps=3e-4)) < 3e-4)


def test_in_the_gap_no_torque_reaches_the_wheel():
    """The body and wheels move as if the motors were not there while the motor side crosses the play."""
    c = dt.robot_constants(P)
    x = dt.initial_state(0.05, 0.0, c[dt.GAP])           # centred in a 4 deg gap
    free = x.copy()
    for _ in range(5):
        dt.robot_tick(c, x, 0.15, VOC, 1e-3)            # 15 % PWM: the rotor runs toward the front flank
    assert x[dt.MODE] == 0.0 and x[dt.PSI_M] > x[dt.THETA] - x[dt.PHI]
    pdd, tdd = dt.free_accelerations(c, free[dt.PHI], 0.0, 0.0)
    assert x[dt.PHI_DOT] == pytest.approx(pdd * 5e-3, rel=2e-2)
    assert x[dt.THETA_DOT] == pytest.approx(tdd * 5e-3, rel=2e-2)
    for _ in range(40):
        dt.robot_tick(c, x, 0.15, VOC, 1e-3)
        if x[dt.MODE] != 0:
            break
    assert x[dt.MODE] == 1.0                            # it met the front flank and pushes the wheel now
    assert x[dt.PSI_M] == pytest.approx(x[dt.THETA] - x[dt.PHI] + 0.5 * c[dt.GAP])


def test_the_impact_conserves_the_generalized_momentum():
    c = dt.robot_constants(P)
    x = dt.initial_state(0.0, 0.3, c[dt.GAP])
    x[dt.OMEGA_M] = 5.0
    a, b, cc, jm2 = c[0], c[1], c[2], c[4]

    def momentum(s):
        return (a * s[dt.THETA_DOT] + cc * s[dt.PHI_DOT] + jm2 * s[dt.OMEGA_M],
                cc * s[dt.THETA_DOT] + b * s[dt.PHI_DOT] - jm2 * s[dt.OMEGA_M])
    before = momentum(x)
    dt._impact(c, x, 1.0)
    assert momentum(x) == pytest.approx(before, rel=1e-12, abs=1e-15)
    assert x[dt.OMEGA_M] == pytest.approx(x[dt.THETA_DOT] - x[dt.PHI_DOT])     # they turn together now


def test_below_the_static_friction_the_motor_does_not_start():
    """Philo's motors do not turn below a few percent PWM: 4 % is 0.3 V, 0.014 N m < the static 0.018 N m."""
    c = dt.robot_constants(P)
    x = dt.initial_state(0.0, 0.0, c[dt.GAP])
    for _ in range(50):
        dt.robot_tick(c, x, 0.04, VOC, 1e-3)
    assert x[dt.PSI_M] == 0.0 and x[dt.STUCK] == 1.0
    for _ in range(50):
        dt.robot_tick(c, x, 0.08, VOC, 1e-3)             # 0.6 V: it breaks away
    assert x[dt.PSI_M] > math.radians(0.5)


@pytest.mark.parametrize("duty,omega", [(0.0, 0.0), (0.5, 3.0), (-1.0, 0.0), (1.0, -8.0), (0.2, 10.0)])
def test_the_battery_sags_with_the_load_as_the_iteration_says(duty, omega):
    c = dt.robot_constants(P)
    terminal = dt.battery_terminal_mv(c, VOC, duty, omega)
    volts = duty * (0.001089 * terminal - 0.625)
    assert volts == pytest.approx(battery_volts(duty, P, VOC, omega), rel=1e-9, abs=1e-12)
    assert dt.open_circuit_mv(c, terminal, duty, omega) == pytest.approx(VOC, rel=1e-12)
    idle_only = VOC - 1000 * P.battery_resistance * P.idle_current
    if duty and omega == 0:                              # a stalled motor draws current: the battery sags more
        assert terminal < idle_only - 50
    elif duty == 0:
        assert terminal == pytest.approx(idle_only)


def test_a_weaker_motor_drives_as_a_lower_duty():
    """A strength k (the motors' mean, in the constants) is the duty k d for nominal motors, bit for bit: the
    volts, the battery's sag and every event of the play and friction."""
    weak = table1().with_changes(right_motor_strength=0.9, left_motor_strength=0.96)
    c_weak, c_nominal = dt.robot_constants(weak), dt.robot_constants(P)
    assert c_weak[dt.STRENGTH] == pytest.approx(0.93) and c_nominal[dt.STRENGTH] == 1.0
    a, b = dt.initial_state(0.01, 0.0, c_weak[dt.GAP]), dt.initial_state(0.01, 0.0, c_nominal[dt.GAP])
    for duty in duties(300):
        lower = duty * c_weak[dt.STRENGTH]
        assert dt.robot_tick(c_weak, a, duty, VOC, 1e-3) == dt.robot_tick(c_nominal, b, lower, VOC, 1e-3)
        assert np.array_equal(a, b)
    assert dt.robot_constants(weak.ideal_gearbox())[dt.STRENGTH] == 1.0    # the design model's: equal motors


def _first_event(rhs, y0, span, events):
    """The earliest of the events' first zeros within the span (solve_ivp's own event location on DOP853's
    dense output at rtol 1e-12), inf when none."""
    for e in events:
        e.terminal = True
    sol = solve_ivp(rhs, (0.0, span), y0, events=events, rtol=1e-12, atol=1e-14, method="DOP853")
    found = [t[0] for t in sol.t_events if len(t)]
    return min(found) if found else math.inf


def test_events_are_timed_on_the_step_s_cubic_within_a_microsecond_of_the_exact_event():
    """Each segment locates its event on its RK4 step's dense output (no step per guess). Against the event
    of the same smooth piece found by solve_ivp (the gap's flank, the relative motion stopping, the mesh
    starting to pull), at the robot's 1 ms tick: the promise is 1e-6 s at worst, 1e-8 s for the median
    (measured: flank 6e-11 s median, 1e-8 s worst; stop 1e-9 / 1.5e-7 s; pull 7e-10 / 2.4e-9 s)."""
    p = P.with_changes(battery_resistance=0.0)
    c = dt.robot_constants(p)
    alpha, beta, rotor, gap = c[5], c[6], c[dt.ROTOR], c[dt.GAP]
    v_max = 0.001089 * VOC - 0.625
    errors_s = {"flank": [], "slide": []}
    x = dt.initial_state(0.01, 0.0, gap)
    for duty in duties(4000, seed=2):
        volts, x0 = duty * v_max, x.copy()
        if x0[dt.MODE] == 0 and x0[dt.STUCK] == 0 and x0[dt.OMEGA_M] != 0:
            y = x0.copy()
            used = dt._gap(c, y, volts, 1e-3)
            if y[dt.MODE] != 0 and used < 1e-3:                  # it met a flank inside the tick
                way = math.copysign(1.0, x0[dt.OMEGA_M])

                def gap_rhs(_t, s, v=volts, way=way):
                    body = full_rhs(s[:4], -2 * p.fw * s[3], p)
                    return np.concatenate([body, [s[5], (alpha * v - beta * s[5] - p.coulomb * way) / rotor]])
                flanks = [lambda _t, s, f=f: 0.5 * gap - f * (s[4] - (s[2] - s[0])) for f in (1.0, -1.0)]
                y0 = x0[[dt.PHI, dt.PHI_DOT, dt.THETA, dt.THETA_DOT, dt.PSI_M, dt.OMEGA_M]]
                errors_s["flank"].append(used - _first_event(gap_rhs, y0, 1e-3, flanks))
        elif x0[dt.MODE] != 0 and x0[dt.STUCK] == 0 and x0[dt.THETA_DOT] != x0[dt.PHI_DOT]:
            used = dt._slide(c, x0.copy(), volts, 1e-3)
            if used < 1e-3:                                      # it stopped sliding or left the flank
                friction = p.coulomb * math.copysign(1.0, x0[dt.THETA_DOT] - x0[dt.PHI_DOT])
                veff = volts - friction / alpha

                def pull(_t, s, v=volts, fr=friction, veff=veff, mode=x0[dt.MODE]):
                    rates = nxt_rhs(s, veff, p)
                    return mode * (alpha * v - beta * (s[3] - s[1]) - fr - rotor * (rates[3] - rates[1]))
                events = [lambda _t, s, fr=friction: (s[3] - s[1]) * fr, pull]
                if all(e(0.0, x0[:4]) > 0 for e in events):      # a crossing inside the tick, not at its start
                    errors_s["slide"].append(
                        used - _first_event(lambda _t, s, veff=veff: nxt_rhs(s, veff, p), x0[:4], 1e-3, events))
        dt.robot_tick(c, x, duty, VOC, 1e-3)
    for kind, errs in errors_s.items():
        errs = np.abs(errs)
        assert len(errs) > 20, kind                              # the run holds events of each kind
        assert np.max(errs) < 1e-6 and np.median(errs) < 1e-8, (kind, np.max(errs), np.median(errs))
