"""Motion geometry of a plan: trapezoidal segments at the wheel-speed limit, chords of the capture
volume (:func:`pattern_waypoints`) and the open runs between pose fixes (:func:`line_waypoints`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from calib.errors import InputError
from calib.robot import Robot
from calib.types import Array
from sim.plan.limits import PlanLimits, positive_duration, robot_limits
from sim.trajectories import Trajectory, waypoints


# --------------------------------------------------------------------------- segments
def _profile_time(length: Array, speed: Array, accel: float) -> Array:
    """Duration (s) of a trapezoidal (or triangular) segment from rest to rest."""
    peak = np.minimum(speed, np.sqrt(length * accel))
    return 2.0 * peak / accel + (length - peak**2 / accel) / peak


def _length_for_time(t: float, speed: float, accel: float) -> float:
    """Longest segment (m) that :func:`_profile_time` drives in ``t`` seconds."""
    if t <= 2.0 * speed / accel:
        return accel * (t / 2.0) ** 2
    return speed * (t - speed / accel)


def segment_speed(robot: Robot, body_dir_rad: float, turn_per_m: float, length_m: float,
                  max_wheel_speed_radps: float) -> float:
    """Highest cruise speed (m/s) of a segment whose peak wheel rate stays within the limit.

    During the segment the body sees the world direction of travel turn from ``body_dir_rad``
    by ``-turn_per_m * length_m``. Wheel ``i`` turns at ``v (A_i cos(a - phi_i) + s_i k)`` for
    the body direction ``a`` (``A_i, phi_i`` from the first two columns of the wheel matrix,
    ``s_i`` its third): the peak over the sweep is at its ends or where ``a = phi_i`` or
    ``phi_i + pi`` inside it, so it is exact.
    """
    w = robot.wheel_matrix()
    sweep = -turn_per_m * length_m
    lo, hi = sorted((body_dir_rad, body_dir_rad + sweep))
    amp = np.hypot(w[:, 0], w[:, 1])
    phase = np.arctan2(w[:, 1], w[:, 0])
    cands = [np.array([lo, hi])]
    for extra in (0.0, np.pi):
        c = phase + extra
        first = c + 2 * np.pi * np.ceil((lo - c) / (2 * np.pi))  # first copy at or above lo
        for m in range(math.ceil((hi - lo) / (2 * np.pi)) + 1):
            cands.append(first + 2 * np.pi * m)
    a = np.concatenate(cands)
    a = a[(a >= lo - 1e-12) & (a <= hi + 1e-12)]
    rate = np.abs(amp[None, :] * np.cos(a[:, None] - phase[None, :]) + w[None, :, 2] * turn_per_m)
    return max_wheel_speed_radps / float(np.max(rate))


def max_turn_per_m(robot: Robot) -> float:
    """Largest turn rate per metre (rad/m) whose rim acceleration stays within the linear one."""
    return 1.0 / float(np.max(robot.arm))


@dataclass(frozen=True)
class PlannedRun:
    """One run of a plan.

    Attributes
    ----------
    name : str
    waypoints : ndarray, shape (K, 4)
        Rows ``[x, y, v, omega]`` (m, m, m/s, rad/s) in the frame of the start pose.
    accel_mps2 : float
        Speed-ramp acceleration the waypoints are driven with, m/s^2.
    trajectory : Trajectory
        ``waypoints(waypoints, accel_mps2)``.
    duration_s : float
        Length of the run (the trajectory, then standing still to this time), s.
    """

    name: str
    waypoints: Array
    accel_mps2: float
    trajectory: Trajectory = field(repr=False)
    duration_s: float

    @classmethod
    def make(cls, name: str, rows: ArrayLike, accel_mps2: float,
             duration_s: float | None = None) -> PlannedRun:
        """Build a run from waypoint rows (duration: the trajectory's, or longer if given)."""
        wp = np.asarray(rows, dtype=float)
        traj = waypoints(wp, accel_mps2, name=name)
        d = traj.duration_s if duration_s is None else max(float(duration_s), traj.duration_s)
        return cls(name, wp, float(accel_mps2), traj, d)

    def reference(self, rate_hz: float = 100.0) -> tuple[Array, Array]:
        """The body poses the robot should follow, sampled at ``rate_hz`` (from 1 kHz arcs).

        Returns
        -------
        t : ndarray, shape (M,)
            ``k / rate_hz`` up to the run's duration, s.
        pose : ndarray, shape (M, 3)
            ``(x, y, theta)`` in m, m, rad, heading unwrapped.
        """
        tf, pf = self.trajectory.reference_path(1000.0)
        t = np.arange(math.floor(self.duration_s * rate_hz + 1e-9) + 1) / rate_hz
        pose = np.stack([np.interp(t, tf, pf[:, j]) for j in range(3)], axis=1)
        return t, pose


def pattern_waypoints(robot: Robot, pattern: ArrayLike, duration_s: float,
                      limits: PlanLimits, rotation_rad: float = 0.0) -> tuple[Array, float]:
    """Waypoints that repeat a pattern of chords of the extent disc for a duration.

    The robot drives from the start (the disc's centre) to a first vertex on the disc's edge at
    angle ``rotation_rad``, then from vertex to vertex: segment ``j`` uses pattern row
    ``[step_rad, turn_rad] = pattern[j mod S]``, moving on by ``step_rad`` round the edge (a chord
    of length ``2 R sin(step_rad / 2)``) while turning by ``turn_rad`` (clipped to
    :func:`max_turn_per_m` per metre), at the fastest speed the wheel-speed limit allows over
    the segment's heading sweep. Its direction in the body frame follows from the chord and the
    heading. The inscribed triangle (three steps of 120 deg) drives across each wheel of a
    120-deg robot when ``rotation_rad`` is 0; whole turns keep that. The last segment is
    shortened to end at ``duration_s``.

    Parameters
    ----------
    robot : Robot
    pattern : array_like, shape (S, 2)
        Rows ``[step_rad, turn_rad]``.
    duration_s : float
        Length of the motion, s.
    limits : PlanLimits
        ``max_extent_m`` is the disc's radius (the vertices sit at 98 % of it).
    rotation_rad : float
        Angle of the first vertex, rad (world frame of the start).

    Returns
    -------
    rows : ndarray, shape (K, 4)
        Waypoints ``[x, y, v, omega]``, the first the start ``[0, 0, 0, 0]``.
    accel_mps2 : float
        The speed-ramp acceleration (the acceleration limit).
    """
    pat = np.asarray(pattern, dtype=float)
    if pat.ndim != 2 or pat.shape[1] != 2 or pat.shape[0] < 1 or not np.all(np.isfinite(pat)):
        raise InputError(f"a pattern must have shape (S, 2) of finite numbers, got {pat.shape}")
    d = positive_duration(duration_s)
    accel = limits.max_accel_mps2
    radius = 0.98 * limits.max_extent_m
    k_max = max_turn_per_m(robot)
    pos, heading, t, angle = np.zeros(2), 0.0, 0.0, float(rotation_rad)
    rows = [[0.0, 0.0, 0.0, 0.0]]
    for j in range(100_000):
        if t >= d - 1e-6:
            break
        if j == 0:
            turn = 0.0
        else:
            step, turn = pat[(j - 1) % pat.shape[0]]
            angle += float(step)
        target = radius * np.array([math.cos(angle), math.sin(angle)])
        delta = target - pos
        length = float(np.hypot(delta[0], delta[1]))
        if length < 0.02 * radius:
            continue  # a step of (nearly) a whole turn: no chord
        k = float(np.clip(turn / length, -k_max, k_max))
        body_dir = math.atan2(delta[1], delta[0]) - heading
        v = segment_speed(robot, body_dir, k, length, limits.max_wheel_speed_radps)
        seg_t = float(_profile_time(np.array(length), np.array(v), accel))
        if t + seg_t > d:
            short = _length_for_time(d - t, v, accel)
            if short < 1e-3:
                break
            target = pos + delta * (short / length)
            length, seg_t = short, d - t
        rows.append([float(target[0]), float(target[1]), v, v * k])
        pos, heading, t = target, heading + k * length, t + seg_t
    if len(rows) < 2:
        raise InputError("the extent and duration leave no room for a motion")
    return np.array(rows), accel


def line_waypoints(robot: Robot, body_dir_rad: float, turn_frac: float, limits: PlanLimits,
                   max_run_s: float) -> tuple[Array, float]:
    """One open run from a mark: a straight line turning while it drives.

    Parameters
    ----------
    robot : Robot
    body_dir_rad : float
        Direction of travel in the body frame at the start (= world frame of the mark), rad.
    turn_frac : float
        Turn rate as a fraction of :func:`max_turn_per_m` (sign: CCW positive).
    limits : PlanLimits
        The line is ``max_extent_m`` long, or shorter to last at most ``max_run_s``.
    max_run_s : float
        Longest run, s.

    Returns
    -------
    rows : ndarray, shape (2, 4)
    accel_mps2 : float
    """
    k = float(np.clip(turn_frac, -1.0, 1.0)) * max_turn_per_m(robot)
    length = limits.max_extent_m
    v = segment_speed(robot, body_dir_rad, k, length, limits.max_wheel_speed_radps)
    accel = limits.max_accel_mps2
    if float(_profile_time(np.array(length), np.array(v), accel)) > max_run_s:
        length = _length_for_time(max_run_s, v, accel)
    end = length * np.array([math.cos(body_dir_rad), math.sin(body_dir_rad)])
    return np.array([[0.0, 0.0, 0.0, 0.0], [end[0], end[1], v, v * k]]), accel


def open_line_runs(robot: Robot, n: int = 8, max_extent_m: float = 4.0,
                   turn_frac: float = 0.8, max_run_s: float = 60.0) -> list[PlannedRun]:
    """A simple fixed layout of open fix runs: lines in ``n`` directions over a half turn.

    Every other line turns while it drives (``+turn_frac``, ``-turn_frac`` alternately, as a
    fraction of :func:`max_turn_per_m`); each starts and ends on a mark. The layout the tests
    and ``benchmarks/bench_fixes.py`` calibrate from start and end fixes (``omnical plan``
    searches its own).

    Parameters
    ----------
    robot : Robot
    n : int
        Number of runs.
    max_extent_m : float
        Floor size: the longest line, m.
    turn_frac : float
        Turn of the turning lines, a fraction of the most the wheels allow.
    max_run_s : float
        Longest run, s.

    Returns
    -------
    list of PlannedRun
        Named ``run_01`` ... .
    """
    lim = robot_limits(robot, max_extent_m=max_extent_m)
    runs = []
    for i in range(n):
        turn = 0.0 if i % 2 == 0 else (turn_frac if (i // 2) % 2 == 0 else -turn_frac)
        rows, acc = line_waypoints(robot, np.pi * i / n, turn, lim, max_run_s)
        runs.append(PlannedRun.make(f"run_{i + 1:02d}", rows, acc))
    return runs


