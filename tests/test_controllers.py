import numpy as np
import pytest
import scipy.signal

from sim.control.controllers import DiscretePID
from sim.control.gains import DiscreteGains
from sim.control.laws import continuous_pid
from sim.errors import DesignError
from tests import reference_models

G = DiscreteGains(q0=-486.915, q1=649.912, q2=-178.832, gamma=-0.040042)


@pytest.mark.parametrize("gains", [G, DiscreteGains(-751.8, 1022.7, -287.8, 0.4769)])
def test_difference_equation_equals_transfer_function_impulse_response(gains):
    pid = DiscretePID(gains)
    n = 40
    ours = np.array([pid.step(1.0 if k == 0 else 0.0) for k in range(n)])
    num = [gains.q0, gains.q1, gains.q2]
    den = np.polymul([1, -1], [1, gains.gamma])      # (1 - z^-1)(1 + gamma z^-1)
    _, (ref,) = scipy.signal.dimpulse((num, den, 1.0), n=n)
    np.testing.assert_allclose(ours, ref[:, 0], rtol=1e-12, atol=1e-9)


def test_gain_change_applies_atomically_at_the_next_step():
    pid = DiscretePID(G)
    for e in (0.01, 0.008, 0.005):
        pid.step(e)
    twin = DiscretePID(G)
    twin.state = type(pid.state)(**vars(pid.state))
    new = DiscreteGains(G.q0 * 1.03, G.q1, G.q2, G.gamma)
    pid.set_gains(new)
    assert pid.gains == new
    e = 0.004
    s = pid.state
    expected = (1 - G.gamma) * s.u1 + G.gamma * s.u2 + new.q0 * e + G.q1 * s.e1 + G.q2 * s.e2
    assert pid.step(e) == pytest.approx(expected)
    assert twin.step(e) != pytest.approx(expected)      # the old gains would have given another u


def test_gain_change_at_equilibrium_is_bumpless():
    """With zero error at the switch, the output continues exactly, whatever it had accumulated."""
    pid = DiscretePID(G)
    for e in (0.02, 0.01):
        pid.step(e)
    for _ in range(30):
        pid.step(0.0)          # error gone; u holds a steady value from the integral action
    before = pid.step(0.0)
    pid.set_gains(DiscreteGains(G.q0 * 2, G.q1 * 2, G.q2 * 2, G.gamma))
    after = pid.step(0.0)
    assert before != 0.0
    assert after == pytest.approx(before, rel=1e-6)


def test_output_limit_saturates_and_stores_the_applied_value():
    pid = DiscretePID(G, output_limit=9.0)
    u = pid.step(-1.0)
    assert u == 9.0 and pid.saturated and pid.state.u1 == 9.0


def test_reset_and_invalid_gains():
    pid = DiscretePID(G)
    pid.step(0.1)
    pid.reset()
    assert pid.state.u1 == 0.0 and pid.state.e1 == 0.0
    with pytest.raises(DesignError) as exc:
        pid.set_gains(DiscreteGains(float("nan"), 0, 0, 0))
    assert exc.value.field == "q0"


def test_continuous_pid_law():
    """The compiled law (55)-(56) against the one written apart, and its clamping anti-windup."""
    assert continuous_pid(2.0, 3.0, 0.5, 10.0, 1.0, 2.0, 0.5)[0] == pytest.approx(2 + 0.5 + 1.0)
    assert continuous_pid(2.0, 3.0, 0.5, 10.0, 100.0, 0.0, 0.0) == (10.0, 0.0)     # clamped while saturated
    assert continuous_pid(2.0, 3.0, 0.5, 10.0, 1.0, 0.0, 0.0)[1] == 3.0
    assert continuous_pid(2.0, 3.0, 0.5, -1.0, 100.0, 0.0, 0.0) == (200.0, 300.0)  # limit <= 0: none
    for e, e_dot, xi in ((0.3, -1.0, 0.2), (-7.0, 2.0, 1.0), (6.0, 1.0, -2.0)):
        assert continuous_pid(2.0, 3.0, 0.5, 10.0, e, e_dot, xi) == pytest.approx(
            reference_models.continuous_pid(2.0, 3.0, 0.5, 10.0, e, e_dot, xi))
