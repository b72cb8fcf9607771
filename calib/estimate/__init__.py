"""Estimators of the calibration: ``from calib.estimate import calibrate`` is the way in.

:func:`calibrate` prepares the runs, runs the linear initialiser and one back end, and returns a
:class:`CalibrationResult`; :class:`EstimationOptions` and :class:`NoiseModel` configure it and
:func:`cramer_rao_bound` gives the bound a scenario allows.
"""

from calib.estimate.api import ESTIMATORS, CalibrationResult, calibrate, cramer_rao_bound
from calib.estimate.problem import EstimationOptions
from calib.estimate.residuals import NoiseModel

__all__ = [
    "ESTIMATORS",
    "CalibrationResult",
    "EstimationOptions",
    "NoiseModel",
    "calibrate",
    "cramer_rao_bound",
]
