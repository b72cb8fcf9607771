"""OptiOdom logs (Sousa et al. 2022): session folders of synchronised encoder and mocap runs.

A session folder holds ``<id>_metadata.csv`` and ``<id>_run-NN.csv``. The metadata rows are
``key,value,...``: ``type`` (``omni3``), ``ngear`` and ``encRes`` (ticks per wheel revolution =
ngear x encRes), ``Li`` (arm, m), ``Di`` (wheel diameters, m), ``N`` (runs) and per run
``gt_ti``, ``gt_tf``, ``odo_ti``, ``odo_tf`` (s), plus ``imarkers`` and empty rows we keep as they
are. Each run row is ``time, x_gt, y_gt, theta_gt, ticks1, ticks2, ticks3``: stamps in s, the
mocap pose (m, m, rad, continuous heading) and the ticks counted in the cycle that ends at that
row. The first row is the start: its pose is the start pose and the ticks it carries were
counted before it, so the cumulative ticks are 0 there and sum the later rows' increments (the
dropped first-row ticks are kept in ``meta["first_row_ticks"]``).

:data:`RUN_FILE` and :data:`METADATA_FILE` are the file-name patterns :mod:`calib.io.detect`
recognises a session by; lines and numbers are parsed with :mod:`calib.io.text`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from calib.errors import LogError, LogFormatError
from calib.io.records import StreamBuffer, ns_to_s
from calib.io.text import (
    check_position,
    parse_float,
    parse_int,
    parse_time_ns,
    split_rows,
    text_lines,
)
from calib.robot import LENGTH_RANGE_M, TICKS_PER_REV_RANGE, Robot
from calib.runlog import RunLog
from calib.types import PathLike

__all__ = [
    "METADATA_FILE",
    "RUN_FILE",
    "OptiOdomMetadata",
    "read_metadata",
    "read_optiodom",
    "read_optiodom_robot",
    "read_run_file",
]

#: File name of a run, ``<id>_run-NN.csv`` (groups ``id`` and ``nn``).
RUN_FILE = re.compile(r"^(?P<id>.+)_run-(?P<nn>\d+)\.csv$")
#: File name of a session's metadata, ``<id>_metadata.csv`` (group ``id``).
METADATA_FILE = re.compile(r"^(?P<id>.+)_metadata\.csv$")
_COLUMNS = "time, x_gt, y_gt, theta_gt, ticks1, ticks2, ticks3"
_PER_RUN = ("gt_ti", "gt_tf", "odo_ti", "odo_tf")


@dataclass(frozen=True)
class OptiOdomMetadata:
    """What an OptiOdom ``<id>_metadata.csv`` says.

    Attributes
    ----------
    session : str
        The session id.
    robot_type : str
        ``omni3`` (the only type read here).
    ngear, enc_res : float
        Gear ratio and encoder counts per motor turn.
    arm_m : tuple of float
        ``Li``, one per wheel (one value in the file is repeated).
    diameter_m : tuple of float
        ``Di``, one per wheel.
    n_runs : int
        ``N``.
    per_run : dict
        ``gt_ti``, ``gt_tf``, ``odo_ti``, ``odo_tf``: one value per run (s).
    imarkers : tuple of int
    source : str
    """

    session: str
    robot_type: str
    ngear: float
    enc_res: float
    arm_m: tuple[float, ...]
    diameter_m: tuple[float, ...]
    n_runs: int
    per_run: dict[str, tuple[float, ...]]
    imarkers: tuple[int, ...]
    source: str

    @property
    def ticks_per_rev(self) -> float:
        """Ticks per wheel revolution, ngear x encRes."""
        return self.ngear * self.enc_res

    def robot(self) -> Robot:
        """The robot the metadata implies, built on :meth:`Robot.optiodom_omni3`."""
        template = Robot.optiodom_omni3()
        wheels = tuple(
            replace(w, radius_m=d / 2.0, arm_m=a)
            for w, d, a in zip(template.wheels, self.diameter_m, self.arm_m, strict=True)
        )
        return replace(template, ticks_per_rev=self.ticks_per_rev, wheels=wheels)

    def run_meta(self, nn: int) -> dict[str, Any]:
        """The metadata values of run ``nn`` (1-based); absent entries are left out."""
        out: dict[str, Any] = {}
        for key, values in self.per_run.items():
            if 1 <= nn <= len(values):
                out[key] = values[nn - 1]
        return out


def read_metadata(path: PathLike) -> OptiOdomMetadata:
    """Parse an OptiOdom ``<id>_metadata.csv``.

    Raises
    ------
    LogFormatError
        A missing or non-numeric field, a robot type other than ``omni3``, wrong counts.
    """
    p = Path(path)
    m = METADATA_FILE.match(p.name)
    if m is None:
        raise LogFormatError(f"{p}: OptiOdom metadata files are named <id>_metadata.csv")
    rows: dict[str, list[str]] = {}
    for _k, line in text_lines(p):
        cells = [c.strip() for c in line.split(",")]
        if cells and cells[0]:
            rows[cells[0]] = [c for c in cells[1:] if c]
    if not rows:
        raise LogFormatError(f"{p}: empty file; expected OptiOdom metadata rows key,value,...")
    src = str(p)

    def numbers(key: str, count: int | None = None) -> tuple[float, ...]:
        if key not in rows or not rows[key]:
            raise LogFormatError(f"{src}: OptiOdom metadata needs a row {key!r} with values")
        vals = tuple(parse_float(v, key, f"{src}: row {key}") for v in rows[key])
        if count is not None and len(vals) != count:
            raise LogFormatError(
                f"{src}: OptiOdom metadata row {key!r} must have {count} values, got {len(vals)}"
            )
        return vals

    robot_type = (rows.get("type") or [""])[0]
    if robot_type != "omni3":
        raise LogFormatError(
            f"{src}: OptiOdom robot type {robot_type!r}; only 'omni3' (three omni wheels) is "
            "supported"
        )
    (ngear,) = numbers("ngear", 1)
    (enc_res,) = numbers("encRes", 1)
    arm = numbers("Li")
    if len(arm) == 1:
        arm = arm * 3
    if len(arm) != 3:
        raise LogFormatError(f"{src}: OptiOdom metadata row 'Li' must have 1 or 3 values")
    diam = numbers("Di", 3)
    (n_runs,) = numbers("N", 1)
    per_run = {key: numbers(key) for key in _PER_RUN if rows.get(key)}
    imarkers = tuple(parse_int(v, "imarkers", f"{src}: row imarkers")
                     for v in rows.get("imarkers", []))
    if ngear <= 0 or enc_res <= 0 or min(arm) <= 0 or min(diam) <= 0:
        raise LogFormatError(f"{src}: ngear, encRes, Li and Di must be positive")
    lo, hi = TICKS_PER_REV_RANGE
    if not lo <= ngear * enc_res <= hi:
        raise LogFormatError(f"{src}: ngear x encRes = {ngear * enc_res:g} ticks per revolution;"
                             f" expected {lo:g} to {hi:g}")
    lo, hi = LENGTH_RANGE_M
    if not all(lo <= v <= hi for v in (*arm, *(d / 2 for d in diam))):
        raise LogFormatError(f"{src}: Li and Di / 2 must be between {lo:g} and {hi:g} m")
    return OptiOdomMetadata(m["id"], robot_type, ngear, enc_res, arm, diam, int(n_runs),
                            per_run, imarkers, src)


def _session_files(path: Path) -> list[tuple[Path, list[tuple[int, Path]]]]:
    """(metadata file, [(NN, run file)]) per session in a folder, or for one run file."""
    if path.is_file():
        m = RUN_FILE.match(path.name)
        if m is None:
            raise LogFormatError(f"{path}: OptiOdom run files are named <id>_run-NN.csv")
        meta = path.parent / f"{m['id']}_metadata.csv"
        if not meta.is_file():
            raise LogFormatError(
                f"{path}: an OptiOdom run file needs its session metadata {meta.name} beside it"
            )
        return [(meta, [(int(m["nn"]), path)])]
    metas = sorted(f for f in path.iterdir() if METADATA_FILE.match(f.name))
    if not metas:
        raise LogFormatError(
            f"{path}: OptiOdom session folder without <id>_metadata.csv; expected the metadata "
            "file beside the <id>_run-NN.csv files"
        )
    out = []
    for meta in metas:
        sid = METADATA_FILE.match(meta.name)["id"]  # type: ignore[index]
        runs = []
        for f in path.iterdir():
            m = RUN_FILE.match(f.name)
            if m is not None and m["id"] == sid:
                runs.append((int(m["nn"]), f))
        if not runs:
            raise LogFormatError(f"{path}: session {sid} has metadata but no {sid}_run-NN.csv")
        out.append((meta, sorted(runs)))
    return out


def read_optiodom_robot(path: PathLike) -> Robot:
    """The robot an OptiOdom session's metadata implies.

    ``ticks_per_rev = ngear * encRes``, radii ``Di / 2``, arm ``Li``, ``beta = (30, 150, 270)``
    deg and every ``encoder_sign = -1`` (the :meth:`Robot.optiodom_omni3` template).

    Parameters
    ----------
    path : path-like
        Session folder, ``<id>_metadata.csv`` or a run file beside it.

    Raises
    ------
    LogError
        If the path does not exist.
    LogFormatError
        If it is not an OptiOdom session, or its metadata is invalid.
    """
    p = Path(path)
    if not p.exists():
        raise LogError(f"{p}: no such file or folder")
    if p.is_file() and METADATA_FILE.match(p.name):
        return read_metadata(p).robot()
    sessions = _session_files(p)
    return read_metadata(sessions[0][0]).robot()


def read_optiodom(path: PathLike) -> list[RunLog]:
    """Read every run of an OptiOdom session folder, or one run file.

    Returns
    -------
    list of RunLog
        Named ``<id>_run-NN``, wheels ``wheel_1..3`` (the :meth:`Robot.optiodom_omni3` names),
        ``ticks_per_rev`` from the metadata, encoder and ground-truth stamps identical; meta
        holds ``session``, ``run``, ``gt_ti``, ``gt_tf``, ``odo_ti``, ``odo_tf``, ``imarkers``,
        ``first_row_ticks``.
    """
    p = Path(path)
    if not p.exists():
        raise LogError(f"{p}: no such file or folder")
    runs = []
    for meta_path, files in _session_files(p):
        md = read_metadata(meta_path)
        robot = md.robot()
        for nn, f in files:
            warnings = []
            if nn > md.n_runs:
                warnings.append(f"run {nn} is beyond the metadata's N = {md.n_runs}")
            extra = {"session": md.session, "run": nn, **md.run_meta(nn),
                     "imarkers": list(md.imarkers), "warnings": warnings,
                     "ticks_per_rev_source": (f"OptiOdom metadata (ngear {md.ngear:g} x encRes "
                                              f"{md.enc_res:g})")}
            runs.append(read_run_file(f, robot.wheel_names, md.ticks_per_rev, extra))
    return runs


def read_run_file(path: PathLike, wheel_names: tuple[str, ...], ticks_per_rev: float,
                  meta: dict[str, Any]) -> RunLog:
    """Read one ``<id>_run-NN.csv`` (see the module notes on the first row).

    Raises
    ------
    LogFormatError
        Empty file, rows without 7 numbers, NaN, non-integer ticks.
    TimestampError
        Stamps that are not strictly increasing.
    """
    p = Path(path)
    src = str(p)
    buf = StreamBuffer(6, what="OptiOdom", source=src, where="line {}")
    rule = f"OptiOdom run rows must have 7 entries ({_COLUMNS})"
    for k, parts, where in split_rows(p, text_lines(p), 7, rule):
        pose = [parse_float(v, "pose value", where) for v in parts[1:4]]
        check_position(pose[0], pose[1], where)
        ticks = [float(parse_int(v, "tick count", where)) for v in parts[4:]]
        buf.append(parse_time_ns(parts[0], where), pose + ticks, k)
    t_ns, v = buf.arrays()
    if t_ns.size == 0:
        raise LogFormatError(f"{p}: empty file; expected OptiOdom rows {_COLUMNS}")
    inc = v[:, 3:]
    cum = np.zeros_like(inc)
    np.cumsum(inc[1:], axis=0, out=cum[1:])
    t = ns_to_s(t_ns, 0)
    m = RUN_FILE.match(p.name)
    name = f"{m['id']}_run-{m['nn']}" if m else p.stem
    return RunLog(
        name=name,
        wheel_names=wheel_names,
        enc_t=t,
        ticks=cum,
        ticks_per_rev=float(ticks_per_rev),
        gt_t=t.copy(),
        gt_pose=np.column_stack([v[:, 0], v[:, 1], np.unwrap(v[:, 2])]),
        source=src,
        meta={"format": "optiodom", **meta, "first_row_ticks": [int(x) for x in inc[0]]},
    )
