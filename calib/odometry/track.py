"""An odometry estimate to publish as ``nav_msgs/msg/Odometry``: values and covariance layout.

Plain data, no files and no import of :mod:`calib.io`: the MCAP writer (:mod:`calib.io.mcap_io`)
imports it, so :mod:`calib.odometry` never depends on the readers. ROS stores pose and twist
covariance as 6x6 row-major matrices over ``(x, y, z, roll, pitch, yaw)`` (twist:
``vx, vy, vz, wx, wy, wz``); a planar estimate has 3x3 covariances over ``(x, y, yaw)``.
:func:`covariance_6x6` puts them in the x, y and yaw rows and columns and sets the unused diagonal
entries (z, roll, pitch) to :data:`UNUSED_VARIANCE`, as ROS's planar odometry publishers
(``diff_drive_controller``'s default ``pose_covariance_diagonal``) mark quantities they do not
estimate. A zero there would claim certainty and a -1 is the ``sensor_msgs/Imu`` convention, not
``nav_msgs/Odometry``'s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from calib.errors import InputError
from calib.types import Array

__all__ = ["BASE_FRAME", "COVARIANCE_FLOOR", "ODOM_FRAME", "ODOM_TOPIC", "PLANAR_INDEX",
           "UNUSED_VARIANCE", "OdometryTrack", "covariance_3x3", "covariance_6x6",
           "floored_covariance"]

#: Default topic, frame and child frame of an odometry track (REP-105 names).
ODOM_TOPIC = "/odom"
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"

#: Variance (m^2 or rad^2) of the 6x6 entries a planar estimate leaves out (z, roll, pitch).
UNUSED_VARIANCE = 1e6

#: Indices of x, y, yaw in ROS's 6-vector (x, y, z, roll, pitch, yaw).
PLANAR_INDEX = (0, 1, 5)

#: Smallest eigenvalue of a published 3x3 covariance (m^2, m rad, rad^2; twist per s^2): a
#: standard deviation of 10 um (10 urad). The odom frame starts exactly at the first encoder
#: sample, so the filter's pose covariance starts at zero and stays rank-deficient, with rounding
#: below zero, for the first intervals; robot_localization clamps such a matrix and fuse drops
#: the message. The floor changes nothing once the covariance has grown.
COVARIANCE_FLOOR = 1e-10


def covariance_6x6(cov3: ArrayLike) -> Array:
    """ROS 6x6 row-major covariances from planar 3x3 ones.

    Parameters
    ----------
    cov3 : array_like, shape (N, 3, 3) or (3, 3)
        Covariance over ``(x, y, yaw)`` (or ``(vx, vy, omega)``).

    Returns
    -------
    ndarray, shape (N, 36) or (36,)
        Flattened row-major 6x6 matrices; z, roll and pitch are uncorrelated with variance
        :data:`UNUSED_VARIANCE`.
    """
    c = np.asarray(cov3, dtype=float)
    if c.shape[-2:] != (3, 3) or c.ndim not in (2, 3):
        raise InputError(f"planar covariances must have shape (N, 3, 3) or (3, 3), got {c.shape}")
    single = c.ndim == 2
    c = c[None] if single else c
    out = np.zeros((c.shape[0], 6, 6))
    for k in (2, 3, 4):
        out[:, k, k] = UNUSED_VARIANCE
    idx = np.array(PLANAR_INDEX)
    out[:, idx[:, None], idx[None, :]] = c
    flat = out.reshape(c.shape[0], 36)
    return flat[0] if single else flat


def floored_covariance(cov: np.ndarray, floor: float = COVARIANCE_FLOOR) -> np.ndarray:
    """Symmetric covariances with every eigenvalue raised to at least ``floor``.

    Parameters
    ----------
    cov : ndarray, shape (N, 3, 3)
    floor : float

    Returns
    -------
    ndarray, shape (N, 3, 3)
        Positive definite: ``V max(w, floor) V^T`` of the symmetric part's ``V w V^T``.
    """
    c = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    w, v = np.linalg.eigh(c)
    low = np.any(w < floor, axis=1)
    if not np.any(low):
        return c
    wl = np.maximum(w[low], floor)
    fixed = np.einsum("nij,nj,nkj->nik", v[low], wl, v[low])
    out: np.ndarray = c.copy()
    out[low] = 0.5 * (fixed + np.swapaxes(fixed, 1, 2))  # only the matrices below the floor
    return out


def covariance_3x3(cov36: ArrayLike) -> Array:
    """Inverse of :func:`covariance_6x6`: the ``(x, y, yaw)`` block, shape (N, 3, 3) or (3, 3)."""
    c = np.asarray(cov36, dtype=float)
    single = c.ndim == 1
    m = c.reshape(-1, 6, 6)
    idx = np.array(PLANAR_INDEX)
    out = m[:, idx[:, None], idx[None, :]]
    return out[0] if single else out


@dataclass(frozen=True, init=False)
class OdometryTrack:
    """A planar odometry estimate with covariances, validated on construction.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Stamps in s, strictly increasing.
    pose : ndarray, shape (N, 3)
        ``(x, y, theta)`` in m, m, rad in ``frame_id``.
    twist : ndarray, shape (N, 3)
        Body twist ``(vx, vy, omega)`` in m/s, m/s, rad/s in ``child_frame_id``.
    pose_cov, twist_cov : ndarray, shape (N, 3, 3)
        Symmetric positive semi-definite covariances.
    topic, frame_id, child_frame_id : str
    """

    t: Array
    pose: Array
    twist: Array
    pose_cov: Array
    twist_cov: Array
    topic: str
    frame_id: str
    child_frame_id: str

    def __init__(self, t: ArrayLike, pose: ArrayLike, twist: ArrayLike, pose_cov: ArrayLike,
                 twist_cov: ArrayLike, *, topic: str = ODOM_TOPIC, frame_id: str = ODOM_FRAME,
                 child_frame_id: str = BASE_FRAME) -> None:
        tt = np.asarray(t, dtype=float)
        if tt.ndim != 1 or tt.size == 0:
            raise InputError(f"odometry stamps must have shape (N,) with N > 0, got {tt.shape}")
        n = tt.shape[0]
        arrays = {}
        for name, value, shape in (("poses", pose, (n, 3)), ("twists", twist, (n, 3)),
                                   ("pose_cov", pose_cov, (n, 3, 3)),
                                   ("twist_cov", twist_cov, (n, 3, 3))):
            a = np.asarray(value, dtype=float)
            if a.shape != shape:
                raise InputError(f"odometry {name} must have shape {shape}, got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise InputError(f"odometry {name} contain NaN or infinite values")
            arrays[name] = a
        if not np.all(np.isfinite(tt)) or np.any(np.diff(tt) <= 0):
            raise InputError("odometry stamps must be finite and strictly increasing")
        for name in ("pose_cov", "twist_cov"):
            c = arrays[name]
            scale = max(1.0, float(np.abs(c).max()))
            if not np.allclose(c, np.swapaxes(c, 1, 2), rtol=0.0, atol=1e-9 * scale):
                raise InputError(f"odometry {name} must be symmetric")
            if np.linalg.eigvalsh(c).min() < -1e-9 * scale:
                raise InputError(f"odometry {name} must be positive semi-definite")
        object.__setattr__(self, "t", tt)
        object.__setattr__(self, "pose", arrays["poses"])
        object.__setattr__(self, "twist", arrays["twists"])
        object.__setattr__(self, "pose_cov", arrays["pose_cov"])
        object.__setattr__(self, "twist_cov", arrays["twist_cov"])
        object.__setattr__(self, "topic", str(topic))
        object.__setattr__(self, "frame_id", str(frame_id))
        object.__setattr__(self, "child_frame_id", str(child_frame_id))

    def publishable(self, floor: float = COVARIANCE_FLOOR) -> OdometryTrack:
        """The track with :func:`floored_covariance` pose and twist covariances: positive
        definite, as a fusion filter needs them (the first samples' pose covariance is zero)."""
        return OdometryTrack(self.t, self.pose, self.twist,
                             floored_covariance(self.pose_cov, floor),
                             floored_covariance(self.twist_cov, floor), topic=self.topic,
                             frame_id=self.frame_id, child_frame_id=self.child_frame_id)

    def __len__(self) -> int:
        return int(self.t.shape[0])
