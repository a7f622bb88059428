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

Self-alignment from spin (:func:`estimate_spin_alignment`, ours) needs no reference attitude
for the tilt: while the body rolls about body y, each revolution's calibrated samples trace
a circle in a plane normal to ``R e_y``, the spin axis in sensor axes, as used by the
attitude-independent calibration of spinning projectiles of Grandvallet et al. (2014), the
paper's reference [4]. Its noise limit is :func:`spin_axis_crb`. The rotation about the spin
axis (a constant roll offset) is not observable from the circles; it is taken from reference
attitudes where given, otherwise reported as unobservable. Both results are
:class:`AlignmentResult` (``method`` says which), so the calibration file stores either.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from scipy.spatial.transform import Rotation

from projmag._checks import in_row_chunks, row_chunks
from projmag.errors import CalibrationError

__all__ = [
    "ALIGN_METHODS",
    "DEFAULT_MIN_SPREAD_DEG",
    "SPIN_AXIS",
    "AlignmentResult",
    "SpinAxisEstimate",
    "estimate_alignment",
    "estimate_spin_alignment",
    "estimate_spin_axis",
    "spin_axis_crb",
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

    Also of :func:`estimate_spin_alignment` (``method="spin"``). The four arrays are stored
    as read-only float copies.

    Parameters
    ----------
    rotation : array_like, shape (3, 3)
        R with ``calibrated ~ R m_b,ref``; the body field is ``R^T calibrated``. Dimensionless.
    angle_deg : float
        Rotation angle of R, degrees.
    rotvec_deg : array_like, shape (3,)
        Rotation vector of R (axis times angle), degrees.
    residual_rms_nT : float
        rms of ``|calibrated - R m_b,ref|`` over the (weighted) samples, nT: what a rotation
        cannot explain (magnitude errors, ellipsoid misfit, noise).
    residual_rms_deg : float
        rms angle between ``u_i`` and ``R v_i``, degrees.
    sensitivity : array_like, shape (3, 3)
        scipy's sensitivity matrix for the unit vectors (Markley 1993): covariance of the
        rotation-vector error per unit of direction variance; for ``method="spin"`` per unit
        of field noise variance (1/nT^2, the Cramér–Rao bound of :func:`spin_axis_crb` at
        sigma = 1 nT), about-y entries NaN when unobservable.
    covariance : array_like, shape (3, 3)
        ``sensitivity * sigma^2`` with ``sigma^2`` the direction residual variance per
        component, rad^2; a white-noise figure, a lower bound when the residuals are
        systematic (as after an ellipsoid fit).
    angle_std_deg : float
        sqrt(trace(covariance)) in degrees: 1-sigma size of the rotation error.
    spread_deg : float
        Angular spread of the reference directions, degrees (see
        :data:`DEFAULT_MIN_SPREAD_DEG`); NaN for ``method="spin"``.
    n_samples : int
        Number of vector pairs used.
    method : {"procrustes", "spin"}, optional
        "procrustes" (:func:`estimate_alignment`, from reference attitudes; the default) or
        "spin" (:func:`estimate_spin_alignment`, from the roll circles).
    roll_offset_observable : bool, optional
        False when the rotation about the spin axis could not be estimated ("spin" without
        reference attitudes): ``rotation`` is then the tilt alone and the roll angles carry
        an unknown constant offset. Default True.
    roll_offset_deg : float, optional
        "spin": the rotation about the spin axis found from the reference attitudes,
        degrees; NaN (the default) when unobservable and for "procrustes" (estimated whole).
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
    method: str = "procrustes"
    roll_offset_observable: bool = True
    roll_offset_deg: float = float("nan")

    def __post_init__(self):
        for name in ("rotation", "rotvec_deg", "sensitivity", "covariance"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))

    def apply(self, calibrated):
        """Shorthand for :func:`apply_alignment`.

        Parameters
        ----------
        calibrated : array_like, shape (..., 3)
            Sphere-calibrated vectors, nT.

        Returns
        -------
        numpy.ndarray, shape (..., 3)
            The body-frame field ``R^T calibrated``, nT.

        Raises
        ------
        ValueError
            If ``calibrated`` is not of shape (..., 3).
        """
        return apply_alignment(self, calibrated)

    def to_dict(self):
        """JSON-ready (plain lists, floats, None for NaN); :meth:`from_dict` restores it bit
        for bit.

        Returns
        -------
        dict
            One key per field: the arrays as nested lists of float, the numbers as int,
            float or bool, ``method`` as str; every NaN as None.
        """
        return {f.name: _nan_to_none(np.asarray(getattr(self, f.name)).tolist())
                for f in fields(self)}

    @classmethod
    def from_dict(cls, d):
        """Inverse of :meth:`to_dict`; the keys added with ``method`` may be absent (files
        written before spin alignment), and then take their defaults.

        Raises ``ValueError`` naming the expected keys when a key is unknown or missing.

        Parameters
        ----------
        d : dict
            As written by :meth:`to_dict` (None read as NaN where a float is meant).

        Returns
        -------
        AlignmentResult
            The result, arrays read-only.

        Raises
        ------
        ValueError
            If a key is unknown or a required one missing (the message names the expected
            keys).
        """
        names = {f.name for f in fields(cls)}
        optional = {"method", "roll_offset_observable", "roll_offset_deg"}
        if not names - optional <= set(d) <= names:
            raise ValueError(f"alignment: expected keys {sorted(names)}, got {sorted(d)}")
        arrays = ("rotation", "rotvec_deg", "sensitivity", "covariance")
        floats = ("angle_std_deg", "roll_offset_deg", "residual_rms_nT", "residual_rms_deg",
                  "spread_deg", "angle_deg")
        out = {}
        for k, v in d.items():
            if k in arrays:
                out[k] = np.asarray(v, dtype=float)
            elif k in floats:
                out[k] = float("nan") if v is None else v
            else:
                out[k] = v
        return cls(**out)


def _nan_to_none(value):
    """NaN -> None in a (nested) list of floats: JSON has no NaN."""
    if isinstance(value, list):
        return [_nan_to_none(v) for v in value]
    if isinstance(value, float) and value != value:
        return None
    return value


def _vectors(name, value):
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (N, 3) in nT, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite vectors (nT), found NaN or inf")
    norms = in_row_chunks(lambda a: np.linalg.norm(a, axis=1), arr)
    if np.any(norms == 0):
        raise ValueError(f"{name}: row {int(np.argmin(norms))} is the zero vector")
    return arr, norms


def _spread_deg(scatter):
    """rms angle of weighted unit vectors from their principal axis, degrees, from their
    weighted mean scatter matrix ``sum(w v v^T) / sum(w)``."""
    lam_max = float(np.linalg.eigvalsh(scatter)[-1])
    return float(np.rad2deg(np.arcsin(np.sqrt(np.clip(1.0 - lam_max, 0.0, 1.0)))))


def _wahba(B, mean_weight):
    """Wahba's problem from ``B = sum(w u v^T)``: the rotation R minimising
    ``sum(w |u - R v|^2)`` (Kabsch: SVD of B, improper solution corrected) and the
    sensitivity matrix of its rotation vector, ``mean_weight / zeta (kappa I + B B^T)``
    (Markley 1988), as ``scipy.spatial.transform.Rotation.align_vectors`` computes both."""
    u, s, vh = np.linalg.svd(B)
    if np.linalg.det(u @ vh) < 0:
        s[-1], u[:, -1] = -s[-1], -u[:, -1]
    zeta = (s[0] + s[1]) * (s[1] + s[2]) * (s[2] + s[0])
    kappa = s[0] * s[1] + s[1] * s[2] + s[2] * s[0]
    return u @ vh, mean_weight / zeta * (kappa * np.eye(3) + B @ B.T)


def estimate_alignment(calibrated, m_body_ref, weights=None,
                       min_spread_deg=DEFAULT_MIN_SPREAD_DEG) -> AlignmentResult:
    """Rotation R with ``calibrated ~ R m_body_ref``: Wahba's problem by SVD (Markley 1988).

    Parameters
    ----------
    calibrated : array_like, shape (N, 3)
        Sphere-calibrated vectors ``W (y - c)`` (sensor-frame sphere), nT.
    m_body_ref : array_like, shape (N, 3)
        The true body field at the reference attitudes, ``C_n^b(yaw, pitch, roll) m_n``
        (:func:`projmag.frames.nav_to_body`), nT.
    weights : array_like, shape (N,), optional
        Non-negative weights (default equal); e.g. 1 / variance. Pairs of weight 0 are left
        out.
    min_spread_deg : float, optional
        Smallest accepted angular spread of the reference directions, degrees (default
        :data:`DEFAULT_MIN_SPREAD_DEG`).

    Returns
    -------
    AlignmentResult
        ``method="procrustes"``: the rotation R, its uncertainty and the residuals.

    Raises
    ------
    ValueError
        For wrong shapes, non-finite values, zero vectors, bad weights (wrong shape,
        negative, non-finite, zero sum), fewer than 2 pairs, or a negative or non-finite
        ``min_spread_deg``.
    CalibrationError
        When the reference directions are (nearly) collinear, their spread not above
        ``min_spread_deg``: a single direction cannot fix a rotation.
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
    # every quantity below is a sum over the samples, taken a chunk of rows at a time, so
    # that a long record holds no unit-vector or residual copy of itself
    def units(rows):
        return u_raw[rows] / u_norm[rows, None], v_raw[rows] / v_norm[rows, None]

    scatter, B = np.zeros((3, 3)), np.zeros((3, 3))
    for rows in row_chunks(n):
        u, v = units(rows)
        scatter += np.einsum("n,ni,nj->ij", w[rows], v, v)
        B += (w[rows, None] * u).T @ v
    spread = _spread_deg(scatter / w.sum())
    if not spread > max(min_spread, 1e-6):
        raise CalibrationError(
            f"m_body_ref: the reference directions are collinear (rms spread {spread:.3g} deg "
            f"about their common axis, need > {min_spread:g} deg): a single direction cannot "
            "fix the rotation about itself; record more than one attitude (e.g. several "
            "headings or roll angles)"
        )
    R, sens = _wahba(B, w.sum() / np.count_nonzero(w))
    rot = Rotation.from_matrix(R)
    squares = np.zeros(3)  # sum of w |u_raw - R v_raw|^2, w angle^2, w |u - R v|^2
    for rows in row_chunks(n):
        u, v = units(rows)
        turned = v @ R.T
        cosang = np.clip(np.sum(u * turned, axis=1), -1.0, 1.0)
        squares += w[rows] @ np.stack([np.sum((u_raw[rows] - v_raw[rows] @ R.T) ** 2, axis=1),
                                       np.arccos(cosang) ** 2,
                                       np.sum((u - turned) ** 2, axis=1)], axis=1)
    residual_rms_nT = float(np.sqrt(squares[0] / w.sum()))
    residual_rms_deg = float(np.rad2deg(np.sqrt(squares[1] / w.sum())))
    # direction residual variance per component: the rotation fits 3 parameters out of the
    # 2 independent (tangential) components of each unit-vector pair
    nonzero = np.count_nonzero(w)
    dof = max(2 * nonzero - 3, 1)
    sigma2 = float(squares[2] / (w.sum() / nonzero * dof))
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
        n_samples=nonzero,
    )


def apply_alignment(result: AlignmentResult, calibrated):
    """Body-frame field ``R^T calibrated`` for calibrated vectors (..., 3) nT.

    Parameters
    ----------
    result : AlignmentResult
        The alignment (its ``rotation`` R is used).
    calibrated : array_like, shape (..., 3)
        Sphere-calibrated vectors, nT.

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        ``R^T calibrated`` per vector: the body-frame field, nT.

    Raises
    ------
    ValueError
        If ``calibrated`` is not of shape (..., 3).
    """
    arr = np.asarray(calibrated, dtype=float)
    if arr.ndim < 1 or arr.shape[-1] != 3:
        raise ValueError(f"calibrated: expected shape (..., 3) in nT, got {arr.shape}")
    return arr @ result.rotation


def rotation_part(matrix):
    """The rotation U of the polar decomposition ``matrix = U P`` (P symmetric positive).

    For the truth comparison: with ``W`` the ellipsoid correction and ``A`` the true
    Eq. (2) matrix, ``rotation_part(W @ A)`` is the R that :func:`estimate_alignment`
    should find.

    Parameters
    ----------
    matrix : array_like, shape (3, 3)
        A finite matrix with a positive determinant.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        The proper rotation U (det +1), dimensionless.

    Raises
    ------
    ValueError
        If ``matrix`` is not a finite (3, 3) array or its determinant is negative.
    """
    m = np.asarray(matrix, dtype=float)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise ValueError(f"matrix: expected a finite (3, 3) array, got shape {m.shape}")
    u, _, vt = np.linalg.svd(m)
    if np.linalg.det(u @ vt) < 0:
        raise ValueError("matrix: has a negative determinant; no proper rotation part")
    return u @ vt


def rotation_angle_deg(r_a, r_b=None):
    """Angle of the rotation ``r_a`` (or of ``r_a^T r_b``, the angle between two), degrees.

    Parameters
    ----------
    r_a : array_like, shape (3, 3)
        Rotation matrix.
    r_b : array_like, shape (3, 3), optional
        Second rotation matrix; default None: the angle of ``r_a`` itself.

    Returns
    -------
    float
        Rotation angle, degrees, in [0, 180].

    Raises
    ------
    ValueError
        From ``scipy.spatial.transform.Rotation.from_matrix``: if the matrix (``r_a`` or
        ``r_a^T r_b``) is not (3, 3) or its determinant is not positive.
    """
    a = np.asarray(r_a, dtype=float)
    rel = a if r_b is None else a.T @ np.asarray(r_b, dtype=float)
    return float(np.rad2deg(Rotation.from_matrix(rel).magnitude()))


# --- self-alignment from spin (ours; the idea underlies Grandvallet et al. 2014) --------------

ALIGN_METHODS = ("procrustes", "spin")
"""Values of the experiment file's ``[calibration] align`` besides true/false (true means
"procrustes")."""

SPIN_AXIS = np.array([0.0, 1.0, 0.0])
"""The body spin (roll) axis: body y (:mod:`projmag.frames`)."""

DEFAULT_MAX_PLANARITY = 1e-2
"""Largest accepted ratio of the out-of-plane to the smaller in-plane variance of the pooled
roll circles; above it the samples do not trace circles and the plane normal is undefined."""


@dataclass(frozen=True, eq=False)
class SpinAxisEstimate:
    """Result of :func:`estimate_spin_axis`.

    The two arrays are stored as read-only float copies.

    Parameters
    ----------
    axis : array_like, shape (3,)
        Unit spin axis in calibrated sensor axes, signed towards sensor +y.
    covariance : array_like, shape (3, 3)
        Covariance of the axis error, rad^2, in the plane normal to ``axis``:
        :func:`spin_axis_crb` at the estimated out-of-plane noise.
    tilt_deg : float
        Angle between ``axis`` and sensor y, degrees (the tilt to correct).
    tilt_std_deg : float
        sqrt(trace(covariance)) in degrees: 1-sigma size of the axis error.
    residual_rms_nT : float
        rms out-of-plane distance of the samples from their circle planes, nT.
    noise_rms_nT : float
        The out-of-plane noise per component, nT (residual corrected for the fitted
        parameters): the ``sigma`` of :func:`spin_axis_crb`.
    n_samples, n_segments : int
        Samples and segments (roll circles) used.
    """

    axis: np.ndarray
    covariance: np.ndarray
    tilt_deg: float
    tilt_std_deg: float
    residual_rms_nT: float
    noise_rms_nT: float
    n_samples: int
    n_segments: int

    def __post_init__(self):
        for name in ("axis", "covariance"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))


def _pooled_scatter(points, segments, name="calibrated"):
    """Within-segment scatter sum_k sum_i (x_i - mean_k)(x_i - mean_k)^T, (3, 3) nT^2."""
    x, _ = _vectors(name, points)
    seg = np.asarray(segments)
    if seg.shape != (x.shape[0],):
        raise ValueError(f"segments: expected one label per sample, shape ({x.shape[0]},), "
                         f"got {seg.shape}")
    labels, index, counts = np.unique(seg, return_inverse=True, return_counts=True)
    if np.any(counts < 3):
        raise ValueError(f"segments: segment {labels[np.argmin(counts)]} has "
                         f"{int(counts.min())} samples; a roll circle needs at least 3")
    means = np.zeros((labels.size, 3))
    np.add.at(means, index, x)
    centred = x - (means / counts[:, None])[index]
    return centred.T @ centred, x.shape[0], labels.size


def spin_axis_crb(points, segments, noise_rms_nT):
    """Cramér–Rao bound on the spin axis from roll circles: the noise limit of self-alignment.

    Model: sample ``i`` of segment ``k`` is ``p_i + e_i`` with ``p_i`` on a plane of unit
    normal ``n`` (common to all segments, one offset per segment) and ``e_i`` white, isotropic,
    ``N(0, sigma^2 I)``. The in-plane positions and offsets are nuisance parameters orthogonal
    to ``n``'s two tilt directions, so the Fisher information on the tilt is the in-plane
    scatter over ``sigma^2`` and (Kay 1993, Eq. 3.24)::

        cov(n_hat) >= sigma^2 * sum_j e_j e_j^T / lambda_j     (j = the two in-plane axes)

    with ``lambda_j``, ``e_j`` the in-plane eigenpairs of the within-segment scatter. For
    ``K`` full circles of radius ``r_k`` with ``N_k`` samples, ``lambda_j = sum N_k r_k^2 / 2``:
    each tilt component has standard deviation ``sigma / sqrt(sum_k N_k r_k^2 / 2)``. The
    plane fit of :func:`estimate_spin_axis` (total least squares, the maximum-likelihood
    estimate for this model) attains it for small noise.

    Parameters
    ----------
    points : array_like, shape (N, 3)
        The samples, nT (noise-free or noisy: the in-plane scatter is barely changed by the
        noise).
    segments : array_like, shape (N,)
        Labels, one roll circle per label (e.g. the turntable heading).
    noise_rms_nT : float
        sigma, per component, nT.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        The bound on the covariance of the unit axis estimate, rad^2.

    Raises
    ------
    ValueError
        Wrong shapes, non-finite values, zero vectors, a segment of fewer than 3 samples,
        samples that do not span a plane, a negative or non-finite noise.
    """
    sigma = float(noise_rms_nT)
    if not np.isfinite(sigma) or sigma < 0:
        raise ValueError(f"noise_rms_nT: expected a finite value >= 0 nT, got {noise_rms_nT!r}")
    scatter, _, _ = _pooled_scatter(points, segments, "points")
    lam, vec = np.linalg.eigh(scatter)
    if not lam[1] > 0:
        raise ValueError("points: the samples do not span a plane; no spin axis")
    return sigma**2 * sum(np.outer(vec[:, j], vec[:, j]) / lam[j] for j in (1, 2))


def estimate_spin_axis(calibrated, segments,
                       max_planarity=DEFAULT_MAX_PLANARITY) -> SpinAxisEstimate:
    """The spin axis in sensor axes, without any reference attitude, from the roll circles.

    While the body turns about its spin axis (body y) at a fixed heading and pitch, the
    body field keeps its y component and turns in the x-z plane: the samples of one
    revolution trace a circle whose plane is normal to the spin axis. After the sphere fit
    the calibrated field is ``R m_b`` (module docstring), so the circle planes are normal to
    ``R e_y``, the spin axis in sensor axes. The estimate is the common normal of all the
    segments' planes in least squares: the smallest-variance direction of the
    within-segment scatter (each segment centred on its own mean), signed towards +y. The
    observation is the one attitude-independent calibrations of spinning projectiles build on
    (Grandvallet et al. 2014, Sec. II); as an alignment step it is ours.

    Parameters
    ----------
    calibrated : array_like, shape (N, 3)
        Sphere-calibrated field samples, nT.
    segments : array_like, shape (N,)
        Labels: samples with equal labels belong to one roll circle at one heading and
        pitch (turntable: the ``heading`` column; a flight: short time windows).
    max_planarity : float, optional
        Largest accepted ratio of the out-of-plane to the smaller in-plane variance,
        dimensionless (default ``DEFAULT_MAX_PLANARITY``, 1e-2).

    Returns
    -------
    SpinAxisEstimate
        The axis, its covariance and tilt, the residual and the noise estimate.

    Raises
    ------
    ValueError
        Wrong shapes, non-finite values, zero vectors, a segment of fewer than 3 samples.
    CalibrationError
        The samples do not trace circles (no roll motion, or too short an arc).

    Examples
    --------
    >>> import numpy as np
    >>> from projmag.alignment import estimate_spin_axis
    >>> roll = np.linspace(0, 2 * np.pi, 36, endpoint=False)
    >>> circle = np.column_stack([3e4 * np.cos(roll), np.full(36, 2e4), 3e4 * np.sin(roll)])
    >>> est = estimate_spin_axis(circle, np.zeros(36))
    >>> np.round(est.axis, 6).tolist(), round(est.tilt_deg, 6)
    ([0.0, 1.0, 0.0], 0.0)
    """
    scatter, n, k = _pooled_scatter(calibrated, segments)
    lam, vec = np.linalg.eigh(scatter)
    if not lam[1] > 0 or lam[0] / lam[1] > float(max_planarity):
        ratio = lam[0] / lam[1] if lam[1] > 0 else float("inf")
        raise CalibrationError(
            f"calibrated: the samples do not trace roll circles (out-of-plane / in-plane "
            f"variance {ratio:.3g}, need <= {float(max_planarity):g}); self-alignment needs "
            "at least part of a roll revolution per segment"
        )
    axis = vec[:, 0] if vec[1, 0] >= 0 else -vec[:, 0]
    dof = max(n - k - 2, 1)  # out of plane: one offset per segment, 2 for the tilt
    sigma = float(np.sqrt(max(lam[0], 0.0) / dof))
    cov = spin_axis_crb(calibrated, segments, sigma)
    return SpinAxisEstimate(
        axis=axis,
        covariance=cov,
        tilt_deg=float(np.rad2deg(np.arccos(np.clip(axis[1], -1.0, 1.0)))),
        tilt_std_deg=float(np.rad2deg(np.sqrt(np.trace(cov)))),
        residual_rms_nT=float(np.sqrt(max(lam[0], 0.0) / n)),
        noise_rms_nT=sigma,
        n_samples=n,
        n_segments=k,
    )


def _rotation_about_spin_axis(angle):
    """Rotation by ``angle`` (rad) about body y."""
    return Rotation.from_rotvec(angle * SPIN_AXIS).as_matrix()


def estimate_spin_alignment(calibrated, segments, m_body_ref=None,
                            max_planarity=DEFAULT_MAX_PLANARITY) -> AlignmentResult:
    """Sensor-to-body rotation from spin: the tilt from the roll circles, the roll offset from
    reference attitudes where there are any, otherwise stated unobservable.

    The tilt is the smallest rotation taking body y onto the estimated spin axis
    (:func:`estimate_spin_axis`). It needs no reference attitude, so heading and levelling
    errors of a turntable do not reach it. The remaining rotation about the spin axis (a
    constant roll offset) leaves every circle unchanged and is not observable from the
    field alone: with ``m_body_ref`` it is the angle that best turns the tilt-corrected
    field onto the reference body field about y (Wahba's problem in one angle); without,
    ``roll_offset_observable`` is False, ``roll_offset_deg`` NaN, and ``rotation`` the tilt
    alone (pitch is then unaffected; roll carries the unknown offset).

    Parameters
    ----------
    calibrated : array_like, shape (N, 3)
        Sphere-calibrated field samples, nT.
    segments : array_like, shape (N,)
        Labels, one roll circle per label (see :func:`estimate_spin_axis`).
    m_body_ref : array_like, shape (N, 3), optional
        The body field at the reference attitudes, ``C_n^b(ref) m_n``, nT, for the roll
        offset only; default None: the roll offset is unobservable.
    max_planarity : float, optional
        See :func:`estimate_spin_axis` (default ``DEFAULT_MAX_PLANARITY``, 1e-2).

    Returns
    -------
    AlignmentResult
        ``method="spin"``; ``covariance`` in rotation-vector components (rad^2) with the
        about-y entries NaN when the roll offset is unobservable; ``angle_std_deg`` the
        1-sigma tilt error (plus the roll offset's when observed); ``spread_deg`` NaN (a
        Procrustes quantity).

    Raises
    ------
    ValueError, CalibrationError
        As :func:`estimate_spin_axis`; ``m_body_ref`` of another shape than ``calibrated``.

    Examples
    --------
    >>> import numpy as np
    >>> from projmag.alignment import estimate_spin_alignment
    >>> roll = np.linspace(0, 2 * np.pi, 36, endpoint=False)
    >>> circle = np.column_stack([3e4 * np.cos(roll), np.full(36, 2e4), 3e4 * np.sin(roll)])
    >>> res = estimate_spin_alignment(circle, np.zeros(36))
    >>> res.method, res.roll_offset_observable, round(res.angle_deg, 6)
    ('spin', False, 0.0)
    """
    est = estimate_spin_axis(calibrated, segments, max_planarity)
    u, _ = _vectors("calibrated", calibrated)
    tilt_vec = np.cross(SPIN_AXIS, est.axis)
    tilt = Rotation.from_rotvec(
        tilt_vec / max(np.linalg.norm(tilt_vec), 1e-300)
        * np.arccos(np.clip(est.axis @ SPIN_AXIS, -1.0, 1.0))).as_matrix()
    # rotation-vector error of the tilt: d(theta) = e_y x d(n) (small angles)
    skew = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])  # e_y x .
    sens = skew @ spin_axis_crb(calibrated, segments, 1.0) @ skew.T
    cov = sens * est.noise_rms_nT**2
    offset = float("nan")
    aligned_body = u @ tilt  # tilt^T calibrated: spin axis on body y
    if m_body_ref is None:
        R = tilt
        cov[1, :] = cov[:, 1] = sens[1, :] = sens[:, 1] = np.nan
        residual_nT = est.residual_rms_nT
        residual_deg = float("nan")
        std = est.tilt_std_deg
    else:
        v, _ = _vectors("m_body_ref", m_body_ref)
        if v.shape != u.shape:
            raise ValueError(f"calibrated and m_body_ref: expected the same shape (N, 3), got "
                             f"{u.shape} and {v.shape}")
        # aligned = R_y(delta)^T ... in x-z: find delta with aligned_xz = rot(delta) v_xz
        b = aligned_body[:, 2] + 1j * aligned_body[:, 0]
        c = v[:, 2] + 1j * v[:, 0]
        s = np.sum(b * np.conj(c))
        offset_rad = float(np.angle(s))
        R = tilt @ _rotation_about_spin_axis(offset_rad)
        offset = float(np.rad2deg(offset_rad))
        resid = u - v @ R.T
        residual_nT = float(np.sqrt(np.mean(np.sum(resid**2, axis=1))))
        un = u / np.linalg.norm(u, axis=1)[:, None]
        vn = (v @ R.T) / np.linalg.norm(v, axis=1)[:, None]
        residual_deg = float(np.rad2deg(np.sqrt(np.mean(
            np.arccos(np.clip(np.sum(un * vn, axis=1), -1.0, 1.0)) ** 2))))
        # roll offset variance: tangential residual variance over sum |c|^2
        tangential = np.imag((b - np.exp(1j * offset_rad) * c) * np.conj(
            np.exp(1j * offset_rad) * c)) / np.abs(c)
        cov[1, 1] = float(np.mean(tangential**2) / np.sum(np.abs(c) ** 2))
        sens[1, 1] = float(1.0 / np.sum(np.abs(c) ** 2))  # per unit tangential variance
        std = float(np.rad2deg(np.sqrt(np.trace(cov))))
    rot = Rotation.from_matrix(R)
    return AlignmentResult(
        rotation=R,
        angle_deg=float(np.rad2deg(rot.magnitude())),
        rotvec_deg=np.rad2deg(rot.as_rotvec()),
        residual_rms_nT=residual_nT,
        residual_rms_deg=residual_deg,
        sensitivity=sens,
        covariance=cov,
        angle_std_deg=std,
        spread_deg=float("nan"),
        n_samples=est.n_samples,
        method="spin",
        roll_offset_observable=m_body_ref is not None,
        roll_offset_deg=offset,
    )
