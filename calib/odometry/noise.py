"""Which wheel noise the odometry filter runs with, and where it came from.

The filter's wheel noise is the calibration's estimated ``noise`` section (the relative slip and
the additive wheel walk of :mod:`calib.estimate.noise`, estimated together by ``calibrate``), a
level given by the user in its place, or the documented default when a calibration has none
(older files, or robot files): one policy for the command line and for Python users.
"""

from __future__ import annotations

from dataclasses import dataclass

from calib.odometry.ekf import OdometryConfig
from calib.robot import Calibration

__all__ = ["NoiseChoice", "choose_noise"]


@dataclass(frozen=True)
class NoiseChoice:
    """The wheel noise of the filter and where it came from.

    Attributes
    ----------
    slip_sigma : float
        Relative white wheel slip per 1 ms step.
    source : {"flag", "calibration", "default"}
        Where the slip came from.
    warning : str or None
        What to tell the user when the documented default is used.
    wheel_walk : float
        Additive wheel-angle random walk, rad/sqrt(s) (0 for a calibration written before the
        walk was estimated: its slip then carries all of the wheels' noise, as it did).
    """

    slip_sigma: float
    source: str
    warning: str | None
    wheel_walk: float = 0.0


def choose_noise(calibration: Calibration, slip: float | None, source: str,
                 wheel_walk: float | None = None) -> NoiseChoice:
    """The wheel noise: the given levels, else the calibration's ``noise``, else the default.

    Parameters
    ----------
    calibration : Calibration
    slip : float or None
        A slip level given by the user (``--slip``), replacing the calibration's.
    source : str
        The calibration's path or name, for the warning.
    wheel_walk : float or None
        A walk level given by the user (``--wheel-walk``, rad/sqrt(s)). With only ``slip``
        given, the walk is the calibration's (0 if it has none).
    """
    noise = calibration.noise
    cal_walk = float(noise.wheel_walk) if noise is not None and noise.wheel_walk else 0.0
    walk = float(wheel_walk) if wheel_walk is not None else cal_walk
    if slip is not None:
        return NoiseChoice(float(slip), "flag", None, walk)
    if noise is not None and noise.slip is not None:
        return NoiseChoice(float(noise.slip), "calibration" if wheel_walk is None else "flag",
                           None, walk)
    default = OdometryConfig.__dataclass_fields__["slip_sigma"].default
    assert isinstance(default, float)
    return NoiseChoice(default, "default",
                       f"{source} has no noise section (noise.slip); using the default slip "
                       f"{default:g} per 1 ms step (set --slip, or calibrate to estimate it)",
                       walk)
