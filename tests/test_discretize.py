import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from sim.errors import ParameterError
from sim.models.discretize import discretize, paper_gamma, zoh_closed_form, zoh_scipy
from sim.physics.params import LinearReducedModel, model_preset


@pytest.mark.parametrize("T", [0.001, 0.01, 0.1, 0.5, 1.0])
@pytest.mark.parametrize("preset", ["table1", "published"])
def test_closed_form_zoh_equals_scipy(preset, T):
    m = model_preset(preset)
    a, b = zoh_closed_form(m, T), zoh_scipy(m, T)
    np.testing.assert_allclose(a.Phi, b.Phi, rtol=1e-10)
    np.testing.assert_allclose(a.Gamma, b.Gamma, rtol=1e-9)


@given(a21=st.floats(-200, 200).filter(lambda x: abs(x) > 1e-3), b2=st.floats(-5, 5).filter(lambda x: abs(x) > 1e-3),
       T=st.floats(0.001, 1.0))
def test_closed_form_zoh_equals_scipy_any_model(a21, b2, T):
    m = LinearReducedModel(a21, b2)
    a, b = zoh_closed_form(m, T), zoh_scipy(m, T)
    np.testing.assert_allclose(a.Phi, b.Phi, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(a.Gamma, b.Gamma, rtol=1e-7, atol=1e-12)


def test_python_control_agrees():
    import control
    m = model_preset("published")
    sysd = control.c2d(control.tf([m.b2], [1, 0, -m.a21]), 0.1, "zoh")
    num, den = zoh_closed_form(m, 0.1).transfer_function()
    np.testing.assert_allclose(np.ravel(sysd.num[0][0]), num, rtol=1e-8)
    np.testing.assert_allclose(np.ravel(sysd.den[0][0]), den, rtol=1e-8)


def test_paper_printed_matrices():
    """(37): Phi agrees with exact ZOH; the printed Gamma is Phi B T0, not ZOH."""
    m = model_preset("published")
    z, p = discretize(m, 0.1, "zoh"), paper_gamma(m, 0.1)
    np.testing.assert_allclose(z.Phi, [[1.440, 0.114], [9.395, 1.440]], atol=5e-4)
    np.testing.assert_allclose(p.Gamma[:, 0], [-0.0038, -0.0483], atol=5e-5)
    assert abs(z.Gamma[0, 0] - (-0.0038)) > 1e-3
    num, _ = p.transfer_function()
    assert abs(num[1]) < 1e-15          # the printed 8.674e-19


@pytest.mark.parametrize("T", [0.0, 0.0009, 1.01, float("nan"), -0.1, "0.1", True])
def test_sample_time_limits(T):
    with pytest.raises(ParameterError) as exc:
        zoh_closed_form(model_preset("table1"), T)
    assert exc.value.field == "sample_time"
