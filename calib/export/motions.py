"""Motions the controller's fit runs over: the calibration logs resampled at the controller's
period (:func:`motion_from_run`), or a reference motion (:func:`reference_motion`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calib import kinematics
from calib.errors import InputError
from calib.robot import Robot
from calib.runlog import RunLog
from calib.types import Array


# ------------------------------------------------------------------ motions
@dataclass(frozen=True)
class Motion:
    """Wheel angle increments at the controller's update period.

    Attributes
    ----------
    name : str
    increments : ndarray, shape (N, n)
        Wheel angle increments in rad, in omnical's sign (positive along the drive direction),
        calibration wheel order.
    dt_s : float
        Update period in s.
    """

    name: str
    increments: Array
    dt_s: float


def motion_from_run(run: RunLog, robot: Robot, rate_hz: float) -> Motion:
    """A run's encoder ticks resampled at the controller's rate (linear interpolation).

    Parameters
    ----------
    run : RunLog
        Wheel columns in ``robot``'s order.
    robot : Robot
        Tick resolution and encoder signs.
    rate_hz : float
        The controller's update rate (``controller_manager`` ``update_rate``).

    Raises
    ------
    InputError
        If the run is shorter than two update periods or its wheels are not the robot's.
    """
    if tuple(run.wheel_names) != robot.wheel_names:
        raise InputError(f"{run.source}: run {run.name!r} has wheels {list(run.wheel_names)}, "
                         f"the calibration {list(robot.wheel_names)}")
    dt = 1.0 / rate_hz
    t = np.arange(run.enc_t[0], run.enc_t[-1] + 0.5 * dt, dt)
    t = t[t <= run.enc_t[-1]]
    if t.size < 3:
        raise InputError(f"{run.source}: run {run.name!r} spans {run.duration:.3g} s, less than "
                         f"two controller periods of {dt:.3g} s")
    ticks = run.ticks_at(t)
    phi = kinematics.ticks_to_angles(np.diff(ticks, axis=0), robot.ticks_per_rev,
                                     robot.encoder_sign)
    return Motion(run.name, phi, dt)


def reference_motion(robot: Robot, speed_m_s: float, yaw_rate_rad_s: float, duration_s: float,
                     rate_hz: float) -> list[Motion]:
    """Constant-twist motions for an export without logs.

    Translation at ``speed_m_s`` towards 0, 90, 180 and 270 deg, each without rotation and with
    ``+-yaw_rate_rad_s``, and rotation on the spot both ways: 14 motions of ``duration_s``,
    with the calibrated robot's wheel increments.

    Returns
    -------
    list of Motion
    """
    for name, v in (("speed", speed_m_s), ("yaw rate", yaw_rate_rad_s),
                    ("duration", duration_s), ("rate", rate_hz)):
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"the reference motion's {name} must be positive, got {v}")
    dt = 1.0 / rate_hz
    steps = max(2, round(duration_s * rate_hz))
    twists = [(speed_m_s * math.cos(a), speed_m_s * math.sin(a), s * yaw_rate_rad_s)
              for a in np.radians([0.0, 90.0, 180.0, 270.0]) for s in (0.0, 1.0, -1.0)]
    twists += [(0.0, 0.0, yaw_rate_rad_s), (0.0, 0.0, -yaw_rate_rad_s)]
    w = robot.wheel_matrix()
    return [Motion(f"reference vx={vx:+.2f} vy={vy:+.2f} omega={om:+.2f}",
                   np.tile(w @ np.array([vx, vy, om]) * dt, (steps, 1)), dt)
            for vx, vy, om in twists]
