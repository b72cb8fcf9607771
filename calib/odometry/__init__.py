"""Odometry: the odometry track record and (next) the EKF that runs the calibrated model.

:mod:`calib.odometry.track` holds :class:`OdometryTrack`, the planar estimate with covariances
that :func:`calib.io.write_odometry` and :func:`calib.io.write_log` publish as
``nav_msgs/msg/Odometry``, and the 3x3 <-> ROS 6x6 covariance layout.
"""

from calib.odometry.track import (
    UNUSED_VARIANCE,
    OdometryTrack,
    covariance_3x3,
    covariance_6x6,
)

__all__ = [
    "UNUSED_VARIANCE",
    "OdometryTrack",
    "covariance_3x3",
    "covariance_6x6",
]
