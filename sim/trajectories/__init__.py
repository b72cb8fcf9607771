"""Commanded motions: the seed's waypoint form and the calibration motions.

A :class:`Trajectory` is the body twist command ``(vx, vy, omega)`` (m/s, m/s, rad/s, body frame)
as a function of time, evaluable at any stamps ``t`` of shape ``(N,)``; before ``0`` and after
``duration_s`` the command is zero (the robot stands still).

Two families build them:

- **Waypoints** (the seed's section 4): a list of rows ``[x, y, v, omega]`` in the world frame of
  the start (m, m, m/s, rad/s). The robot drives a straight segment to each waypoint at speed
  ``v`` while turning at ``omega`` (the values of a row govern the way *to* that row; those of the
  first row, the start, are unused). Each segment starts and ends at rest with a trapezoidal speed
  profile of acceleration ``accel_mps2``; the yaw rate follows the same profile scaled by
  ``omega / v``, so a segment turns the robot by exactly ``omega * length / v``. The
  :class:`WaypointController` is open loop, as in the seed: it turns the world-frame segment
  velocity into the body frame with the heading the command itself integrates.
- **Smooth motions** (exciting multi-sine, circle, pure rotation): a closed-form path in world
  coordinates of a warped time ``tau(t)`` whose rate ramps smoothly from 0 to 1 over ``ramp_s``
  at the start and back to 0 at the end, so the command starts and ends at rest with bounded
  acceleration.

Every generator that draws anything takes an ``np.random.Generator``.

The package: :mod:`~sim.trajectories.base` (the :class:`Trajectory` value),
:mod:`~sim.trajectories.waypoints` (the waypoint form, squares, lines),
:mod:`~sim.trajectories.smooth` (the smooth motions) and :mod:`~sim.trajectories.named`
(:func:`make_trajectory`).
"""

from __future__ import annotations

from sim.trajectories.base import (
    Trajectory,
)
from sim.trajectories.named import (
    TRAJECTORY_NAMES,
    make_trajectory,
)
from sim.trajectories.smooth import (
    MultiSine,
    TimeWarp,
    circle,
    exciting,
    rotation,
    still,
)
from sim.trajectories.waypoints import (
    WaypointController,
    line,
    square,
    waypoints,
)

__all__ = [
    "TRAJECTORY_NAMES",
    "MultiSine",
    "TimeWarp",
    "Trajectory",
    "WaypointController",
    "circle",
    "exciting",
    "line",
    "make_trajectory",
    "rotation",
    "square",
    "still",
    "waypoints",
]
