"""The entry points of :mod:`calib.io`: read any log, write a run or an odometry estimate.

:func:`read_logs` and :func:`read_log` detect each path's format (:mod:`calib.io.detect`), call
the format's reader and fit the result to a robot (:func:`calib.io.records.fit_to_robot`);
:func:`write_log` and :func:`write_odometry` pick the writer from the format or the suffix. The
readers and writers themselves live in :mod:`calib.io.mcap_io`, :mod:`calib.io.csv_io` and
:mod:`calib.io.optiodom`.
"""

from __future__ import annotations

import hashlib
import os
import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

from numpy.typing import ArrayLike

from calib import plausibility
from calib._files import same_file
from calib._typing import PathLike
from calib.errors import InputError
from calib.io import csv_io, mcap_io, optiodom
from calib.io.counters import check_counter_bits
from calib.io.detect import detect_format
from calib.io.records import check_same_robot, fit_to_robot, order_for_robot
from calib.odometry.track import BASE_FRAME, ODOM_FRAME, ODOM_TOPIC, OdometryTrack
from calib.robot import DEFAULT_TOPICS, Robot
from calib.runlog import RunLog

__all__ = ["check_distinct", "read_log", "read_logs", "run_fingerprint", "write_log",
           "write_odometry"]


def read_logs(
    paths: PathLike | Iterable[PathLike],
    robot: Robot | None = None,
    *,
    topics: Mapping[str, str] | None = None,
    counter_bits: int | None = None,
    ground_truth: PathLike | None = None,
    check: bool = True,
    split_gaps: bool = True,
) -> list[RunLog]:
    """Read every run of one or more logs, detecting each format.

    Every run is checked for unit mistakes (:func:`calib.plausibility.check_run`: times in
    milliseconds, and with a robot ground-truth positions in millimetres, headings in degrees,
    wheel angles in degrees) and split where its ground truth (or its encoder stream) drops out
    (:func:`calib.plausibility.split_at_gaps`), each split announced as a
    :class:`calib.plausibility.DataWarning`, as are joint positions that are not whole ticks
    (:func:`calib.plausibility.data_notes`).

    Parameters
    ----------
    paths : path-like or iterable of path-like
        Logs as accepted by :func:`calib.io.detect.detect_format`. An OptiOdom session gives one
        run per run file.
    robot : Robot, optional
        Wheel names, tick resolution and topic names. Without one, MCAP joint positions are
        turned back into ticks with the resolution inferred from their quantisation step (said
        in ``meta["ticks_per_rev_source"]``).
    topics : mapping, optional
        Topic overrides with keys ``joints``, ``pose``, ``imu``; a topic named here must exist.
    counter_bits : {16, 32}, optional
        Unwrap CSV tick counters of this width.
    ground_truth : path-like, optional
        TUM trajectory for a CSV log (default: the ``.tum`` file beside ``encoders.csv``).
    check : bool
        Check the units (default); ``False`` reads the data as it is (``omnical info`` lists
        :func:`calib.plausibility.findings` as warnings instead).
    split_gaps : bool
        Split runs at gaps into parts ``NAME#1``, ``NAME#2``... (default); ``False`` keeps every
        run whole (converting a log, or odometry over the whole encoder stream).

    Returns
    -------
    list of RunLog
        Each run once: a run given twice (the same path, another path to the same file, a run
        file and its session folder, or a byte copy) is refused, since counting it twice would
        shrink the reported standard deviations by sqrt(2). Parts of a split run follow each
        other; the parts of a run too short to use are left out (said in the warning).

    Raises
    ------
    InputError
        For bad options (``counter_bits``, ``topics`` keys, a ground-truth file for a log that
        is not CSV), or a run given twice (naming both).
    RobotMismatchError
        If the robot contradicts what the log records of its robot (ticks_per_rev, OptiOdom
        geometry), a wheel turns faster than any robot, or the wheels imply far more or less
        motion than the ground truth shows (wheel angles in degrees, ticks that are angles).
    LogError
        Or a subclass (:class:`LogFormatError`, :class:`MissingTopicError`,
        :class:`TimestampError`, :class:`WheelMismatchError`) for bad input, including
        ground-truth positions in millimetres or centimetres, headings in degrees and times in
        milliseconds.
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    check_counter_bits(counter_bits)
    if topics is not None:
        unknown = set(topics) - set(DEFAULT_TOPICS)
        if unknown:
            raise InputError(f"unknown topic keys {sorted(unknown)}; expected joints, pose, imu")
    runs: list[RunLog] = []
    for path in paths:
        fmt = detect_format(path)
        if ground_truth is not None and fmt != "csv":
            raise InputError(f"{path}: a separate ground-truth file applies to CSV logs only, "
                             f"this is {fmt}")
        if fmt in ("mcap", "rosbag2"):
            runs.append(mcap_io.read_mcap(path, robot, topics=topics))
        elif fmt == "optiodom":
            fitted = [fit_to_robot(r, robot, positional=True)
                      for r in optiodom.read_optiodom(path)]
            if robot is not None:
                check_same_robot(optiodom.read_optiodom_robot(path), robot, str(path))
            runs.extend(fitted)
        else:
            run = csv_io.read_csv_run(path, counter_bits=counter_bits, ground_truth=ground_truth)
            positional = all(csv_io.POSITIONAL_COLUMN.match(n) for n in run.wheel_names)
            runs.append(fit_to_robot(run, robot, positional=positional))
    check_distinct(runs)
    if check:
        for run in runs:
            plausibility.check_run(run, robot)
        for run in runs:
            for note in plausibility.data_notes(run):
                warnings.warn(note, plausibility.DataWarning, stacklevel=2)
    if not split_gaps:
        return runs
    out: list[RunLog] = []
    for run in runs:
        parts, notes = plausibility.split_at_gaps(run)
        for note in notes:
            warnings.warn(note, plausibility.DataWarning, stacklevel=2)
        out.extend(parts)
    return out


def run_fingerprint(run: RunLog) -> str:
    """A digest of a run's data (stamps, ticks, ground truth, gyro), equal for equal runs.

    Two reads of one file, a byte copy, or the same run in another format give the same value.
    """
    h = hashlib.sha256()
    for a in (run.enc_t, run.ticks, run.gt_t, run.gt_pose, run.gyro_t, run.gyro_z):
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def check_distinct(runs: Sequence[RunLog]) -> None:
    """Every run is given once.

    Raises
    ------
    InputError
        Naming both sources of a run given twice: the same file (by any path) or the same data
        (a copy).
    """
    seen: dict[str, RunLog] = {}
    for run in runs:
        key = run_fingerprint(run)
        first = seen.setdefault(key, run)
        if first is run:
            continue
        a, b = first.source, run.source
        if a == b or same_file(a, b):
            what = f"{b}: given twice" if a == b else f"{a} and {b} are the same file"
        else:
            what = f"{a} and {b} hold the same data (a copy of one log?)"
        raise InputError(f"{what}; give each log once (a run counted twice would shrink the "
                         "reported standard deviations by sqrt(2))")


def read_log(
    path: PathLike,
    robot: Robot | None = None,
    *,
    topics: Mapping[str, str] | None = None,
    counter_bits: int | None = None,
    ground_truth: PathLike | None = None,
    check: bool = True,
    split_gaps: bool = False,
) -> RunLog:
    """Read a log that holds exactly one run; see :func:`read_logs` for the arguments.

    Unlike :func:`read_logs`, a run with gaps is kept whole by default (``split_gaps=False``).

    Returns
    -------
    RunLog

    Raises
    ------
    InputError
        If the log holds several runs (an OptiOdom session): use :func:`read_logs`.
    """
    runs = read_logs([path], robot, topics=topics, counter_bits=counter_bits,
                     ground_truth=ground_truth, check=check, split_gaps=split_gaps)
    if len(runs) != 1:
        raise InputError(f"{path}: holds {len(runs)} runs, expected one; use read_logs")
    return runs[0]


def write_log(
    path: PathLike,
    run: RunLog,
    robot: Robot | None = None,
    fmt: str | None = None,
    *,
    topics: Mapping[str, str] | None = None,
    odometry: OdometryTrack | None = None,
) -> list[Path]:
    """Write one run, whole or not at all (each file atomically).

    Parameters
    ----------
    path : path-like
        ``*.mcap`` for MCAP; a folder for CSV (``encoders.csv``, ``groundtruth.tum``,
        ``imu.csv`` if there is gyro data, ``omnical.json``).
    run : RunLog
    robot : Robot, optional
        Tick resolution (MCAP positions are ``ticks * 2pi / ticks_per_rev``), wheel order and
        topic names; without one the run's own ``ticks_per_rev`` is used.
    fmt : {"mcap", "csv"}, optional
        Default: ``mcap`` for a ``.mcap`` suffix, else ``csv``.
    topics : mapping, optional
        Topic overrides (``joints``, ``pose``, ``imu``, ``odom``) for MCAP.
    odometry : calib.odometry.OdometryTrack, optional
        An odometry estimate on the run's time base, written on ``/odom`` (MCAP only).

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    InputError
        For an unknown format, or odometry with CSV output.
    WheelMismatchError
        If the run's wheel names are not the robot's.
    """
    fmt = fmt or ("mcap" if Path(path).suffix == ".mcap" else "csv")
    if robot is not None:
        run = order_for_robot(run, robot)
    if fmt == "mcap":
        return [mcap_io.write_mcap(path, run, robot, topics=topics, odometry=odometry)]
    if fmt == "csv":
        if odometry is not None:
            raise InputError("odometry can only be written to MCAP (or with write_odometry)")
        return csv_io.write_csv_run(path, run)
    raise InputError(f"unknown output format {fmt!r}: expected 'mcap' or 'csv'")


def write_odometry(
    path: PathLike,
    t: ArrayLike,
    poses: ArrayLike,
    twists: ArrayLike,
    pose_cov: ArrayLike,
    twist_cov: ArrayLike,
    *,
    topic: str = ODOM_TOPIC,
    frame_id: str = ODOM_FRAME,
    child_frame_id: str = BASE_FRAME,
    time_origin_ns: int = 0,
) -> Path:
    """Write an odometry estimate as ``nav_msgs/msg/Odometry`` (MCAP) or a TUM file (``.tum``).

    The 3x3 covariances over ``(x, y, yaw)`` fill the x, y, yaw rows and columns of ROS's 6x6
    row-major covariance over ``(x, y, z, roll, pitch, yaw)``; the unused diagonal entries
    (z, roll, pitch) are :data:`calib.odometry.UNUSED_VARIANCE` (1e6), the convention of ROS's
    planar odometry publishers for "not estimated". The TUM form drops the covariances.

    Parameters
    ----------
    path : path-like
        ``*.mcap`` or ``*.tum``.
    t : array_like, shape (N,)
        Stamps in s (strictly increasing), relative to ``time_origin_ns``.
    poses : array_like, shape (N, 3)
        ``(x, y, theta)`` in m, m, rad in the ``frame_id`` frame.
    twists : array_like, shape (N, 3)
        Body twists ``(vx, vy, omega)`` in m/s, m/s, rad/s in the ``child_frame_id`` frame.
    pose_cov, twist_cov : array_like, shape (N, 3, 3)
        Symmetric positive semi-definite covariances in m^2, m^2 rad, rad^2 (twist: per s^2).
    topic, frame_id, child_frame_id : str
        Default ``/odom``, ``odom``, ``base_link``.
    time_origin_ns : int
        Added to every stamp (see :mod:`calib.io` on time).

    Returns
    -------
    Path

    Raises
    ------
    InputError
        For another suffix, or values that are not a valid :class:`OdometryTrack`.
    """
    track = OdometryTrack(t, poses, twists, pose_cov, twist_cov, topic=topic, frame_id=frame_id,
                          child_frame_id=child_frame_id)
    p = Path(path)
    if p.suffix == ".tum":
        return csv_io.write_tum(p, track.t, track.pose, time_origin_ns=time_origin_ns)
    if p.suffix != ".mcap":
        raise InputError(f"{p}: odometry files must end in .mcap or .tum")
    return mcap_io.write_odometry_mcap(p, track, time_origin_ns=time_origin_ns)
