"""Pitch and roll from the body-frame field with yaw known, Eq. (25)-(29) and Table 1.

With yaw phi known (gyro) and the reference field m_n (ENU), the y_b row of Eq. (26) reads::

    M_yb = P cos(theta) + M_zn sin(theta),   P = sin(phi) M_xn + cos(phi) M_yn

so with R = sqrt(P^2 + M_zn^2) and delta = atan2(M_zn, P), M_yb = R cos(theta - delta) and
theta = delta +/- arccos(M_yb / R). This is Eq. (27) (the print reaches it by the half-angle
substitution); the two roots are the same, this form has no singular denominator. The print's
root choice, Eq. (29) "rho > theta", needs theta itself; here the caller supplies a prior
(``pitch_hint``: launch elevation, previous sample) and the nearer root is taken.

Roll uses two-argument arctangents in Eq. (28); Table 1 as printed puts two quadrants 180
degrees off. Roll is undefined when the spin axis (body y) is along the field: solutions
there are flagged through ``axis_field_angle`` and ``valid``.
"""

from dataclasses import dataclass

import numpy as np

from projmag.frames import wrap_2pi, wrap_pi

TWO_PI = 2.0 * np.pi
DEFAULT_MIN_AXIS_FIELD_ANGLE = np.deg2rad(5.0)


def _as_vectors(name, value):
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise ValueError(f"{name}: expected shape (..., 3) in nT, got shape {arr.shape}")
    return arr


def _check_nav(m_nav):
    m_nav = _as_vectors("m_nav", m_nav)
    if not np.all(np.isfinite(m_nav)):
        raise ValueError("m_nav: the reference field must be finite (nT)")
    if np.any(np.linalg.norm(m_nav, axis=-1) == 0):
        raise ValueError("m_nav: the reference field must be non-zero")
    return m_nav


def _p_component(yaw, m_nav):
    """P = sin(phi) M_xn + cos(phi) M_yn: the field along the horizontal shot direction."""
    return np.sin(yaw) * m_nav[..., 0] + np.cos(yaw) * m_nav[..., 1]


def pitch_roots(m_yb, yaw, m_nav):
    """Both roots of Eq. (27), wrapped to (-pi, pi], and whether they are real.

    Returns ``(root_plus, root_minus, has_root)`` with root_plus/minus = delta +/- arccos(c),
    c = M_yb / R. These are the print's "+" and "-" fractions. Where |M_yb| > R (noise),
    ``has_root`` is False and c is clamped to +/-1: the double root, i.e. the feasible pitch
    nearest the measurement. Where R = 0 the pitch is undetermined (``has_root`` False).
    """
    m_nav = _check_nav(m_nav)
    m_yb, yaw = np.asarray(m_yb, dtype=float), np.asarray(yaw, dtype=float)
    p = _p_component(yaw, m_nav)
    m_zn = m_nav[..., 2]
    r = np.hypot(p, m_zn)
    m_yb, p, m_zn, r = np.broadcast_arrays(m_yb, p, m_zn, r)
    ratio = m_yb / np.where(r > 0, r, 1.0)
    has_root = (r > 0) & (np.abs(ratio) <= 1.0)
    half_width = np.arccos(np.clip(ratio, -1.0, 1.0))
    delta = np.arctan2(m_zn, p)
    return wrap_pi(delta + half_width), wrap_pi(delta - half_width), has_root


def printed_eq27(m_yb, yaw, m_nav):
    """Eq. (27) as printed, 2 arctan((M_zn +/- sqrt(.)) / (M_yb + P)); erratum demo only.

    NaN where the discriminant is negative and undefined where M_yb + P = 0.
    """
    m_nav = _check_nav(m_nav)
    p = _p_component(np.asarray(yaw, dtype=float), m_nav)
    m_zn = m_nav[..., 2]
    m_yb = np.asarray(m_yb, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(m_zn**2 + p**2 - m_yb**2)
        plus = 2.0 * np.arctan((m_zn + root) / (m_yb + p))
        minus = 2.0 * np.arctan((m_zn - root) / (m_yb + p))
    return plus, minus


def printed_rho(yaw, m_nav):
    """Eq. (29) as printed: rho = arctan(P / M_zn)."""
    m_nav = _check_nav(m_nav)
    p = _p_component(np.asarray(yaw, dtype=float), m_nav)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.arctan(p / m_nav[..., 2])


def printed_pitch_rule(m_yb, yaw, m_nav, theta):
    """The print's root choice: the "+" root of Eq. (27) if rho > theta, else the "-" root.

    It needs ``theta``, the very pitch being solved for: the rule is circular.
    """
    plus, minus = printed_eq27(m_yb, yaw, m_nav)
    return np.where(printed_rho(yaw, m_nav) > np.asarray(theta, dtype=float), plus, minus)


def roll_from_field(m_body, yaw, pitch, m_nav):
    """Eq. (28) with two-argument arctangents; roll in [0, 2 pi).

    After yaw and pitch the field is m'' = R_x(theta) R_z(-phi) m_n, with
    x'' = cos(phi) M_xn - sin(phi) M_yn and z'' = cos(theta) M_zn - sin(theta) P. Write
    x'' = r sin(a), z'' = r cos(a). Roll about y gives x_b = r sin(a - gamma),
    z_b = r cos(a - gamma), so atan2(x_b, z_b) = a - gamma and
    gamma = atan2(x'', z'') - atan2(M_xb, M_zb). The print's one-argument arctangents
    lose the quadrant (Table 1 tries to restore it, see ``printed_table1_tau``).
    """
    m_body, m_nav = _as_vectors("m_body", m_body), _check_nav(m_nav)
    yaw, pitch = np.asarray(yaw, dtype=float), np.asarray(pitch, dtype=float)
    x2 = np.cos(yaw) * m_nav[..., 0] - np.sin(yaw) * m_nav[..., 1]
    z2 = np.cos(pitch) * m_nav[..., 2] - np.sin(pitch) * _p_component(yaw, m_nav)
    return wrap_2pi(np.arctan2(x2, z2) - np.arctan2(m_body[..., 0], m_body[..., 2]))


def printed_table1_tau(m_xb, m_zb):
    """Table 1 exactly as printed: the quadrant-resolved arctan(M_xb / M_zb) of Eq. (28).

    tau = arctan|M_xb / M_zb|; rows (+,+) tau, (+,-) 2 pi - tau, (-,+) pi - tau,
    (-,-) pi + tau, (+,0) pi/2, (-,0) 3 pi/2, (0,+) 0, (0,-) pi. (0, 0) is not in the table:
    NaN. The correct value is atan2(M_xb, M_zb) in [0, 2 pi); the (+,-) and (-,+) rows are
    swapped, 180 degrees off.
    """
    x, z = np.broadcast_arrays(np.asarray(m_xb, dtype=float), np.asarray(m_zb, dtype=float))
    tau = np.arctan2(np.abs(x), np.abs(z))
    conditions = [
        (x > 0) & (z > 0),
        (x > 0) & (z < 0),
        (x < 0) & (z > 0),
        (x < 0) & (z < 0),
        (x > 0) & (z == 0),
        (x < 0) & (z == 0),
        (x == 0) & (z > 0),
        (x == 0) & (z < 0),
    ]
    choices = [tau, TWO_PI - tau, np.pi - tau, np.pi + tau, np.pi / 2, 1.5 * np.pi, 0.0, np.pi]
    return np.select(conditions, choices, default=np.nan)


def _axis_nav(yaw, pitch):
    """Body y (spin) axis in ENU: the middle row of Eq. (23)."""
    return np.stack([np.cos(pitch) * np.sin(yaw), np.cos(pitch) * np.cos(yaw), np.sin(pitch)], -1)


def _axis_field_angle(yaw, pitch, m_nav):
    """Angle between the spin axis and the field line, folded to [0, pi/2]."""
    axis = _axis_nav(yaw, pitch)
    along = np.abs(np.sum(axis * m_nav, axis=-1))
    across = np.linalg.norm(np.cross(axis, m_nav), axis=-1)
    return np.arctan2(across, along)


@dataclass(frozen=True)
class AttitudeSolution:
    """Pitch (rad, (-pi, pi]) and roll (rad, [0, 2 pi)) with their quality flags.

    ``has_root``: Eq. (27) had a real root (else the clamped, nearest feasible pitch).
    ``axis_field_angle``: psi between spin axis and field line, in [0, pi/2].
    ``valid``: has_root, finite inputs, and psi at least the requested minimum.
    """

    pitch: np.ndarray
    roll: np.ndarray
    valid: np.ndarray
    has_root: np.ndarray
    axis_field_angle: np.ndarray


def _broadcast_shape(shape, name, other, other_desc):
    try:
        return np.broadcast_shapes(shape, other)
    except ValueError:
        raise ValueError(
            f"{name}: shape {other} does not broadcast against {other_desc} shape {shape}"
        ) from None


def solve_attitude(
    m_body, yaw, m_nav, pitch_hint=None, min_axis_field_angle=DEFAULT_MIN_AXIS_FIELD_ANGLE
):
    """Pitch and roll from Eq. (27)-(28) for body field ``m_body`` (..., 3) nT, yaw in rad.

    ``m_nav`` is the ENU reference field, (3,) or (..., 3). Of the two pitch roots the one
    nearest ``pitch_hint`` (wrapped distance) is taken; the default hint 0 gives the root in
    (-pi/2, pi/2] nearest level, which is right while the other root (2 delta - theta) is
    farther from level. A bad sample never raises: it is flagged ``valid = False``.
    """
    m_body, m_nav = _as_vectors("m_body", m_body), _check_nav(m_nav)
    min_angle = np.asarray(min_axis_field_angle, dtype=float)
    if min_angle.ndim != 0 or not np.isfinite(min_angle) or min_angle < 0:
        raise ValueError(
            f"min_axis_field_angle: expected a finite angle >= 0 rad, got {min_axis_field_angle!r}"
        )
    yaw = np.asarray(yaw, dtype=float)
    hint = np.asarray(0.0 if pitch_hint is None else pitch_hint, dtype=float)
    shape = _broadcast_shape(m_body.shape[:-1], "yaw", yaw.shape, "m_body[..., 0]")
    shape = _broadcast_shape(shape, "m_nav", m_nav.shape[:-1], "m_body[..., 0] and yaw")
    shape = _broadcast_shape(shape, "pitch_hint", hint.shape, "m_body[..., 0], yaw and m_nav")
    m_body = np.broadcast_to(m_body, (*shape, 3))
    m_nav = np.broadcast_to(m_nav, (*shape, 3))
    yaw, hint = np.broadcast_to(yaw, shape), np.broadcast_to(hint, shape)

    plus, minus, has_root = pitch_roots(m_body[..., 1], yaw, m_nav)
    take_plus = np.abs(wrap_pi(plus - hint)) <= np.abs(wrap_pi(minus - hint))
    pitch = np.where(take_plus, plus, minus)
    roll = roll_from_field(m_body, yaw, pitch, m_nav)
    psi = _axis_field_angle(yaw, pitch, m_nav)
    finite = np.all(np.isfinite(m_body), axis=-1) & np.isfinite(yaw) & np.isfinite(hint)
    valid = has_root & finite & (psi >= min_angle)
    return AttitudeSolution(
        pitch=pitch, roll=roll, valid=valid, has_root=has_root & finite, axis_field_angle=psi
    )


def roll_error_gain(yaw, pitch, m_nav):
    """1 / sin(psi): roll error (rad) per unit of field noise relative to F.

    Field noise across the spin axis is seen against the field's own cross-axis part,
    F sin(psi), so sigma_roll ~ sigma_B / (F sin psi); infinite with the axis on the field.
    """
    m_nav = _check_nav(m_nav)
    psi = _axis_field_angle(np.asarray(yaw, dtype=float), np.asarray(pitch, dtype=float), m_nav)
    with np.errstate(divide="ignore", over="ignore"):
        return 1.0 / np.sin(psi)


def pitch_error_gain(yaw, pitch, m_nav):
    """F / |R sin(theta - delta)|: pitch error (rad) per unit of M_yb noise relative to F.

    dM_yb/dtheta = -R sin(theta - delta), so pitch is ill-conditioned where the two roots of
    Eq. (27) merge (the axis along the field's projection on the vertical plane of the shot),
    which happens away from the roll singularity too. Infinite at the double root.
    """
    m_nav = _check_nav(m_nav)
    yaw, pitch = np.asarray(yaw, dtype=float), np.asarray(pitch, dtype=float)
    p = _p_component(yaw, m_nav)
    slope = np.abs(-p * np.sin(pitch) + m_nav[..., 2] * np.cos(pitch))
    with np.errstate(divide="ignore", over="ignore"):
        return np.linalg.norm(m_nav, axis=-1) / slope


def singular_direction(m_nav):
    """(azimuth, elevation) in rad of the spin-axis direction along the field line, pointing up.

    Azimuth clockwise from north in [0, 2 pi), i.e. the yaw of Eq. (23); elevation the pitch.
    In the northern hemisphere this is anti-parallel to the field (a shot towards magnetic
    south at elevation = inclination), where roll is undefined.
    """
    m_nav = _check_nav(m_nav)
    unit = m_nav / np.linalg.norm(m_nav, axis=-1, keepdims=True)
    unit = np.where(unit[..., 2:3] < 0, -unit, unit)
    azimuth = wrap_2pi(np.arctan2(unit[..., 0], unit[..., 1]))
    return azimuth, np.arcsin(np.clip(unit[..., 2], -1.0, 1.0))
