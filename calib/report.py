"""The calibration report folder: plots and the identifiability table (matplotlib, Agg).

:func:`write_report` writes, for the runs a calibration was fitted on:

- ``noise_study.png`` (when given a noise study, :mod:`calib.noise_plots`): the wheel-angle
  residuals against the calibration's noise model, three views per wheel, first of the plots;
- ``trajectories.png``: ground truth and nominal and calibrated dead reckoning, one panel per run;
- ``residuals.png``: calibrated position and heading error over time, the runs one after another;
- ``run_errors.png``: final position error per run, nominal beside calibrated;
- ``identifiability.md``: :func:`identifiability_markdown`;
- ``summary.json``: the calibration mapping plus ``per_run`` errors (strict JSON, NaN as null);
- ``index.html``: :func:`report_page` written by :func:`calib.html.write_index`: the fit
  summary, the parameters with their standard deviations beside the nominal robot, the
  identifiability table, the per-run errors and the plots (the noise study first, with a
  sentence per view saying what it tests, or a note why there is none), in one static page.

:func:`pyplot` and :func:`save_png` are the figure helpers every report of the project uses.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from numbers import Real
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from calib._files import atomic_write
from calib._json import to_json_types
from calib._typing import PathLike
from calib.evaluate import RunErrors, dead_reckon_run, position_errors, summarise, track_errors
from calib.html import Figure, Files, Item, Page, Section, Table, Text, write_index
from calib.robot import MocapExtrinsic, Robot
from calib.runlog import RunLog

if TYPE_CHECKING:
    from calib.estimate.noise_study import NoiseStudy


def clock_offset_lines(fit: Mapping[str, Any], covariance_order: Sequence[str] = (),
                       covariance: Any = None) -> list[str]:
    """The fitted clock offsets in words, one line per run (empty without them).

    The offset is ``encoder time = mocap time + offset`` (CONVENTIONS; ``fit["clock_offsets_s"]``):
    a positive offset means the encoder stamps are late, and subtracting it from them puts the
    encoders on the mocap clock.

    Parameters
    ----------
    fit : mapping
        A calibration's ``fit`` section.
    covariance_order : sequence of str
        Its covariance's entry names; ``clock_<k>`` (s) gives the k-th run's std.
    covariance : ndarray, shape (P, P), optional

    Returns
    -------
    list of str
    """
    offsets = fit.get("clock_offsets_s") or {}
    out = []
    for k, (name, value) in enumerate(offsets.items(), start=1):
        ms = float(value) * 1e3
        std = ""
        key = f"clock_{k}"
        if covariance is not None and key in covariance_order:
            i = list(covariance_order).index(key)
            std = f" +- {np.sqrt(float(np.asarray(covariance)[i, i])) * 1e3:.2f}"
        when = "later" if ms >= 0 else "earlier"
        out.append(f"clock offset of {name}: {ms:+.2f}{std} ms: its encoder stamps are "
                   f"{abs(ms):.2f} ms {when} than the mocap's for the same instant (encoder time "
                   f"= mocap time + offset; subtract it from the encoder stamps to put them on "
                   f"the mocap clock)")
    return out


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


#: Scalar entries of the ``fit`` record shown in the fit-summary table, in this order.
FIT_KEYS = ("estimator", "runs", "samples", "duration_s", "converged", "status", "message",
            "iterations", "cost", "variance_factor", "condition_number", "identifiable",
            "outlier_fraction", "rms_position_m", "rms_heading_deg")

#: Plots of the report folder with their captions, in page order.
FIGURES = (("trajectories.png", "Ground truth and dead reckoning with the nominal and the "
            "calibrated robot, from the first ground-truth pose, one panel per run."),
           ("run_errors.png", "Final position error per run, nominal beside calibrated."),
           ("residuals.png", "Calibrated dead-reckoning error over time, the runs one after "
            "another."))


def parameter_rows(summary: Mapping[str, Any], nominal: Robot) -> list[dict[str, Any]]:
    """The parameter table: one row per wheel, calibrated values with std beside the nominal.

    Parameters
    ----------
    summary : mapping
        The calibration mapping; its ``wheels`` carry ``skew_deg``, ``radius_m``, ``arm_m`` and
        optionally ``std``.
    nominal : Robot
        The robot before calibration (same wheel order).

    Returns
    -------
    list of dict
        Keys ``wheel``, ``skew_deg``, ``skew_std_deg``, ``radius_mm``, ``radius_std_mm``,
        ``arm_mm``, ``arm_std_mm``, ``nominal_skew_deg``, ``nominal_radius_mm``,
        ``nominal_arm_mm`` (std ``None`` when the calibration has none).
    """
    rows = []
    for w, n in zip(summary.get("wheels", []), nominal.wheels, strict=False):
        std = w.get("std") or {}
        rows.append({
            "wheel": w["name"],
            "skew_deg": w["skew_deg"], "skew_std_deg": std.get("skew_deg"),
            "radius_mm": w["radius_m"] * 1e3,
            "radius_std_mm": std["radius_m"] * 1e3 if "radius_m" in std else None,
            "arm_mm": w["arm_m"] * 1e3,
            "arm_std_mm": std["arm_m"] * 1e3 if "arm_m" in std else None,
            "nominal_skew_deg": n.skew_deg, "nominal_radius_mm": n.radius_m * 1e3,
            "nominal_arm_mm": n.arm_m * 1e3,
        })
    return rows


_PARAMETER_HEADERS = {
    "wheel": "wheel", "skew_deg": "skew (deg)", "skew_std_deg": "skew std (deg)",
    "radius_mm": "radius (mm)", "radius_std_mm": "radius std (mm)", "arm_mm": "arm L (mm)",
    "arm_std_mm": "L std (mm)", "nominal_skew_deg": "nominal skew (deg)",
    "nominal_radius_mm": "nominal radius (mm)", "nominal_arm_mm": "nominal L (mm)",
}

#: Columns of the per-run table: (key, header); ``nominal_``/``calibrated_`` prefixed keys come
#: from the two :class:`calib.evaluate.RunErrors` of a run.
RUN_COLUMNS = (("name", "run"), ("duration_s", "duration (s)"), ("path_length_m", "path (m)"),
               ("nominal_final_position_m", "final, nominal (m)"),
               ("calibrated_final_position_m", "final, calibrated (m)"),
               ("nominal_max_position_m", "max, nominal (m)"),
               ("calibrated_max_position_m", "max, calibrated (m)"),
               ("nominal_final_heading_deg", "heading, nominal (deg)"),
               ("calibrated_final_heading_deg", "heading, calibrated (deg)"),
               ("calibrated_ape_rmse_m", "APE, calibrated (m)"))


def run_rows(errs_nominal: Sequence[RunErrors],
             errs_calibrated: Sequence[RunErrors]) -> list[dict[str, Any]]:
    """The per-run table: errors of each run with the nominal and the calibrated robot.

    Parameters
    ----------
    errs_nominal, errs_calibrated : sequence of RunErrors
        The same runs, in the same order.

    Returns
    -------
    list of dict
        ``name``, ``duration_s``, ``path_length_m`` and every measure of
        :class:`calib.evaluate.RunErrors` prefixed ``nominal_`` and ``calibrated_``.
    """
    rows = []
    for a, b in zip(errs_nominal, errs_calibrated, strict=True):
        row: dict[str, Any] = {"name": a.name, "duration_s": a.duration_s,
                               "path_length_m": a.path_length_m}
        for label, e in (("nominal", a), ("calibrated", b)):
            row.update({f"{label}_{k}": v for k, v in e.as_dict().items()
                        if k not in ("name", "duration_s", "path_length_m")})
        rows.append(row)
    return rows


def error_summary_table(errs_nominal: Sequence[RunErrors], errs_calibrated: Sequence[RunErrors],
                        caption: str = "") -> Table:
    """Mean and max over runs (:func:`calib.evaluate.summarise`), nominal beside calibrated."""
    a, b = summarise(errs_nominal), summarise(errs_calibrated)
    return Table(("measure", "nominal", "calibrated"), [(k, a[k], b[k]) for k in a], caption)


def report_page(summary: Mapping[str, Any], nominal: Robot,
                identifiability: Sequence[Mapping[str, Any]], errs_nominal: Sequence[RunErrors],
                errs_calibrated: Sequence[RunErrors], extra_sections: Sequence[Section] = (),
                title: str | None = None, noise_items: Sequence[Item] = ()) -> Page:
    """The ``index.html`` page of a calibration report folder.

    Parameters
    ----------
    summary : mapping
        The calibration mapping (:meth:`calib.robot.Calibration.to_dict`).
    nominal : Robot
    identifiability : sequence of mapping
        Rows ``{"parameter", "std_natural_units"}``.
    errs_nominal, errs_calibrated : sequence of RunErrors
        Per-run errors of the fitted runs with each robot.
    extra_sections : sequence of Section
        Added after the plots (the demo adds its held-out evaluation and odometry filter).
    title : str, optional
        Default ``"Calibration of <name>"``.
    noise_items : sequence of calib.html.Item
        The noise study's figure and text (:func:`calib.noise_plots.noise_items`), first in
        the plots section.

    Returns
    -------
    calib.html.Page
    """
    fit = summary.get("fit", {})
    sub = (f"model {summary.get('model', '?')}, estimator {fit.get('estimator', '?')}, "
           f"{len(errs_calibrated)} run(s); nominal robot {nominal.name}")
    fit_items: list[Any] = [Table.from_mapping(fit, "Fit", keys=FIT_KEYS)]
    ext = summary.get("mocap_extrinsic")
    if ext:
        fit_items.append(Table.from_mapping(ext, "Mocap marker offset (base frame)"))
    noise = summary.get("noise")
    if noise:
        fit_items.append(Table.from_mapping(noise, "Noise model"))
    gyro = fit.get("gyro")
    if gyro:
        fit_items += gyro_tables(gyro)
    params = Table.from_records(parameter_rows(summary, nominal),
                                "Calibrated parameters (std: one standard deviation)",
                                headers=_PARAMETER_HEADERS)
    inflation = fit.get("std_inflation") or {}
    ident_rows = [{"parameter": r["parameter"], "std_natural_units": r["std_natural_units"],
                   "std_inflation": inflation.get(r["parameter"])} for r in identifiability]
    ident: list[Any] = [
        Table.from_records(ident_rows, "Standard deviation in natural units (above 1: not "
                           "determined)", headers={"std_natural_units": "std (natural units)",
                                                   "std_inflation": "std inflation"}),
        Text("Natural units: skew 0.01 rad (0.57 deg), radius and arm 1 % of their value, "
             "marker offset 1 cm, clock offset 10 ms, gyro scale error 1 %, gyro delay 10 ms, "
             "gyro bias 0.01 rad/s."),
        Table.from_mapping({"condition number (natural units)": fit.get("condition_number"),
                            "identifiable": fit.get("identifiable")}, "Conditioning"),
    ]
    ident += [Text(f"Weakly observable: {w}") for w in fit.get("weak_directions", [])]
    ident += [Text(f"Note: {n}") for n in fit.get("notes", [])]
    ident += [Text(f"Down-weighted run (inconsistent with the others): {r}")
              for r in fit.get("downweighted_runs", [])]
    outliers = fit.get("outliers") or {}
    if outliers:
        ident.append(Table(("run", "odometry factors (slip)", "mocap samples (glitches)"),
                           [(k, o.get("odometry_outliers"), o.get("mocap_outliers"))
                            for k, o in outliers.items()], "Set aside by the robust loss"))
    runs = [Table.from_records(run_rows(errs_nominal, errs_calibrated),
                               "Dead-reckoning error per run (from the first ground-truth pose)",
                               columns=[k for k, _ in RUN_COLUMNS], headers=dict(RUN_COLUMNS)),
            error_summary_table(errs_nominal, errs_calibrated, "Over the runs")]
    sections = [Section("Fit summary", fit_items), Section("Parameters", [params]),
                Section("Identifiability", ident), Section("Runs", runs),
                Section("Plots", [*noise_items, *(Figure(src, cap) for src, cap in FIGURES)]),
                *extra_sections,
                Section("Files", [Files(["summary.json", "identifiability.md"])])]
    return Page(title or f"Calibration of {summary.get('name', nominal.name)}", sections, sub)


def gyro_tables(gyro: Mapping[str, Any]) -> list[Table]:
    """The fit's gyro section (``fit.gyro``) as tables: scale error and delay, bias per run."""
    main = Table(("quantity", "estimate", "std"), [
        ("scale error c (true rate = (1 - c) (measured - bias))", gyro.get("scale_error"),
         gyro.get("scale_error_std")),
        ("delay of its stamps on the encoders' clock, ms", 1e3 * gyro.get("delay_s", np.nan),
         1e3 * gyro.get("delay_std_s", np.nan)),
        ("spacing of the pose variables between the fixes, s", gyro.get("knot_step_s"), None),
    ], "Gyro (estimated with the calibration)")
    std = gyro.get("bias_std_radps", {})
    bias = Table(("run", "bias, rad/s", "std, rad/s"),
                 [(run, b, std.get(run)) for run, b in gyro.get("bias_radps", {}).items()],
                 "Gyro bias per run")
    return [main, bias]


def _extrinsic(summary: Mapping[str, Any]) -> MocapExtrinsic | None:
    """The calibration mapping's ``mocap_extrinsic`` (None without one)."""
    e = summary.get("mocap_extrinsic")
    if not e:
        return None
    return MocapExtrinsic(float(e.get("x_m", 0.0)), float(e.get("y_m", 0.0)),
                          float(e.get("yaw_deg", 0.0)), bool(e.get("estimated", False)))


def write_report(
    folder: PathLike, logs: Sequence[RunLog], nominal: Robot, calibrated: Robot,
    summary: Mapping[str, Any], identifiability: Sequence[Mapping[str, Any]],
    extra_sections: Sequence[Section] = (), title: str | None = None,
    noise_study: NoiseStudy | str | None = None,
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
    extra_sections : sequence of calib.html.Section
        More sections for ``index.html`` (after the plots); the files they refer to must be in
        ``folder`` already.
    title : str, optional
        Title of ``index.html`` (:func:`report_page`).
    noise_study : NoiseStudy or str, optional
        The calibration's noise study (:func:`calib.noise_plots.calibration_noise_study`),
        drawn as ``noise_study.png`` first of the plots; or a note saying why there is none
        (:data:`calib.noise_plots.FIXES_NOTE`), shown in its place. None: neither.

    Returns
    -------
    list of Path
        The files written, in the order of the module notes (``index.html`` last).
    """
    plt = pyplot()
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    noise: list[Item] = []
    if noise_study is not None:
        from calib.noise_plots import NOISE_FIGURE, noise_items

        names = [w.name for w in calibrated.wheels]
        noise = noise_items(out, noise_study, names)
        if not isinstance(noise_study, str):
            written.append(out / NOISE_FIGURE)
    n = len(logs)
    cols = min(n, 4)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.4 * rows), squeeze=False)
    # Dead-reckon every run once per robot; plots and errors share the tracks.
    tracks_nom = [dead_reckon_run(run, nominal) for run in logs]
    # The calibrated track is the marker's when the calibration fitted a marker offset, as
    # in ``omnical evaluate`` (the nominal robot's is the base's, as its baseline).
    ext = _extrinsic(summary)
    tracks_cal = [dead_reckon_run(run, calibrated, ext) for run in logs]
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
    page = report_page(summary, nominal, identifiability, errs_nom, errs_cal, extra_sections,
                       title, noise)
    written.append(write_index(out, page))
    return written
