"""Sensor-to-body alignment from reference attitudes: Wahba's problem (ours, not the paper's).

The sphere fit of Eq. (15)-(19) maps the readings onto a sphere, ``m = W (y - c)``, but any
rotation of that sphere fits equally well: ``W`` is known only up to ``W -> R W``
(:mod:`projmag.ellipsoid`). The fit returns the symmetric representative, so the calibrated
vector is ``W (y - c) = R m_b`` with ``R`` the rotation part (polar decomposition) of ``W A``:
what remains of the sensor-to-body misalignment and of the non-orthogonality's rotation.
The paper's pipeline keeps ``R`` in its results; here it is estimated from reference
attitudes (turntable yaw, pitch, roll), where the true body field is known,
``m_b,ref = C_n^b(ref) m_n`` (Eq. 25), so::

    calibrated_i = R m_b,ref,i + e_i          minimise  sum_i w_i |u_i - R v_i|^2

with ``u_i``, ``v_i`` the *unit* vectors of ``calibrated_i`` and ``m_b,ref,i``. This is
Wahba's problem (Wahba 1965), solved in closed form by the SVD of
``B = sum w_i u_i v_i^T`` (Markley 1988) as in
``scipy.spatial.transform.Rotation.align_vectors``. Unit vectors are used because a
magnitude error of the calibration carries no information on the rotation; it shows in
``residual_rms_nT`` instead.

The aligned body field is ``R^T calibrated`` (:func:`apply_alignment`). A rotation about a
single direction is not observable: all ``v_i`` (nearly) parallel raise
:class:`~projmag.errors.CalibrationError`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from scipy.spatial.transform import Rotation

from projmag.errors import CalibrationError

__all__ = [
    "DEFAULT_MIN_SPREAD_DEG",
    "AlignmentResult",
    "estimate_alignment",
    "apply_alignment",
    "rotation_angle_deg",
    "rotation_part",
]

DEFAULT_MIN_SPREAD_DEG = 1.0
"""Smallest accepted angular spread of the reference directions, degrees: the rms angle of
the ``m_b,ref`` directions from their principal axis. Below it the rotation about that axis
is poorly observed (its standard error grows as 1 / spread); exactly collinear vectors
cannot fix it at all."""


def _frozen(value):
    arr = np.array(value, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class AlignmentResult:
    """Result of :func:`estimate_alignment`.

    rotation : (3, 3) R with ``calibrated ~ R m_b,ref``; the body field is ``R^T calibrated``.
    angle_deg : rotation angle of R, degrees.
    rotvec_deg : (3,) rotation vector of R (axis times angle), degrees.
    residual_rms_nT : rms of ``|calibrated - R m_b,ref|`` over the (weighted) samples, nT:
        what a rotation cannot explain (magnitude errors, ellipsoid misfit, noise).
    residual_rms_deg : rms angle between ``u_i`` and ``R v_i``, degrees.
    sensitivity : (3, 3) scipy's sensitivity matrix for the unit vectors (Markley 1993):
        covariance of the rotation-vector error per unit of direction variance.
    covariance : (3, 3) ``sensitivity * sigma^2`` with ``sigma^2`` the direction residual
        variance per component (rad^2); a white-noise figure, a lower bound when the
        residuals are systematic (as after an ellipsoid fit).
    angle_std_deg : sqrt(trace(covariance)) in degrees: 1-sigma size of the rotation error.
    spread_deg : angular spread of the reference directions (see DEFAULT_MIN_SPREAD_DEG).
    n_samples : number of vector pairs used.
    """

    rotation: np.ndarray
    angle_deg: float
    rotvec_deg: np.ndarray
    residual_rms_nT: float
    residual_rms_deg: float
    sensitivity: np.ndarray
    covariance: np.ndarray
    angle_std_deg: float
    spread_deg: float
    n_samples: int

    def __post_init__(self):
        for name in ("rotation", "rotvec_deg", "sensitivity", "covariance"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))

    def apply(self, calibrated):
        """Shorthand for :func:`apply_alignment`."""
        return apply_alignment(self, calibrated)

    def to_dict(self):
        """JSON-ready (plain lists and floats); :meth:`from_dict` restores it bit for bit."""
        return {f.name: np.asarray(getattr(self, f.name)).tolist() for f in fields(self)}

    @classmethod
    def from_dict(cls, d):
        names = {f.name for f in fields(cls)}
        if set(d) != names:
            raise ValueError(f"alignment: expected keys {sorted(names)}, got {sorted(d)}")
        arrays = ("rotation", "rotvec_deg", "sensitivity", "covariance")
        return cls(**{k: np.asarray(v, dtype=float) if k in arrays else v for k, v in d.items()})


def _vectors(name, value):
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (N, 3) in nT, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite vectors (nT), found NaN or inf")
    norms = np.linalg.norm(arr, axis=1)
    if np.any(norms == 0):
        raise ValueError(f"{name}: row {int(np.argmin(norms))} is the zero vector")
    return arr, norms


def _spread_deg(unit, weights):
    """rms angle of the weighted unit vectors from their principal axis, degrees."""
    scatter = np.einsum("n,ni,nj->ij", weights, unit, unit) / weights.sum()
    lam_max = float(np.linalg.eigvalsh(scatter)[-1])
    return float(np.rad2deg(np.arcsin(np.sqrt(np.clip(1.0 - lam_max, 0.0, 1.0)))))


def estimate_alignment(calibrated, m_body_ref, weights=None,
                       min_spread_deg=DEFAULT_MIN_SPREAD_DEG) -> AlignmentResult:
    """Rotation R with ``calibrated ~ R m_body_ref``: Wahba's problem by SVD (Markley 1988).

    Parameters
    ----------
    calibrated : (N, 3) nT, sphere-calibrated vectors ``W (y - c)`` (sensor-frame sphere).
    m_body_ref : (N, 3) nT, the true body field at the reference attitudes,
        ``C_n^b(yaw, pitch, roll) m_n`` (:func:`projmag.frames.nav_to_body`).
    weights : (N,) non-negative, optional (default equal); e.g. 1 / variance.
    min_spread_deg : smallest accepted angular spread of the reference directions.

    Raises ``ValueError`` for wrong shapes, non-finite values, zero vectors, bad weights or
    fewer than 2 pairs, and :class:`~projmag.errors.CalibrationError` when the reference
    directions are (nearly) collinear: a single direction cannot fix a rotation.
    """
    u_raw, u_norm = _vectors("calibrated", calibrated)
    v_raw, v_norm = _vectors("m_body_ref", m_body_ref)
    if u_raw.shape != v_raw.shape:
        raise ValueError(
            f"calibrated and m_body_ref: expected the same shape (N, 3), got {u_raw.shape} "
            f"and {v_raw.shape}"
        )
    n = u_raw.shape[0]
    if n < 2:
        raise ValueError(f"calibrated: need at least 2 vector pairs to fix a rotation, got {n}")
    if weights is None:
        w = np.ones(n)
    else:
        w = np.asarray(weights, dtype=float)
        if w.shape != (n,):
            raise ValueError(f"weights: expected shape ({n},), got {w.shape}")
        if not np.all(np.isfinite(w)) or np.any(w < 0) or not w.sum() > 0:
            raise ValueError("weights: expected finite, non-negative weights with a positive sum")
    try:
        min_spread = float(min_spread_deg)
    except (TypeError, ValueError):
        raise ValueError(f"min_spread_deg: expected a number, got {min_spread_deg!r}") from None
    if not np.isfinite(min_spread) or min_spread < 0:
        raise ValueError(f"min_spread_deg: expected a finite angle >= 0, got {min_spread_deg!r}")
    u = u_raw / u_norm[:, None]
    v = v_raw / v_norm[:, None]
    spread = _spread_deg(v, w)
    if not spread > max(min_spread, 1e-6):
        raise CalibrationError(
            f"m_body_ref: the reference directions are collinear (rms spread {spread:.3g} deg "
            f"about their common axis, need > {min_spread:g} deg): a single direction cannot "
            "fix the rotation about itself; record more than one attitude (e.g. several "
            "headings or roll angles)"
        )
    nonzero = w > 0
    rot, _, sens = Rotation.align_vectors(u[nonzero], v[nonzero], weights=w[nonzero],
                                          return_sensitivity=True)
    R = rot.as_matrix()
    wn = w / w.sum()
    resid_nT = u_raw - v_raw @ R.T
    residual_rms_nT = float(np.sqrt(wn @ np.sum(resid_nT**2, axis=1)))
    cosang = np.clip(np.sum(u * (v @ R.T), axis=1), -1.0, 1.0)
    residual_rms_deg = float(np.rad2deg(np.sqrt(wn @ np.arccos(cosang) ** 2)))
    # direction residual variance per component: the rotation fits 3 parameters out of the
    # 2 independent (tangential) components of each unit-vector pair
    dof = max(2 * int(nonzero.sum()) - 3, 1)
    sigma2 = float(np.sum(w[nonzero] * np.sum((u - v @ R.T)[nonzero] ** 2, axis=1))
                   / (w[nonzero].mean() * dof))
    covariance = sens * sigma2
    return AlignmentResult(
        rotation=R,
        angle_deg=float(np.rad2deg(rot.magnitude())),
        rotvec_deg=np.rad2deg(rot.as_rotvec()),
        residual_rms_nT=residual_rms_nT,
        residual_rms_deg=residual_rms_deg,
        sensitivity=sens,
        covariance=covariance,
        angle_std_deg=float(np.rad2deg(np.sqrt(np.trace(covariance)))),
        spread_deg=spread,
        n_samples=int(nonzero.sum()),
    )


def apply_alignment(result: AlignmentResult, calibrated):
    """Body-frame field ``R^T calibrated`` for calibrated vectors (..., 3) nT."""
    arr = np.asarray(calibrated, dtype=float)
    if arr.ndim < 1 or arr.shape[-1] != 3:
        raise ValueError(f"calibrated: expected shape (..., 3) in nT, got {arr.shape}")
    return arr @ result.rotation


def rotation_part(matrix):
    """The rotation U of the polar decomposition ``matrix = U P`` (P symmetric positive).

    For the truth comparison: with ``W`` the ellipsoid correction and ``A`` the true
    Eq. (2) matrix, ``rotation_part(W @ A)`` is the R that :func:`estimate_alignment`
    should find.
    """
    m = np.asarray(matrix, dtype=float)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise ValueError(f"matrix: expected a finite (3, 3) array, got shape {m.shape}")
    u, _, vt = np.linalg.svd(m)
    if np.linalg.det(u @ vt) < 0:
        raise ValueError("matrix: has a negative determinant; no proper rotation part")
    return u @ vt


def rotation_angle_deg(r_a, r_b=None):
    """Angle of the rotation ``r_a`` (or of ``r_a^T r_b``, the angle between two), degrees."""
    a = np.asarray(r_a, dtype=float)
    rel = a if r_b is None else a.T @ np.asarray(r_b, dtype=float)
    return float(np.rad2deg(Rotation.from_matrix(rel).magnitude()))
