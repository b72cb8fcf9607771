"""The seed's waypoint form: rows ``[x, y, v, omega]`` driven segment by segment with
trapezoidal speed profiles by an open-loop :class:`WaypointController`; squares and lines."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import InputError
from sim.trajectories.base import Array, Trajectory, positive


# --------------------------------------------------------------------------- waypoints
@dataclass(frozen=True, eq=False)
class WaypointController:
    """Open-loop trajectory controller for a waypoint list (seed section 4).

    Build with :meth:`from_waypoints`; call with stamps to get body twists.

    Attributes
    ----------
    start : ndarray, shape (S,)
        Start time of each segment in s (pauses follow each segment).
    length : ndarray, shape (S,)
        Segment lengths in m.
    direction : ndarray, shape (S, 2)
        Unit direction of each segment in the world frame.
    speed : ndarray, shape (S,)
        Peak speed of each segment in m/s (below ``v`` when the segment is too short to reach it).
    accel : float
        Acceleration of the speed ramps in m/s^2.
    turn_per_m : ndarray, shape (S,)
        Heading change per metre driven, ``omega / v``, in rad/m.
    heading0 : ndarray, shape (S,)
        Heading at the start of each segment in rad, relative to the start heading.
    t_acc, t_cruise : ndarray, shape (S,)
        Ramp and cruise times of each segment in s.
    """

    start: Array
    length: Array
    direction: Array
    speed: Array
    accel: float
    turn_per_m: Array
    heading0: Array
    t_acc: Array
    t_cruise: Array
    duration_s: float

    @classmethod
    def from_waypoints(cls, waypoints: ArrayLike, accel_mps2: float = 0.5,
                       pause_s: float = 0.0) -> WaypointController:
        """Plan the segments of a waypoint list.

        Parameters
        ----------
        waypoints : array_like, shape (K, 4)
            Rows ``[x, y, v, omega]`` (m, m, m/s, rad/s) in the world frame of the start; ``v``
            and ``omega`` of row ``k`` govern the segment from row ``k - 1`` to row ``k``.
        accel_mps2 : float
            Acceleration and deceleration of every segment's speed profile, m/s^2.
        pause_s : float
            Standstill after each segment in s.

        Raises
        ------
        InputError
            On a bad shape, non-finite values, a non-positive speed, or two consecutive
            waypoints at the same place (use :func:`rotation` for turning on the spot).
        """
        wp = np.asarray(waypoints, dtype=float)
        if wp.ndim != 2 or wp.shape[1] != 4 or wp.shape[0] < 2:
            raise InputError(f"waypoints must have shape (K >= 2, 4) with rows [x, y, v, omega],"
                             f" got {wp.shape}")
        if not np.all(np.isfinite(wp)):
            raise InputError("waypoints contain NaN or infinite values")
        accel = positive(accel_mps2, "waypoint acceleration accel_mps2")
        if not (math.isfinite(pause_s) and pause_s >= 0):
            raise InputError(f"pause_s must be >= 0, got {pause_s!r}")
        delta = np.diff(wp[:, :2], axis=0)
        length = np.hypot(delta[:, 0], delta[:, 1])
        if np.any(length < 1e-9):
            k = int(np.argmax(length < 1e-9))
            raise InputError(f"waypoints {k} and {k + 1} are at the same place; a waypoint list "
                             "cannot turn on the spot (use the rotation trajectory)")
        v = wp[1:, 2]
        if np.any(v <= 0):
            k = int(np.argmax(v <= 0)) + 1
            raise InputError(f"waypoint {k}: speed v must be positive, got {v[k - 1]!r} m/s")
        turn = wp[1:, 3] / v
        direction = delta / length[:, None]
        # Trapezoid (or triangle when the segment is too short to reach v).
        peak = np.minimum(v, np.sqrt(length * accel))
        t_acc = peak / accel
        t_cruise = (length - peak * t_acc) / peak
        seg_t = 2.0 * t_acc + t_cruise
        start = np.concatenate([[0.0], np.cumsum(seg_t + pause_s)[:-1]])
        heading0 = np.concatenate([[0.0], np.cumsum(turn * length)[:-1]])
        duration = float(start[-1] + seg_t[-1] + pause_s)
        return cls(start, length, direction, peak, accel, turn, heading0, t_acc,
                   np.maximum(t_cruise, 0.0), duration)

    def progress(self, t: ArrayLike) -> tuple[NDArray[np.intp], Array, Array]:
        """Segment index, distance along it (m) and speed (m/s) at stamps ``t`` (s), each (N,)."""
        tq = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(self.start, tq, side="right") - 1, 0, self.start.size - 1)
        tl = tq - self.start[k]
        ta, tc, vp, a, d_tot = self.t_acc[k], self.t_cruise[k], self.speed[k], self.accel, \
            self.length[k]
        t_end = 2.0 * ta + tc
        tl = np.clip(tl, 0.0, t_end)  # pauses: at the end of the segment, at rest
        acc = tl < ta
        dec = tl > ta + tc
        td = t_end - tl
        dist = np.where(acc, 0.5 * a * tl**2,
                        np.where(dec, d_tot - 0.5 * a * td**2, 0.5 * a * ta**2 + vp * (tl - ta)))
        speed = np.where(acc, a * tl, np.where(dec, a * td, vp))
        return k, dist, speed

    def __call__(self, t: Array) -> Array:
        k, dist, speed = self.progress(t)
        heading = self.heading0[k] + self.turn_per_m[k] * dist
        vw = self.direction[k] * speed[:, None]
        c, s = np.cos(heading), np.sin(heading)
        return np.stack([c * vw[:, 0] + s * vw[:, 1], -s * vw[:, 0] + c * vw[:, 1],
                         self.turn_per_m[k] * speed], axis=-1)


def waypoints(points: ArrayLike, accel_mps2: float = 0.5, pause_s: float = 0.0,
              name: str = "waypoints") -> Trajectory:
    """A trajectory through a list of ``[x, y, v, omega]`` waypoints (seed section 4).

    Parameters
    ----------
    points : array_like, shape (K, 4)
        See :meth:`WaypointController.from_waypoints`.
    accel_mps2 : float
        Speed ramp acceleration in m/s^2.
    pause_s : float
        Standstill after each segment in s.
    name : str
        Name of the trajectory.

    Returns
    -------
    Trajectory
    """
    ctl = WaypointController.from_waypoints(points, accel_mps2, pause_s)
    pts = np.asarray(points, dtype=float)
    return Trajectory(name, ctl.duration_s, ctl,
                      {"waypoints": pts.tolist(), "accel_mps2": float(accel_mps2),
                       "pause_s": float(pause_s)})


def square(side_m: float = 1.0, speed_mps: float = 0.3, direction: str = "ccw", laps: int = 1,
           yaw_rate_radps: float = 0.0, accel_mps2: float = 0.5,
           pause_s: float = 0.5) -> Trajectory:
    """UMBmark-style square(s), driven sideways as an omni robot can (no turns at the corners).

    Parameters
    ----------
    side_m : float
        Side length in m.
    speed_mps : float
        Cruise speed in m/s.
    direction : {"ccw", "cw", "both"}
        Counter-clockwise, clockwise, or ``laps`` of each (CCW first), as UMBmark asks.
    laps : int
        Number of laps (per direction for ``both``).
    yaw_rate_radps : float
        Yaw rate while driving (0: the heading stays fixed).
    accel_mps2, pause_s : float
        Speed ramps (m/s^2) and the standstill at each corner (s).

    Returns
    -------
    Trajectory
    """
    s = positive(side_m, "square side_m")
    if int(laps) != laps or laps < 1:
        raise InputError(f"laps must be a positive integer, got {laps!r}")
    ccw = [(s, 0.0), (s, s), (0.0, s), (0.0, 0.0)]
    cw = [(s, 0.0), (s, -s), (0.0, -s), (0.0, 0.0)]
    if direction == "ccw":
        corners = ccw * int(laps)
    elif direction == "cw":
        corners = cw * int(laps)
    elif direction == "both":
        corners = ccw * int(laps) + cw * int(laps)
    else:
        raise InputError(f"square direction must be 'ccw', 'cw' or 'both', got {direction!r}")
    v = positive(speed_mps, "square speed_mps")
    pts = [[0.0, 0.0, 0.0, 0.0]] + [[x, y, v, float(yaw_rate_radps)] for x, y in corners]
    name = "umbmark" if direction == "both" else ("square" if direction == "ccw" else "square-cw")
    traj = waypoints(pts, accel_mps2, pause_s, name)
    return Trajectory(name, traj.duration_s, traj.fn,
                      {"side_m": s, "speed_mps": v, "direction": direction, "laps": int(laps),
                       "yaw_rate_radps": float(yaw_rate_radps), "accel_mps2": float(accel_mps2),
                       "pause_s": float(pause_s)})


def line(length_m: float = 2.0, speed_mps: float = 0.3, direction_deg: float = 0.0,
         accel_mps2: float = 0.5, laps: int = 0, pause_s: float = 0.5) -> Trajectory:
    """A straight line from rest to rest (a degenerate motion: it excites little).

    With ``laps > 0`` the robot drives the line back and forth ``laps`` times (out and back is
    one lap), pausing ``pause_s`` at each end.

    Parameters
    ----------
    length_m : float
        Length in m.
    speed_mps : float
        Cruise speed in m/s.
    direction_deg : float
        Direction of travel in the body frame in deg (0: forward, 90: left).
    accel_mps2 : float
        Speed ramps in m/s^2.
    laps : int
        0: one way; otherwise the number of out-and-back laps.
    pause_s : float
        Standstill at the ends of a back-and-forth line, s.

    Returns
    -------
    Trajectory
    """
    d = positive(length_m, "line length_m")
    if int(laps) != laps or laps < 0:
        raise InputError(f"line laps must be a non-negative integer, got {laps!r}")
    h = math.radians(direction_deg)
    far = [d * math.cos(h), d * math.sin(h), speed_mps, 0.0]
    back = [0.0, 0.0, speed_mps, 0.0]
    pts = [[0.0, 0.0, 0.0, 0.0], far, *([back, far] * int(laps))[:max(2 * int(laps) - 1, 0)]]
    traj = waypoints(pts, accel_mps2, pause_s if laps else 0.0, "line")
    return Trajectory("line", traj.duration_s, traj.fn,
                      {"length_m": d, "speed_mps": float(speed_mps),
                       "direction_deg": float(direction_deg), "accel_mps2": float(accel_mps2),
                       "laps": int(laps)})
