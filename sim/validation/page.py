"""The batch's plots and its ``index.html``."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from calib.html import Figure, Files, Measured, Page, Section, Table, Text, write_index
from calib.report import pyplot, save_png
from calib.types import (
    Array,
    PathLike,
)
from sim.validation.robots import model_key, parameter_names
from sim.validation.scenario import ODOMETRY_ROBOTS, SWEEP_UNITS, Scenario
from sim.validation.summary import column


# ---------------------------------------------------------------------------- plots, page
def _short(model: str) -> str:
    return "per-wheel" if model in ("per-wheel", "per_wheel") else model


def plot_bound(summary_point: Mapping[str, Any], path: PathLike) -> Path:
    """RMSE over the bound and coverage of the 95 % intervals per parameter, one column of
    panels per model."""
    plt = pyplot()
    models = list(summary_point["models"])
    fig, axes = plt.subplots(2, len(models), figsize=(4.5 * len(models), 6), squeeze=False)
    for j, m in enumerate(models):
        params = summary_point["models"][m]["parameters"]
        names = list(params)
        x = np.arange(len(names))
        ax1, ax2 = axes[0, j], axes[1, j]
        ax1.bar(x, [params[p]["rmse_over_crb"] for p in names], 0.6, color="C0")
        ax2.bar(x, [params[p]["coverage_95"] for p in names], 0.6, color="C1")
        ax1.axhline(1.0, color="k", lw=0.8)
        ax1.axhline(1.5, color="r", ls="--", lw=0.8, label="1.5x bound")
        ax2.axhspan(0.90, 0.98, color="g", alpha=0.15, label="90-98 %")
        ax2.axhline(0.95, color="k", lw=0.8)
        ax2.set_ylim(0.0, 1.05)
        ax1.set_title(f"{_short(m)} model")
        for ax in (ax1, ax2):
            ax.set_xticks(x, names, rotation=30, fontsize=8)
        if j == 0:
            ax1.set_ylabel("RMSE / Cramer-Rao bound")
            ax2.set_ylabel("coverage of 95 % intervals")
            ax1.legend(fontsize=8)
            ax2.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return save_png(fig, path)


def draw_normalised(ax: Any, z: Mapping[str, Array], bins: int = 40) -> None:
    """Density histograms of ``error / reported std`` per label, clipped at +-4, against the
    standard normal density (the labels count the values)."""
    for label, values in z.items():
        ax.hist(np.clip(values, -4, 4), bins=bins, range=(-4, 4), density=True, alpha=0.5,
                label=f"{label} ({np.size(values)} values)")
    grid = np.linspace(-4, 4, 200)
    ax.plot(grid, np.exp(-grid**2 / 2) / np.sqrt(2 * np.pi), "k", label="N(0, 1)")
    ax.set_ylabel("density")


def plot_normalised(rows: Sequence[Mapping[str, Any]], scenario: Scenario,
                    path: PathLike) -> Path:
    """Histogram of error / reported std over every parameter, against N(0, 1), per model."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    per_model = {}
    for m in scenario.models:
        key = model_key(m)
        ok = [r for r in rows if r.get(f"{key}_status") == "ok"]
        z = np.concatenate([column(ok, f"{key}_err_{p}") / column(ok, f"{key}_std_{p}")
                            for p in parameter_names(scenario, m)]) if ok else np.array([])
        z = z[np.isfinite(z)]
        if z.size:
            per_model[_short(m)] = z
    draw_normalised(ax, per_model)
    ax.set_xlabel("(estimate - truth) / reported std")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_png(fig, path)


def plot_odometry(rows: Sequence[Mapping[str, Any]], path: PathLike) -> Path:
    """Held-out final position errors of dead reckoning and the EKF, per robot (box plots)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(9, 4), sharey=True)
    for ax, kind, title in zip(axes, ("dr_final", "ekf_final"), ("dead reckoning", "EKF"),
                               strict=True):
        data, labels = [], []
        for robot in ODOMETRY_ROBOTS:
            col = column(rows, f"{kind}_{robot}_m") * 1e3
            col = col[np.isfinite(col)]
            if col.size:
                data.append(col)
                labels.append(_short(robot))
        if data:
            ax.boxplot(data)
            ax.set_xticks(np.arange(1, len(data) + 1), labels)
        ax.set_title(f"held-out final position error, {title}")
        ax.set_yscale("log")
    axes[0].set_ylabel("mm")
    fig.tight_layout()
    return save_png(fig, path)


def plot_sweep(summary: Mapping[str, Any], scenario: Scenario, path: PathLike) -> Path:
    """RMSE against the swept value beside the Cramer-Rao bound, per model and parameter."""
    plt = pyplot()
    models = list(scenario.models)
    fig, axes = plt.subplots(1, len(models), figsize=(5 * len(models), 4), squeeze=False)
    values = [p["sweep_value"] for p in summary["points"]]
    param = scenario.sweep_parameter or ""
    for ax, m in zip(axes[0], models, strict=True):
        names = parameter_names(scenario, m)
        show = [n for n in names if n in ("skew_1", "radius", "arm", "radius_1", "arm_1",
                                          "marker_x")]
        for k, name in enumerate(show):
            pts = [p["models"][m]["parameters"][name] for p in summary["points"]]
            color = f"C{k}"
            unit = pts[0]["unit"]
            ax.plot(values, [q["rmse"] for q in pts], "o-", color=color,
                    label=f"{name} RMSE ({unit})")
            ax.plot(values, [q["crb"] for q in pts], "--", color=color,
                    label=f"{name} bound")
        ax.set_xlabel(f"{param} ({SWEEP_UNITS.get(param, '')})")
        ax.set_ylabel("error (deg or mm)")
        ax.set_yscale("log")
        ax.set_title(f"{_short(m)} model")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return save_png(fig, path)


#: Columns of the page's parameter table (:func:`parameter_table`).
PARAMETER_COLUMNS = ("parameter", "unit (of RMSE, bound, std)", "RMSE ± SE", "bound",
                     "RMSE / bound ± SE", "mean reported std", "coverage of the 95 % interval "
                     "(%) ± SE")


def parameter_table(point: Mapping[str, Any], model: str) -> Table:
    """One model's parameter figures of a sweep point, for a person to read.

    The RMSE and RMSE / bound carry their standard error over the ``n`` reliable robots
    (relative ``1 / sqrt(2 n)``, that of a root-mean-square of Gaussian errors), the coverage
    its binomial standard error (``sqrt(p (1 - p) / n)``), each rounded to it
    (:func:`calib.html.format_with_std`); the bound and the mean reported std, whose spread the
    summary does not keep, to 6 significant digits.

    Parameters
    ----------
    point : mapping
        A point of the batch summary (``points[k]``).
    model : str

    Returns
    -------
    calib.html.Table
        :data:`PARAMETER_COLUMNS`, one row per parameter.
    """
    s = point["models"][model]
    n = int(s["ok"])
    rel = 1.0 / math.sqrt(2 * n) if n else math.nan
    rows = []
    for p, v in s["parameters"].items():
        cov = 100.0 * v["coverage_95"]
        cov_se = math.sqrt(cov * (100.0 - cov) / n) if n else math.nan
        rows.append((p, v["unit"], Measured(v["rmse"], v["rmse"] * rel), v["crb"],
                     Measured(v["rmse_over_crb"], v["rmse_over_crb"] * rel),
                     v["mean_reported_std"], Measured(cov, cov_se)))
    caption = (f"{_short(model)} model: {s['ok']} of {s['robots']} robots reliable, "
               f"{s['unreliable']} unreliable, {s['failed']} failed")
    return Table(PARAMETER_COLUMNS, rows, caption=caption)


def write_page(results_dir: PathLike, scenario: Scenario, summary: Mapping[str, Any],
               figures: Sequence[tuple[str, str]], files: Sequence[str]) -> Path:
    """The folder's ``index.html`` (:mod:`calib.html`): plots, scenario, tables, files.

    The plots come first; the tables give units in their headers and each figure with a
    standard error rounded to it (:func:`parameter_table`).
    """
    sections = [Section("Plots", [Figure(name, caption) for name, caption in figures]),
                Section("Scenario", [Text(scenario.description or scenario.name),
                                     Table.from_mapping(scenario.as_dict())])]
    for point in summary["points"]:
        title = ("Results" if point["sweep_value"] is None else
                 f"{scenario.sweep_parameter} = {point['sweep_value']:g}")
        items: list[Any] = [parameter_table(point, m) for m in point["models"]]
        odo = point["odometry"]
        items.append(Table(
            ["robot", "dead reckoning final error (median, mm)",
             "EKF final error (median, mm)",
             "dead reckoning improvement over nominal (median ratio)"],
            [[_short(r), 1e3 * odo["dr_final_median_m"][r], 1e3 * odo["ekf_final_median_m"][r],
              odo["dr_final_improvement"].get(r, math.nan) if r != "nominal" else 1.0]
             for r in ODOMETRY_ROBOTS],
            caption=f"held-out run, {point['robots']} robots, "
                    f"{point['seconds_per_robot']:.2f} s per robot"))
        sections.append(Section(title, items))
    sections.append(Section("Files", [Files(list(files))]))
    page = Page(f"Validation batch: {scenario.name}", sections,
                subtitle=f"{summary['robots']} robots")
    return write_index(results_dir, page)
