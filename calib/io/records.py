"""What every log reader and writer shares: stamp buffers, the time origin, run records, robots.

The format modules (:mod:`calib.io.csv_io`, :mod:`calib.io.mcap_io`, :mod:`calib.io.optiodom`)
and the entry points (:mod:`calib.io.api`) import from here; this module imports none of them.

- :class:`StreamBuffer` collects integer-ns stamps and values sample by sample and checks each.
- :func:`time_origin_ns`, :func:`ns_to_s`, :func:`s_to_ns`, :func:`format_ns`: the time rules
  of :mod:`calib.io` (stamps to ns first; a wall-clock log gets a whole-second origin).
- :func:`run_record`, :func:`record_strings`, :func:`parse_run_record`, :func:`persisted_meta`
  and :data:`DERIVED_META`: the ``omnical`` record a writer stores beside the data (MCAP
  metadata, ``omnical.json``) and reads back.
- :func:`fit_to_robot` and :func:`order_for_robot`: a run's wheel columns matched to a robot;
  :func:`check_ticks_per_rev`, :func:`check_same_robot` and :func:`check_wheel_speeds`: a robot
  file that contradicts the log (its recorded tick resolution or geometry, or wheel speeds no
  robot reaches, which is what a corrupt tick count looks like).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib._json import to_json_types
from calib._typing import Array, IntArray
from calib.errors import LogFormatError, RobotMismatchError, TimestampError, WheelMismatchError
from calib.robot import Robot
from calib.runlog import RunLog

__all__ = [
    "DERIVED_META",
    "EPOCH_THRESHOLD_NS",
    "MAX_WHEEL_SPEED_M_S",
    "MERGE_TOLERANCE_S",
    "NS_PER_S",
    "RUN_RECORD_FORMAT",
    "StreamBuffer",
    "check_same_robot",
    "check_ticks_per_rev",
    "check_wheel_speeds",
    "fit_to_robot",
    "format_ns",
    "merge_near_stamps",
    "ns_to_s",
    "order_for_robot",
    "parse_run_record",
    "persisted_meta",
    "record_strings",
    "run_record",
    "s_to_ns",
    "time_origin_ns",
]

#: Nanoseconds per second.
#: The first bytes of an MCAP file (its magic), which format detection looks for without
#: importing the MCAP reader.
MCAP_MAGIC = b"\x89MCAP0\r\n"

NS_PER_S = 1_000_000_000

#: Earliest stamp (ns) from which a log counts as wall-clock stamped and gets a time origin.
EPOCH_THRESHOLD_NS = 10**15

#: ``meta`` keys a reader derives itself; writers do not persist them.
DERIVED_META = frozenset(
    {"format", "topics", "ticks_per_rev_source", "warnings", "time_origin_ns", "missing_topics",
     "ground_truth_file", "counter_bits", "split", "tick_residual", "merged_stamps", "notes",
     "ground_truth_source", "log"}
)

#: ``format`` of the ``omnical`` run record.
RUN_RECORD_FORMAT = "omnical-run/1"

#: Fastest rim speed of a wheel between two encoder samples (m/s), beyond a few ticks of
#: quantisation: anything faster is a corrupt count (or a wrong ticks_per_rev or radius).
MAX_WHEEL_SPEED_M_S = 50.0
#: Relative differences between a robot file and the geometry an OptiOdom session records
#: (radius, arm) and drive direction difference (deg) within which it is the same robot.
SAME_ROBOT_REL = 0.25
SAME_ROBOT_BETA_DEG = 20.0


# ============================================================================ stamps
class StreamBuffer:
    """Integer-ns stamps and a row of values per sample, grown in chunks; checks each stamp.

    Parameters
    ----------
    width : int
        Values per sample.
    capacity : int
        Expected sample count (from an MCAP summary); 0 grows from a small chunk by doubling.
    what : str
        Stream name for messages (``encoder``, ``ground-truth``, ``gyro``).
    source : str
        File name for messages.
    where : str
        Format of a sample's location with one ``{}`` (``"line {}"``, ``"message {} on /imu"``).
    dtype : numpy dtype
        Of the values (``int64`` for raw counters, ``float64`` otherwise).
    """

    def __init__(self, width: int, capacity: int = 0, *, what: str, source: str, where: str,
                 dtype: Any = np.float64) -> None:
        cap = max(int(capacity), 1024)
        self.t = np.empty(cap, dtype=np.int64)
        self.v = np.empty((cap, width), dtype=dtype)
        self.n = 0
        self.what, self.source, self.where = what, source, where
        self._last: int | None = None

    def append(self, t_ns: int, values: Sequence[float], at: int | str) -> None:
        """Add a sample at ``t_ns`` with ``values``; ``at`` fills the ``where`` format.

        Raises
        ------
        TimestampError
            If ``t_ns`` is not later than the previous stamp.
        LogFormatError
            If a value is NaN or infinite.
        """
        if self._last is not None and t_ns <= self._last:
            kind = "duplicate" if t_ns == self._last else "earlier"
            raise TimestampError(
                f"{self.source}: {kind} {self.what} stamp {format_ns(t_ns)} s after "
                f"{format_ns(self._last)} s at {self.where.format(at)}; expected strictly "
                "increasing time"
            )
        for x in values:
            if not math.isfinite(x):
                raise LogFormatError(
                    f"{self.source}: {self.what} value {x} at {self.where.format(at)}; expected "
                    "finite numbers"
                )
        if self.n == self.t.shape[0]:
            self.t = np.concatenate([self.t, np.empty_like(self.t)])
            self.v = np.concatenate([self.v, np.empty_like(self.v)])
        self.t[self.n] = t_ns
        self.v[self.n] = values
        self.n += 1
        self._last = t_ns

    def arrays(self) -> tuple[IntArray, NDArray[Any]]:
        """Stamps (ns), shape (n,), and values, shape (n, width), trimmed to the samples."""
        n = self.n
        if n == self.t.shape[0]:
            return self.t, self.v
        return self.t[:n].copy(), self.v[:n].copy()


def time_origin_ns(first_stamps_ns: Iterable[int]) -> int:
    """The time origin of a log from the first stamp of each stream (see :mod:`calib.io`).

    Parameters
    ----------
    first_stamps_ns : iterable of int
        First stamp (ns) of each non-empty stream.

    Returns
    -------
    int
        0, or the whole second (in ns) at or below the earliest stamp if that is at least
        :data:`EPOCH_THRESHOLD_NS`.
    """
    firsts = [int(x) for x in first_stamps_ns]
    if not firsts:
        return 0
    lo = min(firsts)
    if lo < EPOCH_THRESHOLD_NS:
        return 0
    return (lo // NS_PER_S) * NS_PER_S


def ns_to_s(t_ns: IntArray, origin_ns: int) -> Array:
    """Seconds since ``origin_ns``, correctly rounded, shape as ``t_ns``."""
    return (t_ns - np.int64(origin_ns)) / NS_PER_S


def s_to_ns(t_s: ArrayLike, origin_ns: int) -> IntArray:
    """Integer ns (origin added back) from seconds, rounded to the nearest ns."""
    return np.rint(np.asarray(t_s, dtype=float) * NS_PER_S).astype(np.int64) + np.int64(origin_ns)


#: Stamps of the ground truth and the encoders closer than this (s) are one instant
#: (:func:`merge_near_stamps`): a stamp written from float seconds is up to about 0.1 us off
#: the integer-ns stamp it was meant to equal, and a grid of both streams must not hold a
#: sub-microsecond interval that equal stamps would not.
MERGE_TOLERANCE_S = 1e-6


def merge_near_stamps(run: RunLog, tolerance_s: float = MERGE_TOLERANCE_S) -> RunLog:
    """The run with every ground-truth stamp within ``tolerance_s`` of an encoder stamp set to
    that encoder stamp exactly.

    Stamps that differ by less than a microsecond are the same instant written twice (one from
    integer ns, one from float seconds); taken as they are, the estimators' grid of the two
    streams gets sub-microsecond intervals and a different fit than equal stamps give. Merged,
    the run is the one equal stamps give, bit for bit.

    Parameters
    ----------
    run : RunLog
    tolerance_s : float
        Largest difference (s) merged, default :data:`MERGE_TOLERANCE_S`; strictly less merges.

    Returns
    -------
    RunLog
        ``run`` itself when nothing moves; else a copy with ``meta["merged_stamps"]`` the number
        of ground-truth stamps moved. A stamp whose move would break the ground truth's strict
        order (two stamps near one encoder stamp) is left where it is.
    """
    gt, enc = run.gt_t, run.enc_t
    if gt.size == 0 or enc.size == 0:
        return run
    k = np.clip(np.searchsorted(enc, gt), 1, max(enc.size - 1, 1))
    lo, hi = enc[k - 1], enc[np.minimum(k, enc.size - 1)]
    nearest = np.where(np.abs(gt - lo) <= np.abs(hi - gt), lo, hi)
    move = (np.abs(nearest - gt) < tolerance_s) & (nearest != gt)
    if not move.any():
        return run
    out = np.where(move, nearest, gt)
    if out.size > 1:
        bad = np.flatnonzero(np.diff(out) <= 0)
        if bad.size:  # keep both stamps of a pair the merge would make equal or reversed
            move[bad] = move[bad + 1] = False
            out = np.where(move, nearest, gt)
    if not move.any():
        return run
    meta = dict(run.meta)
    meta["merged_stamps"] = int(move.sum())
    return replace(run, gt_t=out, meta=meta)


def format_ns(t_ns: int) -> str:
    """Integer ns as exact decimal seconds (``-1.500000000``)."""
    sign = "-" if t_ns < 0 else ""
    sec, frac = divmod(abs(int(t_ns)), NS_PER_S)
    return f"{sign}{sec}.{frac:09d}"


# ============================================================================ run records
def persisted_meta(run: RunLog) -> dict[str, Any]:
    """The part of ``run.meta`` a writer keeps: everything but :data:`DERIVED_META`.

    Returns
    -------
    dict
        Plain JSON types (:func:`calib._json.to_json_types`; NaN kept, a value JSON cannot
        hold becomes its ``repr``).
    """
    keep = {k: v for k, v in run.meta.items() if k not in DERIVED_META}
    out: dict[str, Any] = to_json_types(keep, unknown="repr")
    return out


def run_record(run: RunLog, ticks_per_rev: float | None) -> dict[str, Any]:
    """The ``omnical`` record a writer stores beside the data (JSON types).

    Keys ``format`` (:data:`RUN_RECORD_FORMAT`), ``name``, ``wheel_names``, ``ticks_per_rev``
    (float or None) and ``meta`` (:func:`persisted_meta`). MCAP metadata records hold strings
    only, so :func:`record_strings` JSON-encodes the values there.
    """
    return {
        "format": RUN_RECORD_FORMAT,
        "name": run.name,
        "wheel_names": list(run.wheel_names),
        "ticks_per_rev": None if ticks_per_rev is None else float(ticks_per_rev),
        "meta": persisted_meta(run),
    }


def record_strings(record: Mapping[str, Any]) -> dict[str, str]:
    """A record with every non-string value JSON-encoded (for MCAP metadata)."""
    return {k: v if isinstance(v, str) else json.dumps(v) for k, v in record.items()}


def parse_run_record(record: Mapping[str, Any], source: str) -> dict[str, Any]:
    """Inverse of :func:`run_record` (also of :func:`record_strings`).

    Returns
    -------
    dict
        ``name`` (str), ``ticks_per_rev`` (float or None), ``meta`` (dict).

    Raises
    ------
    LogFormatError
        If a value is not valid JSON or ``meta`` is not a mapping.
    """
    out: dict[str, Any] = {"name": str(record.get("name", ""))}
    try:
        values = {}
        for key, default in (("ticks_per_rev", None), ("meta", {})):
            v = record.get(key, default)
            values[key] = json.loads(v) if isinstance(v, str) and v else v
        tpr = values["ticks_per_rev"]
        out["ticks_per_rev"] = None if tpr in (None, "") else float(tpr)
    except (ValueError, TypeError) as exc:
        raise LogFormatError(f"{source}: unreadable omnical run record ({exc})") from exc
    if not isinstance(values["meta"], dict):
        raise LogFormatError(f"{source}: the omnical run record's meta is not a mapping")
    out["meta"] = values["meta"]
    return out


# ============================================================================ robots
def fit_to_robot(run: RunLog, robot: Robot | None, *, positional: bool) -> RunLog:
    """Fit a run read from CSV or OptiOdom to a robot.

    Parameters
    ----------
    run : RunLog
    robot : Robot or None
        None returns ``run`` unchanged.
    positional : bool
        Whether the run's wheel names are positions (``ticks1..3``), not joint names: then,
        unless they are the robot's names, the columns are renamed in order after checking
        their count; otherwise they are reordered by name.

    Returns
    -------
    RunLog
        Wheels in the robot's order and names, ``ticks_per_rev`` the robot's.

    Raises
    ------
    WheelMismatchError
        If the names or the counts do not match.
    RobotMismatchError
        If the log records another tick resolution (:func:`check_ticks_per_rev`) or shows
        wheel speeds no robot drives at (:func:`check_wheel_speeds`).
    """
    if robot is None:
        return run
    names = robot.wheel_names
    if set(run.wheel_names) == set(names) and len(run.wheel_names) == len(names):
        run = run.select_wheels(names)
    elif positional:
        if run.n_wheels != robot.n_wheels:
            raise WheelMismatchError(
                f"{run.source}: the log has {run.n_wheels} wheel columns "
                f"{list(run.wheel_names)}, the robot {robot.name!r} has {robot.n_wheels} wheels "
                f"{list(names)}"
            )
        run = replace(run, wheel_names=names)
    else:
        run = run.select_wheels(names)
    if run.ticks_per_rev is not None:
        check_ticks_per_rev(run.ticks_per_rev, robot, run.source,
                            run.meta.get("ticks_per_rev_source", "the log"))
    meta = dict(run.meta)
    meta["ticks_per_rev_source"] = f"robot {robot.name!r}"
    out = replace(run, ticks_per_rev=float(robot.ticks_per_rev), meta=meta)
    check_wheel_speeds(out, robot)
    return out


def order_for_robot(run: RunLog, robot: Robot) -> RunLog:
    """The run's wheels in the robot's order.

    Raises
    ------
    WheelMismatchError
        If the run's wheel names are not the robot's.
    """
    if run.wheel_names == robot.wheel_names:
        return run
    if set(run.wheel_names) != set(robot.wheel_names):
        raise WheelMismatchError(
            f"{run.source}: the run's wheels {list(run.wheel_names)} are not the robot "
            f"{robot.name!r}'s {list(robot.wheel_names)}"
        )
    return run.select_wheels(robot.wheel_names)


def check_ticks_per_rev(log_tpr: float, robot: Robot, source: str, said_by: str) -> None:
    """The robot's tick resolution is the one the log records.

    Parameters
    ----------
    log_tpr : float
        Ticks per revolution the log records (its ``omnical`` record, OptiOdom metadata).
    robot : Robot
    source : str
        The log, for messages.
    said_by : str
        Where the log's value comes from, for messages.

    Raises
    ------
    RobotMismatchError
        If they differ by more than one part in 10^9.
    """
    if math.isclose(float(log_tpr), float(robot.ticks_per_rev), rel_tol=1e-9):
        return
    raise RobotMismatchError(
        f"{source}: the log records {log_tpr:g} ticks per revolution ({said_by}), the robot "
        f"{robot.name!r} {robot.ticks_per_rev:g}; is this the robot that recorded the log? "
        "(fix ticks_per_rev in the robot file, or give the right --robot)"
    )


def check_same_robot(recorded: Robot, robot: Robot, source: str) -> None:
    """``robot`` is (a calibration of) the robot a log records, such as OptiOdom metadata.

    The tick resolution must agree exactly, the wheel count, encoder signs and drive
    directions (within :data:`SAME_ROBOT_BETA_DEG`) too, radii and arms within
    :data:`SAME_ROBOT_REL`: a calibration of the recorded robot passes, another robot does not.

    Raises
    ------
    RobotMismatchError
        Naming the first field that differs.
    """
    check_ticks_per_rev(recorded.ticks_per_rev, robot, source, f"robot {recorded.name!r}")
    if recorded.n_wheels != robot.n_wheels:
        raise RobotMismatchError(f"{source}: the log records {recorded.n_wheels} wheels, the "
                                 f"robot {robot.name!r} has {robot.n_wheels}")
    for i, (a, b) in enumerate(zip(recorded.wheels, robot.wheels, strict=True)):
        diff = (b.beta_deg - a.beta_deg + 180.0) % 360.0 - 180.0
        checks = (
            ("encoder_sign", a.encoder_sign != b.encoder_sign, a.encoder_sign, b.encoder_sign),
            ("beta_deg", abs(diff) > SAME_ROBOT_BETA_DEG, a.beta_deg, b.beta_deg),
            ("radius_m", abs(b.radius_m / a.radius_m - 1) > SAME_ROBOT_REL, a.radius_m,
             b.radius_m),
            ("arm_m", abs(b.arm_m / a.arm_m - 1) > SAME_ROBOT_REL, a.arm_m, b.arm_m),
        )
        for name, bad, want, got in checks:
            if bad:
                raise RobotMismatchError(
                    f"{source}: wheel {i + 1} has {name} {want:g} in the log's own robot "
                    f"description, {got:g} in the robot {robot.name!r}; is this the robot that "
                    "recorded the log?"
                )


def check_wheel_speeds(run: RunLog, robot: Robot) -> None:
    """No wheel turns faster than :data:`MAX_WHEEL_SPEED_M_S` at its rim between two samples.

    An increment of up to two ticks more than that speed allows is accepted (quantisation and
    stamp jitter).

    Raises
    ------
    RobotMismatchError
        Naming the wheel, the time and the speed: a corrupt tick count, or a robot whose
        ticks_per_rev or radius is not the log's.
    """
    if run.enc_t.size < 2:
        return
    dt = np.diff(run.enc_t)
    m_per_tick = 2.0 * np.pi / float(robot.ticks_per_rev) * robot.radius
    allowed = MAX_WHEEL_SPEED_M_S * dt[:, None] / m_per_tick[None, :] + 2.0
    inc = np.abs(np.diff(run.ticks, axis=0))
    bad = inc > allowed
    if not bad.any():
        return
    i, j = (int(x) for x in np.argwhere(bad)[0])
    speed = inc[i, j] * m_per_tick[j] / dt[i]
    raise RobotMismatchError(
        f"{run.source}: wheel {run.wheel_names[j]} counts {inc[i, j]:.0f} ticks in "
        f"{dt[i] * 1e3:.4g} ms at {run.enc_t[i + 1]:.3f} s, {speed:.3g} m/s at its rim "
        f"(r = {robot.radius[j]:g} m, {robot.ticks_per_rev:g} ticks/rev); expected at most "
        f"{MAX_WHEEL_SPEED_M_S:g} m/s: a corrupt tick count, or a robot file that is not the "
        "log's"
    )
