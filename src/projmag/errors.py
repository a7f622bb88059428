"""Exceptions raised for input the method cannot use."""


class CalibrationError(ValueError):
    """The data cannot support the requested calibration (too few, degenerate, not an ellipsoid)."""


class CalibrationWarning(UserWarning):
    """A fit returned a result that should not be trusted without a look (e.g. not converged)."""
