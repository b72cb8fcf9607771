"""Checks of a robot's or a calibration's values that no single field shows.

:func:`check_uncertainty` refuses a standard deviation larger than the value it describes;
:func:`direction_condition` measures how far a robot's wheel directions are from degenerate.
The readers of :mod:`calib.robot` call both; :mod:`calib.export` checks a calibration with the
first before it fits a controller.
"""

from __future__ import annotations

import math
import re
from typing import TYPE_CHECKING

import numpy as np

from calib.errors import RobotFileError

if TYPE_CHECKING:
    from calib.robot import Calibration, Robot

__all__ = ["MAX_DIRECTION_CONDITION", "MAX_SKEW_STD_DEG", "check_uncertainty",
           "direction_condition"]

#: Largest standard deviation of a skew (deg) a calibration may state, in ``std`` or on the
#: diagonal of ``covariance``: skews are confined to +-45 deg, so a larger one says that nothing
#: is known of the skew. A radius or an arm may not have a standard deviation above its value.
MAX_SKEW_STD_DEG = 45.0

#: Condition number of the wheel directions in natural units (:func:`direction_condition`)
#: from which a robot counts as degenerate.
MAX_DIRECTION_CONDITION = 1e6


def check_uncertainty(calibration: Calibration, source: str = "<calibration>") -> None:
    """Refuse standard deviations larger than the values they describe.

    A radius or arm whose standard deviation (in ``std`` or from the diagonal of
    ``covariance``) exceeds the radius or arm itself, or a skew whose standard deviation
    exceeds :data:`MAX_SKEW_STD_DEG`, is not an uncertainty but a broken file (a covariance
    scaled by 1e8 makes a 40 mm wheel's radius uncertain by 57 mm). Covariance entries other
    than the model's ``skew_i``, ``radius[_i]`` and ``arm[_i]`` are not checked here.

    Parameters
    ----------
    calibration : Calibration
    source : str
        The file, for the message.

    Raises
    ------
    RobotFileError
        Naming the first entry at fault, its standard deviation and its bound (units m, deg).
    """
    robot = calibration.robot
    bounds = {"radius_m": robot.radius, "arm_m": robot.arm}
    for i, s in enumerate(calibration.std or ()):
        for key, sd in s.items():
            if math.isnan(sd):  # absent from the file
                continue
            what = f"{source}: wheels[{i}].std: field '{key}' is {sd:g}"
            problem = _std_problem(key, sd, float(bounds[key][i]) if key in bounds else None)
            if problem:
                raise RobotFileError(f"{what} {problem}")
    if calibration.covariance is None:
        return
    diag = np.diag(calibration.covariance)
    n = robot.n_wheels
    for name, var in zip(calibration.covariance_order, diag, strict=True):
        m = re.fullmatch(r"(skew|radius|arm)(?:_([1-9][0-9]*))?", name)
        if m is None or (m.group(2) is not None and int(m.group(2)) > n):
            continue
        key = {"skew": "skew_deg", "radius": "radius_m", "arm": "arm_m"}[m.group(1)]
        value = None
        if key in bounds:
            b = bounds[key]
            value = float(b.min() if m.group(2) is None else b[int(m.group(2)) - 1])
        sd = math.sqrt(float(var)) if var >= 0 else math.nan
        problem = _std_problem(key, sd, value)
        if problem:
            raise RobotFileError(f"{source}: covariance entry '{name}' has a standard "
                                 f"deviation of {sd:.3g} {problem}")


def _std_problem(key: str, sd: float, value: float | None) -> str | None:
    """Why ``sd`` (m or deg) cannot be the std of the wheel field ``key``, or None."""
    if key == "skew_deg":
        return (None if sd <= MAX_SKEW_STD_DEG
                else f"deg, more than the {MAX_SKEW_STD_DEG:g} deg a calibrated skew may have")
    what = key.removesuffix("_m")
    assert value is not None
    return None if sd <= value else f"m, more than the {what} itself ({value:g} m)"


def direction_condition(robot: Robot) -> float:
    """Condition number of the robot's wheel matrix in natural units.

    Row ``i`` is ``(cos(beta_i - alpha_i), sin(beta_i - alpha_i), cos(alpha_i) L_i / L)`` with
    ``L`` the mean arm: the wheel matrix with each row multiplied by its radius and the spin
    column divided by the mean arm, so the number depends on the directions alone, not on the
    size of the robot (a radius of 400 m and one of 1e-300 m give the same number).

    Returns
    -------
    float
        ``s_max / s_min`` of that (n, 3) matrix; infinite when it has rank below 3.
    """
    phi = robot.beta - robot.skew
    arm = robot.arm
    m = np.column_stack([np.cos(phi), np.sin(phi), np.cos(robot.skew) * arm / arm.mean()])
    sv = np.linalg.svd(m, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
