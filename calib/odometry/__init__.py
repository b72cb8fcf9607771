"""Odometry: the odometry track record and the EKF that runs the calibrated model.

:mod:`calib.odometry.track` holds :class:`OdometryTrack`, the planar estimate with covariances
that :func:`calib.io.write_odometry` and :func:`calib.io.write_log` publish as
``nav_msgs/msg/Odometry``, and the 3x3 <-> ROS 6x6 covariance layout.

The EKF: :mod:`calib.odometry.model` (its equations), :mod:`calib.odometry.ekf` (the filterpy
filter, its frozen :class:`OdometryConfig` and :func:`make_filter`), :mod:`calib.odometry.gyro`
(the gyro's interval rate), :mod:`calib.odometry.node` (the streaming :class:`OdometryNode` and
:func:`run_odometry` over a log), :mod:`calib.odometry.batch` (:func:`run_batch`, many runs at
once) and :mod:`calib.odometry.runs` (inputs and results of a filtered run).

The names below are imported on first use (PEP 562), so that ``calib.io``, which needs only
:mod:`calib.odometry.track`, does not load the filter and filterpy with it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from calib._lazy import lazy_exports

if TYPE_CHECKING:
    from calib.odometry.batch import BatchResult, filter_batch, run_batch
    from calib.odometry.ekf import (
        GyroNoise,
        OdometryConfig,
        OdometryEKF,
        StepInfo,
        config_summary,
        make_filter,
    )
    from calib.odometry.node import EncoderSample, GyroSample, Odometry, OdometryNode, run_odometry
    from calib.odometry.noise import NoiseChoice, choose_noise
    from calib.odometry.runs import (
        Intervals,
        OdometryRun,
        OdometrySummary,
        SlipEvent,
        prepare_intervals,
    )
    from calib.odometry.track import (
        UNUSED_VARIANCE,
        OdometryTrack,
        covariance_3x3,
        covariance_6x6,
    )

__all__ = [
    "UNUSED_VARIANCE",
    "BatchResult",
    "EncoderSample",
    "GyroNoise",
    "GyroSample",
    "Intervals",
    "NoiseChoice",
    "Odometry",
    "OdometryConfig",
    "OdometryEKF",
    "OdometryNode",
    "OdometryRun",
    "OdometrySummary",
    "OdometryTrack",
    "SlipEvent",
    "StepInfo",
    "choose_noise",
    "config_summary",
    "covariance_3x3",
    "covariance_6x6",
    "filter_batch",
    "make_filter",
    "prepare_intervals",
    "run_batch",
    "run_odometry",
]

#: Where each public name lives.
_HOME = {
    **dict.fromkeys(("BatchResult", "filter_batch", "run_batch"), "batch"),
    **dict.fromkeys(("GyroNoise", "OdometryConfig", "OdometryEKF", "StepInfo", "config_summary",
                     "make_filter"), "ekf"),
    **dict.fromkeys(("EncoderSample", "GyroSample", "Odometry", "OdometryNode", "run_odometry"),
                    "node"),
    **dict.fromkeys(("NoiseChoice", "choose_noise"), "noise"),
    **dict.fromkeys(("Intervals", "OdometryRun", "OdometrySummary", "SlipEvent",
                     "prepare_intervals"), "runs"),
    **dict.fromkeys(("UNUSED_VARIANCE", "OdometryTrack", "covariance_3x3", "covariance_6x6"),
                    "track"),
}


__getattr__, __dir__ = lazy_exports(__name__, _HOME)
