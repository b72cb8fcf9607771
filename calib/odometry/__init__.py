"""Odometry: the odometry track record and (next) the EKF that runs the calibrated model."""

__all__: list[str] = []
