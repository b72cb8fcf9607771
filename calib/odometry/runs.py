"""What the odometry filter consumes from a log and what a filtered run gives back.

:func:`prepare_intervals` turns a :class:`calib.runlog.RunLog` into per-interval inputs (wheel
increments, gyro means, gaps) exactly as the streaming node forms them message by message, so
the batched path (:mod:`calib.odometry.batch`) and the node (:mod:`calib.odometry.node`) see
the same numbers. :class:`OdometryRun` is a filtered run: the track (an
:class:`calib.odometry.track.OdometryTrack`) and an :class:`OdometrySummary` of counters and
slip events.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from calib import kinematics
from calib.errors import InputError, WheelMismatchError
from calib.gyro_check import gyro_lag_problem, gyro_turn_problem
from calib.odometry.ekf import OdometryConfig
from calib.odometry.gyro import interval_rates
from calib.odometry.track import OdometryTrack
from calib.plausibility import DataWarning
from calib.runlog import RunLog
from calib.types import Array, BoolArray, IntArray

__all__ = [
    "EVENT_JOIN_INTERVALS",
    "GyroEvent",
    "Intervals",
    "OdometryRun",
    "OdometrySummary",
    "SlipEvent",
    "check_gyro",
    "check_log",
    "group_gyro_events",
    "group_slip_events",
    "intervals_of",
    "path_length",
    "prepare_intervals",
]


@dataclass(frozen=True)
class SlipEvent:
    """A stretch of encoder intervals in which the gate down-weighted one wheel.

    Attributes
    ----------
    wheel : int
        Wheel index (encoder order).
    wheel_name : str
    t_start_s, t_end_s : float
        Start of the first and end of the last gated interval, s.
    samples : int
        Number of gated intervals in it.
    max_d2 : float
        Largest gate statistic in the event (chi-square(1) scale).
    """

    wheel: int
    wheel_name: str
    t_start_s: float
    t_end_s: float
    samples: int
    max_d2: float


@dataclass(frozen=True)
class GyroEvent:
    """A stretch of encoder intervals in which the gate down-weighted the gyro.

    The wheels and the motion contradicted the gyro's mean rate there (a saturated or corrupt
    sample, a burst of them): the heading followed the wheels. The attributes are those of
    :class:`SlipEvent` without the wheel: the stretch's first start and last end (s), its
    gated intervals and its largest gate statistic (chi-square(1) scale).
    """

    t_start_s: float
    t_end_s: float
    samples: int
    max_d2: float


#: Gated intervals of one wheel at most this many intervals apart form one slip event (a burst
#: whose slip dips under the gate for a few samples, as it does when the wheel slows, stays one).
EVENT_JOIN_INTERVALS = 10


def group_slip_events(k: IntArray, wheel: IntArray, t_start: Array, t_end: Array, d2: Array,
                      wheel_names: Sequence[str]) -> tuple[SlipEvent, ...]:
    """Slip events from the gated (interval, wheel) pairs of a run.

    Gated intervals of one wheel at most :data:`EVENT_JOIN_INTERVALS` apart are one event.

    Parameters
    ----------
    k : ndarray of int, shape (G,)
        Interval index of each gated pair, non-decreasing.
    wheel : ndarray of int, shape (G,)
        Wheel index of each pair.
    t_start, t_end : ndarray, shape (G,)
        Start and end stamps of the pair's interval, s.
    d2 : ndarray, shape (G,)
        Gate statistics.
    wheel_names : sequence of str

    Returns
    -------
    tuple of SlipEvent
        Ordered by start time, then wheel.
    """
    events: list[SlipEvent] = []
    for w in np.unique(np.asarray(wheel, dtype=np.int64)):
        sel = np.flatnonzero(wheel == w)
        for idx in _stretches(np.asarray(k), sel):
            events.append(SlipEvent(int(w), str(wheel_names[int(w)]), float(t_start[idx[0]]),
                                    float(t_end[idx[-1]]), int(idx.size),
                                    float(np.max(d2[idx]))))
    events.sort(key=lambda e: (e.t_start_s, e.wheel))
    return tuple(events)


def group_gyro_events(k: IntArray, t_start: Array, t_end: Array, d2: Array
                      ) -> tuple[GyroEvent, ...]:
    """Gyro events from the intervals whose gyro reading the gate down-weighted.

    Gated intervals at most :data:`EVENT_JOIN_INTERVALS` apart are one event.

    Parameters
    ----------
    k : ndarray of int, shape (G,)
        Interval index of each gated interval, increasing.
    t_start, t_end : ndarray, shape (G,)
        Start and end stamps of those intervals, s.
    d2 : ndarray, shape (G,)
        Gate statistics.

    Returns
    -------
    tuple of GyroEvent
        Ordered by start time.
    """
    k = np.asarray(k)
    return tuple(GyroEvent(float(t_start[idx[0]]), float(t_end[idx[-1]]), int(idx.size),
                           float(np.max(d2[idx])))
                 for idx in _stretches(k, np.arange(k.size)))


def _stretches(k: IntArray, sel: IntArray) -> list[IntArray]:
    """``sel`` split where its interval indices ``k[sel]`` jump by more than the join gap."""
    if sel.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(k[sel]) > EVENT_JOIN_INTERVALS) + 1
    return [sel[part] for part in np.split(np.arange(sel.size), breaks)]


@dataclass(frozen=True)
class OdometrySummary:
    """Counters of a filtered run or of a streaming node.

    Attributes
    ----------
    messages : int
        Messages received (encoder and gyro).
    encoder, gyro : int
        Encoder and gyro messages received.
    dropped_duplicate, dropped_out_of_order : int
        Messages dropped for a stamp equal to / earlier than the previous one of their stream.
    dropped_late_gyro : int
        Gyro samples stamped at or before an encoder sample already fused.
    gyro_unused : int
        Gyro samples before the first encoder sample.
    gaps : int
        Encoder intervals longer than ``max_interval_s`` (predicted only).
    gated_samples : int
        (Interval, wheel) pairs the slip gate down-weighted.
    slip_events : tuple of SlipEvent
    gyro_gated_samples : int
        Intervals whose gyro reading the gate down-weighted.
    gyro_events : tuple of GyroEvent
    distance_m : float
        Path length of the estimated track, m.
    """

    messages: int = 0
    encoder: int = 0
    gyro: int = 0
    dropped_duplicate: int = 0
    dropped_out_of_order: int = 0
    dropped_late_gyro: int = 0
    gyro_unused: int = 0
    gaps: int = 0
    gated_samples: int = 0
    slip_events: tuple[SlipEvent, ...] = field(default=())
    gyro_gated_samples: int = 0
    gyro_events: tuple[GyroEvent, ...] = field(default=())
    distance_m: float = 0.0

    @property
    def dropped(self) -> int:
        """All dropped messages."""
        return self.dropped_duplicate + self.dropped_out_of_order + self.dropped_late_gyro


@dataclass(frozen=True)
class OdometryRun:
    """A filtered run: the track at every encoder sample and its summary."""

    track: OdometryTrack
    summary: OdometrySummary


@dataclass(frozen=True)
class Intervals:
    """Per-interval filter inputs of one run.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Encoder stamps, s.
    dphi : ndarray, shape (N - 1, n)
        Wheel angle increments, rad, positive along the drive direction.
    gyro_mean : ndarray, shape (N - 1,)
        Mean yaw rate over each interval (:func:`calib.odometry.gyro.interval_rates`), rad/s.
    gyro_spacing : ndarray, shape (N - 1,)
        Knot spacing of the gyro measurement, s; 0 where an interval has none.
    gyro_count : ndarray of int, shape (N - 1,)
        Gyro samples inside each interval.
    gap : ndarray of bool, shape (N - 1,)
        Intervals longer than the configuration's ``max_interval_s``.
    gyro_total : int
        Gyro samples in the log.
    gyro_unused : int
        Gyro samples at or before the first encoder stamp.
    """

    t: Array
    dphi: Array
    gyro_mean: Array
    gyro_spacing: Array
    gyro_count: IntArray
    gap: BoolArray
    gyro_total: int
    gyro_unused: int

    @property
    def dt(self) -> Array:
        """Interval lengths, s, shape (N - 1,)."""
        return np.diff(self.t)


def check_log(log: RunLog, config: OdometryConfig) -> RunLog:
    """The log with its wheels in the robot's order, checked for what the filter needs.

    A log without gyro samples is fine with a gyro configuration (the gyro rows are then
    absent); a log without encoder samples is not.

    Raises
    ------
    WheelMismatchError
        Wheel names or count that differ from the robot's.
    InputError
        Fewer than two encoder samples.

    Warns
    -----
    calib.plausibility.DataWarning
        With a gyro configuration, for gyro samples none of which lies within the encoders'
        span (the filter then runs on the encoders alone).
    """
    robot = config.robot
    if log.n_wheels != robot.n_wheels:
        raise WheelMismatchError(f"{log.source}: the log has {log.n_wheels} wheels "
                                 f"{list(log.wheel_names)}, the robot {robot.n_wheels} "
                                 f"{list(robot.wheel_names)}")
    if log.wheel_names != robot.wheel_names:
        log = log.select_wheels(robot.wheel_names)
    if log.enc_t.size < 2:
        raise InputError(f"{log.source}: the odometry needs at least 2 encoder samples, got "
                         f"{log.enc_t.size}")
    if config.gyro is not None and log.gyro_t.size:
        t0, t1 = float(log.enc_t[0]), float(log.enc_t[-1])
        inside = (log.gyro_t > t0) & (log.gyro_t <= t1)
        if not np.any(inside):
            warnings.warn(
                f"{log.source}: run {log.name!r}: none of its {log.gyro_t.size} gyro samples "
                f"({float(log.gyro_t[0]):.3f}-{float(log.gyro_t[-1]):.3f} s) lies within the "
                f"encoders' span ({t0:.3f}-{t1:.3f} s): the gyro is not used (another clock, "
                "or the wrong log?)", DataWarning, stacklevel=2)
    return log


#: Length (s) of the windows over which :func:`check_gyro` compares the headings.
GYRO_CHECK_WINDOW_S = 0.5


def check_gyro(log: RunLog, config: OdometryConfig, intervals: Intervals) -> None:
    """Refuse a gyro that the calibrated robot's wheels show to be wrong, naming the fault.

    The same judgement as ``omnical calibrate --gyro`` (:mod:`calib.gyro_check`), on the log
    itself: the gyro's heading change over windows of :data:`GYRO_CHECK_WINDOW_S` against the
    wheels' (upside down, degrees per second, reading nothing, the wrong scale), and its rate
    against the wheels' at other time shifts (stamps on another clock). A fault of a few samples
    (a saturated reading) passes here; the filter's gate sets it aside
    (:func:`calib.odometry.model.gate_measurements`). A gyro that measures no interval (none of
    its samples within the encoders' span: :func:`check_log` warns) is not judged.

    Parameters
    ----------
    log : RunLog
        Wheels in the robot's order (:func:`check_log`).
    config : OdometryConfig
    intervals : Intervals
        The log's intervals (:func:`intervals_of`).

    Raises
    ------
    InputError
        Naming the run and the fault.
    """
    iv = intervals
    ok = iv.gyro_spacing > 0  # intervals with a gyro measurement (never a gap)
    if config.gyro is None or not np.any(ok):
        return
    t, dt = iv.t, iv.dt
    twist = np.linalg.lstsq(config.w_matrix, (iv.dphi / dt[:, None]).T, rcond=None)[0].T
    wheel_rate: Array = np.asarray(twist[:, 2], dtype=float)
    problem = gyro_lag_problem(0.5 * (t[:-1] + t[1:])[ok], wheel_rate[ok], log.gyro_t,
                               log.gyro_z)
    if problem is None:
        window = np.floor((t[:-1] - t[0]) / GYRO_CHECK_WINDOW_S).astype(np.int64)[ok]
        size = int(window.max()) + 1
        gyro_turn = np.bincount(window, (iv.gyro_mean * dt)[ok], minlength=size).astype(float)
        wheel_turn = np.bincount(window, (wheel_rate * dt)[ok], minlength=size).astype(float)
        problem = gyro_turn_problem(gyro_turn, wheel_turn)
    if problem is not None:
        raise InputError(f"{log.source}: run {log.name!r}: {problem} (or --no-gyro)")


def prepare_intervals(log: RunLog, config: OdometryConfig) -> Intervals:
    """Per-interval inputs of a log, as the streaming node forms them, checked.

    :func:`check_log`, :func:`intervals_of`, then :func:`check_gyro` on them.

    Parameters
    ----------
    log : RunLog
    config : OdometryConfig

    Returns
    -------
    Intervals

    Raises
    ------
    WheelMismatchError, InputError
        As :func:`check_log` and :func:`check_gyro`.
    """
    log = check_log(log, config)
    iv = intervals_of(log, config)
    check_gyro(log, config, iv)
    return iv


def intervals_of(log: RunLog, config: OdometryConfig) -> Intervals:
    """Per-interval inputs of a log whose wheels are in the robot's order (:func:`check_log`).

    A gyro sample stamped ``g`` belongs to the interval ``(t[k], t[k + 1]]`` that contains it;
    the interval's gyro measurement is the mean rate of :mod:`calib.odometry.gyro`. Samples at
    or before the first encoder stamp count as unused (the last of them still anchors the first
    interval's interpolation), and so do the samples inside a gap.

    Parameters
    ----------
    log : RunLog
    config : OdometryConfig

    Returns
    -------
    Intervals
    """
    robot = config.robot
    phi = kinematics.ticks_to_angles(np.diff(log.ticks, axis=0), robot.ticks_per_rev,
                                     robot.encoder_sign)
    t = log.enc_t
    n_int = t.size - 1
    mean, spacing = np.zeros(n_int), np.zeros(n_int)
    counts = np.zeros(n_int, dtype=np.int64)
    unused = 0
    if config.gyro is not None and log.gyro_t.size:
        mean, spacing = interval_rates(t, log.gyro_t, log.gyro_z)
        k = np.searchsorted(t, log.gyro_t, side="left") - 1
        inside = (k >= 0) & (k < n_int)
        counts = np.bincount(k[inside], minlength=n_int).astype(np.int64)
        unused = int(np.count_nonzero(k < 0))
    gap = np.diff(t) > config.max_interval_s
    spacing = np.where(gap, 0.0, spacing)
    return Intervals(t, phi, mean, spacing, counts, gap, int(log.gyro_t.size), unused)


def path_length(pose: Array) -> float:
    """Length of a planar path, m (``pose`` shape (N, 3))."""
    return float(np.sum(np.hypot(np.diff(pose[:, 0]), np.diff(pose[:, 1]))))
