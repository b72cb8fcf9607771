"""CSV logs for robots without ROS: ``encoders.csv`` plus a TUM ground-truth trajectory.

A CSV run is a folder (or an encoders file and the files beside it):

``encoders.csv``
    Header ``t,<wheel names...>``; ``t`` in s; cumulative integer ticks as the counter reports
    them. A counter of ``counter_bits`` 16 or 32 that wraps is unwrapped; without the option a
    jump of more than half a 16- (or 32-) bit range between two samples, with every value in
    that range, is an error that suggests the option.
TUM ground truth
    ``t x y z qx qy qz qw`` per line, space separated, ``#`` comments (what evo reads and
    writes). Looked up as the explicit ``ground_truth`` path, else ``<stem>.tum``, else
    ``groundtruth.tum``, else the only ``*.tum`` beside the encoders file.
``imu.csv`` (optional, omnical's extension)
    Header ``t,gyro_z``; yaw rate in rad/s.
``omnical.json`` (optional, written by :func:`write_csv_run`)
    Run name, ``ticks_per_rev`` and the run's meta.

Times are parsed as exact decimals to integer nanoseconds (see :mod:`calib.io` on the time
origin) and written back the same way, so a CSV round trip keeps stamps to the ns. Line parsing
comes from :mod:`calib.io.text`, counter unwrapping from :mod:`calib.io.counters`, stamps and the
``omnical`` record from :mod:`calib.io.records`.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from calib.errors import InputError, LogError, LogFormatError
from calib.files import atomic_write
from calib.io.counters import unwrap_counter
from calib.io.records import (
    StreamBuffer,
    format_ns,
    ns_to_s,
    parse_run_record,
    run_record,
    s_to_ns,
    time_origin_ns,
)
from calib.io.text import (
    check_position,
    first_line,
    parse_float,
    parse_int,
    parse_time_ns,
    split_rows,
    text_lines,
)
from calib.runlog import RunLog
from calib.se2 import quaternion_from_yaw, yaw_from_quaternion
from calib.types import Array, IntArray, PathLike

__all__ = [
    "ENCODERS",
    "GROUND_TRUTH",
    "IMU",
    "POSITIONAL_COLUMN",
    "RECORD",
    "read_csv_run",
    "read_encoders_csv",
    "read_imu_csv",
    "read_tum",
    "read_tum_ns",
    "write_csv_run",
    "write_tum",
]

ENCODERS = "encoders.csv"
GROUND_TRUTH = "groundtruth.tum"
IMU = "imu.csv"
RECORD = "omnical.json"

#: Wheel column names that are positions, not joint names (``ticks1``, ``enc_2``, ``counts3``):
#: matched to a robot's wheels in order (:func:`calib.io.records.fit_to_robot`).
POSITIONAL_COLUMN = re.compile(r"^(ticks?|enc(oder)?|counts?)_?\d+$", re.IGNORECASE)


# ============================================================================ encoders
def read_encoders_csv(
    path: PathLike, *, counter_bits: int | None = None
) -> tuple[tuple[str, ...], IntArray, IntArray]:
    """Read an ``encoders.csv`` file.

    Parameters
    ----------
    path : path-like
    counter_bits : {16, 32}, optional
        Unwrap counters of this width (signed or unsigned values).

    Returns
    -------
    wheel_names : tuple of str
    t_ns : ndarray of int64, shape (N,)
        Stamps in ns (absolute, as in the file).
    ticks : ndarray of int64, shape (N, n)
        Cumulative unwrapped ticks.

    Raises
    ------
    LogFormatError
        Empty file, wrong header or column count, non-integer or NaN ticks, a counter wrap
        without ``counter_bits`` or values outside the counter's range.
    TimestampError
        Stamps that are not strictly increasing.
    """
    p = Path(path)
    src = str(p)
    lines = text_lines(p)
    header = first_line(lines)
    if header is None:
        raise LogFormatError(f"{p}: empty file; expected a header t,<wheel names...> and rows")
    cols = [c.strip() for c in header[1].split(",")]
    if len(cols) < 2 or cols[0] != "t" or any(not c for c in cols[1:]):
        raise LogFormatError(
            f"{p}: encoder CSV files must start with a header t,<wheel names...>, got "
            f"{header[1][:80]!r} at line {header[0]}"
        )
    names = tuple(cols[1:])
    if len(set(names)) != len(names):
        raise LogFormatError(f"{p}: wheel names in the header must be distinct, got {list(names)}")
    n = len(names)
    buf = StreamBuffer(n, what="encoder", source=src, where="line {}", dtype=np.int64)
    rule = f"encoder CSV rows must have {n + 1} entries (t and {n} wheels as in the header)"
    for k, parts, where in split_rows(p, lines, n + 1, rule):
        t = parse_time_ns(parts[0], where)
        buf.append(t, [parse_int(x, "tick count", where) for x in parts[1:]], k)
    t_ns, raw = buf.arrays()
    if t_ns.size == 0:
        raise LogFormatError(f"{p}: no encoder rows after the header; expected at least one")
    return names, t_ns, unwrap_counter(raw, counter_bits, src)


# ============================================================================ TUM
def read_tum_ns(path: PathLike) -> tuple[IntArray, Array]:
    """Read a TUM trajectory: stamps in ns and planar poses with continuous yaw.

    Returns
    -------
    t_ns : ndarray of int64, shape (M,)
    pose : ndarray, shape (M, 3)
        ``(x, y, theta)`` in m, m, rad; z and roll/pitch dropped, yaw unwrapped.

    Raises
    ------
    LogFormatError
        Empty file, rows without 8 entries, non-numbers, NaN, a zero quaternion.
    TimestampError
        Stamps that are not strictly increasing.
    """
    p = Path(path)
    src = str(p)
    buf = StreamBuffer(3, what="ground-truth", source=src, where="line {}")
    rule = "TUM trajectory files must have 8 entries per row (t x y z qx qy qz qw)"
    for k, parts, where in split_rows(p, text_lines(p), 8, rule, sep=None, comment="#"):
        t = parse_time_ns(parts[0], where)
        x, y, _z, qx, qy, qz, qw = (parse_float(v, "value", where) for v in parts[1:])
        check_position(x, y, where)
        try:
            yaw = yaw_from_quaternion(qx, qy, qz, qw)
        except ValueError:
            raise LogFormatError(f"{where}: zero quaternion; expected a unit quaternion") from None
        buf.append(t, (x, y, yaw), k)
    t_ns, v = buf.arrays()
    if t_ns.size == 0:
        raise LogFormatError(f"{p}: no poses; expected TUM rows t x y z qx qy qz qw")
    v[:, 2] = np.unwrap(v[:, 2])
    return t_ns, v


def read_tum(path: PathLike) -> tuple[Array, Array]:
    """Read a TUM trajectory file.

    Returns
    -------
    t : ndarray, shape (M,)
        Stamps in s as in the file.
    pose : ndarray, shape (M, 3)
        ``(x, y, theta)`` with continuous yaw.
    """
    t_ns, pose = read_tum_ns(path)
    return ns_to_s(t_ns, 0), pose


def write_tum(path: PathLike, t: ArrayLike, poses: ArrayLike, *, time_origin_ns: int = 0) -> Path:
    """Write planar poses as a TUM trajectory (z = 0, yaw-only quaternion), atomically.

    Parameters
    ----------
    path : path-like
    t : array_like, shape (M,)
        Stamps in s relative to ``time_origin_ns``; written as exact decimal ns.
    poses : array_like, shape (M, 3)
        ``(x, y, theta)`` in m, m, rad; written with round-trip precision.
    time_origin_ns : int
    """
    tt = np.asarray(t, dtype=float)
    pp = np.asarray(poses, dtype=float)
    if tt.ndim != 1 or pp.shape != (tt.shape[0], 3):
        raise InputError(f"TUM output needs t of shape (M,) and poses (M, 3), got {tt.shape} "
                         f"and {pp.shape}")
    ns = s_to_ns(tt, time_origin_ns)
    quat = quaternion_from_yaw(pp[:, 2])
    target = Path(path)
    with atomic_write(target) as fh:
        fh.write("# t x y z qx qy qz qw\n")
        for i in range(tt.shape[0]):
            x, y = (float(v) for v in pp[i, :2])
            qx, qy, qz, qw = (float(v) for v in quat[i])
            fh.write(f"{format_ns(int(ns[i]))} {x!r} {y!r} 0.0 {qx!r} {qy!r} {qz!r} {qw!r}\n")
    return target


# ============================================================================ gyro
def read_imu_csv(path: PathLike) -> tuple[IntArray, Array]:
    """Read ``imu.csv`` (``t,gyro_z``): stamps in ns and yaw rates in rad/s, shapes (K,)."""
    p = Path(path)
    buf = StreamBuffer(1, what="gyro", source=str(p), where="line {}")
    lines = text_lines(p)
    header = first_line(lines)
    if header is None or [c.strip() for c in header[1].split(",")] != ["t", "gyro_z"]:
        raise LogFormatError(f"{p}: gyro CSV files must start with the header t,gyro_z")
    rule = "gyro CSV rows must have 2 entries (t, gyro_z)"
    for k, parts, where in split_rows(p, lines, 2, rule):
        buf.append(parse_time_ns(parts[0], where), (parse_float(parts[1], "gyro_z", where),), k)
    t_ns, v = buf.arrays()
    return t_ns, v[:, 0]


# ============================================================================ runs
def _find_ground_truth(enc: Path) -> Path | None:
    folder = enc.parent
    for cand in (folder / f"{enc.stem}.tum", folder / GROUND_TRUTH):
        if cand.is_file():
            return cand
    tums = sorted(folder.glob("*.tum"))
    if len(tums) == 1:
        return tums[0]
    if len(tums) > 1:
        raise LogFormatError(
            f"{folder}: several TUM files {[t.name for t in tums]}; name the ground truth with "
            "--ground-truth"
        )
    return None


def read_csv_run(
    path: PathLike,
    *,
    counter_bits: int | None = None,
    ground_truth: PathLike | None = None,
) -> RunLog:
    """Read a CSV run: a folder with ``encoders.csv`` or an encoders file, plus its TUM file.

    Parameters
    ----------
    path : path-like
        Folder or encoders CSV file.
    counter_bits : {16, 32}, optional
        See :func:`calib.io.counters.unwrap_counter`.
    ground_truth : path-like, optional
        The TUM trajectory; default looked up beside the encoders file (module notes).

    Returns
    -------
    RunLog
        Named after the folder (``encoders.csv``) or the file stem; ``ticks_per_rev`` from
        ``omnical.json`` if present, else None.
    """
    p = Path(path)
    enc = p / ENCODERS if p.is_dir() else p
    if not enc.is_file():
        raise LogError(f"{enc}: no such file; expected the encoder CSV of the run")
    names, enc_ns, ticks = read_encoders_csv(enc, counter_bits=counter_bits)
    gt_path = Path(ground_truth) if ground_truth is not None else _find_ground_truth(enc)
    if gt_path is not None and not gt_path.is_file():
        raise LogError(f"{gt_path}: no such ground-truth file")
    gt_ns, gt_pose = read_tum_ns(gt_path) if gt_path is not None else (
        np.zeros(0, np.int64), np.zeros((0, 3)))
    imu_path = enc.parent / IMU
    gy_ns, gy_z = read_imu_csv(imu_path) if imu_path.is_file() else (
        np.zeros(0, np.int64), np.zeros(0))
    record: dict[str, Any] | None = None
    rec_path = enc.parent / RECORD
    if rec_path.is_file():
        try:
            raw = json.loads(rec_path.read_text(encoding="utf-8-sig"))
        except (OSError, ValueError) as exc:
            raise LogFormatError(f"{rec_path}: not valid JSON ({exc})") from exc
        if not isinstance(raw, dict):
            raise LogFormatError(f"{rec_path}: expected a JSON object")
        record = parse_run_record(raw, str(rec_path))
    origin = time_origin_ns(a[0] for a in (enc_ns, gt_ns, gy_ns) if a.size)
    warnings = [] if gt_path is not None else ["no ground-truth TUM file beside the encoders"]
    tpr = record["ticks_per_rev"] if record else None
    meta: dict[str, Any] = {
        **(record["meta"] if record else {}),
        "format": "csv",
        "ticks_per_rev_source": "omnical.json" if tpr else "unknown (CSV ticks carry none)",
        "warnings": warnings,
    }
    if gt_path is not None:
        meta["ground_truth_file"] = str(gt_path)
    if counter_bits:
        meta["counter_bits"] = int(counter_bits)
    if origin:
        meta["time_origin_ns"] = origin
    default_name = enc.parent.name if enc.name == ENCODERS else enc.stem
    return RunLog(
        name=(record or {}).get("name") or default_name,
        wheel_names=names,
        enc_t=ns_to_s(enc_ns, origin),
        ticks=ticks.astype(float),
        ticks_per_rev=tpr,
        gt_t=ns_to_s(gt_ns, origin),
        gt_pose=gt_pose,
        gyro_t=ns_to_s(gy_ns, origin),
        gyro_z=gy_z,
        source=str(enc),
        meta=meta,
    )


def write_csv_run(folder: PathLike, run: RunLog) -> list[Path]:
    """Write a run as a CSV folder, each file atomically.

    Writes ``encoders.csv`` (exact decimal stamps, integer ticks), ``groundtruth.tum`` if the
    run has ground truth, ``imu.csv`` if it has gyro data, and ``omnical.json`` (run name,
    ticks_per_rev, meta). The folder is created if needed.

    Parameters
    ----------
    folder : path-like
    run : RunLog

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    origin = int(run.meta.get("time_origin_ns", 0))
    written = []
    ticks = np.rint(run.ticks).astype(np.int64)
    if not np.array_equal(ticks, run.ticks):
        raise InputError(f"{run.source}: ticks must be whole numbers to write encoders.csv")
    enc_ns = s_to_ns(run.enc_t, origin)
    with atomic_write(out / ENCODERS) as fh:
        fh.write(",".join(("t", *run.wheel_names)) + "\n")
        for i in range(enc_ns.shape[0]):
            fh.write(format_ns(int(enc_ns[i])) + "," + ",".join(str(int(v)) for v in ticks[i])
                     + "\n")
    written.append(out / ENCODERS)
    if run.gt_t.size:
        written.append(write_tum(out / GROUND_TRUTH, run.gt_t, run.gt_pose,
                                 time_origin_ns=origin))
    if run.gyro_t.size:
        gy_ns = s_to_ns(run.gyro_t, origin)
        with atomic_write(out / IMU) as fh:
            fh.write("t,gyro_z\n")
            for i in range(gy_ns.shape[0]):
                fh.write(f"{format_ns(int(gy_ns[i]))},{float(run.gyro_z[i])!r}\n")
        written.append(out / IMU)
    with atomic_write(out / RECORD) as fh:
        json.dump(run_record(run, run.ticks_per_rev), fh, indent=2)
        fh.write("\n")
    written.append(out / RECORD)
    return written
