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
from dataclasses import replace
from pathlib import Path
from types import ModuleType

from numpy.typing import ArrayLike

from calib import plausibility
from calib._files import same_file
from calib._typing import PathLike
from calib.errors import InputError, LogError, LogFormatError, MissingTopicError
from calib.io import csv_io, optiodom
from calib.io.counters import check_counter_bits
from calib.io.detect import detect_format, expand_logs
from calib.io.records import (
    check_same_robot,
    fit_to_robot,
    merge_near_stamps,
    ns_to_s,
    order_for_robot,
)
from calib.odometry.track import BASE_FRAME, ODOM_FRAME, ODOM_TOPIC, OdometryTrack
from calib.robot import DEFAULT_TOPICS, Robot
from calib.runlog import RunLog

__all__ = ["check_distinct", "read_log", "read_logs", "require_ground_truth", "run_fingerprint",
           "unique_run_names", "write_log", "write_odometry"]



def _mcap_io() -> ModuleType:
    """:mod:`calib.io.mcap_io`, imported on first use: rosbags and mcap take a few tenths of a
    second to import, which a session of CSV logs does not need."""
    from calib.io import mcap_io

    return mcap_io

def read_logs(
    paths: PathLike | Iterable[PathLike],
    robot: Robot | None = None,
    *,
    topics: Mapping[str, str] | None = None,
    counter_bits: int | None = None,
    ground_truth: PathLike | None = None,
    check: bool = True,
    split_gaps: bool = True,
    pose_frame: str | None = None,
    merge_stamps: bool = False,
) -> list[RunLog]:
    """Read every run of one or more logs, detecting each format.

    Every run is checked for unit mistakes (:func:`calib.plausibility.check_run`: times in
    milliseconds, and with a robot ground-truth positions in millimetres, headings in degrees,
    wheel angles in degrees) and split where its ground truth (or its encoder stream) drops out
    (:func:`calib.plausibility.split_at_gaps`), each split announced as a
    :class:`calib.plausibility.DataWarning`, as are joint positions that are not whole ticks
    (:func:`calib.plausibility.data_notes`) and what a reader chose or had to make up
    (``meta["notes"]``: the ``/tf`` frame taken as ground truth, wheel angles integrated from
    velocities).

    With ``merge_stamps``, ground-truth stamps within :data:`calib.io.records.MERGE_TOLERANCE_S`
    (1 us) of an encoder stamp are set to it (:func:`calib.io.records.merge_near_stamps`), so
    that stamps that differ by less than a microsecond give the calibration equal stamps give.
    Run names are made distinct across logs (:func:`unique_run_names`).

    Parameters
    ----------
    paths : path-like or iterable of path-like
        Logs as accepted by :func:`calib.io.detect.detect_format`, or folders holding several
        bags or MCAP files (:func:`calib.io.detect.expand_logs`). An OptiOdom session gives one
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
        TUM trajectory: for a CSV log (default: the ``.tum`` file beside ``encoders.csv``), or
        for a bag, whose ground truth it replaces; on the log's clock (the same epoch, or the
        same zero).
    pose_frame : str, optional
        ``PARENT:CHILD`` of the ground-truth transform when the pose topic is ``/tf``
        (:func:`calib.io.mcap_io.read_mcap`).
    merge_stamps : bool
        Merge ground-truth stamps within 1 us of an encoder stamp into it (what the commands
        that calibrate and evaluate read with); default off: the stamps as in the file.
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
        For bad options (``counter_bits``, ``topics`` keys, ``pose_frame``, a ground-truth file
        for an OptiOdom session), or a run given twice (naming both).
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
    if pose_frame is not None:
        _mcap_io().parse_pose_frame(pose_frame)
    runs: list[RunLog] = []
    labels: list[str] = []
    for path in expand_logs(paths):
        fmt = detect_format(path)
        if ground_truth is not None and fmt == "optiodom":
            raise InputError(f"{path}: a separate ground-truth file applies to CSV logs and "
                             "bags, not to an OptiOdom session (its run files hold the ground "
                             "truth)")
        first = len(runs)
        if fmt in ("mcap", "rosbag2"):
            run = _mcap_io().read_mcap(path, robot, topics=topics, pose_frame=pose_frame)
            if ground_truth is not None:
                run = _with_tum(run, ground_truth)
            runs.append(run)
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
        labels += [_log_label(Path(path), r.name) for r in runs[first:]]
    runs = unique_run_names(runs, labels)
    if merge_stamps:
        runs = [merge_near_stamps(r) for r in runs]
    check_distinct(runs)
    if check:
        for run in runs:
            plausibility.check_run(run, robot)
        for run in runs:
            for note in [*run.meta.get("notes", []), *plausibility.data_notes(run)]:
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


def _log_label(path: Path, name: str) -> str:
    """What tells a run apart from another of the same name: its log's name (without a bag
    file's suffix), or the folder holding the log when that is the run's name already."""
    label = path.stem if path.suffix in (".mcap", ".db3") else path.name
    return label if label != name else (path.absolute().parent.name or label)


def _with_tum(run: RunLog, path: PathLike) -> RunLog:
    """A bag's run with the TUM file's ground truth, on the bag's time base."""
    if not Path(path).is_file():
        raise LogError(f"{path}: no such ground-truth file")
    t_ns, pose = csv_io.read_tum_ns(path)
    origin = int(run.meta.get("time_origin_ns", 0))
    gt_t = ns_to_s(t_ns, origin)
    lo, hi = float(gt_t[0]), float(gt_t[-1])
    if hi < run.enc_t[0] or lo > run.enc_t[-1]:
        raise LogFormatError(
            f"{path}: its stamps ({lo:.3f} to {hi:.3f} s on the log's time base) do not overlap "
            f"the encoder stamps of {run.source} ({run.enc_t[0]:.3f} to {run.enc_t[-1]:.3f} s); "
            "expected the TUM file on the log's clock (the same epoch, or both from zero)"
        )
    meta = dict(run.meta)
    notes = list(meta.get("notes", []))
    warnings_ = [w for w in meta.get("warnings", []) if not w.startswith("no ground truth")]
    if run.has_ground_truth:
        topic = (meta.get("ground_truth_source") or {}).get("topic")
        notes.append(f"{run.source}: the ground truth of {path} replaces the {run.gt_t.size} "
                     f"poses on {topic}")
        warnings_.append(notes[-1])
    meta.update(notes=notes, warnings=warnings_, ground_truth_file=str(path),
                ground_truth_source={"file": str(path)})
    return replace(run, gt_t=gt_t, gt_pose=pose, meta=meta)


def unique_run_names(runs: Sequence[RunLog], labels: Sequence[str]) -> list[RunLog]:
    """The runs with names that are distinct: a name that several runs share is qualified.

    A shared name becomes ``LABEL/NAME`` with the label of its log (:func:`read_logs` gives the
    bag's file or folder name, or the folder holding it when that is the run's name already);
    if that is still not distinct, ``LABEL/NAME (k)`` in the order given. Distinct names stay
    as they are.

    Parameters
    ----------
    runs : sequence of RunLog
    labels : sequence of str
        One per run: the name of the log it came from (a label equal to the name is not
        prefixed).

    Returns
    -------
    list of RunLog
    """
    names = [r.name for r in runs]
    shared = {n for n in names if names.count(n) > 1}
    if not shared:
        return list(runs)
    out = [f"{lab}/{n}" if n in shared and lab != n else n
           for n, lab in zip(names, labels, strict=True)]
    still = {n for n in out if out.count(n) > 1}
    seen: dict[str, int] = {}
    for k, n in enumerate(out):
        if n in still:
            seen[n] = seen.get(n, 0) + 1
            out[k] = f"{n} ({seen[n]})"
    return [r if r.name == n else replace(r, name=n) for r, n in zip(runs, out, strict=True)]


def require_ground_truth(runs: Sequence[RunLog]) -> None:
    """Every run has ground truth; else say where it was looked for and what is there.

    Raises
    ------
    MissingTopicError
        For the first run without ground truth: for a bag the pose topic looked for, the topics
        present and those of a ground-truth type (with the flags that pick one); for a CSV log
        the TUM file that is missing.
    """
    for run in runs:
        if run.has_ground_truth:
            continue
        src = run.meta.get("ground_truth_source") or {}
        topics = run.meta.get("topics")
        if topics is not None and src.get("topic"):
            present = ", ".join(f"{t['topic']} ({t['type']})" for t in topics) or "none"
            cands = [t["topic"] for t in topics if t["type"] in _mcap_io().GROUND_TRUTH_TYPES
                     and t["count"] and t["topic"] != src["topic"]]
            pick = (f"; ground-truth topics there: {', '.join(cands)} (pick one with "
                    "--pose-topic)" if cands else "")
            raise MissingTopicError(
                f"{run.source}: run {run.name!r} has no ground-truth poses: no messages on "
                f"{src['topic']!r} (the pose topic looked for; "
                f"{' or '.join(_mcap_io().GROUND_TRUTH_TYPES)}); topics present: {present}{pick}; "
                "or give a TUM file on the log's clock with --ground-truth"
            )
        raise MissingTopicError(
            f"{run.source}: run {run.name!r} has no ground-truth poses (no TUM file beside the "
            "encoders); give one with --ground-truth"
        )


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
    pose_frame: str | None = None,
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
                     ground_truth=ground_truth, check=check, split_gaps=split_gaps,
                     pose_frame=pose_frame)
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
        return [_mcap_io().write_mcap(path, run, robot, topics=topics, odometry=odometry)]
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
    return _mcap_io().write_odometry_mcap(p, track, time_origin_ns=time_origin_ns)
