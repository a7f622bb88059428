"""Exceptions raised for input the method cannot use."""


class CalibrationError(ValueError):
    """The data cannot support the requested calibration (too few, degenerate, not an ellipsoid)."""
