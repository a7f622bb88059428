"""Temperature model order by leave-one-temperature-out cross-validation (projmag.temperature)."""

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose

from projmag import frames
from projmag.errors import CalibrationError
from projmag.model import SensorErrors, apply_errors
from projmag.simulate import DEFAULT_ERRORS, chamber_positions
from projmag.temperature import (
    CrossValidation,
    TemperatureRangeWarning,
    compensation_errors,
    cross_validate,
    fit_temperature_model,
)

M_NAV = np.array([-3497.5, 32749.2, -37663.4])
TEMPS = (-40.0, -30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0)


def errors_of_degree(degree):
    base = DEFAULT_ERRORS.sensor_errors()
    scale = np.column_stack([[-2.7e-3, -2.5e-3, -2.9e-3], [4e-6, -3e-6, 5e-6],
                             [2e-7, -1.5e-7, 1e-7]])[:, :degree]
    bias = np.column_stack([[250.0, -180.0, 320.0], [25.0, -18.0, 30.0], [0.15, 0.10, -0.12],
                            [4e-3, -3e-3, 2e-3]])[:, :degree + 1]
    return SensorErrors(A=base.A, G=base.G, scale_coeffs=scale, bias_coeffs=bias)


def chamber_table(errors, temps=TEMPS, noise=0.0, seed=0):
    pos = chamber_positions(M_NAV)
    rows = []
    rng = np.random.default_rng(seed)
    for t in temps:
        for name, (yaw, pitch, roll) in pos.items():
            m_body = frames.nav_to_body(M_NAV, yaw, pitch, roll)
            raw = apply_errors(m_body, t, errors) + rng.normal(0, noise, 3)
            rows.append({"temperature_C": t, "position": name, "mx_nT": raw[0],
                         "my_nT": raw[1], "mz_nT": raw[2]})
    return pd.DataFrame(rows)


@pytest.mark.parametrize("true_degree", [1, 2, 3])
def test_noise_free_data_prefers_the_true_degree(true_degree):
    cv = cross_validate(chamber_table(errors_of_degree(true_degree)))
    assert isinstance(cv, CrossValidation)
    assert cv.best_degree == true_degree
    assert cv.rms[true_degree - 1] < 1e-6
    for lower in range(1, true_degree):
        assert cv.rms[lower - 1] > 0.1  # nT: the lower degree misses the curvature


def test_shapes_and_table():
    cv = cross_validate(chamber_table(errors_of_degree(2), noise=3.0), degrees=(1, 2))
    n = len(TEMPS) - 1  # T0 is never held out
    assert cv.errors.shape == (n, 2) and cv.per_axis.shape == (n, 2, 3) and cv.rms.shape == (2,)
    assert 20.0 not in cv.temperatures
    df = cv.table()
    assert list(df.columns) == [1, 2] and len(df) == n
    assert_allclose(cv.rms, np.sqrt((cv.errors**2).mean(axis=0)))
    assert cv.best_degree == 2
    assert 1.0 < cv.rms[1] < 10.0  # a few nT of noise, not zero


def test_fold_equals_a_manual_fit():
    table = chamber_table(errors_of_degree(2), noise=3.0, seed=1)
    cv = cross_validate(table, degrees=(2,))
    held = 50.0
    model = fit_temperature_model(table[table.temperature_C != held], degree=2)
    temps, err = compensation_errors(model, table)
    with pytest.warns(TemperatureRangeWarning):
        compensation_errors(fit_temperature_model(table[table.temperature_C != 60.0]), table)
    i = list(temps).index(held)
    expected = np.sqrt(np.mean(err[i] ** 2))
    assert cv.errors[list(cv.temperatures).index(held), 0] == pytest.approx(expected)


def test_free_fit_and_bad_input():
    table = chamber_table(errors_of_degree(1))
    assert cross_validate(table, degrees=(1, 2), anchor_reference=False).best_degree == 1
    with pytest.raises(ValueError, match="degrees"):
        cross_validate(table, degrees=(4,))
    with pytest.raises(ValueError, match="degrees"):
        cross_validate(table, degrees=())
    with pytest.raises(ValueError, match="tolerance"):
        cross_validate(table, tolerance=0.5)
    with pytest.raises(CalibrationError, match="T0"):
        cross_validate(table, T0=25.0)
    short = chamber_table(errors_of_degree(1), temps=(0.0, 20.0, 40.0))
    with pytest.raises(CalibrationError, match="needs at least"):
        cross_validate(short, degrees=(3,))
    with pytest.raises(CalibrationError, match="only T0"):
        cross_validate(chamber_table(errors_of_degree(1), temps=(20.0,)), degrees=(1,))
