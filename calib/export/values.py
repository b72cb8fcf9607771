"""The export's options (:class:`ExportOptions`), the controller's parameters and the fit's
result (:class:`ControllerFit`)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from calib.errors import InputError
from calib.export.controller import CONTROLLER_TYPE, JointMapping
from calib.robot import Calibration
from calib.ros_names import NodeKey, check_joint_name, node_key

#: Name of the controller's node (the key above ``ros__parameters``) unless told otherwise.
DEFAULT_CONTROLLER_NAME = "omni_wheel_drive_controller"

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

    @classmethod
    def for_calibration(cls, calibration: Calibration, **settings: Any) -> ExportOptions:
        """Options whose noise is the calibration's: its ``noise.slip`` and ``noise.wheel_walk``
        (no slip and no walk without a noise section); ``settings`` sets the other fields.

        Raises
        ------
        InputError
            As the constructor, for a bad setting.
        """
        noise = calibration.noise
        return cls(slip=None if noise is None else noise.slip,
                   wheel_walk=0.0 if noise is None else float(noise.wheel_walk or 0.0),
                   **settings)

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
