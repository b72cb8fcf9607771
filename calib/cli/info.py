"""``omnical info LOG... [--robot R] [--json]``: what is in a log, run by run.

For every log: its format and (MCAP) topics with type and message count, and for a bag the topic
each stream (joints, ground truth, gyro) would be read from, or, where that is not in the bag,
the topics of a type that would do with the flag that picks one; a bag without the joints
topic is listed so, not refused (unless ``--joints-topic`` named it). For every run: wheel
names, duration, each stream's sample count, median rate, largest gap and number of gaps longer
than twice the median period, the span where encoders and ground truth overlap, and the tick
resolution with where it came from (robot, file metadata, or inferred). A table on stdout, or
with ``--json`` the same as a JSON document ``{"logs": [{"path", "format", "topics", "runs"}]}``.

``info`` shows a log as it is: the unit checks that make the other commands refuse a log
(:mod:`calib.plausibility`: positions in millimetres, times in milliseconds, ...) and the gaps
at which they split a run are listed as warnings instead. The motion units need a robot:
``--robot``, or an OptiOdom session's own metadata; without one a note says so.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from calib.cli.common import (
    add_log_arguments,
    emit_json,
    log_read_options,
    robot_argument,
    robot_for_log,
)
from calib.plausibility import find_gaps, findings
from calib.robot import Robot
from calib.runlog import RunLog


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``info`` subcommand."""
    p = subparsers.add_parser(
        "info",
        help="summarise logs: streams, rates, gaps, overlap, tick resolution",
        description="Summarise logs (MCAP files, rosbag2 folders, OptiOdom sessions or runs, "
        "CSV folders): per run the wheel names, duration, rate and gaps of each stream, the "
        "encoder/ground-truth overlap and the tick resolution.",
    )
    add_log_arguments(p, logs_help="log file or folder")
    p.add_argument("--json", action="store_true", help="print a JSON summary instead of a table")
    p.set_defaults(func=run)


def stream_stats(t: ArrayLike) -> dict[str, Any]:
    """Sample count, span, median rate and gaps of one stream.

    Parameters
    ----------
    t : array_like, shape (N,)
        Stamps in s, increasing.

    Returns
    -------
    dict
        ``samples``, ``start_s``, ``end_s``, ``duration_s``, ``rate_hz`` (1 / median period),
        ``median_period_s``, ``largest_gap_s`` and ``gaps`` (intervals longer than twice the
        median period); NaN where undefined (fewer than two samples).
    """
    tt = np.asarray(t, dtype=float)
    nan = float("nan")
    out: dict[str, Any] = {"samples": int(tt.size), "start_s": nan, "end_s": nan,
                           "duration_s": 0.0, "rate_hz": nan, "median_period_s": nan,
                           "largest_gap_s": nan, "gaps": 0}
    if tt.size == 0:
        return out
    out.update(start_s=float(tt[0]), end_s=float(tt[-1]), duration_s=float(tt[-1] - tt[0]))
    if tt.size > 1:
        d = np.diff(tt)
        med = float(np.median(d))
        out.update(rate_hz=1.0 / med, median_period_s=med, largest_gap_s=float(d.max()),
                   gaps=int(np.count_nonzero(d > 2.0 * med)))
    return out


def gyro_dropouts(run: RunLog, most: int = 5) -> list[str]:
    """Warnings for the gyro's dropouts (:func:`calib.estimate.problem.gyro_gap_index`): the
    windows across them get no gyro term in ``calibrate --gyro``; at most ``most`` listed."""
    t = run.gyro_t
    if t.size < 3:  # no dropouts to find: the estimators need not load (omnical info is quick)
        return []
    from calib.estimate.problem import gyro_gap_index

    k = gyro_gap_index(t)
    out = [f"gyro dropout of {t[i + 1] - t[i]:.3g} s at {t[i]:.3f} s: calibrate --gyro leaves "
           "the windows across it without a gyro term" for i in k[:most]]
    if k.size > most:
        out.append(f"{k.size - most} more gyro dropouts")
    return out


def summarise_run(run: RunLog, robot: Robot | None = None) -> dict[str, Any]:
    """The ``info`` summary of one run (the items of ``runs`` in the JSON output).

    Its ``warnings`` are the reader's, then every :func:`calib.plausibility.findings` (with a
    robot: the motion units too), then the gaps at which the other commands split the run.
    """
    from calib.io import DERIVED_META

    lo, hi = run.overlap()
    notes = list(run.meta.get("warnings", []))
    notes += [str(problem) for problem in findings(run, robot)]
    notes += [f"{gap}: calibrate and evaluate split the run there" for gap in find_gaps(run)]
    notes += gyro_dropouts(run)
    tpr = run.ticks_per_rev
    return {
        "name": run.name,
        "source": run.source,
        "wheel_names": list(run.wheel_names),
        "duration_s": run.duration,
        "streams": {
            "encoders": stream_stats(run.enc_t),
            "ground_truth": stream_stats(run.gt_t),
            "gyro": stream_stats(run.gyro_t),
        },
        "overlap": {"start_s": lo, "end_s": hi,
                    "duration_s": (hi - lo) if math.isfinite(lo) else 0.0},
        "ticks_per_rev": tpr,
        "rad_per_tick": (2.0 * math.pi / tpr) if tpr else None,
        "ticks_per_rev_source": run.meta.get("ticks_per_rev_source", "unknown"),
        "time_origin_ns": int(run.meta.get("time_origin_ns", 0)),
        "warnings": notes,
        "meta": {k: v for k, v in run.meta.items() if k not in DERIVED_META},
    }


def summarise_log(path: str, runs: Sequence[RunLog], robot: Robot | None = None,
                  streams: dict[str, Any] | None = None, fmt: str | None = None,
                  topics: Sequence[dict[str, Any]] | None = None) -> dict[str, Any]:
    """The ``info`` summary of one log with its runs (:func:`summarise_run`).

    ``streams`` is a bag's :func:`calib.io.mcap_io.topic_choices`; ``fmt`` and ``topics`` stand
    in for the runs' own when there are none (a bag without its joints topic).
    """
    first = runs[0].meta if runs else {}
    out = {
        "path": path,
        "format": first.get("format", fmt or "unknown"),
        "topics": first.get("topics", list(topics or [])),
        "runs": [summarise_run(r, robot) for r in runs],
    }
    if streams is not None:
        out["streams"] = streams
    return out


def stream_lines(streams: dict[str, Any]) -> list[str]:
    """What each stream of a bag would be read from, or what could serve and its flag."""
    lines = []
    for key, c in streams.items():
        if c["used"]:
            lines.append(f"    {key:<6}  {c['topic']} ({c['type']})")
            continue
        why = ("not in the log" if c["type"] is None else
               f"{c['type']}, not {' or '.join(c['accepted'])}" if c["type"] not in c["accepted"]
               else "no messages")
        pick = (f"; could be {', '.join(c['candidates'])} (pick with {c['flag']} TOPIC)"
                if c["candidates"] else "")
        lines.append(f"    {key:<6}  {c['topic']}: {why}{pick}")
    return lines


def _f(x: Any, fmt: str) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return format(x, fmt)


def format_table(logs: Sequence[dict[str, Any]]) -> str:
    """The human-readable ``info`` output."""
    lines: list[str] = []
    for log in logs:
        runs = log["runs"]
        lines.append(f"{log['path']}")
        lines.append(f"  format {log['format']}, {len(runs)} run{'s' if len(runs) != 1 else ''}")
        if log["topics"]:
            lines.append("  topics:")
            width = max(len(t["topic"]) for t in log["topics"])
            for t in log["topics"]:
                lines.append(f"    {t['topic']:<{width}}  {t['type']:<32} {t['count']:>8} msgs")
        if log.get("streams"):
            lines.append("  reads:")
            lines += stream_lines(log["streams"])
        for key, label in (("wheel_names", "wheels"), ("ticks_per_rev", "ticks/rev")):
            values = {repr(r[key]) for r in runs}
            if len(values) == 1 and runs:
                r = runs[0]
                if key == "wheel_names":
                    lines.append(f"  wheels {', '.join(r['wheel_names'])}")
                else:
                    lines.append(
                        f"  ticks/rev {_f(r['ticks_per_rev'], 'g')} "
                        f"({_f(r['rad_per_tick'], '.6g')} rad/tick; {r['ticks_per_rev_source']})"
                    )
            elif runs:
                lines.append(f"  {label} differ between runs (see --json)")
        gyro = any(r["streams"]["gyro"]["samples"] for r in runs)
        cols = [("run", "<"), ("duration_s", ">"), ("enc_n", ">"), ("enc_hz", ">"),
                ("enc_gap_s", ">"), ("enc_gaps", ">"), ("gt_n", ">"), ("gt_hz", ">"),
                ("gt_gap_s", ">"), ("gt_gaps", ">"), ("overlap_s", ">")]
        if gyro:
            cols += [("imu_n", ">"), ("imu_hz", ">")]
        rows = []
        for r in runs:
            e, g, y = (r["streams"][k] for k in ("encoders", "ground_truth", "gyro"))
            row = [r["name"], _f(r["duration_s"], ".2f"), str(e["samples"]),
                   _f(e["rate_hz"], ".2f"), _f(e["largest_gap_s"], ".3f"), str(e["gaps"]),
                   str(g["samples"]),
                   _f(g["rate_hz"], ".2f"), _f(g["largest_gap_s"], ".3f"), str(g["gaps"]),
                   _f(r["overlap"]["duration_s"], ".2f")]
            if gyro:
                row += [str(y["samples"]), _f(y["rate_hz"], ".2f")]
            rows.append(row)
        widths = [max(len(c[0]), *(len(row[i]) for row in rows)) if rows else len(c[0])
                  for i, c in enumerate(cols)]
        lines.append("  " + "  ".join(f"{c[0]:{c[1]}{w}}" for c, w in zip(cols, widths,
                                                                             strict=True)))
        for row in rows:
            lines.append("  " + "  ".join(f"{v:{c[1]}{w}}" for v, c, w in zip(row, cols, widths,
                                                                              strict=True)))
        for r in runs:
            for w in r["warnings"]:
                lines.append(f"  warning: {r['name']}: {w}")
        lines += [f"  note: {n}" for n in log.get("notes", [])]
    return "\n".join(lines) + "\n"


#: The note of ``info`` on a log with ground truth whose motion units it could not check.
UNITS_NOTE = ("the motion units (m or mm, rad or deg, ticks per revolution) are checked against "
              "a robot: give --robot R")


def _summary(args: argparse.Namespace, path: str) -> dict[str, Any]:
    """One log's summary, judged with ``--robot`` or an OptiOdom session's own robot."""
    # the log readers load when the command runs
    from calib.io import detect_format, read_logs
    from calib.io.mcap_io import list_topics, topic_choices

    given = robot_argument(args)
    robot = robot_for_log(args, path)
    options = log_read_options(args)
    fmt = detect_format(path)
    streams = topics = None
    runs: list[RunLog] = []
    if fmt in ("mcap", "rosbag2"):
        topics = list_topics(path)
        streams = topic_choices(topics, options["topics"], robot)
    if streams is None or streams["joints"]["used"] or args.joints_topic:
        runs = read_logs([path], robot, check=False, split_gaps=False, **options)
    out = summarise_log(path, runs, robot, streams, fmt, topics)
    if streams is not None and not runs:
        out["notes"] = [f"no runs read: the joints topic {streams['joints']['topic']} is not in "
                        "the log; pick the joint states with --joints-topic TOPIC"]
    out["units_checked_with"] = None if robot is None else (
        robot.name if given is not None else f"{robot.name} (the session's own metadata)")
    if robot is None and any(r.has_ground_truth for r in runs):
        out["notes"] = [UNITS_NOTE]
    return out


def run(args: argparse.Namespace) -> int:
    """Run ``omnical info``."""
    from calib.io.detect import expand_logs

    logs = [_summary(args, str(path)) for path in expand_logs(args.logs)]
    if args.json:
        emit_json({"logs": logs})
    else:
        sys.stdout.write(format_table(logs))
    return 0
