"""Pose fixes: a few ground-truth poses per run, measured by hand (floor marks, tape measure).

One fixes file holds the fixes of every run of a calibration, one pose per row::

    # omnical pose fixes: run, stamp, position and heading of the robot's base frame
    run,t_s,x_m,y_m,yaw_deg
    run_01,start,0.000,0.000,0.0
    run_01,end,3.412,0.018,90.5
    run_02,start,0,0,0
    run_02,41.250,2.001,-1.334,-30

- UTF-8 text (a byte-order mark is skipped), comma separated, blanks around fields ignored;
  blank lines and lines starting with ``#`` are skipped.
- The first other line is the header ``run,t_s,x_m,y_m,yaw_deg``, exactly.
- ``run``: the name of a run of the logs (as ``omnical info`` prints it: the file stem, the
  OptiOdom run id ``<session>_run-NN``, the MCAP run name ...).
- ``t_s``: the stamp in seconds on the log's own clock (as its files write them, epoch stamps
  too), or ``start`` / ``end``: the first / last encoder sample of the run, for a robot that
  stands still on its mark when the log starts and stops.
- ``x_m``, ``y_m``: position in m; ``yaw_deg``: heading in degrees, counter-clockwise (any
  finite value; only its value modulo 360 matters), all in the world frame of the marks, which
  may differ from run to run (each run's fixes only need to share one frame).
- Every run needs at least two fixes (its start and its end); no two fixes of a run at the same
  stamp; every value finite (no NaN).

Every error is one line naming the file and the line. :func:`read_fixes` parses a file into a
:class:`FixTable`; :func:`apply_fixes` puts its poses into runs as their ground truth (the
runs' own ground truth, if any, is replaced); :func:`write_fixes` writes a table back.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from calib.errors import InputError, LogFormatError
from calib.files import atomic_write
from calib.io.records import format_ns, s_to_ns
from calib.io.text import (
    check_position,
    first_line,
    parse_float,
    parse_time_ns,
    split_rows,
    text_lines,
)
from calib.runlog import RunLog
from calib.types import Array, PathLike

__all__ = ["ANCHORS", "HEADER", "MIN_FIXES_PER_RUN", "FixTable", "PoseFix", "apply_fixes",
           "read_fixes", "write_fixes"]

#: The header line of a fixes file.
HEADER = ("run", "t_s", "x_m", "y_m", "yaw_deg")
#: Stamps that name the first and the last encoder sample of a run.
ANCHORS = ("start", "end")
#: Fewest fixes a run needs.
MIN_FIXES_PER_RUN = 2
#: A stamp this close to the encoder span (s) counts as inside it (and is moved onto its end).
STAMP_TOLERANCE_S = 1e-6
#: Largest heading magnitude in a fixes file, deg (a heading beyond it is a unit error).
MAX_YAW_DEG = 1e6


@dataclass(frozen=True)
class PoseFix:
    """One measured pose of a run.

    Attributes
    ----------
    run : str
        Run name.
    stamp : int or str
        Stamp in ns on the log's own clock, or ``"start"`` / ``"end"`` (:data:`ANCHORS`).
    x_m, y_m : float
        Position, m.
    yaw_rad : float
        Heading, rad (as given, not wrapped).
    line : int
        Line of the file it came from (0 when built in memory).
    """

    run: str
    stamp: int | str
    x_m: float
    y_m: float
    yaw_rad: float
    line: int = 0


@dataclass(frozen=True)
class FixTable:
    """The fixes of a file, in file order.

    Attributes
    ----------
    source : str
        Where they came from, for messages.
    fixes : tuple of PoseFix
    """

    source: str
    fixes: tuple[PoseFix, ...]

    @property
    def runs(self) -> tuple[str, ...]:
        """Run names in order of first appearance."""
        return tuple(dict.fromkeys(f.run for f in self.fixes))

    def for_run(self, name: str) -> tuple[PoseFix, ...]:
        """The fixes of run ``name`` (file order)."""
        return tuple(f for f in self.fixes if f.run == name)

    @classmethod
    def from_runs(cls, runs: Iterable[RunLog], which: Sequence[int] = (0, -1),
                  source: str = "<memory>") -> FixTable:
        """Fixes taken from the runs' own ground truth (by default its first and last pose).

        Parameters
        ----------
        runs : iterable of RunLog
            Runs with ground truth.
        which : sequence of int
            Indices into each run's ground-truth samples.
        source : str

        Raises
        ------
        InputError
            For a run without ground truth or an index it does not have.
        """
        out = []
        for run in runs:
            m = run.gt_t.size
            if any(not -m <= i < m for i in which):
                raise InputError(f"{run.source}: run {run.name!r} has {m} ground-truth poses, "
                                 f"not the samples {list(which)}")
            origin = int(run.meta.get("time_origin_ns", 0))
            for i in which:
                x, y, th = run.gt_pose[i]
                out.append(PoseFix(run.name, int(s_to_ns(run.gt_t[i], origin)),
                                   float(x), float(y), float(th)))
        return cls(source, tuple(out))


def read_fixes(path: PathLike) -> FixTable:
    """Read a fixes file (format in the module docstring).

    Raises
    ------
    LogFormatError
        For an empty file, a wrong header, a row without 5 entries, an empty run name, a
        stamp that is neither a number nor ``start`` / ``end``, a value that is not a finite
        number or out of range, two fixes of one run at the same stamp, or a run with fewer
        than :data:`MIN_FIXES_PER_RUN` fixes.
    LogError
        If the file cannot be read.
    """
    p = Path(path)
    lines = ((k, line) for k, line in text_lines(p) if not line.lstrip().startswith("#"))
    header = first_line(lines)
    if header is None:
        raise LogFormatError(f"{p}: empty fixes file; expected the header "
                             f"{','.join(HEADER)} and one row per pose")
    cols = tuple(c.strip() for c in header[1].split(","))
    if cols != HEADER:
        raise LogFormatError(f"{p}: fixes files must start with the header {','.join(HEADER)}, "
                             f"got {header[1][:80]!r} at line {header[0]}")
    rule = f"fixes rows must have 5 entries ({', '.join(HEADER)})"
    fixes: list[PoseFix] = []
    seen: dict[tuple[str, int | str], int] = {}
    for k, parts, where in split_rows(p, lines, len(HEADER), rule):
        run = parts[0].strip()
        if not run:
            raise LogFormatError(f"{where}: empty run name; expected the name of a run")
        text = parts[1].strip()
        stamp: int | str = text if text in ANCHORS else parse_time_ns(text, where)
        x, y = (parse_float(v, name, where) for v, name in zip(parts[2:4], HEADER[2:4],
                                                                strict=True))
        yaw = parse_float(parts[4], "yaw_deg", where)
        check_position(x, y, where)
        if abs(yaw) > MAX_YAW_DEG:
            raise LogFormatError(f"{where}: yaw_deg = {yaw:g} is out of range; expected degrees "
                                 f"(at most {MAX_YAW_DEG:g} in magnitude)")
        if (run, stamp) in seen:
            raise LogFormatError(f"{where}: run {run!r} already has a fix at t_s = {text} "
                                 f"(line {seen[run, stamp]}); expected one pose per stamp")
        seen[run, stamp] = k
        fixes.append(PoseFix(run, stamp, x, y, float(np.radians(yaw)), k))
    if not fixes:
        raise LogFormatError(f"{p}: no fixes after the header; expected one row per pose")
    table = FixTable(str(p), tuple(fixes))
    for name in table.runs:
        mine = table.for_run(name)
        if len(mine) < MIN_FIXES_PER_RUN:
            raise LogFormatError(
                f"{p}: line {mine[0].line}: run {name!r} has {len(mine)} fix; expected at least "
                f"{MIN_FIXES_PER_RUN} per run (its start and its end)")
    return table


def _resolve(fix: PoseFix, run: RunLog, where: str) -> float:
    """A fix's stamp on the run's time axis (s)."""
    if fix.stamp == "start":
        return float(run.enc_t[0])
    if fix.stamp == "end":
        return float(run.enc_t[-1])
    assert isinstance(fix.stamp, int)
    t = (fix.stamp - int(run.meta.get("time_origin_ns", 0))) / 1e9
    lo, hi = float(run.enc_t[0]), float(run.enc_t[-1])
    if lo - STAMP_TOLERANCE_S <= t <= hi + STAMP_TOLERANCE_S:
        return min(max(t, lo), hi)  # a stamp written to the ns may round past the span's end
    if not lo <= t <= hi:
        origin = int(run.meta.get("time_origin_ns", 0))
        raise InputError(
            f"{where}: t_s = {format_ns(fix.stamp)} is outside the encoder span of run "
            f"{run.name!r} ({format_ns(int(s_to_ns(lo, origin)))} to "
            f"{format_ns(int(s_to_ns(hi, origin)))} s); use start or end for its ends")
    return t


def apply_fixes(runs: Sequence[RunLog], table: FixTable) -> list[RunLog]:
    """The runs with their fixes of ``table`` as ground truth (poses sorted by time).

    Each run's own ground truth, if any, is replaced; ``meta["fixes"]`` records the file.
    Its gyro and encoders are kept.

    Raises
    ------
    InputError
        If a run has no fixes in the table, the table names a run that is not among
        ``runs`` (or two runs share the name), a stamp lies outside its run's encoder span,
        or ``start`` / ``end`` falls on the same stamp as another fix of the run.
    """
    names = [r.name for r in runs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"{table.source}: runs {dup} appear more than once among the logs; "
                         "fixes name runs, so run names must be distinct")
    unknown = [n for n in table.runs if n not in names]
    if unknown:
        line = table.for_run(unknown[0])[0].line
        raise InputError(f"{table.source}: line {line}: run {unknown[0]!r} is not among the "
                         f"logs' runs ({', '.join(names)})")
    missing = [n for n in names if n not in table.runs]
    if missing:
        raise InputError(f"{table.source}: no fixes for run(s) {', '.join(missing)}; every "
                         f"run needs at least {MIN_FIXES_PER_RUN} (its start and its end)")
    out = []
    for run in runs:
        mine = table.for_run(run.name)
        stamps: dict[float, int] = {}
        t, pose = [], []
        for f in mine:
            where = f"{table.source}: line {f.line}"
            tf = _resolve(f, run, where)
            if tf in stamps:
                raise InputError(f"{where}: run {run.name!r} already has a fix at this stamp "
                                 f"(line {stamps[tf]}); expected one pose per stamp")
            stamps[tf] = f.line
            t.append(tf)
            pose.append((f.x_m, f.y_m, f.yaw_rad))
        order = np.argsort(t)
        gt_pose: Array = np.asarray(pose, dtype=float)[order]
        gt_pose[:, 2] = np.unwrap(gt_pose[:, 2])
        out.append(replace(run, gt_t=np.asarray(t, dtype=float)[order], gt_pose=gt_pose,
                           meta={**run.meta, "fixes": table.source}))
    return out


def write_fixes(path: PathLike, table: FixTable | Mapping[str, Sequence[PoseFix]]) -> Path:
    """Write fixes as a fixes file (atomically), readable by :func:`read_fixes`.

    Stamps are written as exact decimal seconds (or ``start`` / ``end``), positions and
    headings with round-trip precision.
    """
    fixes = table.fixes if isinstance(table, FixTable) else tuple(
        f for group in table.values() for f in group)
    rows = ["# omnical pose fixes (calib.io.fixes)", ",".join(HEADER)]
    for f in fixes:
        if "," in f.run or not f.run.strip() or f.run != f.run.strip():
            raise InputError(f"run name {f.run!r} cannot be written in a fixes file (commas "
                             "or blanks at its ends)")
        stamp = f.stamp if isinstance(f.stamp, str) else format_ns(f.stamp)
        rows.append(f"{f.run},{stamp},{f.x_m!r},{f.y_m!r},{float(np.degrees(f.yaw_rad))!r}")
    p = Path(path)
    with atomic_write(p) as fh:
        fh.write("\n".join(rows) + "\n")
    return p
