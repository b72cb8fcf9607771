"""``make demo``: the main job end to end on the bundled logs, in well under two minutes.

:func:`run_demo` reads the bundled OMR IV logs of ``datasets/`` (see its ``MANIFEST.yaml``):

1. calibrates the per-wheel model on the three calibration runs (factor graph) and compares the
   estimate with the true robot behind the logs (``omr4_a_exciting.truth.yaml``);
2. dead-reckons the held-out run (UMBmark squares) with the nominal, calibrated and true robots;
3. runs the odometry EKF (:mod:`calib.odometry`) over the held-out run against the ground
   truth: the calibrated robot with encoders only and with the gyro, the nominal robot with the
   gyro (with encoders only it is the nominal dead reckoning of step 2);
4. calibrates the real OptiOdom omni3 robot on the bundled part of its sample
   (``datasets/optiodom-omni3/``: :data:`BUNDLED_TRAIN`, the square session) and evaluates it
   on the held-out joystick session (:data:`BUNDLED_TEST`) against the nominal robot; with
   ``--optiodom DIR`` (the full shared sample) on the README's reference split instead, also
   against the figures of Lin et al.;
5. writes a report folder that opens as ``index.html`` (:func:`calib.report.write_report` plus
   the held-out, filter and real-robot sections), ``headline.json`` with the figures, and
   prints where it is and the headline figures.

It needs nothing outside the repository, and runs the same on every machine: the bundled real
data are used even when the shared sample is beside the checkout.
``python -m calib.demo [-o DIR] [--optiodom DIR | --no-real-data]``.

The pieces are plain functions the notebooks and tests use too: :func:`load_bundled` and
:func:`calibrate_bundled`, :func:`evaluate_robots` and :func:`held_out_figure`,
:func:`filter_runs`, :func:`filter_track_at_truth` and :func:`filter_figure` for the EKF
against ground truth, and :func:`optiodom_study` for the real robot (with
:data:`OPTIODOM_TRAIN`, :data:`OPTIODOM_TEST` and :data:`LIN_ET_AL` for the reference split,
:data:`BUNDLED_OPTIODOM`, :data:`BUNDLED_TRAIN` and :data:`BUNDLED_TEST` for the bundled part).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from calib.errors import EstimateUnreliable, InputError, OmnicalError
from calib.estimate import CalibrationResult, EstimationOptions, calibrate
from calib.evaluate import dead_reckon_run, position_errors
from calib.files import atomic_write
from calib.html import Figure, Files, Section, Table, Text
from calib.io import read_log
from calib.json_types import to_json_types
from calib.report import RUN_COLUMNS, pyplot, run_rows, save_png, write_report
from calib.robot import Calibration, Robot
from calib.runlog import RunLog
from calib.studies import (
    LIN_ET_AL,
    OPTIODOM_ESTIMATOR,
    OPTIODOM_OPTIONS,
    OPTIODOM_TEST,
    OPTIODOM_TRAIN,
    REPO,
    FilterCase,
    RealRobotStudy,
    evaluate_robots,
    filter_runs,
    filter_track_at_truth,
    optiodom_study,
    shared_optiodom,
)
from calib.types import PathLike

__all__ = [
    "BUNDLED_OPTIODOM",
    "BUNDLED_TEST",
    "BUNDLED_TRAIN",
    "CALIBRATION_RUNS",
    "DATASETS",
    "HELD_OUT_RUN",
    "LIN_ET_AL",
    "OPTIODOM_OPTIONS",
    "OPTIODOM_TEST",
    "OPTIODOM_TRAIN",
    "TRUTH_FILE",
    "Bundled",
    "DemoResult",
    "FilterCase",
    "RealRobotStudy",
    "calibrate_bundled",
    "default_split",
    "evaluate_robots",
    "filter_figure",
    "filter_runs",
    "filter_track_at_truth",
    "held_out_figure",
    "load_bundled",
    "main",
    "optiodom_study",
    "real_robot_section",
    "run_demo",
    "shared_optiodom",
]

#: The bundled synthetic logs (``datasets/MANIFEST.yaml`` lists how each was made).
DATASETS = REPO / "datasets"
#: Calibration runs, held-out run and the truth file of the robot behind all of them.
CALIBRATION_RUNS = ("omr4_a_exciting", "omr4_b_exciting", "omr4_c_circle")
HELD_OUT_RUN = "omr4_d_umbmark"
TRUTH_FILE = "omr4_a_exciting.truth.yaml"

#: The bundled part of the OptiOdom omni3 sample (two sessions, MIT licence: its README and
#: LICENSE are inside; ``datasets/MANIFEST.yaml`` lists its files) and the demo's split of it.
BUNDLED_OPTIODOM = DATASETS / "optiodom-omni3"
BUNDLED_TRAIN = ("square/221220201934",)
BUNDLED_TEST = ("joystick/221220202228",)
Say = Callable[[str], None]


def default_split(root: PathLike) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The train and test sessions :func:`run_demo` uses for an OptiOdom omni3 folder.

    The README's reference split (:data:`OPTIODOM_TRAIN`, :data:`OPTIODOM_TEST`) when ``root``
    holds all of its sessions (the full shared sample), else the bundled part's
    (:data:`BUNDLED_TRAIN`, :data:`BUNDLED_TEST`).
    """
    base = Path(root)
    if all((base / s).is_dir() for s in OPTIODOM_TRAIN + OPTIODOM_TEST):
        return OPTIODOM_TRAIN, OPTIODOM_TEST
    return BUNDLED_TRAIN, BUNDLED_TEST


# --------------------------------------------------------------------------- the bundled logs
@dataclass(frozen=True)
class Bundled:
    """The bundled logs, read (:func:`load_bundled`).

    Attributes
    ----------
    nominal : Robot
        OMR IV as designed (the logs' nominal robot).
    truth : Calibration
        The true robot behind every log.
    calibration_runs : list of RunLog
        :data:`CALIBRATION_RUNS`, in order.
    held_out : RunLog
        :data:`HELD_OUT_RUN` (with gyro).
    """

    nominal: Robot
    truth: Calibration
    calibration_runs: list[RunLog]
    held_out: RunLog


def load_bundled(datasets: PathLike = DATASETS) -> Bundled:
    """Read the bundled logs and their truth file from ``datasets``."""
    data = Path(datasets)
    nominal = Robot.nominal_omr4()
    return Bundled(nominal, Calibration.from_yaml(data / TRUTH_FILE),
                   [read_log(data / f"{n}.mcap", nominal) for n in CALIBRATION_RUNS],
                   read_log(data / f"{HELD_OUT_RUN}.mcap", nominal))


def calibrate_bundled(bundled: Bundled) -> CalibrationResult:
    """The demo's calibration: per-wheel model, factor graph, on the calibration runs.

    Raises
    ------
    EstimateUnreliable
        If the calibration is not reliable.
    """
    result = calibrate(bundled.calibration_runs, bundled.nominal,
                       EstimationOptions(model="per-wheel"), "graph")
    if not result.reliable:
        raise EstimateUnreliable("the bundled logs cannot determine the calibration: "
                                 + "; ".join(result.messages))
    return result


# --------------------------------------------------------------------------- plots
_COLOURS = {"nominal": "tab:red", "calibrated": "tab:blue", "true robot": "tab:green"}


def held_out_figure(log: RunLog, robots: Mapping[str, Robot]) -> Any:
    """Dead reckoning of each robot on a run: paths beside position error over time.

    Parameters
    ----------
    log : RunLog
        With ground truth.
    robots : mapping of str to Robot

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.2))
    truth = None
    for label, robot in robots.items():
        t, est, truth = dead_reckon_run(log, robot)
        colour = _COLOURS.get(label)
        ax0.plot(est[:, 0], est[:, 1], lw=1, color=colour, label=label)
        ax1.plot(t - t[0], position_errors(est, truth) * 1e3, lw=0.8, color=colour, label=label)
    if truth is not None:
        ax0.plot(truth[:, 0], truth[:, 1], "k--", lw=1, label="ground truth")
    ax0.set_aspect("equal", adjustable="datalim")
    ax0.set_xlabel("x (m)")
    ax0.set_ylabel("y (m)")
    ax0.legend(fontsize=7)
    ax0.set_title(f"held-out run {log.name}: dead reckoning", fontsize=9)
    ax1.set_xlabel("time (s)")
    ax1.set_ylabel("position error (mm)")
    ax1.set_title("position error (mocap noise is 0.5 mm per axis)", fontsize=9)
    ax1.legend(fontsize=7)
    return fig


def filter_figure(cases: Sequence[FilterCase]) -> Any:
    """Position error of each :class:`FilterCase` over time with the filter's own std.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(9, 4))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for c, colour in zip(cases, colours * len(cases), strict=False):
        ax.plot(c.t - c.t[0], c.position_error_m * 1e3, lw=0.8, color=colour, label=c.label)
        ax.plot(c.t - c.t[0], c.position_std_m * 1e3, lw=1.2, ls="--", color=colour)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("position error (mm)")
    ax.set_title("Odometry EKF on the held-out run: error (solid) and the filter's own std "
                 "(dashed)", fontsize=9)
    ax.legend(fontsize=7)
    return fig


# --------------------------------------------------------------------------- the demo
@dataclass(frozen=True)
class DemoResult:
    """What :func:`run_demo` made.

    Attributes
    ----------
    report : Path
        The report folder (``index.html`` inside).
    calibration_file : Path
    headline : dict
        The figures printed and written to ``headline.json`` (JSON types).
    seconds : dict of str to float
        Wall time of each step and ``total``.
    """

    report: Path
    calibration_file: Path
    headline: dict[str, Any]
    seconds: dict[str, float]


def _truth_rows(cal: Calibration, truth: Robot) -> list[dict[str, Any]]:
    rows = []
    for w, s, t in zip(cal.robot.wheels, cal.std or (), truth.wheels, strict=False):
        rows.append({"wheel": w.name, "skew_error_deg": w.skew_deg - t.skew_deg,
                     "skew_error_sigma": (w.skew_deg - t.skew_deg) / s["skew_deg"],
                     "radius_error_um": (w.radius_m - t.radius_m) * 1e6,
                     "radius_error_sigma": (w.radius_m - t.radius_m) / s["radius_m"],
                     "arm_error_um": (w.arm_m - t.arm_m) * 1e6,
                     "arm_error_sigma": (w.arm_m - t.arm_m) / s["arm_m"]})
    return rows


_ERR_KEYS = ("final_position_m", "max_position_m", "final_heading_deg", "ape_rmse_m")
#: Header text of the demo's tables, per key.
_HEADERS = {
    "skew_error_deg": "skew error (deg)", "skew_error_sigma": "skew error / std",
    "radius_error_um": "radius error (um)", "radius_error_sigma": "radius error / std",
    "arm_error_um": "L error (um)", "arm_error_sigma": "L error / std",
    "final_position_m": "final position error (m)", "max_position_m": "max position error (m)",
    "final_heading_deg": "final heading error (deg)", "ape_rmse_m": "APE (m)",
    "rpe_rmse_m": "RPE (m)", "duration_s": "duration (s)", "path_length_m": "path (m)",
    "final_position_std_m": "filter's final position std (m)",
    "gated_samples": "slip-gated samples", "slip_events": "slip events", "label": "filter",
    "mean_final_position_m": "mean final position error (m)",
    "max_final_position_m": "max final position error (m)",
    "mean_final_heading_deg": "mean final heading error (deg)",
}
_REAL_HEADERS = {"nominal": "nominal", "calibrated": "calibrated", "lin_et_al": "Lin et al."}


def real_robot_section(folder: PathLike, study: RealRobotStudy) -> Section:
    """Write the real robot's calibration report into ``folder``; the main page's section.

    Parameters
    ----------
    folder : path-like
        Its report folder (:func:`calib.report.write_report` plus the test runs' errors),
        a subfolder of the main report so that the section can link to it.
    study : RealRobotStudy

    Returns
    -------
    calib.html.Section
        The summary against the nominal robot and Lin et al., with a link to the folder.
    """
    folder = Path(folder)
    res = study.result
    errs_cal = study.errors["calibrated"]
    test_section = Section("Test runs (held out)", [
        Table.from_records(run_rows(study.errors["nominal"], errs_cal),
                           "Dead-reckoning error per test run", columns=[k for k, _ in RUN_COLUMNS],
                           headers=dict(RUN_COLUMNS)),
    ])
    write_report(folder, study.train, study.nominal, res.calibration.robot,
                 res.calibration.to_dict(), res.identifiability.table(), [test_section],
                 "OptiOdom omni3: calibration on the "
                 + ("reference split" if study.reference_split else "bundled sessions"))
    s = study.summary()
    labels = tuple(s)  # nominal, calibrated and, on the reference split, lin_et_al
    where = ("" if study.reference_split else " (the bundled part of the sample, "
             "datasets/optiodom-omni3/; Lin et al.'s figures are for the reference split's "
             "test runs, so they are not compared here)")
    return Section("Real robot (OptiOdom omni3, Sousa et al. 2022)", [
        Text(f"Calibrated ({OPTIODOM_ESTIMATOR}, per-wheel) on "
             f"{', '.join(study.train_sessions)}; evaluated on the {len(study.test)} held-out "
             f"runs of {', '.join(study.test_sessions)}{where}."),
        Table(("measure", *(_REAL_HEADERS[k] for k in labels)),
              [(_HEADERS[k], *(s[label][k] for label in labels)) for k in LIN_ET_AL],
              "Test runs: mean and max final position error, mean final heading error"),
        Files([f"{folder.name}/index.html"], "Its calibration report:"),
    ])


def _write_json(path: Path, doc: Mapping[str, Any]) -> None:
    with atomic_write(path) as fh:
        json.dump(to_json_types(doc, nonfinite="null"), fh, indent=2, allow_nan=False)


def run_demo(out: PathLike = "demo-output", *, datasets: PathLike = DATASETS,
             optiodom: PathLike | None = BUNDLED_OPTIODOM,
             stream: TextIO | None = None) -> DemoResult:
    """Run the demo (module notes) into ``out``.

    Parameters
    ----------
    out : path-like
        Output folder (created): ``omr4_calib.yaml`` and ``report/``.
    datasets : path-like
        The bundled logs.
    optiodom : path-like or None
        The OptiOdom omni3 folder (default the bundled part, :data:`BUNDLED_OPTIODOM`), split by
        :func:`default_split`; None skips the real robot.
    stream : text stream, optional
        Where the progress and the headline figures are printed (default stdout).

    Returns
    -------
    DemoResult

    Raises
    ------
    EstimateUnreliable
        If a calibration is not reliable.
    """
    t_start = time.perf_counter()
    stream = stream or sys.stdout

    def say(text: str) -> None:
        stream.write(text + "\n")
        stream.flush()

    seconds: dict[str, float] = {}
    lap = time.perf_counter()

    def tick(name: str) -> None:
        nonlocal lap
        now = time.perf_counter()
        seconds[name] = now - lap
        lap = now

    data, root = Path(datasets), Path(out)
    report = root / "report"
    report.mkdir(parents=True, exist_ok=True)
    bundled = load_bundled(data)
    nominal, truth = bundled.nominal, bundled.truth.robot
    logs, held = bundled.calibration_runs, bundled.held_out
    say(f"omnical demo: OMR IV logs in {data}/: {len(logs)} calibration runs "
        f"({sum(r.duration for r in logs):.0f} s), held-out run {held.name} "
        f"({held.duration:.0f} s)")
    tick("read")

    result = calibrate_bundled(bundled)
    cal = result.calibration
    cal_file = root / "omr4_calib.yaml"
    cal.write(cal_file)
    tick("calibrate")
    say(f"calibrated the per-wheel model (factor graph) in {seconds['calibrate']:.1f} s "
        f"-> {cal_file}")
    truth_rows = _truth_rows(cal, truth)
    for w, s, row in zip(cal.robot.wheels, cal.std or (), truth_rows, strict=False):
        say(f"  {w.name}: skew {w.skew_deg:+.4f} +- {s['skew_deg']:.4f} deg "
            f"(error {row['skew_error_sigma']:+.1f} sigma), r {w.radius_m * 1e3:.4f} mm "
            f"({row['radius_error_sigma']:+.1f} sigma), L {w.arm_m * 1e3:.3f} mm "
            f"({row['arm_error_sigma']:+.1f} sigma)")

    robots = {"nominal": nominal, "calibrated": cal.robot, "true robot": truth}
    held_errs = {k: v[0] for k, v in evaluate_robots([held], robots).items()}
    tick("evaluate")
    say(f"held-out run {held.name}, dead reckoning (max position error / APE / final heading):")
    for label, e in held_errs.items():
        say(f"  {label:<11} {e.max_position_m:.4f} m / {e.ape_rmse_m:.4f} m / "
            f"{e.final_heading_deg:.2f} deg")

    # Without a gyro the nominal filter is the nominal dead reckoning above: not run again.
    cases = (filter_runs(held, {"nominal": nominal}, gyro=(True,))
             + filter_runs(held, {"calibrated": cal}, gyro=(False, True)))
    tick("odometry_filter")
    say(f"odometry EKF on {held.name} (final / max position error, own final std, "
        "slip-gated samples):")
    for c in cases:
        say(f"  {c.label:<28} {c.errors.final_position_m:.4f} m / "
            f"{c.errors.max_position_m:.4f} m, std {c.final_position_std_m:.4f} m, "
            f"gated {c.gated_samples}")

    real_section: list[Section] = []
    real: dict[str, Any] | None = None
    if optiodom is not None:
        train, test = default_split(optiodom)
        study = optiodom_study(optiodom, train, test)
        real_section = [real_robot_section(report / "omni3", study)]
        real = study.summary()
        tick("real_robot")
        say(f"real robot (OptiOdom omni3 in {optiodom}/): calibrated on {', '.join(train)} "
            f"({len(study.train)} runs), evaluated and reported in {seconds['real_robot']:.1f} s")
        say(f"held-out runs of {', '.join(test)} ({len(study.test)} runs), dead reckoning "
            "(mean final / max final position error / mean final heading error):")
        for label, v in real.items():
            say(f"  {label:<11} {v['mean_final_position_m']:.3f} m / "
                f"{v['max_final_position_m']:.3f} m / {v['mean_final_heading_deg']:.1f} deg")

    save_png(held_out_figure(held, robots), report / "held_out.png", bbox_inches="tight")
    save_png(filter_figure(cases), report / "odometry.png", bbox_inches="tight")
    headline: dict[str, Any] = {
        "calibration": {"file": str(cal_file), "runs": list(CALIBRATION_RUNS),
                        "against_truth": truth_rows},
        "held_out": {"run": held.name, **{k: v.as_dict() for k, v in held_errs.items()}},
        "odometry_filter": [c.as_dict() for c in cases],
        "real_robot": real,
    }
    sections = [
        Section("Against the true robot", [
            Text(f"The bundled logs were simulated from {TRUTH_FILE}; the calibration's error "
                 "in units of its own standard deviation should mostly lie within +-2."),
            Table.from_records(truth_rows, "Calibrated minus true", headers=_HEADERS),
        ]),
        Section(f"Held-out run ({held.name})", [
            Table.from_records([{"robot": k, **v.as_dict()} for k, v in held_errs.items()],
                               "Dead reckoning from the first ground-truth pose",
                               columns=("robot", *_ERR_KEYS, "rpe_rmse_m"), headers=_HEADERS),
            Figure("held_out.png", "Paths and position error over time."),
        ]),
        Section("Odometry EKF on the held-out run", [
            Text("calib.odometry's filter (batched path), started at the ground-truth pose; "
                 "the calibrated robot brings its parameter covariance (consider treatment). "
                 "The nominal robot with encoders only is its dead reckoning above."),
            Table.from_records([c.as_dict() for c in cases], "Filter against ground truth",
                               columns=("label", *_ERR_KEYS, "final_position_std_m",
                                        "gated_samples", "slip_events"), headers=_HEADERS),
            Figure("odometry.png", "Position error and the filter's own standard deviation."),
        ]),
        *real_section,
        Section("Headline figures", [Files(["headline.json"])]),
    ]
    _write_json(report / "headline.json", headline)
    write_report(report, logs, nominal, cal.robot, cal.to_dict(), result.identifiability.table(),
                 sections, "omnical demo: OMR IV calibration, held-out run and odometry EKF")
    tick("report")
    seconds["total"] = time.perf_counter() - t_start
    headline["seconds"] = dict(seconds)
    _write_json(report / "headline.json", headline)  # again, now with every step's time
    say(f"report: {report / 'index.html'}")
    say(f"done in {seconds['total']:.0f} s")
    return DemoResult(report, cal_file, headline, seconds)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m calib.demo``; returns the exit code (module notes)."""
    ap = argparse.ArgumentParser(prog="python -m calib.demo", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", default="demo-output", help="output folder (demo-output)")
    real = ap.add_mutually_exclusive_group()
    real.add_argument("--optiodom", metavar="DIR", default=str(BUNDLED_OPTIODOM),
                      help="OptiOdom omni3 folder for the real-robot part (default: the bundled "
                           "part, datasets/optiodom-omni3; the full shared sample, e.g. "
                           "../shared/datasets/optiodom-omni3, runs the reference split)")
    real.add_argument("--no-real-data", action="store_true",
                      help="skip the OptiOdom real-robot part")
    args = ap.parse_args(argv)
    try:
        optiodom = None if args.no_real_data else Path(args.optiodom)
        if optiodom is not None and not optiodom.is_dir():
            raise InputError(f"--optiodom {optiodom}: no such folder")
        run_demo(args.output, optiodom=optiodom)
    except OmnicalError as exc:
        sys.stderr.write(f"omnical demo: error: {exc}\n")
        return exc.exit_code
    return 0


if __name__ == "__main__":
    sys.exit(main())
