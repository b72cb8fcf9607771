"""Export a calibration to ros2_controllers' ``omni_wheel_drive_controller``.

The controller's model, read from its own source (ros-controls/ros2_controllers, snapshot
94e74de of 2026-08-18, package ``omni_wheel_drive_controller``)
---------------------------------------------------------------------------------------------
``src/omni_wheel_drive_controller_parameters.yaml`` declares ``wheel_names`` (anti-clockwise,
starting from the wheel at ``wheel_offset``), ``wheel_offset`` (rad, the first wheel's angle
from body +x), ``robot_radius`` and ``wheel_radius`` (m), and ``diagonal_covariance.pose`` /
``diagonal_covariance.twist`` (six variances each, copied to the diagonal of the published
``nav_msgs/Odometry`` covariances over x, y, z, roll, pitch, yaw).

Its wheel ``i`` (0-based, in ``wheel_names`` order) sits at the angle
``theta_i = 2 pi i / n + wheel_offset``. The inverse kinematics
(``OmniWheelDriveController::compute_and_set_wheel_velocities`` in
``src/omni_wheel_drive_controller.cpp``) commands the joint velocity

    u_i = (sin(theta_i) vx - cos(theta_i) vy - R omega) / r,

and the odometry (``Odometry::compute_robot_velocity`` in ``src/odometry.cpp``) inverts the same
matrix ``A`` with rows ``(sin theta_i, -cos theta_i, -R)``: the body twist is the least-squares
(SVD) solution of ``A (vx, vy, omega) = r u``, with ``u`` the joint velocities (or, with
``position_feedback``, the joint position differences over the update period). It integrates the
twist with the exact arc (``Odometry::integrate``; Euler below ``|dtheta| < 1e-6``).

Mapping to omnical's convention (CONVENTIONS section 1)
-------------------------------------------------------
Ours: ``w_i = (1/r_i) [cos(beta_i - alpha_i) vx + sin(beta_i - alpha_i) vy + L_i cos(alpha_i)
omega]``. Since ``sin t = -cos(t + 90 deg)`` and ``-cos t = -sin(t + 90 deg)``, the
controller's row is ``-(1/r) [cos(theta_i + 90 deg), sin(theta_i + 90 deg), R]``: our row at
zero skew with ``beta_i = theta_i + 90 deg``, ``L = R``, and the opposite sign. So

- the controller's wheel at ``theta_i`` is our wheel with ``beta_i = theta_i + 90 deg``, i.e.
  ``wheel_offset = beta_first - 90 deg``, and ``wheel_names`` lists our wheels by increasing
  ``beta`` (anti-clockwise) starting from our first wheel;
- the controller's positive joint turn drives the wheel's contact point clockwise about the
  centre (``theta_i - 90 deg``; a right-hand turn about an axle pointing away from the centre),
  ours anti-clockwise, so the controller needs ``u_i = -w_i``;
- a joint reports our angle times ``encoder_sign_i`` (its counter's sign, as in omnical's
  ``JointState`` logs), so the joints with ``encoder_sign = +1`` must be reversed for the
  controller (URDF joint axis and the hardware interface's sign), those with ``-1`` are right.

At zero skew with one radius and one arm the two models are then identical; otherwise the
controller cannot express the skews (beyond their mean, which a rotation of ``wheel_offset``
absorbs), unequal radii or unequal arms.

The fit
-------
``(wheel_offset, robot_radius, wheel_radius)`` minimise, over wheel-angle increments at the
controller's period (the calibration logs resampled, or a reference motion), the mean square of
``|v_ctrl - v_cal|^2 + L^2 (omega_ctrl - omega_cal)^2`` (``L`` the mean calibrated arm): the
mean square velocity error of the points on the wheel circle, one unit for all three axes. The
leftover is what the controller's model gets wrong against the full calibration: both models
dead-reckon the same increments and their final and mean position and heading differences are
reported, with the skew, radius and arm of every wheel that the fitted model drops.

The covariances (the controller publishes them as constants)
------------------------------------------------------------
twist
    The mean square over the samples of the controller's twist error at its update rate: the
    model error against the calibration (a bias for a given motion, counted as its mean
    square), the calibration's parameter covariance propagated through the forward kinematics
    (``J Sigma_q J^T``, averaged), tick quantisation of a position difference over one period
    (``(2 pi / ticks_per_rev)^2 / 6 / dt^2`` per wheel) and, when the calibration carries a
    noise model, its relative wheel slip (std ``slip`` per 1 ms, so ``slip sqrt(1 ms / dt)`` per
    period).
pose
    The same error sources accumulated over a horizon (default 10 s) of the samples' own motion:
    the mean square of the window pose difference between the two models, the parameter
    covariance propagated to the window pose (finite differences), the slip as a random walk and
    the quantisation of one position reading. x and y get the same (isotropic) variance because
    the heading turns body errors into both odom axes.

z, roll and pitch (which a planar controller never estimates) get :data:`UNUSED_VARIANCE`, so
no entry is zero (robot_localization clamps zero variances to 1e-9 and then trusts them). An x,
y or yaw variance that is not finite and below it, or a pose yaw sd above
:data:`MAX_POSE_YAW_STD_RAD`, is refused (:class:`~calib.errors.InputError`), not written.

The parameter file (:func:`parameter_file`)
-------------------------------------------
One node, under the controller's node key (:func:`calib.ros_names.node_key`: ``name``, or
``/namespace/name`` for a namespaced controller, or ``/**/name``), whose ``ros__parameters``
hold ``type`` (:data:`CONTROLLER_TYPE`, which ``ros2 control load_controller NAME FILE`` and the
spawner read from the file; without it ``controller_manager`` says "The 'type' param was not
defined") and the controller's parameters, written by the YAML serializer. Above them, ``#``
comment lines with every non-printable character escaped: the source, the node key and how the
tools find it, the ``update_rate`` assumed (``--rate-hz``), the joints to reverse, the leftover
and the warnings. Wheel names must be relative ROS names (:func:`calib.ros_names.check_joint_name`).
When the fitted controller misses the calibrated velocity by more than
:data:`LEFTOVER_WARN_FRACTION` of the speed (RMS over the motions), the fit warns in words.

The package, one concern a module: :mod:`~calib.export.controller` (the controller's model and
the joint mapping), :mod:`~calib.export.motions` (the motions fitted over),
:mod:`~calib.export.values` (options, parameters, the fit's result), :mod:`~calib.export.fit`
(the fit and its covariances), :mod:`~calib.export.parameter_file` (the file) and
:mod:`~calib.export.targets` (export targets and :func:`export`).
"""

from __future__ import annotations

from calib.export.controller import (
    CONTROLLER_TYPE,
    JointMapping,
    controller_robot,
    controller_twist,
    controller_wheel_matrix,
    joint_mapping,
)
from calib.export.fit import (
    LEFTOVER_WARN_FRACTION,
    MAX_POSE_YAW_STD_RAD,
    UNUSED_VARIANCE,
    fit_omni_wheel_drive,
    parameter_covariance,
)
from calib.export.motions import (
    Motion,
    motion_from_run,
    reference_motion,
)
from calib.export.parameter_file import (
    parameter_file,
)
from calib.export.targets import (
    EXPORTERS,
    TARGETS,
    Exporter,
    check_exportable,
    export,
)
from calib.export.values import (
    DEFAULT_CONTROLLER_NAME,
    ControllerFit,
    ExportOptions,
    OmniWheelDriveParams,
)

__all__ = [
    "CONTROLLER_TYPE",
    "DEFAULT_CONTROLLER_NAME",
    "EXPORTERS",
    "LEFTOVER_WARN_FRACTION",
    "MAX_POSE_YAW_STD_RAD",
    "TARGETS",
    "UNUSED_VARIANCE",
    "ControllerFit",
    "ExportOptions",
    "Exporter",
    "JointMapping",
    "Motion",
    "OmniWheelDriveParams",
    "check_exportable",
    "controller_robot",
    "controller_twist",
    "controller_wheel_matrix",
    "export",
    "fit_omni_wheel_drive",
    "joint_mapping",
    "motion_from_run",
    "parameter_covariance",
    "parameter_file",
    "reference_motion",
]
