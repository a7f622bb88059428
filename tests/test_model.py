"""Tests of the forward error model, Eq. (1)-(3) (projmag.model)."""

import numpy as np
import pytest
from numpy.polynomial import polynomial as P

from projmag.model import REFERENCE_TEMPERATURE_C, SensorErrors, apply_errors, remove_errors


def random_errors(rng, n_scale=2, n_bias=3, T0=REFERENCE_TEMPERATURE_C):
    A = np.diag(rng.uniform(0.8, 1.2, 3)) + rng.uniform(-0.05, 0.05, (3, 3)) * (1 - np.eye(3))
    scale_size = np.array([2.7e-3, 1e-6, 1e-8, 1e-10])[:n_scale]
    bias_size = np.array([300, 30, 0.1, 1e-3, 1e-5])[:n_bias]
    return SensorErrors(
        A=A,
        G=rng.uniform(-3000, 3000, 3),
        scale_coeffs=rng.normal(0, 1, (3, n_scale)) * scale_size,
        bias_coeffs=rng.normal(0, 1, (3, n_bias)) * bias_size,
        T0=T0,
    )


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("shape", [(3,), (7, 3), (4, 5, 3)])
def test_remove_errors_inverts_apply_errors(seed, shape):
    rng = np.random.default_rng(seed)
    errors = random_errors(rng)
    m = rng.normal(0, 30000, shape)
    t = rng.uniform(-40, 60, shape[:-1])
    raw = apply_errors(m, t, errors)
    assert raw.shape == shape
    np.testing.assert_allclose(remove_errors(raw, t, errors), m, rtol=0, atol=1e-8)
    # and the other way round
    np.testing.assert_allclose(apply_errors(remove_errors(m, t, errors), t, errors), m, atol=1e-8)


def test_temperature_broadcasts_against_leading_axes():
    rng = np.random.default_rng(1)
    errors = random_errors(rng)
    m = rng.normal(0, 30000, (4, 5, 3))
    t_row = np.linspace(-40, 60, 5)  # broadcasts over the first axis
    raw = apply_errors(m, t_row, errors)
    for i in range(4):
        for j in range(5):
            np.testing.assert_allclose(
                raw[i, j], apply_errors(m[i, j], t_row[j], errors), rtol=1e-14
            )
    raw_scalar = apply_errors(m, 35.0, errors)
    np.testing.assert_allclose(
        raw_scalar, apply_errors(m, np.full((4, 5), 35.0), errors), rtol=1e-14
    )
    np.testing.assert_allclose(remove_errors(raw, t_row, errors), m, atol=1e-8)
    # one field, many temperatures
    one = apply_errors(m[0, 0], t_row, errors)
    assert one.shape == (5, 3)


def test_forward_model_is_eq1_eq2():
    rng = np.random.default_rng(2)
    e = random_errors(rng)
    m = rng.normal(0, 30000, 3)
    t = 47.0
    expected = np.diag(e.scale(t)) @ (e.A @ m + e.G) + e.bias(t)
    np.testing.assert_allclose(apply_errors(m, t, e), expected, rtol=1e-14)


def test_scale_is_one_at_reference_temperature():
    rng = np.random.default_rng(3)
    for T0 in (20.0, -5.0):
        e = random_errors(rng, T0=T0)
        np.testing.assert_array_equal(e.scale(T0), np.ones(3))
        np.testing.assert_array_equal(e.scale(np.full(4, T0)), np.ones((4, 3)))
    # at T0 the raw reading is A m + G + H(T0)
    m = rng.normal(0, 30000, 3)
    np.testing.assert_allclose(apply_errors(m, e.T0, e), e.A @ m + e.G + e.bias(e.T0))


@pytest.mark.parametrize("n", [1, 2, 4])
def test_scale_and_bias_evaluate_the_polynomials(n):
    rng = np.random.default_rng(4)
    e = random_errors(rng, n_scale=n, n_bias=n + 1)
    t = np.linspace(-40, 60, 11)
    dt = t - e.T0
    for k in range(3):
        np.testing.assert_allclose(e.bias(t)[:, k], P.polyval(dt, e.bias_coeffs[k]), rtol=1e-13)
        scale_poly = np.concatenate([[1.0], e.scale_coeffs[k]])
        np.testing.assert_allclose(e.scale(t)[:, k], P.polyval(dt, scale_poly), rtol=1e-13)
    assert e.scale(t).shape == (11, 3)
    assert e.bias(5.0).shape == (3,)


def test_defaults_are_temperature_independent():
    e = SensorErrors(A=np.eye(3), G=np.zeros(3))
    np.testing.assert_array_equal(e.scale([-40.0, 60.0]), np.ones((2, 3)))
    np.testing.assert_array_equal(e.bias([-40.0, 60.0]), np.zeros((2, 3)))
    m = np.array([1.0, -2.0, 3.0])
    np.testing.assert_array_equal(apply_errors(m, 55.0, e), m)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"A": np.ones((3, 3))}, "invertible"),
        ({"A": np.diag([1.0, 1.0, 0.0])}, "invertible"),
        ({"A": np.eye(2)}, "A"),
        ({"A": np.eye(3) * np.nan}, "A"),
        ({"G": np.zeros(2)}, "G"),
        ({"G": [0.0, np.inf, 0.0]}, "G"),
        ({"scale_coeffs": np.zeros((2, 2))}, "scale_coeffs"),
        ({"scale_coeffs": [[np.nan, 0], [0, 0], [0, 0]]}, "scale_coeffs"),
        ({"bias_coeffs": np.zeros((4, 3))}, "bias_coeffs"),
        ({"bias_coeffs": np.zeros((3, 2, 2))}, "bias_coeffs"),
    ],
)
def test_bad_parameters_raise(kwargs, match):
    params = {"A": np.eye(3), "G": np.zeros(3)} | kwargs
    with pytest.raises(ValueError, match=match):
        SensorErrors(**params)


@pytest.mark.parametrize("bad", [np.zeros(2), np.zeros((4, 2)), np.zeros((3, 4))])
def test_wrong_field_shapes_raise(bad):
    e = SensorErrors(A=np.eye(3), G=np.zeros(3))
    with pytest.raises(ValueError, match="m_body"):
        apply_errors(bad, 20.0, e)
    with pytest.raises(ValueError, match="raw"):
        remove_errors(bad, 20.0, e)


@pytest.mark.parametrize(
    "field, temperature",
    [([np.nan, 0.0, 0.0], 20.0), ([1.0, 0.0, 0.0], np.nan), ([np.inf, 0.0, 0.0], 20.0)],
)
def test_non_finite_inputs_raise(field, temperature):
    e = SensorErrors(A=np.eye(3), G=np.zeros(3))
    with pytest.raises(ValueError):
        apply_errors(field, temperature, e)
