"""The controller's model: its wheel matrix and twist, the joint mapping from omnical's wheels,
and a robot as the controller sees it (see :mod:`calib.export` for the derivation)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from calib import se2
from calib.errors import InputError
from calib.robot import Robot
from calib.types import Array

#: The plugin name a ``controller_manager`` configuration gives as the controller's ``type``.
CONTROLLER_TYPE = "omni_wheel_drive_controller/OmniWheelDriveController"
#: How far (deg) the nominal drive directions may be from even spacing.
EVEN_SPACING_TOL_DEG = 1.0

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
