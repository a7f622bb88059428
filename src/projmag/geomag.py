"""Reference geomagnetic field, Eq. (24), from IGRF-13 (pyIGRF 0.3.3).

The paper takes the field's total intensity M', declination alpha and inclination beta from
the IGRF and writes the east-north-up components as Eq. (24). The printed components are
permuted; the consistent form (declination east positive, inclination down positive) is::

    m_n = F [cos I sin D, cos I cos D, -sin I]            (E, N, U)

IGRF-13 is defined for 1900.0-2025.0 (2020-2025 by its predicted secular variation).
pyIGRF 0.3.3 evaluates it there and, outside, prints a message and returns a placeholder
(F = 1 nT, X = Y = Z = 0). So dates before 1900 raise; dates in 2025-2030 are extrapolated
here linearly with IGRF-13's 2020-2025 secular variation (the field is linear in the
coefficients, so extrapolating X, Y, Z is extrapolating the model) and warn
(``IGRFExtrapolationWarning``); dates after 2030 raise.
"""

import datetime as _dt
import numbers
import warnings
from dataclasses import dataclass

import numpy as np
import pyIGRF

IGRF_FIRST_YEAR = 1900.0
IGRF13_LAST_YEAR = 2025.0
EXTRAPOLATION_LIMIT_YEAR = 2030.0
SOURCE_IGRF13 = "IGRF-13 (pyIGRF 0.3.3)"


class IGRFExtrapolationWarning(UserWarning):
    """The date lies after IGRF-13's validity (2025.0): the field is extrapolated."""


def field_enu(total_nT, inclination_rad, declination_rad):
    """Eq. (24), corrected: east-north-up field (..., 3) in nT.

    The print gives [M' cos(beta) cos(alpha), M' sin(beta), M' cos(beta) sin(alpha)], which
    permutes the components (see ``printed_eq24``). Declination is east positive and
    inclination down positive, so the up component is -F sin I.
    """
    f, inc, dec = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (total_nT, inclination_rad, declination_rad))
    )
    return np.stack(
        [f * np.cos(inc) * np.sin(dec), f * np.cos(inc) * np.cos(dec), -f * np.sin(inc)], -1
    )


def printed_eq24(total_nT, inclination_rad, declination_rad):
    """Eq. (24) exactly as printed (beta inclination, alpha declination); erratum demo only."""
    f, beta, alpha = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (total_nT, inclination_rad, declination_rad))
    )
    return np.stack(
        [f * np.cos(beta) * np.cos(alpha), f * np.sin(beta), f * np.cos(beta) * np.sin(alpha)], -1
    )


@dataclass(frozen=True)
class ReferenceField:
    """A reference field and where it came from; ``enu`` in nT, angles in degrees."""

    enu: np.ndarray
    total_nT: float
    inclination_deg: float
    declination_deg: float
    lat_deg: float | None
    lon_deg: float | None
    alt_m: float | None
    decimal_year: float | None
    source: str


def decimal_year(date):
    """Decimal year of a ``datetime.date``, ``datetime.datetime`` or number (returned as float).

    The fraction is the elapsed part of that calendar year (365 or 366 days); aware datetimes
    are converted to UTC first.
    """
    if isinstance(date, _dt.datetime):
        if date.tzinfo is not None:
            date = date.astimezone(_dt.UTC).replace(tzinfo=None)
        start = _dt.datetime(date.year, 1, 1)
        end = _dt.datetime(date.year + 1, 1, 1)
        return date.year + (date - start) / (end - start)
    if isinstance(date, _dt.date):
        return decimal_year(_dt.datetime(date.year, date.month, date.day))
    if isinstance(date, numbers.Real) and not isinstance(date, bool):
        year = float(date)
        if not np.isfinite(year):
            raise ValueError(f"date: expected a finite decimal year, got {date!r}")
        return year
    raise ValueError(
        f"date: expected datetime.date, datetime.datetime or a decimal year, got {date!r}"
    )


def _check_year(year, name="date"):
    if not IGRF_FIRST_YEAR <= year <= EXTRAPOLATION_LIMIT_YEAR:
        raise ValueError(
            f"{name}: IGRF-13 covers {IGRF_FIRST_YEAR}-{IGRF13_LAST_YEAR} (extrapolated here to "
            f"{EXTRAPOLATION_LIMIT_YEAR}), got {year!r}"
        )


def _warn_extrapolated(year):
    warnings.warn(
        f"date {year:.3f} is after IGRF-13's last year ({IGRF13_LAST_YEAR}): the field is "
        "extrapolated with its 2020-2025 secular variation; a newer model (IGRF-14) is better",
        IGRFExtrapolationWarning,
        stacklevel=3,
    )


def _igrf13(lat, lon, alt_km, year):
    """pyIGRF's (D, I, H, X, Y, Z, F), extrapolated linearly in X, Y, Z past 2025."""
    if year <= IGRF13_LAST_YEAR:
        return pyIGRF.igrf_value(lat, lon, alt_km, year)
    end = np.array(pyIGRF.igrf_value(lat, lon, alt_km, IGRF13_LAST_YEAR)[3:6])
    before = np.array(pyIGRF.igrf_value(lat, lon, alt_km, IGRF13_LAST_YEAR - 1.0)[3:6])
    x, y, z = end + (year - IGRF13_LAST_YEAR) * (end - before)
    h = np.hypot(x, y)
    return (np.rad2deg(np.arctan2(y, x)), np.rad2deg(np.arctan2(z, h)), h, x, y, z,
            np.sqrt(h * h + z * z))


def _check_site(lat_deg, lon_deg, alt_m):
    values = {}
    for name, value in (("lat_deg", lat_deg), ("lon_deg", lon_deg), ("alt_m", alt_m)):
        if not isinstance(value, numbers.Real) or isinstance(value, bool):
            raise ValueError(f"{name}: expected a real number, got {value!r}")
        if not np.isfinite(value):
            raise ValueError(f"{name}: expected a finite number, got {value!r}")
        values[name] = float(value)
    if abs(values["lat_deg"]) > 90.0:
        raise ValueError(
            f"lat_deg: geodetic latitude must lie in [-90, 90] degrees, got {lat_deg!r} "
            "(the paper's Table 2 swaps the labels: 119.07 is the longitude, 32.08 N the latitude)"
        )
    if not -180.0 <= values["lon_deg"] <= 360.0:
        raise ValueError(f"lon_deg: longitude must lie in [-180, 360] degrees, got {lon_deg!r}")
    return values["lat_deg"], values["lon_deg"], values["alt_m"]


def reference_field(lat_deg, lon_deg, alt_m, date):
    """IGRF-13 field at a geodetic site (degrees, metres) and date, as a ``ReferenceField``.

    ``enu`` is built from pyIGRF's X (north), Y (east), Z (down) directly: E = Y, N = X,
    U = -Z, so it does not depend on Eq. (24) at all (the tests check the two agree).
    """
    lat, lon, alt = _check_site(lat_deg, lon_deg, alt_m)
    year = decimal_year(date)
    _check_year(year)
    if year > IGRF13_LAST_YEAR:
        _warn_extrapolated(year)
    d, i, _, x, y, z, f = _igrf13(lat, lon, alt / 1000.0, year)
    return ReferenceField(
        enu=np.array([y, x, -z], dtype=float),
        total_nT=float(f),
        inclination_deg=float(i),
        declination_deg=float(d),
        lat_deg=lat,
        lon_deg=lon,
        alt_m=alt,
        decimal_year=year,
        source=SOURCE_IGRF13,
    )


def field_from_elements(total_nT, inclination_deg, declination_deg, source="printed Table 2"):
    """``ReferenceField`` from a total field and angles in degrees (e.g. the paper's Table 2)."""
    values = []
    for name, value in (
        ("total_nT", total_nT),
        ("inclination_deg", inclination_deg),
        ("declination_deg", declination_deg),
    ):
        if not isinstance(value, numbers.Real) or isinstance(value, bool) or not np.isfinite(value):
            raise ValueError(f"{name}: expected a finite real number, got {value!r}")
        values.append(float(value))
    f, inc, dec = values
    if f <= 0:
        raise ValueError(f"total_nT: expected a positive total field, got {total_nT!r}")
    if abs(inc) > 90.0:
        raise ValueError(f"inclination_deg: must lie in [-90, 90] degrees, got {inclination_deg!r}")
    return ReferenceField(
        enu=field_enu(f, np.deg2rad(inc), np.deg2rad(dec)),
        total_nT=f,
        inclination_deg=inc,
        declination_deg=dec,
        lat_deg=None,
        lon_deg=None,
        alt_m=None,
        decimal_year=None,
        source=source,
    )


def epoch_search(lat_deg, lon_deg, alt_m, years):
    """IGRF-13 F, I, D at one site over an array of decimal years (for the Table 2 check).

    Returns a dict of 1-D arrays: ``year``, ``total_nT``, ``inclination_deg``,
    ``declination_deg``. One ``IGRFExtrapolationWarning`` if any year is after 2025.0.
    """
    lat, lon, alt = _check_site(lat_deg, lon_deg, alt_m)
    years = np.atleast_1d(np.asarray(years, dtype=float))
    if years.ndim != 1 or years.size == 0 or not np.all(np.isfinite(years)):
        raise ValueError(
            f"years: expected a non-empty 1-D array of finite decimal years, got {years!r}"
        )
    _check_year(float(years.min()), "years")
    _check_year(float(years.max()), "years")
    if years.max() > IGRF13_LAST_YEAR:
        _warn_extrapolated(float(years.max()))
    values = np.array([_igrf13(lat, lon, alt / 1000.0, year) for year in years])
    return {
        "year": years,
        "total_nT": values[:, 6],
        "inclination_deg": values[:, 1],
        "declination_deg": values[:, 0],
    }
