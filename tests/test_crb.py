"""Tests of projmag.crb: the Cramér–Rao bound of the sphere model y = F W^-1 u + c + e."""

import numpy as np
import pytest

from projmag import crb
from projmag import montecarlo as mc
from projmag.ellipsoid import fit_ellipsoid
from projmag.errors import CalibrationError

F = 50000.0


@pytest.fixture(scope="module")
def sensor():
    A, c, _ = mc.default_sensor()
    return A, c


def sphere(n, seed):
    return mc.sphere_directions(n, np.random.default_rng([seed, 99]))


def test_symmetric_correction_maps_the_ellipsoid_onto_the_sphere(sensor):
    A, c = sensor
    W = crb.symmetric_correction(A)
    np.testing.assert_allclose(W, W.T, atol=1e-15)
    assert np.linalg.eigvalsh(W)[0] > 0
    ub = sphere(100, 1)
    y = F * ub @ A.T + c
    np.testing.assert_allclose(np.linalg.norm((y - c) @ W.T, axis=1), F, rtol=1e-12)
    u = crb.symmetric_directions(A, ub)
    np.testing.assert_allclose(y - c, F * u @ np.linalg.inv(W).T, atol=1e-8)
    R = W @ A  # a rotation
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_parameter_vector_order():
    W = np.arange(9.0).reshape(3, 3)
    W = W + W.T
    v = crb.parameter_vector([1, 2, 3], W)
    np.testing.assert_array_equal(v, [1, 2, 3, W[0, 0], W[0, 1], W[0, 2], W[1, 1], W[1, 2],
                                      W[2, 2]])
    assert crb.PARAMETERS[3:] == ("W_xx", "W_xy", "W_xz", "W_yy", "W_yz", "W_zz")
    stacked = crb.parameter_vector(np.zeros((4, 3)), np.broadcast_to(W, (4, 3, 3)))
    assert stacked.shape == (4, 9)


@pytest.mark.parametrize("known", [False, True])
def test_bound_is_positive_definite_and_scales_as_sigma_squared(sensor, known):
    A, _ = sensor
    W = crb.symmetric_correction(A)
    u = crb.symmetric_directions(A, mc.protocol_directions())
    C1 = crb.crb(u, W, F, 100.0, known_directions=known)
    C2 = crb.crb(u, W, F, 300.0, known_directions=known)
    np.testing.assert_allclose(C1, C1.T, atol=0)
    assert np.linalg.eigvalsh(C1)[0] > 0
    np.testing.assert_allclose(C2, 9.0 * C1, rtol=1e-10)
    np.testing.assert_allclose(crb.crb_std(u, W, F, 100.0, known), np.sqrt(np.diag(C1)))


def test_known_directions_bound_is_smaller(sensor):
    """Knowing the directions adds information: J_known - J_unknown is positive semidefinite."""
    A, _ = sensor
    W = crb.symmetric_correction(A)
    u = crb.symmetric_directions(A, sphere(500, 2))
    J_u = crb.fisher_information(u, W, F, 50.0)
    J_k = crb.fisher_information(u, W, F, 50.0, known_directions=True)
    scale = np.r_[np.ones(3), np.full(6, 1 / F)]
    diff = (J_k - J_u) * np.outer(scale, scale)
    assert np.linalg.eigvalsh(diff)[0] > -1e-9 * np.abs(diff).max()
    assert np.all(np.diag(crb.crb(u, W, F, 50.0, True)) < np.diag(crb.crb(u, W, F, 50.0)))


def test_known_directions_information_by_finite_differences(sensor):
    """J = sum G^T G / sigma^2 with G the Jacobian of mu = F W^-1 u + c."""
    A, c = sensor
    W = crb.symmetric_correction(A)
    u = crb.symmetric_directions(A, sphere(7, 3))
    theta = crb.parameter_vector(c, W)

    def mean(th):
        Wm = np.zeros((3, 3))
        Wm[np.triu_indices(3)] = th[3:]
        Wm = Wm + np.triu(Wm, 1).T
        return (F * u @ np.linalg.inv(Wm).T + th[:3]).ravel()

    G = np.column_stack([(mean(theta + h * e) - mean(theta - h * e)) / (2 * h)
                         for e, h in zip(np.eye(9), [1.0] * 3 + [1e-7] * 6, strict=True)])
    np.testing.assert_allclose(crb.fisher_information(u, W, F, 2.0, True), G.T @ G / 4.0,
                               rtol=1e-5, atol=1e-9)


def test_nuisance_information_is_the_normal_projection(sensor):
    """Eliminating the directions keeps only the component of G_i along the normal."""
    A, _ = sensor
    W = crb.symmetric_correction(A)
    u = crb.symmetric_directions(A, sphere(5, 4))
    # full information with 2 tangent coordinates per direction, then the Schur complement
    n = len(u)
    Winv = np.linalg.inv(W)
    Jfull = np.zeros((9 + 2 * n, 9 + 2 * n))
    for i in range(n):
        t1 = np.cross(u[i], [0.3, 0.5, 0.8])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(u[i], t1)
        T = F * Winv @ np.column_stack([t1, t2])  # d mu_i / d tangent coords
        Gfull = np.zeros((3, 9 + 2 * n))
        Gfull[:, :9] = _g_matrix(u[i], W, 1e-7)
        Gfull[:, 9 + 2 * i:11 + 2 * i] = T
        Jfull += Gfull.T @ Gfull
    Jtt, Jtu, Juu = Jfull[:9, :9], Jfull[:9, 9:], Jfull[9:, 9:]
    schur = Jtt - Jtu @ np.linalg.solve(Juu, Jtu.T)
    np.testing.assert_allclose(crb.fisher_information(u, W, F, 1.0), schur, rtol=1e-6,
                               atol=1e-6 * np.abs(schur).max())


def _g_matrix(u, W, h):
    """3 x 9 Jacobian of F W^-1 u + c at one direction, by central differences."""
    cols = []
    for k in range(9):
        if k < 3:
            col = np.eye(3)[k]
        else:
            E = np.zeros((3, 3))
            j, m = np.triu_indices(3)[0][k - 3], np.triu_indices(3)[1][k - 3]
            E[j, m] = E[m, j] = 1.0
            col = F * (np.linalg.inv(W + h * E) - np.linalg.inv(W - h * E)) @ u / (2 * h)
        cols.append(col)
    return np.column_stack(cols)


def test_ml_reaches_the_bound_on_the_full_sphere(sensor):
    """Empirical covariance of the ml fit over 300 noise draws vs the bound (N = 240)."""
    A, c = sensor
    W = crb.symmetric_correction(A)
    ub = sphere(240, 5)
    u = crb.symmetric_directions(A, ub)
    sigma = 200.0
    y0 = F * ub @ A.T + c
    rng = np.random.default_rng(6)
    theta = crb.parameter_vector(c, W)
    est = np.array([
        crb.parameter_vector(*(lambda f: (f.center, f.correction))(
            fit_ellipsoid(y0 + sigma * rng.standard_normal(y0.shape), "ml", F)))
        for _ in range(300)
    ])
    err = est - theta
    bound = np.diag(crb.crb(u, W, F, sigma))
    ratio = np.mean(err**2, axis=0) / bound
    # sampling error of a variance from 300 draws ~ 8 % (1 sigma); measured 0.85 .. 1.11
    assert np.all((ratio > 0.7) & (ratio < 1.35)), ratio
    for sl in (crb.CENTER, crb.MATRIX):
        group = np.mean(err[:, sl] ** 2, axis=0).sum() / bound[sl].sum()
        assert group == pytest.approx(1, abs=0.12)
    # an estimator that ignores half the data is clearly above the bound
    half = np.array([
        crb.parameter_vector(*(lambda f: (f.center, f.correction))(
            fit_ellipsoid((y0 + sigma * rng.standard_normal(y0.shape))[::2], "ml", F)))
        for _ in range(60)
    ])
    assert np.mean((half - theta)[:, crb.CENTER] ** 2, axis=0).sum() > 1.4 * bound[crb.CENTER].sum()


def test_coplanar_directions_have_no_bound(sensor):
    A, _ = sensor
    W = crb.symmetric_correction(A)
    u = crb.symmetric_directions(A, mc.planar_directions(tilt_deg=0.0))
    with pytest.raises(CalibrationError, match="singular"):
        crb.crb(u, W, F, 12.0)
    # a few degrees of tilt make it finite but large
    u5 = crb.symmetric_directions(A, mc.planar_directions(tilt_deg=5.0))
    up = crb.symmetric_directions(A, mc.protocol_directions())
    assert crb.crb_std(u5, W, F, 12.0)[:3].max() > 20 * crb.crb_std(up, W, F, 12.0)[:3].max()


@pytest.mark.parametrize("bad", [
    dict(directions=np.ones((5, 2))),
    dict(directions=np.full((5, 3), 2.0)),
    dict(W=np.eye(2)),
    dict(W=np.array([[1.0, 0.1, 0], [0, 1, 0], [0, 0, 1]])),
    dict(field_magnitude=-1.0),
    dict(sigma_nT=0.0),
])
def test_bad_input_raises(bad):
    args = dict(directions=sphere(20, 7), W=np.eye(3), field_magnitude=F, sigma_nT=10.0)
    args.update(bad)
    with pytest.raises(ValueError):
        crb.fisher_information(**args)
