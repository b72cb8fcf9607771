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
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
import yaml
from numpy.typing import ArrayLike
from scipy.optimize import least_squares

from calib import __version__, kinematics, se2
from calib._typing import Array, IntArray
from calib.errors import InputError
from calib.robot import Calibration, Robot, check_uncertainty
from calib.ros_names import NodeKey, check_joint_name, comment_text, node_key
from calib.runlog import RunLog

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

#: Name of the controller's node (the key above ``ros__parameters``) unless told otherwise.
DEFAULT_CONTROLLER_NAME = "omni_wheel_drive_controller"
#: The plugin name a ``controller_manager`` configuration gives as the controller's ``type``.
CONTROLLER_TYPE = "omni_wheel_drive_controller/OmniWheelDriveController"
#: Variance written for z, roll and pitch (and their rates), which a planar robot never measures.
UNUSED_VARIANCE = 1e6
#: How far (deg) the nominal drive directions may be from even spacing.
EVEN_SPACING_TOL_DEG = 1.0
#: Largest pose yaw standard deviation the export writes (rad): beyond half a turn the heading
#: is unknown and the variance means nothing.
MAX_POSE_YAW_STD_RAD = math.pi
#: RMS velocity error of the fitted controller, as a fraction of the RMS speed, above which
#: the export warns that the controller's model cannot follow the calibration.
LEFTOVER_WARN_FRACTION = 0.05


# ------------------------------------------------------------------ the controller's model
def controller_wheel_matrix(
    n_wheels: int, wheel_offset: float, robot_radius: float, wheel_radius: float
) -> Array:
    """The controller's inverse kinematics: joint velocities ``u = M @ (vx, vy, omega)``.

    Parameters
    ----------
    n_wheels : int
    wheel_offset : float
        Angle of the first wheel from body +x in rad.
    robot_radius, wheel_radius : float
        In m.

    Returns
    -------
    ndarray, shape (n_wheels, 3)
        Rows ``(sin theta_i, -cos theta_i, -R) / r`` with ``theta_i = 2 pi i / n + offset``,
        in rad/m, rad/m, rad/rad (``compute_and_set_wheel_velocities``).
    """
    theta = 2.0 * np.pi * np.arange(n_wheels) / n_wheels + wheel_offset
    rows = np.stack([np.sin(theta), -np.cos(theta), np.full(n_wheels, -robot_radius)], axis=-1)
    return rows / wheel_radius


def controller_twist(
    wheel_offset: float, robot_radius: float, wheel_radius: float, joint_rates: ArrayLike
) -> Array:
    """The controller's forward kinematics (``Odometry::compute_robot_velocity``).

    Parameters
    ----------
    wheel_offset, robot_radius, wheel_radius : float
        As for :func:`controller_wheel_matrix`.
    joint_rates : array_like, shape (n,) or (N, n)
        Joint velocities in rad/s in the controller's sign (or joint angle increments in rad).

    Returns
    -------
    ndarray, shape (3,) or (N, 3)
        ``(vx, vy, omega)``: the least-squares solution of ``A xi = r u`` with ``A`` the rows
        ``(sin theta_i, -cos theta_i, -R)`` (a body displacement for increments).
    """
    u = np.asarray(joint_rates, dtype=float)
    a = controller_wheel_matrix(u.shape[-1], wheel_offset, robot_radius, 1.0)
    sol = np.linalg.lstsq(a, wheel_radius * u.reshape(-1, u.shape[-1]).T, rcond=None)[0]
    return np.asarray(sol.T.reshape(*u.shape[:-1], 3), dtype=np.float64)


@dataclass(frozen=True)
class JointMapping:
    """How omnical's wheels map onto the controller's joints.

    Attributes
    ----------
    order : tuple of int
        ``order[k]`` is the index (in the calibration's wheel list) of the controller's wheel
        ``k``, i.e. ``wheel_names[k]``.
    reverse : tuple of bool
        Per omnical wheel (calibration order): whether the joint must be reversed for the
        controller (``encoder_sign = +1``).
    nominal_offset_rad : float
        ``wheel_offset`` of the nominal drive directions: ``beta_first - 90 deg``.
    """

    order: tuple[int, ...]
    reverse: tuple[bool, ...]
    nominal_offset_rad: float

    def joint_sign(self) -> Array:
        """Factor from a joint's reported angle (counter sign) to the controller's sign.

        Returns
        -------
        ndarray, shape (n,)
            ``-1`` for a reversed joint, else ``+1``, in calibration order.
        """
        return np.where(np.array(self.reverse), -1.0, 1.0).astype(np.float64)

    def to_controller(self, angles: ArrayLike) -> Array:
        """Our wheel angles (or rates), shape (N, n), to the controller's joints in its order."""
        return -np.asarray(angles, dtype=float)[..., list(self.order)]


def joint_mapping(robot: Robot) -> JointMapping:
    """Order, reversal and nominal offset of the controller's joints for ``robot``.

    Raises
    ------
    InputError
        If the robot does not have three wheels, or its nominal drive directions are not evenly
        spaced (within :data:`EVEN_SPACING_TOL_DEG`).
    """
    n = robot.n_wheels
    if n != 3:
        raise InputError(
            f"the omni-wheel-drive-controller export takes three-wheeled calibrations, this one "
            f"has {n} wheels"
        )
    beta = np.degrees(robot.beta)
    rel = (beta - beta[0]) % 360.0
    order = tuple(int(i) for i in np.argsort(rel, kind="stable"))
    spacing = rel[list(order)] - 360.0 * np.arange(n) / n
    off = np.abs((spacing + 180.0) % 360.0 - 180.0)
    if np.any(off > EVEN_SPACING_TOL_DEG):
        raise InputError(
            f"omni_wheel_drive_controller assumes evenly spaced wheels; the nominal drive "
            f"directions {[round(float(b), 3) for b in beta]} deg are up to {off.max():.2f} deg "
            f"from even spacing"
        )
    reverse = tuple(w.encoder_sign == 1 for w in robot.wheels)
    offset = float(se2.wrap_angle(np.radians(beta[0] - 90.0)))
    return JointMapping(order, reverse, offset)


def controller_robot(robot: Robot, wheel_offset: float, robot_radius: float,
                     wheel_radius: float, mapping: JointMapping) -> Robot:
    """The controller's model as an omnical robot (zero skew, one radius, one arm).

    Our wheel ``order[k]`` gets ``beta = theta_k + 90 deg``; names, encoder signs and tick
    resolution stay those of ``robot``, so it reads the same logs.

    Returns
    -------
    Robot
        Its wheel matrix equals ``-controller_wheel_matrix`` (rows in our wheel order).
    """
    n = robot.n_wheels
    wheels = list(robot.wheels)
    for k, j in enumerate(mapping.order):
        beta = math.degrees(wheel_offset + 2.0 * math.pi * k / n) + 90.0
        wheels[j] = replace(wheels[j], beta_deg=beta, radius_m=wheel_radius, arm_m=robot_radius,
                            skew_deg=0.0)
    return replace(robot, name=f"{robot.name}-omni-wheel-drive-controller", wheels=tuple(wheels))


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


# ------------------------------------------------------------------ calibration uncertainty
def parameter_covariance(calibration: Calibration) -> tuple[Array, str]:
    """Covariance of the per-wheel parameters ``q = (alpha_1..n, r_1..n, L_1..n)``.

    Parameters
    ----------
    calibration : Calibration
        Its ``covariance`` (report units: skews in deg, lengths in m) over the model's
        parameter names, else its per-wheel ``std``.

    Returns
    -------
    covariance : ndarray, shape (3n, 3n)
        In rad and m.
    source : str
        ``covariance``, ``std`` or ``none`` (then zeros: a truth file from the simulator).
    """
    robot = calibration.robot
    n = robot.n_wheels
    model = kinematics.ParamModel.named(calibration.model, n)
    order = list(calibration.covariance_order)
    if calibration.covariance is not None and all(name in order for name in model.names):
        idx = [order.index(name) for name in model.names]
        scale = model.display_scale()
        cov_p = calibration.covariance[np.ix_(idx, idx)] / np.outer(scale, scale)
        return model.expansion @ cov_p @ model.expansion.T, "covariance"
    if calibration.std is not None:
        s = calibration.std
        std = np.array([math.radians(w["skew_deg"]) for w in s] + [w["radius_m"] for w in s]
                       + [w["arm_m"] for w in s])
        if np.all(np.isfinite(std)):
            return np.diag(std**2), "std"
    return np.zeros((3 * n, 3 * n)), "none"


# ------------------------------------------------------------------ the fit
@dataclass(frozen=True)
class ExportOptions:
    """Settings of the export.

    Attributes
    ----------
    controller_name : str
        The controller's node name, optionally namespaced (``/robot1/omni_controller``,
        ``/**/omni_controller``; see :func:`calib.ros_names.node_key`).
    rate_hz : float
        The controller's update rate in Hz (sets the period of the increments and the
        quantisation noise).
    horizon_s : float
        Horizon of the pose covariance in s.
    slip : float or None
        Relative wheel slip std per 1 ms (the calibration's ``noise.slip``); None leaves slip out.
    wheel_walk : float
        Additive wheel-angle random walk, rad/sqrt(s) (the calibration's ``noise.wheel_walk``;
        its part is counted with the slip's).
    reference_speed_m_s, reference_yaw_rate_rad_s : float
        The reference motion used without logs.
    """

    controller_name: str = DEFAULT_CONTROLLER_NAME
    rate_hz: float = 100.0
    horizon_s: float = 10.0
    slip: float | None = None
    reference_speed_m_s: float = 0.5
    wheel_walk: float = 0.0
    reference_yaw_rate_rad_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("rate_hz", "horizon_s", "reference_speed_m_s", "reference_yaw_rate_rad_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"{name} must be a positive number, got {v!r}")
        if self.slip is not None and not (math.isfinite(self.slip) and self.slip >= 0):
            raise InputError(f"slip must be a non-negative number, got {self.slip!r}")
        if not (math.isfinite(self.wheel_walk) and self.wheel_walk >= 0):
            raise InputError(f"wheel_walk must be a non-negative number, got {self.wheel_walk!r}")
        node_key(self.controller_name)  # raises for a name that breaks ROS's rules

    @property
    def node(self) -> NodeKey:
        """The controller's node as the parameter file addresses it."""
        return node_key(self.controller_name)


@dataclass(frozen=True)
class OmniWheelDriveParams:
    """The controller's parameters.

    Attributes
    ----------
    wheel_names : tuple of str
        Anti-clockwise from the wheel at ``wheel_offset``.
    wheel_offset_rad : float
    robot_radius_m, wheel_radius_m : float
    pose_variance, twist_variance : tuple of float
        Six variances each, over x, y, z, roll, pitch, yaw (m^2, rad^2; per s^2 for the twist).
    """

    wheel_names: tuple[str, ...]
    wheel_offset_rad: float
    robot_radius_m: float
    wheel_radius_m: float
    pose_variance: tuple[float, ...]
    twist_variance: tuple[float, ...]

    def ros_parameters(self, controller_name: str = DEFAULT_CONTROLLER_NAME) -> dict[str, Any]:
        """The ROS 2 parameter file mapping ``{key: {ros__parameters: {...}}}``.

        ``key`` is the controller's node key (:func:`calib.ros_names.node_key`: the name, or
        ``/namespace/name``); ``type`` is :data:`CONTROLLER_TYPE`, which
        ``ros2 control load_controller`` and the spawner read from the file. Every number is a
        Python float, so ROS reads each as a double.

        Raises
        ------
        InputError
            A controller name or a wheel name that breaks ROS's naming rules.
        """
        for name in self.wheel_names:
            check_joint_name(name)
        return {node_key(controller_name).key: {"ros__parameters": {
            "type": CONTROLLER_TYPE,
            "wheel_names": list(self.wheel_names),
            "wheel_offset": float(self.wheel_offset_rad),
            "robot_radius": float(self.robot_radius_m),
            "wheel_radius": float(self.wheel_radius_m),
            "diagonal_covariance": {"pose": [float(v) for v in self.pose_variance],
                                    "twist": [float(v) for v in self.twist_variance]},
        }}}


@dataclass(frozen=True)
class ControllerFit:
    """Result of :func:`fit_omni_wheel_drive`.

    Attributes
    ----------
    params : OmniWheelDriveParams
    mapping : JointMapping
    reversed_joints : tuple of str
        Joint names whose direction the robot description must reverse.
    motion_source : str
        ``logs`` or ``reference``.
    success : bool
        Whether the least-squares fit converged.
    message : str
    rms_velocity_error_m_s : float
        RMS over the samples of ``sqrt(|dv|^2 + L^2 domega^2)`` at the fitted parameters.
    rms_speed_m_s : float
        RMS of ``sqrt(|v|^2 + L^2 omega^2)`` of the calibrated model, for scale.
    dropped : tuple of dict
        Per wheel (calibration order) what the controller's model drops: ``skew_deg``,
        ``direction_residual_deg`` (drive direction error after the fitted offset),
        ``radius_residual_mm`` and ``arm_residual_mm`` (``L cos alpha`` minus ``robot_radius``).
    leftover : tuple of dict
        Per motion: ``name``, ``duration_s``, ``path_length_m``, ``final_position_m``,
        ``mean_position_m``, ``max_position_m``, ``final_heading_deg``, ``mean_heading_deg``:
        the differences of the controller's dead reckoning from the calibration's.
    leftover_summary : dict
        Means and maxima of ``leftover``.
    covariance_parts : dict
        The pose and twist variances split into ``model``, ``parameters``, ``slip`` and
        ``quantisation`` (each over x, y, yaw), plus ``parameter_source`` and ``horizon_s``.
    warnings : tuple of str
    """

    params: OmniWheelDriveParams
    mapping: JointMapping
    reversed_joints: tuple[str, ...]
    motion_source: str
    success: bool
    message: str
    rms_velocity_error_m_s: float
    rms_speed_m_s: float
    dropped: tuple[dict[str, Any], ...]
    leftover: tuple[dict[str, Any], ...]
    leftover_summary: dict[str, float]
    covariance_parts: dict[str, Any]
    warnings: tuple[str, ...] = field(default=())

    def as_dict(self, controller_name: str = DEFAULT_CONTROLLER_NAME) -> dict[str, Any]:
        """Plain mapping for ``--json``."""
        return {
            "target": "omni-wheel-drive-controller",
            "controller_type": CONTROLLER_TYPE,
            "parameters": self.params.ros_parameters(controller_name),
            "joint_order": [self.params.wheel_names[k] for k in range(len(self.mapping.order))],
            "reversed_joints": list(self.reversed_joints),
            "motion_source": self.motion_source,
            "fit": {"success": self.success, "message": self.message,
                    "rms_velocity_error_m_s": self.rms_velocity_error_m_s,
                    "rms_speed_m_s": self.rms_speed_m_s},
            "dropped": [dict(d) for d in self.dropped],
            "leftover": {"summary": dict(self.leftover_summary),
                         "motions": [dict(d) for d in self.leftover]},
            "covariance": self.covariance_parts,
            "warnings": list(self.warnings),
            "mapping": asdict(self.mapping),
        }


def parameter_file(fit: ControllerFit, controller_name: str = DEFAULT_CONTROLLER_NAME, *,
                   source: str = "", robot_name: str = "") -> str:
    """The text of the ROS 2 parameter file: a comment header, then the YAML of the parameters.

    The parameters are written by the YAML serializer; the header's lines are ``# `` comments
    whose every non-printable character (line breaks, tabs ...) is escaped
    (:func:`calib.ros_names.comment_text`), so no name or path can end a comment. The header
    says where the file came from, how ``controller_manager``'s tools find the node key, the
    ``update_rate`` the fit and the covariances assumed, the joints to reverse, the leftover
    and any warning.

    Parameters
    ----------
    fit : ControllerFit
    controller_name : str
        The controller's node name, optionally namespaced (:func:`calib.ros_names.node_key`).
    source : str, optional
        The calibration file, for the header.
    robot_name : str, optional
        The calibration's robot name, for the header.

    Returns
    -------
    str
        Parses (``yaml.safe_load``) as one mapping with exactly one key, the node key.

    Raises
    ------
    InputError
        A controller or wheel name that breaks ROS's naming rules.
    """
    node = node_key(controller_name)
    params = fit.params.ros_parameters(controller_name)
    rate = float(fit.covariance_parts["rate_hz"])
    s = fit.leftover_summary
    where = "the calibration logs" if fit.motion_source == "logs" else "a reference motion"
    origin = f" from {source}" if source else ""
    robot = f" (robot {robot_name})" if robot_name else ""
    lines = [
        f"omni_wheel_drive_controller parameters exported by omnical {__version__}{origin}"
        f"{robot}.",
        f"Node {node.key}, type {CONTROLLER_TYPE} (set below): {node.load_hint()}.",
        f"update_rate assumed: {rate:g} Hz (the controller_manager's update_rate, or this "
        f"controller's own): the fit and the covariances are for that period; export again with"
        f" --rate-hz if the controller updates at another rate.",
        "Joints to reverse for this controller (URDF joint axis and hardware interface sign): "
        + (", ".join(fit.reversed_joints) or "none"),
        f"Leftover against the full calibration on {where}: mean final position "
        f"{s['mean_final_position_m']:.4g} m (max {s['max_final_position_m']:.4g} m), mean final "
        f"heading {s['mean_final_heading_deg']:.4g} deg.",
        *(f"warning: {w}" for w in fit.warnings),
    ]
    header = "".join(f"# {comment_text(line)}\n" for line in lines)
    body = yaml.safe_dump(params, sort_keys=False, default_flow_style=None, width=100,
                          allow_unicode=False)
    text = header + body
    parsed = yaml.safe_load(text)
    if parsed != params or list(parsed) != [node.key]:  # pragma: no cover - a bug, not input
        raise AssertionError("the parameter file does not read back as its one node")
    return text


def _check_motions(motions: Sequence[Motion], n: int) -> None:
    if not motions:
        raise InputError("the export needs at least one motion (logs or a reference motion)")
    for m in motions:
        inc = np.asarray(m.increments)
        if inc.ndim != 2 or inc.shape[1] != n or inc.shape[0] < 2:
            raise InputError(f"motion {m.name!r}: increments must have shape (N >= 2, {n}), "
                             f"got {inc.shape}")
        if not np.all(np.isfinite(inc)):
            raise InputError(f"motion {m.name!r}: increments contain NaN or infinite values")
        if not (math.isfinite(m.dt_s) and m.dt_s > 0):
            raise InputError(f"motion {m.name!r}: dt_s must be positive, got {m.dt_s}")


def _windows(n_steps: int, m: int) -> tuple[IntArray, IntArray]:
    """Start and end indices of windows of ``m`` steps every ``max(1, m // 4)`` steps."""
    m = min(m, n_steps)
    starts = np.arange(0, n_steps - m + 1, max(1, m // 4), dtype=np.int64)
    return starts, starts + m


def _track(f_matrix: Array, inc: Array) -> Array:
    return se2.integrate(np.zeros(3), inc @ f_matrix.T)


def fit_omni_wheel_drive(calibration: Calibration, motions: Sequence[Motion],
                         options: ExportOptions | None = None,
                         motion_source: str = "logs") -> ControllerFit:
    """Fit the controller's model to a calibration and measure what it leaves over.

    Parameters
    ----------
    calibration : Calibration
        Three wheels, nominal drive directions evenly spaced.
    motions : sequence of Motion
        Wheel increments (logs via :func:`motion_from_run`, or :func:`reference_motion`).
    options : ExportOptions, optional
    motion_source : str
        ``logs`` or ``reference``, for the report.

    Returns
    -------
    ControllerFit

    Raises
    ------
    InputError
        For a robot the controller cannot take (see :func:`joint_mapping`) or bad motions.
    """
    opts = options or ExportOptions()
    robot = calibration.robot
    mapping = joint_mapping(robot)
    check_uncertainty(calibration)
    n = robot.n_wheels
    _check_motions(motions, n)
    warnings: list[str] = []
    w_cal = robot.wheel_matrix()
    f_cal = kinematics.forward_matrix(w_cal)
    arm = float(np.mean(robot.arm))
    weight = np.array([1.0, 1.0, arm])
    incs = [np.asarray(m.increments, dtype=float) for m in motions]
    rates = np.concatenate([inc / m.dt_s for inc, m in zip(incs, motions, strict=True)])
    xi_cal = rates @ f_cal.T
    joint = mapping.to_controller(rates)

    def residual(x: Array) -> Array:
        return ((controller_twist(x[0], x[1], x[2], joint) - xi_cal) * weight).ravel()

    x0 = np.array([mapping.nominal_offset_rad,
                   float(np.mean(robot.arm * np.cos(robot.skew))), float(np.mean(robot.radius))])
    if not np.any(rates):
        raise InputError("the motions never turn a wheel: nothing to fit the controller to")
    sol = least_squares(residual, x0, x_scale=np.array([1.0, arm, float(robot.radius.mean())]),
                        xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=200)
    offset, radius_r, wheel_r = float(se2.wrap_angle(sol.x[0])), float(sol.x[1]), float(sol.x[2])
    if not (radius_r > 0 and wheel_r > 0):
        raise InputError(f"the fit gave a non-positive robot or wheel radius ({radius_r:.4g}, "
                         f"{wheel_r:.4g} m): the calibration is not an omni-wheel drive")
    ctrl = controller_robot(robot, offset, radius_r, wheel_r, mapping)
    f_ctrl = kinematics.forward_matrix(ctrl.wheel_matrix())
    err = (rates @ f_ctrl.T - xi_cal) * weight
    rms_err = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    rms_speed = float(np.sqrt(np.mean(np.sum((xi_cal * weight) ** 2, axis=1))))
    if rms_err > LEFTOVER_WARN_FRACTION * rms_speed:
        warnings.append(
            f"the controller's model misses the calibrated velocity by "
            f"{100 * rms_err / rms_speed:.1f} % of the speed (RMS {rms_err * 1e3:.1f} mm/s of "
            f"{rms_speed * 1e3:.1f} mm/s), more than {100 * LEFTOVER_WARN_FRACTION:g} %: it "
            f"cannot express this calibration's unequal skews, radii or arms, and its odometry "
            f"and commands will be off by about that much")

    # What the model drops, wheel by wheel.
    dropped = []
    for k, j in enumerate(mapping.order):
        w = robot.wheels[j]
        direction = math.radians(w.beta_deg - w.skew_deg)
        ctrl_direction = offset + 2.0 * math.pi * k / n + math.pi / 2.0
        dropped.append((j, {
            "name": w.name, "skew_deg": w.skew_deg,
            "direction_residual_deg": math.degrees(float(se2.wrap_angle(direction
                                                                        - ctrl_direction))),
            "radius_residual_mm": (w.radius_m - wheel_r) * 1e3,
            "arm_residual_mm": (w.arm_m * math.cos(math.radians(w.skew_deg)) - radius_r) * 1e3,
        }))
    dropped.sort(key=lambda item: item[0])

    # Leftover odometry error and the window errors of the pose covariance.
    cov_q, cov_source = parameter_covariance(calibration)
    if cov_source == "none":
        warnings.append("the calibration has no covariance or std: the covariances leave the "
                        "calibration uncertainty out")
    q0 = np.concatenate([robot.skew, robot.radius, robot.arm])
    steps_q = np.concatenate([np.full(n, 1e-6), robot.radius * 1e-6, robot.arm * 1e-6])
    leftover = []
    win_model: list[Array] = []
    win_param: list[Array] = []
    win_slip: list[Array] = []
    horizon_used = 0.0
    for m, inc in zip(motions, incs, strict=True):
        cal_track = _track(f_cal, inc)
        ctrl_track = _track(f_ctrl, inc)
        cal_heading = np.concatenate([[0.0], np.cumsum(inc @ f_cal[2])])
        ctrl_heading = np.concatenate([[0.0], np.cumsum(inc @ f_ctrl[2])])
        pos = np.hypot(*(ctrl_track[:, :2] - cal_track[:, :2]).T)
        head = np.degrees(np.abs(ctrl_heading - cal_heading))
        leftover.append({
            "name": m.name, "duration_s": inc.shape[0] * m.dt_s,
            "path_length_m": float(np.sum(np.hypot(*np.diff(cal_track[:, :2], axis=0).T))),
            "final_position_m": float(pos[-1]), "mean_position_m": float(pos.mean()),
            "max_position_m": float(pos.max()), "final_heading_deg": float(head[-1]),
            "mean_heading_deg": float(head.mean()),
        })
        starts, ends = _windows(inc.shape[0], max(1, round(opts.horizon_s / m.dt_s)))
        horizon_used = max(horizon_used, float((ends[0] - starts[0]) * m.dt_s))
        rel_cal = se2.between(cal_track[starts], cal_track[ends])
        win_model.append(se2.between(rel_cal, se2.between(ctrl_track[starts], ctrl_track[ends])))
        if np.any(cov_q):
            jac = np.empty((starts.size, 3, 3 * n))
            for k in range(3 * n):
                q = q0.copy()
                q[k] += steps_q[k]
                fk = kinematics.forward_matrix(kinematics.wheel_matrix(robot.beta, q[:n],
                                                                       q[n:2 * n], q[2 * n:]))
                tk = _track(fk, inc)
                jac[:, :, k] = se2.between(rel_cal, se2.between(tk[starts], tk[ends])) / steps_q[k]
            win_param.append(np.einsum("wik,kl,wil->wi", jac, cov_q, jac))
        else:
            win_param.append(np.zeros((starts.size, 3)))
        if opts.slip or opts.wheel_walk:
            # (N, n) per-step angle variance: the slip's and the walk's
            step_var = ((opts.slip or 0.0)**2 * 1e-3 / m.dt_s) * inc**2 \
                + opts.wheel_walk**2 * m.dt_s
            disp_var = step_var @ (f_cal**2).T  # (N, 3) body displacement variance
            cum = np.concatenate([np.zeros((1, 3)), np.cumsum(disp_var, axis=0)])
            win_slip.append(cum[ends] - cum[starts])
        else:
            win_slip.append(np.zeros((starts.size, 3)))
    fp = np.array([d["final_position_m"] for d in leftover])
    fh = np.array([d["final_heading_deg"] for d in leftover])
    summary = {
        "motions": len(leftover),
        "mean_final_position_m": float(fp.mean()), "max_final_position_m": float(fp.max()),
        "mean_mean_position_m": float(np.mean([d["mean_position_m"] for d in leftover])),
        "mean_final_heading_deg": float(fh.mean()), "max_final_heading_deg": float(fh.max()),
        "mean_final_position_per_path": float(np.sum(fp) / max(
            1e-12, sum(d["path_length_m"] for d in leftover))),
    }

    # Twist variances (vx, vy, omega), averaged over the samples.
    dt_all = np.concatenate([np.full(inc.shape[0], m.dt_s) for inc, m in zip(incs, motions,
                                                                            strict=True)])
    tw_model = np.mean(((rates @ f_ctrl.T) - xi_cal) ** 2, axis=0)
    if np.any(cov_q):
        _, dxi = kinematics.forward_kinematics_jacobian(robot.beta, robot.skew, robot.radius,
                                                        robot.arm, rates)
        tw_param = np.mean(np.einsum("nik,kl,nil->ni", dxi, cov_q, dxi), axis=0)
    else:
        tw_param = np.zeros(3)
    tick = 2.0 * math.pi / robot.ticks_per_rev
    fsq = (f_ctrl**2).sum(axis=1)  # (3,): sum over wheels of F_ij^2
    tw_quant = fsq * float(np.mean(tick**2 / 6.0 / dt_all**2))
    tw_slip = (np.mean((opts.slip**2 * 1e-3 / dt_all)[:, None] * rates**2 @ (f_ctrl**2).T,
                       axis=0) if opts.slip else np.zeros(3))
    if opts.wheel_walk:  # the walk's rate noise over one period, walk^2 / dt per wheel
        tw_slip = tw_slip + float(np.mean(opts.wheel_walk**2 / dt_all)) * (f_ctrl**2).sum(axis=1)
    twist = tw_model + tw_param + tw_quant + tw_slip

    # Pose variances (x, y, yaw) after the horizon.
    wm, wp, ws = (np.concatenate(v) for v in (win_model, win_param, win_slip))
    ps_model = np.mean(wm**2, axis=0)
    ps_param = np.mean(wp, axis=0)
    ps_slip = np.mean(ws, axis=0)
    ps_quant = fsq * tick**2 / 6.0
    pose3 = ps_model + ps_param + ps_slip + ps_quant
    xy = 0.5 * (pose3[0] + pose3[1])
    big = UNUSED_VARIANCE
    params = OmniWheelDriveParams(
        wheel_names=tuple(robot.wheels[j].name for j in mapping.order),
        wheel_offset_rad=offset, robot_radius_m=radius_r, wheel_radius_m=wheel_r,
        pose_variance=(float(xy), float(xy), big, big, big, float(pose3[2])),
        twist_variance=(float(twist[0]), float(twist[1]), big, big, big, float(twist[2])),
    )

    _check_variances(params, cov_source)

    def parts(v: Array) -> list[float]:
        return [float(x) for x in v]

    cov_parts = {
        "parameter_source": cov_source, "horizon_s": horizon_used, "rate_hz": opts.rate_hz,
        "slip": opts.slip,
        "twist": {"model": parts(tw_model), "parameters": parts(tw_param),
                  "slip": parts(tw_slip), "quantisation": parts(tw_quant)},
        "pose": {"model": parts(ps_model), "parameters": parts(ps_param),
                 "slip": parts(ps_slip), "quantisation": parts(ps_quant)},
        "axes": ["x", "y", "yaw"],
    }
    if not sol.success:
        warnings.append(f"the least-squares fit did not converge: {sol.message}")
    reversed_joints = tuple(w.name for w, r in zip(robot.wheels, mapping.reverse, strict=True)
                            if r)
    return ControllerFit(
        params=params, mapping=mapping, reversed_joints=reversed_joints,
        motion_source=motion_source, success=bool(sol.success), message=str(sol.message),
        rms_velocity_error_m_s=rms_err, rms_speed_m_s=rms_speed,
        dropped=tuple(d for _, d in dropped), leftover=tuple(leftover),
        leftover_summary=summary, covariance_parts=cov_parts, warnings=tuple(warnings),
    )


def _check_variances(params: OmniWheelDriveParams, cov_source: str) -> None:
    """Refuse a pose or twist variance of x, y or yaw that is not finite and below
    :data:`UNUSED_VARIANCE` (what the file says of the axes a planar robot never measures), and
    a pose yaw standard deviation above :data:`MAX_POSE_YAW_STD_RAD` (no heading known)."""
    axes = ("x", "y", "z", "roll", "pitch", "yaw")
    why = (f"the calibration's uncertainty ({cov_source}), its slip or the horizon is too large "
           "to give the controller a covariance")
    for kind, values, units in (("pose", params.pose_variance, ("m^2", "rad^2")),
                                ("twist", params.twist_variance, ("m^2/s^2", "rad^2/s^2"))):
        for k in (0, 1, 5):
            v = values[k]
            if not (math.isfinite(v) and v < UNUSED_VARIANCE):
                unit = units[1] if k == 5 else units[0]
                raise InputError(f"the exported {kind} variance of {axes[k]} would be {v:.3g} "
                                 f"{unit}, not below the {UNUSED_VARIANCE:g} written for the axes "
                                 f"a planar robot never measures: {why}")
    yaw = params.pose_variance[5]
    if yaw > MAX_POSE_YAW_STD_RAD**2:
        raise InputError(f"the exported pose variance of yaw would be {yaw:.3g} rad^2 (sd "
                         f"{math.degrees(math.sqrt(yaw)):.0f} deg), more than a heading can be "
                         f"uncertain ({math.degrees(MAX_POSE_YAW_STD_RAD):.0f} deg sd): {why}")


def _check_omni_wheel_drive(calibration: Calibration) -> None:
    joint_mapping(calibration.robot)
    for w in calibration.robot.wheels:
        check_joint_name(w.name, "wheel name (a joint of wheel_names)")
    check_uncertainty(calibration)


def _export_omni_wheel_drive(calibration: Calibration, runs: Sequence[RunLog],
                             options: ExportOptions) -> ControllerFit:
    robot = calibration.robot
    if runs:
        motions = [motion_from_run(r, robot, options.rate_hz) for r in runs]
        return fit_omni_wheel_drive(calibration, motions, options, "logs")
    motions = reference_motion(robot, options.reference_speed_m_s,
                               options.reference_yaw_rate_rad_s, options.horizon_s,
                               options.rate_hz)
    return fit_omni_wheel_drive(calibration, motions, options, "reference")


@dataclass(frozen=True)
class Exporter:
    """An export target: a cheap check of the calibration, and the export itself."""

    check: Callable[[Calibration], None]
    run: Callable[[Calibration, Sequence[RunLog], ExportOptions], ControllerFit]


#: Export targets by name.
EXPORTERS: Mapping[str, Exporter] = {
    "omni-wheel-drive-controller": Exporter(_check_omni_wheel_drive, _export_omni_wheel_drive),
}
#: Names of the export targets.
TARGETS: tuple[str, ...] = tuple(EXPORTERS)


def check_exportable(calibration: Calibration, target: str) -> None:
    """Raise :class:`InputError` unless ``target`` exists and can take ``calibration``.

    Cheap (no logs, no fit): the command line calls it before reading any log.
    """
    if target not in EXPORTERS:
        raise InputError(f"unknown export target {target!r}: expected one of {list(TARGETS)}")
    EXPORTERS[target].check(calibration)


def export(calibration: Calibration, target: str, runs: Sequence[RunLog] = (),
           options: ExportOptions | None = None) -> ControllerFit:
    """Fit an export target's model to a calibration.

    Parameters
    ----------
    calibration : Calibration
    target : str
        One of :data:`TARGETS`.
    runs : sequence of RunLog, optional
        The calibration logs (wheels in the calibration's order); without them a reference
        motion stands in.
    options : ExportOptions, optional

    Returns
    -------
    ControllerFit

    Raises
    ------
    InputError
        For an unknown target or a calibration the target cannot take.
    """
    check_exportable(calibration, target)
    return EXPORTERS[target].run(calibration, runs, options or ExportOptions())
