import cmath
import math

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from sim.control.design import PoleSpec, closed_loop_poles_discrete, design_continuous, design_discrete
from sim.control.gains import DiscreteGains
from sim.control.poles import match_poles
from sim.errors import SimError
from sim.physics.params import LinearReducedModel, model_preset


def assert_poles_equal(achieved, desired, rel=1e-6):
    ordered = match_poles(achieved, desired)
    for a, d in zip(ordered, desired, strict=True):
        assert abs(a - d) <= rel * abs(d), (achieved, desired)


def test_paper_continuous_design():
    r = design_continuous(model_preset("published"), PoleSpec(zeta=0.707, wn=5.0, extra=(-20,)))
    assert r.gains.kp == pytest.approx(-740.884, rel=1e-5)
    # the paper prints ki and kd exchanged: ki = -1490.04, kd = -80.67 follow from (50)-(51)
    assert r.gains.ki == pytest.approx(-1490.04, rel=1e-5)
    assert r.gains.kd == pytest.approx(-80.6705, rel=1e-5)
    assert_poles_equal(r.closed_loop_poles, r.desired_poles)
    assert r.stable


def test_paper_discrete_design_on_the_paper_discretization():
    r = design_discrete(model_preset("published"), PoleSpec(poles=(0.6588 + 0.2432j, 0.6588 - 0.2432j, 0.13534, 0.6)),
                        0.1, "paper")
    assert (r.gains.q0, r.gains.q1, r.gains.q2, r.gains.gamma) == pytest.approx(
        (-486.915, 649.912, -178.832, -0.040042), rel=1e-3)


def test_published_discrete_gains_are_unstable_on_exact_zoh():
    g = DiscreteGains(-486.915, 649.912, -178.832, -0.040042)
    assert max(abs(p) for p in closed_loop_poles_discrete(model_preset("published"), g, 0.1, "paper")) < 1
    assert max(abs(p) for p in closed_loop_poles_discrete(model_preset("published"), g, 0.1, "zoh")) > 1


def test_zeta_wn_spec_maps_to_z_with_exp():
    r = design_discrete(model_preset("table1"), PoleSpec(zeta=0.707, wn=5.0), 0.1)
    s = -0.707 * 5 + 5j * math.sqrt(1 - 0.707**2)
    assert min(abs(p - cmath.exp(s * 0.1)) for p in r.closed_loop_poles) < 1e-8
    assert min(abs(p - math.exp(-2.0)) for p in r.closed_loop_poles) < 1e-8


def test_closed_loop_poles_are_recomputed_not_echoed():
    """A design on one model, checked on another, gives other poles: the field is computed."""
    r = design_discrete(model_preset("table1"), PoleSpec(zeta=0.707, wn=5.0), 0.1)
    other = closed_loop_poles_discrete(model_preset("published"), r.gains, 0.1)
    pairs = zip(sorted(other, key=abs), sorted(r.closed_loop_poles, key=abs), strict=True)
    assert max(abs(a - b) for a, b in pairs) > 1e-3


# ----------------------------------------------------------------------------- properties
models = st.sampled_from(["table1", "published"]).map(model_preset) | st.builds(
    LinearReducedModel, a21=st.floats(5, 400), b2=st.floats(-3, -0.05))


def _separated(poles, sep):
    return all(abs(a - b) >= sep for i, a in enumerate(poles) for b in poles[i + 1:])


@settings(max_examples=150, deadline=None)
@given(model=models, re=st.floats(-30, -0.5), im=st.floats(0.2, 20), real=st.floats(-60, -0.5))
def test_continuous_random_valid_poles_are_achieved(model, re, im, real):
    poles = [complex(re, im), complex(re, -im), complex(real)]
    assume(_separated(poles, 0.2))
    r = design_continuous(model, PoleSpec(poles=tuple(poles)))
    assert_poles_equal(r.closed_loop_poles, poles)
    assert r.stable


@settings(max_examples=150, deadline=None)
@given(model=models, radius=st.floats(0.1, 0.95), angle=st.floats(0.05, 3.0),
       r1=st.floats(-0.9, 0.95), r2=st.floats(-0.9, 0.95), T=st.sampled_from([0.005, 0.01, 0.05, 0.1, 0.2]))
def test_discrete_random_valid_poles_are_achieved(model, radius, angle, r1, r2, T):
    pair = cmath.rect(radius, angle)
    poles = [pair, pair.conjugate(), complex(r1), complex(r2)]
    assume(_separated(poles, 0.05) and abs(r1) > 0.05 and abs(r2) > 0.05)
    r = design_discrete(model, PoleSpec(poles=tuple(poles)), T)
    assert_poles_equal(r.closed_loop_poles, poles)


bad_number = st.sampled_from([float("nan"), float("inf"), -float("inf")])


@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_random_invalid_requests_raise_clear_errors(data):
    kind = data.draw(st.sampled_from(["count", "conjugate", "nonfinite", "unstable", "sample_time", "zeta", "wn"]))
    domain = data.draw(st.sampled_from(["continuous", "discrete"]))
    m = model_preset("table1")
    need = 3 if domain == "continuous" else 4
    stable_real = st.floats(-20, -0.1) if domain == "continuous" else st.floats(-0.9, 0.9)
    T = 0.1
    spec = None
    if kind == "count":
        n = data.draw(st.integers(0, 8).filter(lambda k: k != need))
        spec = PoleSpec(poles=tuple(data.draw(st.lists(stable_real, min_size=n, max_size=n))))
    elif kind == "conjugate":
        re = data.draw(stable_real)
        im = data.draw(st.floats(0.01, 0.3))
        other = data.draw(st.floats(0.4, 0.8))
        rest = data.draw(st.lists(stable_real, min_size=need - 2, max_size=need - 2))
        spec = PoleSpec(poles=(complex(re, im), complex(re, -other), *rest))
    elif kind == "nonfinite":
        poles = data.draw(st.lists(stable_real, min_size=need, max_size=need))
        poles[data.draw(st.integers(0, need - 1))] = data.draw(bad_number)
        spec = PoleSpec(poles=tuple(poles))
    elif kind == "unstable":
        poles = data.draw(st.lists(stable_real, min_size=need, max_size=need))
        poles[0] = data.draw(st.floats(0.0, 50) if domain == "continuous" else st.floats(1.0, 50))
        spec = PoleSpec(poles=tuple(poles))
    elif kind == "sample_time":
        T = data.draw(st.floats(1.0001, 1e6) | st.floats(-1e6, 0.000999) | bad_number)
        spec = PoleSpec(zeta=0.7, wn=5.0)
        if domain == "continuous":
            domain = "discrete"
    elif kind == "zeta":
        spec = PoleSpec(zeta=data.draw(st.floats(-10, 0) | bad_number | st.floats(10.01, 1e9)), wn=5.0)
    else:
        spec = PoleSpec(zeta=0.7, wn=data.draw(st.floats(-10, 0) | bad_number | st.floats(1e4 + 1, 1e9)))
    with pytest.raises(SimError) as exc:
        if domain == "continuous":
            design_continuous(m, spec)
        else:
            design_discrete(m, spec, T)
    assert exc.value.field in {"poles", "extra", "sample_time", "zeta", "wn"}
    assert str(exc.value).startswith(exc.value.field + ":")


def test_allow_unstable_places_poles_anyway():
    r = design_continuous(model_preset("table1"), PoleSpec(poles=(1.0, -2.0, -3.0), allow_unstable=True))
    assert not r.stable
    assert_poles_equal(r.closed_loop_poles, [1.0, -2.0, -3.0])


def test_singular_discrete_system_is_refused():
    # b2 so small that the input has practically no effect on the discrete model
    with pytest.raises(SimError) as exc:
        design_discrete(LinearReducedModel(a21=100.0, b2=-1e-300), PoleSpec(zeta=0.7, wn=5.0), 0.1)
    assert exc.value.field in {"model", "q0", "q1", "q2", "gamma"}


def test_poles_and_zeta_together_are_refused():
    with pytest.raises(SimError, match="either"):
        design_continuous(model_preset("table1"), PoleSpec(poles=(-1, -2, -3), zeta=0.7, wn=5))


def test_predicted_metrics_of_a_design():
    from sim.studies.linear import predicted_metrics
    m = model_preset("table1")
    r = design_discrete(m, PoleSpec(zeta=0.707, wn=5.0), 0.1)
    predicted = predicted_metrics(r, m)
    assert predicted["diverges"] is False and 0 < predicted["settling_time"] < 3
    assert predicted["peak_abs_u"] == pytest.approx(abs(r.gains.q0) * 0.01, rel=1e-9)   # u(0) = q0 e(0)
    unstable = design_discrete(m, PoleSpec(poles=(1.2, 0.5, 0.3, 0.1), allow_unstable=True), 0.1)
    assert predicted_metrics(unstable, m)["diverges"] is True and not unstable.stable
