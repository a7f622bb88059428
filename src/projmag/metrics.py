"""The error measures of Table 3, defined (the print does not say how it normalised them).

The paper defines field error as "output minus the IGRF value" and attitude error as
"solved value minus the gyro output", and reports percentages without a normaliser.
This package uses, and the book states beside every percentage:

* **field error, axis k**: e_k = m_k - m_ref,k, with m_ref = C_n^b(reference attitude) m_n
  the reference field in the body frame (Eq. 25). Reported as the RMS of e_k in nT and as
  a percentage of the reference total field F: 100 * rms(e_k) / F.
* **pitch and roll error**: the solved angle minus the reference (turntable) angle, wrapped
  to (-180, 180] deg. Reported as the RMS in degrees and as a percentage of 90 deg, one
  normaliser for both angles: 100 * rms / 90 deg (90 deg is the largest pitch magnitude,
  a quarter turn of roll). Pitch on a level turntable is near 0, so a percentage of the
  true angle would be meaningless. The book shows Table 3 under other normalisers too.

RMS over all samples of the record, valid or not (the solver always returns its best
estimate; the number of samples flagged invalid is reported beside).
"""

import numpy as np
import pandas as pd

from projmag.frames import wrap_pi

#: Normaliser of the pitch and roll percentages, deg.
ANGLE_NORMALISER_DEG = 90.0
#: Row keys of Table 3, in the paper's order.
QUANTITIES = ("x_field", "y_field", "z_field", "pitch", "roll")
LABELS = {
    "x_field": "X-axis field error", "y_field": "Y-axis field error",
    "z_field": "Z-axis field error", "pitch": "pitch error", "roll": "roll error",
}


def rms(values, axis=0):
    """Root mean square along an axis, the one average every error of Table 3 uses.

    Parameters
    ----------
    values : array_like
        Errors, any unit.
    axis : int or None, optional
        Axis to average over (default 0; None for all elements).

    Returns
    -------
    numpy.ndarray or float
        sqrt(mean(values**2)) along ``axis``, unit of ``values``.
    """
    values = np.asarray(values, dtype=float)
    return np.sqrt(np.mean(values**2, axis=axis))


def p95(values):
    """95th percentile (linear interpolation), the tail the book's Monte Carlo tables print
    beside mean and standard deviation; its name labels the column of a ``groupby.agg``.

    Parameters
    ----------
    values : array_like
        Samples, any unit.

    Returns
    -------
    float
        The 95th percentile of all elements, unit of ``values``.
    """
    return np.percentile(values, 95)


def attitude_score(error):
    """One number to rank calibration pipelines by: the rms of the pitch and roll errors,
    sqrt((pitch**2 + roll**2) / 2), so neither angle dominates the choice.

    Parameters
    ----------
    error : mapping or pandas.Series
        With ``pitch`` and ``roll`` rms errors (e.g. the ``error`` column of :func:`table3`),
        degrees.

    Returns
    -------
    float
        Degrees.

    Raises
    ------
    KeyError
        ``error`` lacks pitch or roll.
    """
    return float(np.sqrt((error["pitch"] ** 2 + error["roll"] ** 2) / 2))


def field_errors(m_body, m_ref_body, total_nT):
    """Per-axis RMS field error of Table 3, in nT and as a percentage of the total field.

    Parameters
    ----------
    m_body : array_like, shape (N, 3)
        Calibrated field in the body frame, nT.
    m_ref_body : array_like, shape (N, 3)
        Reference field in the body frame, C_n^b m_n of Eq. (25), nT.
    total_nT : float
        Reference total field F, nT (> 0).

    Returns
    -------
    error_nT : numpy.ndarray, shape (3,)
        RMS of m_body - m_ref_body per axis, nT.
    percent : numpy.ndarray, shape (3,)
        ``100 * error_nT / total_nT``, %.

    Raises
    ------
    ValueError
        If the shapes differ or are not (N, 3), or ``total_nT`` is not positive.
    """
    m_body, m_ref_body = np.asarray(m_body, float), np.asarray(m_ref_body, float)
    if m_body.shape != m_ref_body.shape or m_body.shape[-1:] != (3,):
        raise ValueError(
            f"m_body and m_ref_body: expected equal shapes (N, 3), got {m_body.shape}"
            f" and {m_ref_body.shape}"
        )
    if not total_nT > 0:
        raise ValueError(f"total_nT: expected a positive field magnitude, got {total_nT!r}")
    err_nT = rms((m_body - m_ref_body).reshape(-1, 3))
    return err_nT, 100.0 * err_nT / total_nT


def angle_error(estimated, reference):
    """RMS angle error of Table 3, wrapped so that 359 deg against 1 deg counts as 2 deg.

    Parameters
    ----------
    estimated, reference : array_like
        Solved and reference angles, rad, same shape.

    Returns
    -------
    error_deg : float
        RMS of the error wrapped to (-180, 180], deg.
    percent : float
        ``100 * error_deg / 90``, % (:data:`ANGLE_NORMALISER_DEG`).

    Examples
    --------
    >>> import numpy as np
    >>> error_deg, percent = angle_error(np.deg2rad(359.0), np.deg2rad(1.0))
    >>> round(error_deg, 6), round(percent, 6)
    (2.0, 2.222222)
    """
    err = np.rad2deg(rms(wrap_pi(np.asarray(estimated) - np.asarray(reference)).ravel()))
    return float(err), float(100.0 * err / ANGLE_NORMALISER_DEG)


def angle_differences_deg(estimated, reference):
    """Per-sample angle error, wrapped: ``|estimated - reference|`` in [0, 180] deg.

    Parameters
    ----------
    estimated, reference : array_like
        Angles, rad (broadcast against each other).

    Returns
    -------
    numpy.ndarray
        Absolute wrapped difference, deg.

    Examples
    --------
    >>> import numpy as np
    >>> angle_differences_deg(np.deg2rad([359.0, 10.0]), np.deg2rad([1.0, 20.0])).round(6)
    array([ 2., 10.])
    """
    return np.rad2deg(np.abs(wrap_pi(np.asarray(estimated) - np.asarray(reference))))


def attitude_error_summary(pitch, roll, pitch_ref, roll_ref, valid=None):
    """Mean, rms and worst pitch and roll error of a solved record, as the figures show them.

    The rms of Table 3 hides a constant offset (a roll offset of the unobservable rotation,
    a pitch bias) and a few large errors; the mean and the largest error beside it show them.

    Parameters
    ----------
    pitch, roll : array_like, shape (N,)
        Solved angles, rad.
    pitch_ref, roll_ref : array_like, shape (N,)
        Reference angles, rad.
    valid : array_like of bool, shape (N,), optional
        The solver's validity flags; default: all valid.

    Returns
    -------
    dict of str to float
        ``pitch mean (deg)``, ``pitch rms (deg)``, ``roll mean (deg)``, ``roll rms (deg)``,
        ``roll max |err| (deg)`` of the errors wrapped to (-180, 180] deg, over all samples
        (valid or not, as in Table 3), and ``invalid samples`` (their count, as a float so
        the dict makes one numeric table row).

    Examples
    --------
    >>> import numpy as np
    >>> s = attitude_error_summary(np.deg2rad([1.0, 3.0]), np.deg2rad([359.0, 4.0]),
    ...                            np.zeros(2), np.deg2rad([1.0, 0.0]), valid=[True, False])
    >>> {k: round(float(v), 6) for k, v in s.items()}  # doctest: +NORMALIZE_WHITESPACE
    {'pitch mean (deg)': 2.0, 'pitch rms (deg)': 2.236068, 'roll mean (deg)': 1.0,
     'roll rms (deg)': 3.162278, 'roll max |err| (deg)': 4.0, 'invalid samples': 1.0}
    """
    dp = np.rad2deg(wrap_pi(np.asarray(pitch, dtype=float) - pitch_ref))
    dr = np.rad2deg(wrap_pi(np.asarray(roll, dtype=float) - roll_ref))
    n_invalid = 0 if valid is None else (~np.asarray(valid, dtype=bool)).sum()
    return {"pitch mean (deg)": dp.mean(), "pitch rms (deg)": rms(dp),
            "roll mean (deg)": dr.mean(), "roll rms (deg)": rms(dr),
            "roll max |err| (deg)": np.abs(dr).max(), "invalid samples": float(n_invalid)}


def table3(m_body, m_ref_body, total_nT, pitch, roll, pitch_ref, roll_ref, valid=None):
    """One column pair of Table 3 (error and percentage), so ours sits beside the paper's.

    Parameters
    ----------
    m_body, m_ref_body : array_like, shape (N, 3)
        Calibrated and reference body-frame field, nT.
    total_nT : float
        Reference total field F, nT.
    pitch, roll : array_like, shape (N,)
        Solved pitch and roll, rad.
    pitch_ref, roll_ref : array_like, shape (N,)
        Reference (turntable) pitch and roll, rad.
    valid : array_like of bool, shape (N,), optional
        Samples the solver flagged valid; only counted, every sample enters the RMS.

    Returns
    -------
    pandas.DataFrame
        Indexed by quantity (:data:`QUANTITIES`), columns ``error`` (nT or deg), ``unit`` and
        ``percent`` (% of F, or % of 90 deg); ``attrs["n_samples"]`` and
        ``attrs["n_invalid"]`` hold the counts.

    Raises
    ------
    ValueError
        As :func:`field_errors`.

    Examples
    --------
    A record 10 nT off in x and 0.9 deg off in roll:

    >>> import numpy as np
    >>> ref = np.tile([0.0, 30000.0, -40000.0], (4, 1))
    >>> zero = np.zeros(4)
    >>> df = table3(ref + [10.0, 0, 0], ref, 50000.0, zero, zero + np.deg2rad(0.9), zero, zero)
    >>> df.round(4)
              error unit  percent
    quantity
    x_field    10.0   nT     0.02
    y_field     0.0   nT     0.00
    z_field     0.0   nT     0.00
    pitch       0.0  deg     0.00
    roll        0.9  deg     1.00
    """
    f_nT, f_pct = field_errors(m_body, m_ref_body, total_nT)
    p_deg, p_pct = angle_error(pitch, pitch_ref)
    r_deg, r_pct = angle_error(roll, roll_ref)
    df = pd.DataFrame(
        {
            "error": [*f_nT, p_deg, r_deg],
            "unit": ["nT"] * 3 + ["deg"] * 2,
            "percent": [*f_pct, p_pct, r_pct],
        },
        index=pd.Index(QUANTITIES, name="quantity"),
    )
    df.attrs["n_samples"] = int(np.size(pitch))
    df.attrs["n_invalid"] = 0 if valid is None else int(np.size(valid) - np.count_nonzero(valid))
    return df


def pooled_table3(parts):
    """Table 3 of a record from the :func:`table3` of its consecutive parts, so that a long
    record can be measured a chunk at a time.

    Each RMS is pooled by sample count, ``sqrt(sum(n_i * rms_i**2) / sum(n_i))``: the RMS
    over all samples, equal to the whole record's up to round-off. One part is returned as
    it is.

    Parameters
    ----------
    parts : sequence of pandas.DataFrame
        :func:`table3` of each part, with ``attrs["n_samples"]`` and ``attrs["n_invalid"]``.

    Returns
    -------
    pandas.DataFrame
        As :func:`table3`, for the whole record.

    Raises
    ------
    ValueError
        No parts.

    Examples
    --------
    >>> import numpy as np
    >>> ref = np.tile([0.0, 30000.0, -40000.0], (4, 1))
    >>> zero = np.zeros(4)
    >>> parts = [table3(ref[:k] + [10.0 * (k == 1), 0, 0], ref[:k], 50000.0, zero[:k],
    ...                 zero[:k], zero[:k], zero[:k]) for k in (1, 3)]
    >>> float(pooled_table3(parts).loc["x_field", "error"])  # 10 nT on 1 of 4 samples
    5.0
    """
    if not len(parts):
        raise ValueError("parts: expected at least one Table 3")
    if len(parts) == 1:
        return parts[0]
    n = np.array([p.attrs["n_samples"] for p in parts], dtype=float)
    out = parts[0].copy()
    for column in ("error", "percent"):
        squares = np.stack([p[column].to_numpy(float) ** 2 for p in parts])
        out[column] = np.sqrt(n @ squares / n.sum())
    out.attrs = {"n_samples": int(n.sum()),
                 "n_invalid": int(sum(p.attrs["n_invalid"] for p in parts))}
    return out


def abstract_claims(before_pct, after_pct):
    """The abstract's derived claims recomputed from a Table 3, to check them against the print.

    "field error reduced by nearly 20 %" (mean over the three axes of before - after),
    "attitude error reduced by 14.21 %" (pitch before - after), "roll improved by 30.72 %"
    (roll before - after): differences of percentages.

    Parameters
    ----------
    before_pct, after_pct : mapping or pandas.Series
        Percentages keyed by quantity (:data:`QUANTITIES`), before and after calibration.

    Returns
    -------
    dict
        ``field_reduction_pct``, ``pitch_reduction_pct``, ``roll_reduction_pct`` (percentage
        points, float).

    Examples
    --------
    >>> before = {"x_field": 30.0, "y_field": 20.0, "z_field": 10.0, "pitch": 15.0, "roll": 40.0}
    >>> after = {"x_field": 1.0, "y_field": 2.0, "z_field": 3.0, "pitch": 1.0, "roll": 10.0}
    >>> abstract_claims(before, after)
    {'field_reduction_pct': 18.0, 'pitch_reduction_pct': 14.0, 'roll_reduction_pct': 30.0}
    """
    b, a = pd.Series(before_pct), pd.Series(after_pct)
    fields_ = ["x_field", "y_field", "z_field"]
    return {
        "field_reduction_pct": float((b[fields_] - a[fields_]).mean()),
        "pitch_reduction_pct": float(b["pitch"] - a["pitch"]),
        "roll_reduction_pct": float(b["roll"] - a["roll"]),
    }


def implied_angle_errors(field_pct, pitch_gain, roll_gain):
    """Pitch and roll errors that field errors imply to first order, to check a Table 3 row.

    The geometry ties a Table 3's angle errors to its field errors: pitch to the y (spin
    axis) field through Eq. (27), roll to the x and z fields across the spin axis through
    Eq. (28). With the field errors as percentages of F,

        pitch = (delta_y / F) * pitch_gain,
        roll  = sqrt((delta_x^2 + delta_z^2) / 2) / F * roll_gain   (rad),

    ``pitch_gain`` and ``roll_gain`` being the record's rms of
    :func:`projmag.attitude.pitch_error_gain` (1 / sin I on a level turntable) and
    :func:`projmag.attitude.roll_error_gain` (1 / sin psi). First order only: errors of
    several percent of the field are not small, and the rule then under-estimates roll.

    Parameters
    ----------
    field_pct : mapping or pandas.Series
        Field errors keyed ``x_field``, ``y_field``, ``z_field`` (:data:`QUANTITIES`), % of
        the total field F (rms); other keys are ignored.
    pitch_gain, roll_gain : float
        Pitch and roll error per unit of field error relative to F (rad per unit).

    Returns
    -------
    pitch_deg, roll_deg : float
        The implied rms pitch and roll errors, deg.

    Examples
    --------
    >>> pitch, roll = implied_angle_errors({"x_field": 3.0, "y_field": 1.0, "z_field": 4.0},
    ...                                    pitch_gain=1.0, roll_gain=1.0)
    >>> print(f"{pitch:.4f} {roll:.4f}")
    0.5730 2.0257
    """
    pitch = np.rad2deg(field_pct["y_field"] / 100 * pitch_gain)
    perp = np.sqrt((field_pct["x_field"] ** 2 + field_pct["z_field"] ** 2) / 2) / 100
    return pitch, np.rad2deg(perp * roll_gain)
