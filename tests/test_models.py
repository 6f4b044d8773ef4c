import math

import numpy as np
import pytest

from sim.errors import ParameterError
from sim.models.chain import (
    controllability_determinant,
    controllability_determinant_no_jphi,
    decoupling_input,
    full_dynamics,
    linearize,
    open_loop_divergence_rate,
    reduced_dynamics,
    transfer_function,
)
from sim.physics.params import PhysicalParams, linear_model_from_params, model_preset, table1


def numerical_jacobian(f, x0, eps=1e-6):
    cols = []
    for i in range(len(x0)):
        d = np.zeros(len(x0))
        d[i] = eps
        cols.append((f(x0 + d) - f(x0 - d)) / (2 * eps))
    return np.column_stack(cols)


@pytest.mark.parametrize("preset", ["table1", "published"])
def test_linearization_matches_numerical_jacobian(preset):
    m = model_preset(preset)
    A, B, _ = linearize(m)
    J_x = numerical_jacobian(lambda x: reduced_dynamics(x, 0.0, m), np.zeros(2))
    J_v = (reduced_dynamics(np.zeros(2), 1e-6, m) - reduced_dynamics(np.zeros(2), -1e-6, m)) / 2e-6
    np.testing.assert_allclose(J_x, A, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(J_v, B[:, 0], rtol=1e-7)


def test_table1_derived_values():
    p = table1()
    assert p.L == pytest.approx(0.072)
    assert p.Jphi == pytest.approx(0.6 * 0.072**2 / 3)
    assert p.Jw == pytest.approx(0.03 * 0.04**2 / 2)
    m = linear_model_from_params(p)
    assert m.a21 == pytest.approx(0.6 * 9.81 * 0.072 / (0.6 * 0.072**2 + p.Jphi))
    assert m.b2 == pytest.approx(-0.6 * 0.072 * 0.04 / (0.6 * 0.072**2 + p.Jphi))


def test_transfer_function_is_c_inverse_b():
    m = model_preset("published")
    A, B, C = linearize(m)
    num, den = transfer_function(m)
    for s in (0.3 + 2j, 5.0, -1 + 0.5j):
        direct = (C @ np.linalg.solve(s * np.eye(2) - A, B))[0, 0]
        assert direct == pytest.approx(np.polyval(num, s) / np.polyval(den, s))


def test_decoupled_full_model_phi_equals_reduced_model_phi():
    """(24) substituted into (17) gives (27): phi_ddot agrees at arbitrary states."""
    p = table1()
    m = linear_model_from_params(p)
    rng = np.random.default_rng(1)
    for _ in range(50):
        x = np.array([rng.uniform(-1, 1), rng.uniform(-3, 3), rng.uniform(-5, 5), rng.uniform(-5, 5)])
        v = rng.uniform(-50, 50)
        u = decoupling_input(x, v, p)
        full = full_dynamics(x, u, p)
        assert full[3] == pytest.approx(v, rel=1e-10, abs=1e-9)            # wheel acceleration is v
        assert full[1] == pytest.approx(reduced_dynamics(x[:2], v, m)[1], rel=1e-10, abs=1e-9)


def test_open_loop_divergence_rate_is_sqrt_a21():
    from sim.physics.plants import make_plant
    m = model_preset("table1")
    rate = open_loop_divergence_rate(m)
    assert rate == pytest.approx(max(np.linalg.eigvals(linearize(m)[0]).real), rel=1e-12)   # the unstable pole
    plant = make_plant("reduced", model=m)
    plant.reset(1e-9)
    plant.advance(0.5)
    # phi(t) = phi0 cosh(sqrt(a21) t) for the linearized model; small phi keeps it linear
    assert plant.x[0] == pytest.approx(1e-9 * math.cosh(rate * 0.5), rel=1e-6)
    # once the decaying mode is gone, the lean grows by e every 1/rate seconds
    before = plant.x[0]
    plant.advance(1.0 / rate)
    assert plant.x[0] / before == pytest.approx(math.e, rel=1e-3)
    assert plant.x[1] / plant.x[0] == pytest.approx(rate, rel=1e-3)


def test_controllability_determinant_and_trends():
    p = table1()
    m = linear_model_from_params(p)
    assert controllability_determinant(m) == pytest.approx(-m.b2**2)
    assert controllability_determinant_no_jphi(p) == pytest.approx(-(0.04 / 0.072) ** 2)
    smaller_wheels = abs(controllability_determinant(linear_model_from_params(p.with_changes(R=0.02))))
    longer_body = abs(controllability_determinant(linear_model_from_params(p.with_changes(H=3 * p.H))))
    assert smaller_wheels < abs(controllability_determinant(m))
    assert longer_body < abs(controllability_determinant(m))


@pytest.mark.parametrize("field,value", [("R", 0.0), ("M", -1.0), ("g", float("nan")), ("H", float("inf")),
                                         ("fm", -0.1)])
def test_parameter_validation_names_the_field(field, value):
    with pytest.raises(ParameterError) as exc:
        PhysicalParams(**{field: value})
    assert exc.value.field == field


def test_unknown_parameter_change_is_refused():
    with pytest.raises(ParameterError, match="radius"):
        table1().with_changes(radius=1.0)
