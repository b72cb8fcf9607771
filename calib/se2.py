"""SE(2) on arrays with a leading N axis: compose, inverse, between, exp, log, integration.

Also the planar part of a 3-D orientation: :func:`yaw_from_quaternion` and
:func:`quaternion_from_yaw`, which the log readers and writers use for ROS and TUM poses.

A pose is ``(x, y, theta)`` in metres and radians (REP-103, theta counter-clockwise). A twist or
body displacement is ``(dx, dy, dtheta)`` in the body frame of the start pose. ``exp`` turns a
body displacement into the pose reached by driving it with constant body twist for one sample:
the exact arc, not an Euler step. Every function accepts one pose of shape ``(3,)`` or a stack of
shape ``(N, 3)`` and returns the same leading shape. Functions named ``*_jacobian`` return plain
partial derivatives of the output vector with respect to the input vectors (shape ``(..., 3, 3)``),
which is what the estimators chain together; they are checked against central differences.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from calib.types import Array, BoolArray

#: Below this |theta| the closed forms switch to their Taylor series.
_SMALL = 1e-4


def wrap_angle(theta: ArrayLike) -> Array:
    """Wrap angles to ``[-pi, pi)``.

    Parameters
    ----------
    theta : array_like
        Angles in rad, any shape.

    Returns
    -------
    ndarray
        The same angles in ``[-pi, pi)``, same shape.
    """
    t = np.asarray(theta, dtype=float)
    return (t + np.pi) % (2.0 * np.pi) - np.pi


def _as_poses(p: ArrayLike) -> Array:
    a = np.asarray(p, dtype=float)
    if a.shape[-1:] != (3,):
        raise ValueError(f"SE(2) values must have a last axis of length 3, got shape {a.shape}")
    return a


def _arc_ab(w: Array) -> tuple[Array, Array, BoolArray, Array, Array, Array]:
    """``A = sin(w)/w``, ``B = (1-cos(w))/w``, plus the pieces their derivatives reuse."""
    small = np.abs(w) < _SMALL
    ws = np.where(small, 1.0, w)
    s, c = np.sin(ws), np.cos(ws)
    a = np.where(small, 1.0 - w**2 / 6.0 + w**4 / 120.0, s / ws)
    b = np.where(small, w / 2.0 - w**3 / 24.0 + w**5 / 720.0, (1.0 - c) / ws)
    return a, b, small, ws, s, c


def _arc_coeffs(w: Array) -> tuple[Array, Array, Array, Array]:
    """``A = sin(w)/w``, ``B = (1-cos(w))/w`` and their derivatives dA/dw, dB/dw."""
    a, b, small, ws, s, c = _arc_ab(w)
    da = np.where(small, -w / 3.0 + w**3 / 30.0, (ws * c - s) / ws**2)
    db = np.where(small, 0.5 - w**2 / 8.0 + w**4 / 144.0, (ws * s - (1.0 - c)) / ws**2)
    return a, b, da, db


def compose(a: ArrayLike, b: ArrayLike) -> Array:
    """Pose composition ``a * b`` (b expressed in the frame of a).

    Parameters
    ----------
    a, b : array_like, shape (3,) or (N, 3)
        Poses ``(x, y, theta)``; they broadcast against each other.

    Returns
    -------
    ndarray, shape (3,) or (N, 3)
    """
    a, b = _as_poses(a), _as_poses(b)
    ca, sa = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + ca * b[..., 0] - sa * b[..., 1]
    y = a[..., 1] + sa * b[..., 0] + ca * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def inverse(a: ArrayLike) -> Array:
    """Pose inverse: ``compose(inverse(a), a)`` is the identity.

    Parameters
    ----------
    a : array_like, shape (3,) or (N, 3)

    Returns
    -------
    ndarray, shape (3,) or (N, 3)
    """
    a = _as_poses(a)
    ca, sa = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -ca * a[..., 0] - sa * a[..., 1]
    y = sa * a[..., 0] - ca * a[..., 1]
    return np.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def between(a: ArrayLike, b: ArrayLike) -> Array:
    """Relative pose ``inverse(a) * b``: b seen from a.

    Parameters
    ----------
    a, b : array_like, shape (3,) or (N, 3)

    Returns
    -------
    ndarray, shape (3,) or (N, 3)
    """
    a, b = _as_poses(a), _as_poses(b)
    ca, sa = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    return np.stack(
        [ca * dx + sa * dy, -sa * dx + ca * dy, wrap_angle(b[..., 2] - a[..., 2])], axis=-1
    )


def between_jacobian(a: ArrayLike, b: ArrayLike) -> tuple[Array, Array]:
    """Partial derivatives of :func:`between` with respect to ``a`` and ``b``.

    Returns
    -------
    (J_a, J_b) : ndarray, shape (..., 3, 3) each
    """
    a, b = _as_poses(a), _as_poses(b)
    ca, sa = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    shape = np.broadcast_shapes(a.shape, b.shape)[:-1]
    ja = np.zeros((*shape, 3, 3))
    jb = np.zeros((*shape, 3, 3))
    ja[..., 0, 0], ja[..., 0, 1], ja[..., 0, 2] = -ca, -sa, -sa * dx + ca * dy
    ja[..., 1, 0], ja[..., 1, 1], ja[..., 1, 2] = sa, -ca, -ca * dx - sa * dy
    ja[..., 2, 2] = -1.0
    jb[..., 0, 0], jb[..., 0, 1] = ca, sa
    jb[..., 1, 0], jb[..., 1, 1] = -sa, ca
    jb[..., 2, 2] = 1.0
    return ja, jb


def exp(xi: ArrayLike) -> Array:
    """Exponential map: the pose reached by a constant body twist over one unit of time.

    Parameters
    ----------
    xi : array_like, shape (3,) or (N, 3)
        Body displacement ``(dx, dy, dtheta)`` in m, m, rad.

    Returns
    -------
    ndarray, shape (3,) or (N, 3)
        Pose ``(x, y, theta)`` relative to the start; theta is ``dtheta`` wrapped.
    """
    xi = _as_poses(xi)
    a, b = _arc_ab(xi[..., 2])[:2]
    return _exp_from(xi, a, b)


def _exp_from(xi: Array, a: Array, b: Array) -> Array:
    x = a * xi[..., 0] - b * xi[..., 1]
    y = b * xi[..., 0] + a * xi[..., 1]
    return np.stack([x, y, wrap_angle(xi[..., 2])], axis=-1)


def exp_jacobian(xi: ArrayLike) -> Array:
    """Partial derivatives of :func:`exp` with respect to ``xi``, shape ``(..., 3, 3)``."""
    xi = _as_poses(xi)
    return _exp_jacobian_from(xi, *_arc_coeffs(xi[..., 2]))


def exp_with_jacobian(xi: ArrayLike) -> tuple[Array, Array]:
    """:func:`exp` and :func:`exp_jacobian` of the same ``xi``, the arc coefficients once.

    Returns ``(pose, jacobian)``: shapes ``(..., 3)`` and ``(..., 3, 3)`` for ``xi`` of shape
    ``(..., 3)`` (a body displacement, as for :func:`exp`).
    """
    xi = _as_poses(xi)
    a, b, da, db = _arc_coeffs(xi[..., 2])
    return _exp_from(xi, a, b), _exp_jacobian_from(xi, a, b, da, db)


def _exp_jacobian_from(xi: Array, a: Array, b: Array, da: Array, db: Array) -> Array:
    j = np.zeros((*xi.shape[:-1], 3, 3))
    j[..., 0, 0], j[..., 0, 1] = a, -b
    j[..., 1, 0], j[..., 1, 1] = b, a
    j[..., 0, 2] = da * xi[..., 0] - db * xi[..., 1]
    j[..., 1, 2] = db * xi[..., 0] + da * xi[..., 1]
    j[..., 2, 2] = 1.0
    return j


def _log_coeffs(t: Array) -> tuple[Array, Array]:
    """``a = (t/2) cot(t/2)`` and da/dt."""
    small = np.abs(t) < _SMALL
    h = np.where(small, 1.0, t / 2.0)
    a = np.where(small, 1.0 - t**2 / 12.0 - t**4 / 720.0, h / np.tan(h))
    da = np.where(small, -t / 6.0 - t**3 / 180.0, 0.5 * (1.0 / np.tan(h) - h / np.sin(h) ** 2))
    return a, da


def log(p: ArrayLike) -> Array:
    """Logarithm map, the inverse of :func:`exp` for ``|theta| < pi``.

    Parameters
    ----------
    p : array_like, shape (3,) or (N, 3)
        Pose; its angle is wrapped to ``[-pi, pi)`` first.

    Returns
    -------
    ndarray, shape (3,) or (N, 3)
        Body displacement ``(dx, dy, dtheta)``.
    """
    p = _as_poses(p)
    t = wrap_angle(p[..., 2])
    a, _ = _log_coeffs(t)
    h = t / 2.0
    dx = a * p[..., 0] + h * p[..., 1]
    dy = -h * p[..., 0] + a * p[..., 1]
    return np.stack([dx, dy, t], axis=-1)


def log_jacobian(p: ArrayLike) -> Array:
    """Partial derivatives of :func:`log` with respect to ``p``, shape ``(..., 3, 3)``."""
    p = _as_poses(p)
    t = wrap_angle(p[..., 2])
    a, da = _log_coeffs(t)
    h = t / 2.0
    j = np.zeros((*p.shape[:-1], 3, 3))
    j[..., 0, 0], j[..., 0, 1] = a, h
    j[..., 1, 0], j[..., 1, 1] = -h, a
    j[..., 0, 2] = da * p[..., 0] + 0.5 * p[..., 1]
    j[..., 1, 2] = -0.5 * p[..., 0] + da * p[..., 1]
    j[..., 2, 2] = 1.0
    return j


def integrate(start: ArrayLike, increments: ArrayLike) -> Array:
    """Dead-reckon a chain of body displacements from a start pose, exactly and vectorised.

    Parameters
    ----------
    start : array_like, shape (3,)
        Start pose in the world frame.
    increments : array_like, shape (N, 3)
        Body displacement of each sample, ``(dx, dy, dtheta)``.

    Returns
    -------
    ndarray, shape (N + 1, 3)
        The start pose followed by the pose after each increment (theta wrapped).
    """
    start = np.asarray(start, dtype=float).reshape(3)
    inc = np.asarray(increments, dtype=float).reshape(-1, 3)
    heading = start[2] + np.concatenate([[0.0], np.cumsum(inc[:, 2])])
    local = exp(inc)  # each increment's own translation (frame of its start)
    c, s = np.cos(heading[:-1]), np.sin(heading[:-1])
    dxw = c * local[:, 0] - s * local[:, 1]
    dyw = s * local[:, 0] + c * local[:, 1]
    out = np.empty((inc.shape[0] + 1, 3))
    out[:, 0] = start[0] + np.concatenate([[0.0], np.cumsum(dxw)])
    out[:, 1] = start[1] + np.concatenate([[0.0], np.cumsum(dyw)])
    out[:, 2] = wrap_angle(heading)
    return out


def yaw_from_quaternion(qx: float, qy: float, qz: float, qw: float) -> float:
    """Yaw of a quaternion (z-y-x Euler angles), normalised first.

    Parameters
    ----------
    qx, qy, qz, qw : float
        Quaternion components, any non-zero norm.

    Returns
    -------
    float
        Yaw in rad, in ``(-pi, pi]``.

    Raises
    ------
    ValueError
        For a zero (norm <= 1e-9) or NaN quaternion.
    """
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if not norm > 1e-9:
        raise ValueError("zero quaternion")
    qx, qy, qz, qw = qx / norm, qy / norm, qz / norm, qw / norm
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def quaternion_from_yaw(yaw: ArrayLike) -> Array:
    """Unit quaternions of pure yaw rotations.

    Parameters
    ----------
    yaw : array_like, any shape
        Angles in rad.

    Returns
    -------
    ndarray, shape ``yaw.shape + (4,)``
        ``(qx, qy, qz, qw) = (0, 0, sin(yaw / 2), cos(yaw / 2))``.
    """
    y = np.asarray(yaw, dtype=float)
    q = np.zeros((*y.shape, 4))
    q[..., 2] = np.sin(0.5 * y)
    q[..., 3] = np.cos(0.5 * y)
    return q
