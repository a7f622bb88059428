"""Sensor-to-body alignment, Wahba's problem (projmag.alignment): round trips, bad input."""

from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from projmag import frames, pipeline
from projmag.alignment import (
    AlignmentResult,
    apply_alignment,
    estimate_alignment,
    estimate_spin_alignment,
    estimate_spin_axis,
    rotation_angle_deg,
    rotation_part,
    spin_axis_crb,
)
from projmag.errors import CalibrationError
from projmag.simulate import IMPERFECTIONS, SimulationConfig, ideal, turntable
from projmag.simulate import experiment as simulate_experiment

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


# --- self-alignment from spin ----------------------------------------------------------------


def roll_circles(rng, normal, n_per=120, radii=(3e4, 1.5e4, 4e4), heights=(2e4, -1e4, 3e3)):
    """Full roll circles about the unit ``normal``, one segment per radius, noise-free."""
    basis = np.linalg.svd(normal[None, :])[2][1:]  # two unit vectors normal to ``normal``
    pts, seg = [], []
    for k, (r, h) in enumerate(zip(radii, heights, strict=True)):
        phi = rng.uniform(0, 2 * np.pi) + np.arange(n_per) * 2 * np.pi / n_per
        pts.append(h * normal + r * (np.cos(phi)[:, None] * basis[0]
                                     + np.sin(phi)[:, None] * basis[1]))
        seg.append(np.full(n_per, k))
    return np.concatenate(pts), np.concatenate(seg)


def test_spin_axis_crb_matches_monte_carlo_and_the_closed_form():
    rng = np.random.default_rng(11)
    normal = Rotation.from_rotvec(np.deg2rad([1.5, 0.0, -2.0])).apply([0.0, 1.0, 0.0])
    clean, seg = roll_circles(rng, normal)
    sigma = 300.0
    crb = spin_axis_crb(clean, seg, sigma)
    # closed form for full circles: each tilt component sigma / sqrt(sum N r^2 / 2)
    per_component = sigma / np.sqrt(sum(120 * r**2 / 2 for r in (3e4, 1.5e4, 4e4)))
    assert np.trace(crb) == pytest.approx(2 * per_component**2, rel=1e-3)
    assert abs(normal @ crb @ normal) < 1e-6 * np.trace(crb)
    errors = []
    for _ in range(400):
        est = estimate_spin_axis(clean + rng.normal(0, sigma, clean.shape), seg)
        errors.append(est.axis - normal)
    mc = np.cov(np.array(errors).T)
    assert np.trace(mc) == pytest.approx(np.trace(crb), rel=0.15)
    assert est.noise_rms_nT == pytest.approx(sigma, rel=0.1)
    assert np.trace(est.covariance) == pytest.approx(np.trace(crb), rel=0.2)


def test_spin_axis_sign_and_tilt():
    rng = np.random.default_rng(12)
    normal = Rotation.from_rotvec(np.deg2rad([0.0, 0.0, 3.0])).apply([0.0, 1.0, 0.0])
    clean, seg = roll_circles(rng, normal)
    est = estimate_spin_axis(clean, seg)
    assert_allclose(est.axis, normal, atol=1e-12)
    assert est.tilt_deg == pytest.approx(3.0, abs=1e-9)
    assert (est.n_samples, est.n_segments) == (360, 3)


def test_spin_alignment_without_reference_states_the_roll_offset_unobservable():
    rng = np.random.default_rng(13)
    truth = Rotation.from_rotvec(np.deg2rad([1.0, 4.0, -2.0])).as_matrix()
    m_body = roll_circles(rng, np.array([0.0, 1.0, 0.0]))[0]
    seg = roll_circles(rng, np.array([0.0, 1.0, 0.0]))[1]
    res = estimate_spin_alignment(m_body @ truth.T, seg)
    assert res.method == "spin" and not res.roll_offset_observable
    assert np.isnan(res.roll_offset_deg) and np.isnan(res.covariance[1, 1])
    # the tilt is right: the spin axis maps back onto body y ...
    assert_allclose(res.rotation @ [0.0, 1.0, 0.0], truth @ [0.0, 1.0, 0.0], atol=1e-12)
    # ... and what is left is a rotation about y alone (the unobservable roll offset)
    left = Rotation.from_matrix(res.rotation.T @ truth).as_rotvec()
    assert abs(left[0]) < 1e-12 and abs(left[2]) < 1e-12
    assert abs(np.rad2deg(left[1])) > 1.0
    # with the reference body field the roll offset is found and the rotation is whole
    with_ref = estimate_spin_alignment(m_body @ truth.T, seg, m_body)
    assert with_ref.roll_offset_observable
    assert with_ref.roll_offset_deg == pytest.approx(np.rad2deg(left[1]), abs=1e-9)
    assert rotation_angle_deg(truth, with_ref.rotation) < 1e-9


def test_spin_alignment_survives_the_calibration_file_json():
    import json

    rng = np.random.default_rng(14)
    pts, seg = roll_circles(rng, np.array([0.0, 1.0, 0.0]))
    res = estimate_spin_alignment(pts + rng.normal(0, 10, pts.shape), seg)
    text = json.dumps(res.to_dict(), allow_nan=False)
    back = AlignmentResult.from_dict(json.loads(text))
    assert back.method == "spin" and np.isnan(back.roll_offset_deg)
    assert_allclose(back.rotation, res.rotation, rtol=0, atol=0)
    old = {k: v for k, v in estimate_alignment(pts, pts).to_dict().items()
           if k not in ("method", "roll_offset_observable", "roll_offset_deg")}
    assert AlignmentResult.from_dict(old).method == "procrustes"  # a version-2 file


def test_spin_alignment_bad_input():
    pts, seg = roll_circles(np.random.default_rng(15), np.array([0.0, 1.0, 0.0]))
    with pytest.raises(ValueError, match=r"segments: expected one label per sample"):
        estimate_spin_axis(pts, seg[:-1])
    with pytest.raises(ValueError, match="segment 9 has 2 samples"):
        estimate_spin_axis(np.vstack([pts, pts[:2]]), np.concatenate([seg, [9, 9]]))
    with pytest.raises(CalibrationError, match="do not trace roll circles"):
        estimate_spin_axis(np.random.default_rng(0).normal(0, 1e4, (100, 3)), np.zeros(100))
    with pytest.raises(ValueError, match="noise_rms_nT"):
        spin_axis_crb(pts, seg, -1.0)
    with pytest.raises(ValueError, match="m_body_ref"):
        estimate_spin_alignment(pts, seg, pts[:10])


def test_spin_alignment_within_three_crb_with_imperfect_references():
    """Issue 11 (3), done when: with turntable heading and levelling errors in the reference
    angles, the tilt from spin (no reference used) is within 3x its noise limit. Errors that
    stay constant over a whole revolution average out of Procrustes too (their rotation axis
    turns with roll), so it is no worse here; it needs the angles, spin does not.

    The sensor's own imperfections are off here: the noise limit is a statement about noise.
    With the default 10 s thermal lag the tilt error is about 0.006 deg instead (15x the
    limit, still far below the attitude errors of chapter 09's budget)."""
    default = SimulationConfig()
    reference_errors = [f for name in ("turntable heading", "turntable levelling",
                                       "reference field") for f in IMPERFECTIONS[name]]
    cfg = replace(ideal(), **{f: getattr(default, f) for f in reference_errors})
    data = simulate_experiment(cfg, seed=7)
    rec = data["turntable"].copy()
    rng = np.random.default_rng(8)
    # what the record *claims*: north 0.5 deg off, each heading +-0.1 deg, levelling 0.2 deg
    rec["yaw_deg"] += 0.5 + rng.normal(0, 0.1, 8)[rec["heading"]]
    rec["pitch_deg"] += rng.normal(0, 0.2, 8)[rec["heading"]]
    ref = cfg.reference_field()
    spin = pipeline.calibrate(data["thermal_chamber"], rec, ref, align="spin")
    procrustes = pipeline.calibrate(data["thermal_chamber"], rec, ref, align="procrustes")
    errs = cfg.errors.sensor_errors(cfg.T0_C)
    W = spin.ellipsoid.correction
    truth = rotation_part(W @ errs.A)
    axis_true = truth @ [0.0, 1.0, 0.0]
    # independent noise limit: raw white noise + quantisation, mapped by W onto the normal
    # (the temperature compensation's gain of up to ~6 % is left out: a stricter limit)
    sigma_raw = np.hypot(cfg.errors.noise_rms_nT, cfg.errors.quantisation_nT / np.sqrt(12))
    comp = spin.temperature.compensate(pipeline.readings(rec), rec["temperature_C"].to_numpy())
    calibrated = spin.ellipsoid.apply(comp)
    sigma = sigma_raw * np.linalg.norm(W.T @ axis_true)
    limit = np.rad2deg(np.sqrt(np.trace(spin_axis_crb(calibrated, rec["heading"], sigma))))
    no_ref = estimate_spin_alignment(calibrated, rec["heading"].to_numpy())

    def axis_error_deg(rotation):
        return np.rad2deg(np.arccos(np.clip(rotation[:, 1] @ axis_true, -1, 1)))

    assert rotation_angle_deg(truth) > 1.0
    assert 0 < limit < 0.01
    assert axis_error_deg(spin.alignment.rotation) < 3 * limit
    assert axis_error_deg(no_ref.rotation) < 3 * limit
    assert axis_error_deg(procrustes.alignment.rotation) < 3 * limit
    assert spin.alignment.roll_offset_observable and not no_ref.roll_offset_observable
    assert no_ref.angle_std_deg == pytest.approx(limit, rel=0.25)


def test_spin_alignment_is_stored_in_the_calibration_file(tmp_path):
    from dataclasses import replace

    from projmag import calibration_file, experiment

    exp = experiment.load()
    cal = pipeline.calibrate_experiment(exp, align="spin")
    assert cal.alignment.method == "spin"
    pts = np.asarray(cal.alignment.rotation)
    unobservable = replace(cal, alignment=estimate_spin_alignment(
        *roll_circles(np.random.default_rng(16), pts[:, 1])))
    for c in (cal, unobservable):
        calibration_file.write(tmp_path / "cal.json", c, exp)
        back, _ = calibration_file.read(tmp_path / "cal.json")
        assert back.alignment.method == "spin"
        assert_allclose(back.alignment.rotation, c.alignment.rotation, rtol=0, atol=0)
        assert back.alignment.roll_offset_observable == c.alignment.roll_offset_observable


def test_wahba_solution_and_sensitivity_are_scipys():
    """Our Kabsch solution from the accumulated B is the one of Rotation.align_vectors, with
    its sensitivity matrix, so the chunked sums changed nothing but round-off."""
    from scipy.spatial.transform import Rotation

    from projmag import alignment

    rng = np.random.default_rng(7)
    v = rng.normal(size=(500, 3)) * 4e4
    true = Rotation.from_rotvec([0.02, -0.01, 0.03])
    u = true.apply(v) + rng.normal(size=v.shape) * 50.0
    w = rng.uniform(0.5, 2.0, size=500)
    w[:20] = 0.0
    ours = alignment.estimate_alignment(u, v, weights=w)
    unit = lambda a: a / np.linalg.norm(a, axis=1)[:, None]  # noqa: E731
    rot, _, sens = Rotation.align_vectors(unit(u)[20:], unit(v)[20:], weights=w[20:],
                                          return_sensitivity=True)
    np.testing.assert_allclose(ours.rotation, rot.as_matrix(), atol=1e-14)
    np.testing.assert_allclose(ours.sensitivity, sens, rtol=1e-10)
    assert ours.n_samples == 480
