"""The paper's whole chain on one experiment: temperature fit, ellipsoid fit, attitude, Table 3.

raw --temperature.compensate--> equivalent reading at T0 --ellipsoid.apply--> m_b
m_b, yaw (turntable heading), m_n (reference field) --attitude.solve_attitude--> pitch, roll

As in the paper, the ellipsoid is fitted on the turntable record itself and the errors are
evaluated on the same record (in-sample); the temperature model comes from the chamber.
"""

from dataclasses import dataclass

import numpy as np
import pandas as pd

from projmag import attitude, frames, io, metrics, temperature
from projmag.ellipsoid import EllipsoidFit, fit_ellipsoid
from projmag.geomag import ReferenceField


@dataclass(frozen=True)
class Calibration:
    """A fitted calibration: Eq. (19) corrected = ellipsoid correction after temperature model."""

    temperature: temperature.TemperatureModel
    ellipsoid: EllipsoidFit

    def apply(self, raw, temperature_C):
        """Calibrated body field (..., 3) nT from raw readings at temperature_C."""
        return self.ellipsoid.apply(self.temperature.compensate(raw, temperature_C))


def readings(df: pd.DataFrame) -> np.ndarray:
    return df[io.FIELD_COLUMNS].to_numpy(dtype=float)


def reference_attitude(df: pd.DataFrame):
    """(yaw, pitch, roll) in radians from the record's reference columns."""
    return tuple(np.deg2rad(df[c].to_numpy(dtype=float)) for c in io.ATTITUDE_COLUMNS)


def calibrate(chamber: pd.DataFrame, turntable: pd.DataFrame, ref: ReferenceField,
              method="paper", T0=20.0, degree=2) -> Calibration:
    """Fit the temperature model on the chamber record, then the ellipsoid on the turntable."""
    temp_model = temperature.fit_temperature_model(chamber, T0=T0, degree=degree)
    compensated = temp_model.compensate(readings(turntable), turntable["temperature_C"].to_numpy())
    fit = fit_ellipsoid(compensated, method=method, reference_magnitude=ref.total_nT)
    return Calibration(temperature=temp_model, ellipsoid=fit)


def evaluate(m_body, record: pd.DataFrame, ref: ReferenceField, pitch_hint=None) -> pd.DataFrame:
    """Table 3 measures for body-field estimates ``m_body`` against the record's reference."""
    yaw, pitch_ref, roll_ref = reference_attitude(record)
    m_ref = frames.nav_to_body(ref.enu, yaw, pitch_ref, roll_ref)
    sol = attitude.solve_attitude(m_body, yaw, ref.enu, pitch_hint=pitch_hint)
    return metrics.table3(m_body, m_ref, ref.total_nT, sol.pitch, sol.roll, pitch_ref, roll_ref,
                          valid=sol.valid)


def calibrate_experiment(exp, method=None) -> Calibration:
    """:func:`calibrate` with the experiment's own settings (``method`` overrides its fit)."""
    cal = exp.calibration_settings
    return calibrate(exp.thermal_chamber, exp.turntable, exp.reference,
                     method=method or cal["ellipsoid_method"],
                     T0=cal["reference_temperature_C"], degree=cal["temperature_degree"])


def table3_before_after(exp, method=None) -> pd.DataFrame:
    """Table 3 on the turntable record: raw ("before") and calibrated ("after") readings."""
    record = exp.turntable
    before = evaluate(readings(record), record, exp.reference)
    cal = calibrate_experiment(exp, method)
    after = evaluate(cal.apply(readings(record), record["temperature_C"].to_numpy()),
                     record, exp.reference)
    return pd.concat({"before": before, "after": after}, axis=1)
