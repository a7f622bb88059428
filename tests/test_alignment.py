"""Sensor-to-body alignment, Wahba's problem (projmag.alignment): round trips, bad input."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from projmag import frames, pipeline
from projmag.alignment import (
    AlignmentResult,
    apply_alignment,
    estimate_alignment,
    rotation_angle_deg,
    rotation_part,
)
from projmag.errors import CalibrationError
from projmag.simulate import SimulationConfig, turntable

M_NAV = np.array([-3497.5, 32749.2, -37663.4])  # ENU, nT (IGRF-13 at the paper's site)


def body_vectors(rng, n=200):
    yaw, pitch, roll = rng.uniform(0, 2 * np.pi, n), rng.uniform(-1.2, 1.2, n), \
        rng.uniform(0, 2 * np.pi, n)
    return frames.nav_to_body(M_NAV, yaw, pitch, roll)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_known_rotation_recovered_noise_free(seed):
    rng = np.random.default_rng(seed)
    truth = Rotation.random(random_state=seed).as_matrix()
    m_body = body_vectors(rng)
    res = estimate_alignment(m_body @ truth.T, m_body)
    assert isinstance(res, AlignmentResult)
    assert rotation_angle_deg(truth, res.rotation) < 1e-9
    assert_allclose(res.rotation, truth, atol=1e-12)
    assert res.angle_deg == pytest.approx(np.rad2deg(Rotation.from_matrix(truth).magnitude()))
    assert res.residual_rms_nT < 1e-8
    assert_allclose(apply_alignment(res, m_body @ truth.T), m_body, atol=1e-8)
    assert_allclose(res.apply(m_body @ truth.T), m_body, atol=1e-8)


def test_magnitude_errors_do_not_bias_the_rotation():
    rng = np.random.default_rng(3)
    truth = Rotation.from_rotvec(np.deg2rad([0.5, -2.0, 3.0])).as_matrix()
    m_body = body_vectors(rng)
    scaled = (m_body @ truth.T) * rng.uniform(0.95, 1.05, (len(m_body), 1))
    res = estimate_alignment(scaled, m_body)
    assert rotation_angle_deg(truth, res.rotation) < 1e-9
    assert res.residual_rms_nT > 100.0  # the magnitude error shows in the residual


def test_noise_gives_consistent_covariance():
    rng = np.random.default_rng(4)
    truth = Rotation.from_rotvec(np.deg2rad([1.0, 2.0, -1.0])).as_matrix()
    m_body = body_vectors(rng, 500)
    sigma = 200.0
    errors = []
    for _ in range(200):
        noisy = m_body @ truth.T + rng.normal(0, sigma, m_body.shape)
        res = estimate_alignment(noisy, m_body)
        errors.append(Rotation.from_matrix(res.rotation @ truth.T).as_rotvec())
    spread = np.rad2deg(np.sqrt(np.trace(np.cov(np.array(errors).T))))
    assert res.angle_std_deg == pytest.approx(spread, rel=0.2)
    assert res.residual_rms_nT == pytest.approx(sigma * np.sqrt(3), rel=0.1)


def test_weights_select_samples():
    rng = np.random.default_rng(5)
    good = Rotation.from_rotvec([0.0, 0.0, 0.05]).as_matrix()
    m_body = body_vectors(rng, 100)
    calibrated = m_body @ good.T
    calibrated[:10] = m_body[:10]  # outliers with zero weight
    w = np.ones(100)
    w[:10] = 0.0
    res = estimate_alignment(calibrated, m_body, weights=w)
    assert rotation_angle_deg(good, res.rotation) < 1e-9
    assert res.n_samples == 90


def test_turntable_record_recovers_the_polar_rotation():
    """On a simulated turntable the estimate is the rotation part of W A (truth)."""
    cfg = SimulationConfig(samples_per_revolution=60)
    rec = turntable(cfg, np.random.default_rng(6))
    ref = cfg.reference_field()
    from projmag.ellipsoid import fit_ellipsoid
    from projmag.model import remove_errors

    errs = cfg.errors.sensor_errors(cfg.T0_C)
    # temperature part removed exactly, so only the ellipsoid and the rotation remain
    temp_free = remove_errors(pipeline.readings(rec), rec["temperature_C"].to_numpy(), errs)
    y = temp_free @ errs.A.T + errs.G
    fit = fit_ellipsoid(y, method="li-griffiths", reference_magnitude=ref.total_nT)
    yaw, pitch, roll = pipeline.reference_attitude(rec)
    m_ref = frames.nav_to_body(ref.enu, yaw, pitch, roll)
    res = estimate_alignment(fit.apply(y), m_ref)
    expected = rotation_part(fit.correction @ errs.A)
    assert rotation_angle_deg(expected) > 1.0
    assert rotation_angle_deg(expected, res.rotation) < 0.01
    assert 3 * res.angle_std_deg > rotation_angle_deg(expected, res.rotation)


def test_collinear_and_too_few_raise():
    v = np.tile(M_NAV, (20, 1))
    with pytest.raises(CalibrationError, match="m_body_ref: the reference directions are "
                                               "collinear"):
        estimate_alignment(v, v)
    with pytest.raises(ValueError, match="at least 2"):
        estimate_alignment(v[:1], v[:1])
    # two directions 0.5 deg apart: below the default 1 deg spread, accepted when allowed
    tilt = Rotation.from_rotvec([np.deg2rad(0.5), 0, 0]).apply(M_NAV)
    pair = np.array([M_NAV, tilt])
    with pytest.raises(CalibrationError, match="spread"):
        estimate_alignment(pair, pair)
    res = estimate_alignment(pair, pair, min_spread_deg=0.1)
    assert res.angle_deg < 1e-6


@pytest.mark.parametrize(
    "calibrated, m_ref, weights, match",
    [
        (np.ones((5, 2)), np.ones((5, 2)), None, "calibrated: expected shape"),
        (np.ones((5, 3)), np.ones((4, 3)), None, "same shape"),
        (np.full((5, 3), np.nan), np.ones((5, 3)), None, "calibrated: expected finite"),
        (np.ones((5, 3)), np.zeros((5, 3)), None, "m_body_ref: row 0 is the zero vector"),
        (np.eye(3), np.eye(3), np.ones(2), r"weights: expected shape \(3,\)"),
        (np.eye(3), np.eye(3), -np.ones(3), "weights: expected finite, non-negative"),
    ],
)
def test_bad_input_names_the_argument(calibrated, m_ref, weights, match):
    with pytest.raises(ValueError, match=match):
        estimate_alignment(calibrated, m_ref, weights=weights)


def test_bad_min_spread_and_apply_shape():
    with pytest.raises(ValueError, match="min_spread_deg"):
        estimate_alignment(np.eye(3), np.eye(3), min_spread_deg=-1)
    res = estimate_alignment(np.eye(3), np.eye(3))
    with pytest.raises(ValueError, match="calibrated: expected shape"):
        apply_alignment(res, np.ones(4))
    with pytest.raises(ValueError, match="matrix"):
        rotation_part(np.ones((2, 2)))
    with pytest.raises(ValueError, match="negative determinant"):
        rotation_part(-np.eye(3))


def test_result_is_immutable():
    res = estimate_alignment(np.eye(3), np.eye(3))
    with pytest.raises(ValueError):
        res.rotation[0, 0] = 2.0
