"""Type aliases and the names of interchangeable parts, in one place.

As in evo's ``evo/tools/_typing.py``, every module of :mod:`calib` and :mod:`sim` takes its
array and path aliases from here instead of defining its own, and the names an option may take
(estimator, loss, model) are ``Literal`` types with the tuple of their values beside them, so
that a CLI choice list and a type check cannot drift apart.
"""

from __future__ import annotations

import os
from typing import Literal, get_args

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ESTIMATOR_CHOICES",
    "ESTIMATOR_NAMES",
    "LOSS_NAMES",
    "MODEL_CHOICES",
    "MODEL_NAMES",
    "Array",
    "BoolArray",
    "EstimatorChoice",
    "EstimatorName",
    "IntArray",
    "LossName",
    "ModelChoice",
    "ModelName",
    "PathLike",
]

#: Float64 array of any shape (shapes are given in each docstring).
Array = NDArray[np.float64]
#: Int64 array (raw tick counters, integer-nanosecond stamps).
IntArray = NDArray[np.int64]
#: Boolean mask.
BoolArray = NDArray[np.bool_]
#: Anything :class:`pathlib.Path` accepts.
PathLike = str | os.PathLike[str]

#: Calibration back ends (:data:`calib.estimate.BACKENDS`).
EstimatorName = Literal["graph", "lsq", "windowed"]
#: What ``--estimator`` / :func:`calib.estimate.calibrate` may say: a back end, or ``auto``
#: (``graph``, or ``windowed`` when the errors are correlated in time).
EstimatorChoice = Literal["auto", "graph", "lsq", "windowed"]
#: Robust losses of the estimators.
LossName = Literal["huber", "cauchy"]
#: Parameter models (CONVENTIONS section 1).
ModelName = Literal["shared", "per-wheel"]
#: What ``--model`` / :attr:`calib.estimate.EstimationOptions.model` may say: a model, or
#: ``auto`` (chosen from the data, :mod:`calib.estimate.model_select`).
ModelChoice = Literal["auto", "shared", "per-wheel"]

ESTIMATOR_NAMES: tuple[str, ...] = get_args(EstimatorName)
ESTIMATOR_CHOICES: tuple[str, ...] = get_args(EstimatorChoice)
LOSS_NAMES: tuple[str, ...] = get_args(LossName)
MODEL_NAMES: tuple[str, ...] = get_args(ModelName)
MODEL_CHOICES: tuple[str, ...] = get_args(ModelChoice)
