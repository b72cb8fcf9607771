"""What every log reader and writer shares: stamp buffers, the time origin, run records, robots.

The format modules (:mod:`calib.io.csv_io`, :mod:`calib.io.mcap_io`, :mod:`calib.io.optiodom`)
and the entry points (:mod:`calib.io.api`) import from here; this module imports none of them.

- :class:`StreamBuffer` collects integer-ns stamps and values sample by sample and checks each.
- :func:`time_origin_ns`, :func:`ns_to_s`, :func:`s_to_ns`, :func:`format_ns`: the time rules
  of :mod:`calib.io` (stamps to ns first; a wall-clock log gets a whole-second origin).
- :func:`run_record`, :func:`record_strings`, :func:`parse_run_record`, :func:`persisted_meta`
  and :data:`DERIVED_META`: the ``omnical`` record a writer stores beside the data (MCAP
  metadata, ``omnical.json``) and reads back.
- :func:`fit_to_robot` and :func:`order_for_robot`: a run's wheel columns matched to a robot.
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
from calib.errors import LogFormatError, TimestampError, WheelMismatchError
from calib.robot import Robot
from calib.runlog import RunLog

__all__ = [
    "DERIVED_META",
    "EPOCH_THRESHOLD_NS",
    "NS_PER_S",
    "RUN_RECORD_FORMAT",
    "StreamBuffer",
    "fit_to_robot",
    "format_ns",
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
NS_PER_S = 1_000_000_000

#: Earliest stamp (ns) from which a log counts as wall-clock stamped and gets a time origin.
EPOCH_THRESHOLD_NS = 10**15

#: ``meta`` keys a reader derives itself; writers do not persist them.
DERIVED_META = frozenset(
    {"format", "topics", "ticks_per_rev_source", "warnings", "time_origin_ns", "missing_topics",
     "ground_truth_file", "counter_bits"}
)

#: ``format`` of the ``omnical`` run record.
RUN_RECORD_FORMAT = "omnical-run/1"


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
        Wheels in the robot's order and names, ``ticks_per_rev`` the robot's (a warning in
        ``meta["warnings"]`` if the log said otherwise).

    Raises
    ------
    WheelMismatchError
        If the names or the counts do not match.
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
    meta = dict(run.meta)
    warnings = list(meta.get("warnings", []))
    if run.ticks_per_rev is not None and not math.isclose(run.ticks_per_rev, robot.ticks_per_rev):
        warnings.append(
            f"the log says {run.ticks_per_rev:g} ticks/rev, the robot {robot.ticks_per_rev:g}; "
            "using the robot's"
        )
    meta["warnings"] = warnings
    meta["ticks_per_rev_source"] = f"robot {robot.name!r}"
    return replace(run, ticks_per_rev=float(robot.ticks_per_rev), meta=meta)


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
