"""The calibration report folder: plots and the identifiability table (matplotlib, Agg).

:func:`write_report` writes, for the runs a calibration was fitted on:

- ``trajectories.png``: ground truth and nominal and calibrated dead reckoning, one panel per run;
- ``residuals.png``: calibrated position and heading error over time, the runs one after another;
- ``run_errors.png``: final position error per run, nominal beside calibrated;
- ``identifiability.md``: :func:`identifiability_markdown`;
- ``summary.json``: the calibration mapping plus ``per_run`` errors (strict JSON, NaN as null).

:func:`pyplot` and :func:`save_png` are the figure helpers every report of the project uses.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from numbers import Real
from pathlib import Path
from typing import Any

import numpy as np

from calib._files import atomic_write
from calib._json import to_json_types
from calib._typing import PathLike
from calib.evaluate import dead_reckon_run, position_errors, track_errors
from calib.robot import Robot
from calib.runlog import RunLog


def pyplot() -> Any:
    """:mod:`matplotlib.pyplot` on the file-only Agg backend."""
    # Imported on first use: matplotlib would add 0.4 s to every start of the command line.
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_png(fig: Any, path: PathLike, dpi: int = 110, **savefig: Any) -> Path:
    """Write ``fig`` as a PNG, whole or not at all, and close it.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : path-like
    dpi : int
        Resolution, dots per inch.
    **savefig
        Further keyword arguments of :meth:`matplotlib.figure.Figure.savefig`.

    Returns
    -------
    Path
        ``path``.
    """
    out = Path(path)
    with atomic_write(out, "wb") as fh:
        fig.savefig(fh, format="png", dpi=dpi, **savefig)
    pyplot().close(fig)
    return out


def identifiability_markdown(summary: Mapping[str, Any],
                             identifiability: Sequence[Mapping[str, Any]]) -> str:
    """The text of ``identifiability.md``.

    Parameters
    ----------
    summary : mapping
        The calibration mapping (:meth:`calib.robot.Calibration.to_dict`); its ``fit`` record
        gives the condition number, weak directions, notes, down-weighted runs and outliers.
        A missing or non-numeric condition number is written as ``n/a``.
    identifiability : sequence of mapping
        Rows ``{"parameter", "std_natural_units"}`` (std in natural units).

    Returns
    -------
    str
        Markdown, ending in a newline.
    """
    lines = ["# Identifiability", "", "| parameter | std (natural units) |", "|---|---|"]
    lines += [f"| {row['parameter']} | {row['std_natural_units']:.3g} |" for row in
              identifiability]
    lines += ["", "Natural units: skew 0.01 rad (0.57 deg), radius and arm 1 % of their value, "
              "marker offset 1 cm, clock offset 10 ms. Above 1 is not determined.", ""]
    fit = summary.get("fit", {})
    cond = fit.get("condition_number")
    cond_text = f"{cond:.3g}" if isinstance(cond, Real) and not isinstance(cond, bool) else "n/a"
    lines.append(f"Condition number (natural units): {cond_text}")
    for w in fit.get("weak_directions", []):
        lines.append(f"- weakly observable: {w}")
    for note in fit.get("notes", []):
        lines.append(f"- note: {note}")
    for r in fit.get("downweighted_runs", []):
        lines.append(f"- down-weighted run (inconsistent with the others): {r}")
    outliers = fit.get("outliers", {})
    if outliers:
        lines += ["", "## Set aside by the robust loss", "",
                  "| run | odometry factors (slip) | spans (s) | mocap samples (glitches) |",
                  "|---|---|---|---|"]
        for name, o in outliers.items():
            spans = ", ".join(f"{a:.2f}-{b:.2f}" for a, b in o["odometry_spans_s"])
            lines.append(f"| {name} | {o['odometry_outliers']} | {spans or '-'} | "
                         f"{o['mocap_outliers']} |")
    return "\n".join(lines) + "\n"


def write_report(
    folder: PathLike, logs: Sequence[RunLog], nominal: Robot, calibrated: Robot,
    summary: Mapping[str, Any], identifiability: Sequence[Mapping[str, Any]],
) -> list[Path]:
    """Write the report files (module notes) into ``folder``, created if missing.

    Parameters
    ----------
    folder : path-like
    logs : sequence of RunLog
        Runs with ground truth (those the calibration was fitted on).
    nominal, calibrated : Robot
        The robot before and after calibration.
    summary : mapping
        The calibration mapping (:meth:`calib.robot.Calibration.to_dict`).
    identifiability : sequence of mapping
        :meth:`calib.estimate.identifiability.Identifiability.table`.

    Returns
    -------
    list of Path
        The files written, in the order of the module notes.
    """
    plt = pyplot()
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    n = len(logs)
    cols = min(n, 4)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.4 * rows), squeeze=False)
    # Dead-reckon every run once per robot; plots and errors share the tracks.
    tracks_nom = [dead_reckon_run(run, nominal) for run in logs]
    tracks_cal = [dead_reckon_run(run, calibrated) for run in logs]
    errs_nom = [track_errors(r.name, *tr) for r, tr in zip(logs, tracks_nom, strict=True)]
    errs_cal = [track_errors(r.name, *tr) for r, tr in zip(logs, tracks_cal, strict=True)]
    for ax, run, (_, est_n, truth), (_, est_c, _) in zip(axes.ravel(), logs, tracks_nom,
                                                          tracks_cal, strict=False):
        ax.plot(truth[:, 0], truth[:, 1], "k-", lw=1.5, label="ground truth")
        ax.plot(est_n[:, 0], est_n[:, 1], "-", color="tab:red", lw=1, label="nominal")
        ax.plot(est_c[:, 0], est_c[:, 1], "-", color="tab:blue", lw=1, label="calibrated")
        ax.set_title(run.name, fontsize=8)
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Dead reckoning from the first ground-truth pose (m)")
    written.append(save_png(fig, out / "trajectories.png", bbox_inches="tight"))

    fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    offset = 0.0
    for t, est, truth in tracks_cal:
        head = np.degrees(est[:, 2] - truth[:, 2])
        axes[0].plot(t - t[0] + offset, position_errors(est, truth) * 1000, lw=0.8)
        axes[1].plot(t - t[0] + offset, head, lw=0.8)
        offset += float(t[-1] - t[0]) + 1.0
    axes[0].set_ylabel("position error (mm)")
    axes[1].set_ylabel("heading error (deg)")
    axes[1].set_xlabel("time, runs one after another (s)")
    fig.suptitle("Calibrated dead-reckoning error over time")
    written.append(save_png(fig, out / "residuals.png", bbox_inches="tight"))

    fig, ax = plt.subplots(figsize=(max(5, 0.5 * n + 2), 3.5))
    x = np.arange(n)
    ax.bar(x - 0.2, [e.final_position_m for e in errs_nom], 0.4, color="tab:red",
           label="nominal")
    ax.bar(x + 0.2, [e.final_position_m for e in errs_cal], 0.4, color="tab:blue",
           label="calibrated")
    ax.set_xticks(x, [r.name for r in logs], rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("final position error (m)")
    ax.legend(fontsize=8)
    written.append(save_png(fig, out / "run_errors.png", bbox_inches="tight"))

    with atomic_write(out / "identifiability.md") as fh:
        fh.write(identifiability_markdown(summary, identifiability))
    written.append(out / "identifiability.md")
    payload = dict(summary)
    payload["per_run"] = [{"nominal": a.as_dict(), "calibrated": b.as_dict()}
                          for a, b in zip(errs_nom, errs_cal, strict=True)]
    with atomic_write(out / "summary.json") as fh:
        json.dump(to_json_types(payload, nonfinite="null"), fh, indent=2, allow_nan=False)
    written.append(out / "summary.json")
    return written
