"""Estimators of the calibration: ``from calib.estimate import calibrate`` is the way in.

:func:`calibrate` prepares the runs, runs the linear initialiser and one back end of
:data:`BACKENDS` (names in :data:`ESTIMATORS`), and returns a :class:`CalibrationResult`;
:class:`EstimationOptions` (with its :class:`SolverParams`) and :class:`NoiseModel` configure it,
a back end's :class:`Solution` is in the result, and :func:`cramer_rao_bound` gives the bound a
scenario allows.
"""

from calib.estimate.api import CalibrationResult, calibrate, cramer_rao_bound
from calib.estimate.backends import BACKENDS, ESTIMATORS, Solver
from calib.estimate.noise import NoiseModel
from calib.estimate.options import EstimationOptions, SolverParams
from calib.estimate.solution import Solution

__all__ = [
    "BACKENDS",
    "ESTIMATORS",
    "CalibrationResult",
    "EstimationOptions",
    "NoiseModel",
    "Solution",
    "Solver",
    "SolverParams",
    "calibrate",
    "cramer_rao_bound",
]
