"""Files of a calibration plan (``omnical plan``): waypoints, reference poses, plot, summary.

For each run ``run_NN`` of a :class:`sim.plan.Plan` the plan folder gets

- ``run_NN.waypoints.txt``: the waypoint rows ``x y v omega`` (m, m, m/s, rad/s, space
  separated, ``#`` comments) that ``omnical simulate --waypoints`` and
  :func:`sim.trajectories.waypoints` read, in the frame of the run's start pose;
- ``run_NN.tum``: the body poses the robot should follow, TUM at 100 Hz (``t x y z qx qy qz qw``);

and, once per plan, ``plan.png`` (paths, wheel speeds against the limit, predicted standard
deviations, with a gyro also those without it) and ``plan.json`` (:func:`plan_summary`; with a
gyro its ``gyro`` section, :func:`gyro_summary`). The writers write into a folder the
caller stages (:class:`calib.files.Outputs`), so a plan is written whole or not at all.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from calib.files import atomic_write
from calib.io import write_tum
from calib.json_types import to_json_types
from calib.report import pyplot, save_png
from calib.types import PathLike
from sim.plan import Plan, PlannedRun, motion_peaks, report_std

#: Rate of the reference poses, Hz (CONVENTIONS: motion plans).
REFERENCE_RATE_HZ = 100.0
PNG_NAME = "plan.png"
JSON_NAME = "plan.json"


def waypoint_text(run: PlannedRun, plan: Plan) -> str:
    """The waypoint file of a run: comment header, then one ``x y v omega`` row per waypoint.

    Values are written with round-trip precision, so the file reproduces the planned motion.
    """
    lines = [
        f"# omnical plan ({plan.reference}): {run.name}, {run.duration_s:.2f} s, robot "
        f"{plan.robot.name}",
        "# rows: x y v omega (m, m, m/s, rad/s) in the frame of the start pose; v and omega of a",
        "# row govern the straight segment to it; every segment starts and ends at rest with",
        f"# speed ramps of {run.accel_mps2!r} m/s^2 (sim.trajectories.waypoints accel_mps2)",
    ]
    if plan.reference == "fixes":
        lines.append("# start on a marked pose, measure the end pose (fix) when it stops")
    if plan.noise.gyro:
        lines.append("# log the yaw-rate gyro during the run (omnical calibrate --reference "
                     "fixes --gyro)")
    lines.append("# x y v omega")
    lines += [" ".join(repr(float(v)) for v in row) for row in run.waypoints]
    return "\n".join(lines) + "\n"


def plan_summary(plan: Plan, files: Mapping[str, list[str]] | None = None,
                 target: Mapping[str, float] | None = None,
                 time_needed_s: float | None = None) -> dict[str, Any]:
    """What ``plan.json`` holds and ``--json`` prints: the plan and its predicted accuracy."""
    runs = []
    for r in plan.runs:
        pk = motion_peaks(r.trajectory, plan.robot)
        entry: dict[str, Any] = {
            "name": r.name, "duration_s": r.duration_s, "waypoints": int(r.waypoints.shape[0]),
            "accel_mps2": r.accel_mps2, "peaks": {k: float(v) for k, v in vars(pk).items()},
            "within_limits": pk.within(plan.limits),
        }
        if files and r.name in files:
            entry["files"] = files[r.name]
        if plan.reference == "fixes":
            end = r.reference(REFERENCE_RATE_HZ)[1][-1]
            entry["end_pose"] = {"x_m": float(end[0]), "y_m": float(end[1]),
                                 "yaw_deg": float(np.degrees(end[2]))}
        runs.append(entry)
    out: dict[str, Any] = {
        "format": "omnical-plan/1",
        "reference": plan.reference,
        "robot": plan.robot.name,
        "model": "shared",
        "duration_s": plan.duration_s,
        "limits": {"max_wheel_speed_radps": plan.limits.max_wheel_speed_radps,
                   "max_accel_mps2": plan.limits.max_accel_mps2,
                   "max_extent_m": plan.limits.max_extent_m, "source": plan.limits.source},
        "noise": {k: None if v is None else float(v) for k, v in vars(plan.noise).items()},
        "predicted_std": plan.std_report(),
        "covariance": {"order": list(plan.names), "units": "rad, m",
                       "matrix": plan.covariance.tolist()},
        "runs": runs,
        "optimiser": {"evaluations": plan.evaluations, "pattern": plan.pattern.tolist()},
        "notes": plan_notes(plan),
    }
    if plan.baseline:
        out["baseline"] = {"name": plan.baseline["name"],
                           "duration_s": plan.duration_s if plan.reference == "mocap" else None,
                           "std": dict(zip(plan.names, plan.baseline["std"], strict=True)),
                           "peaks": plan.baseline.get("peaks", {}),
                           "ratio": plan.ratio_to_baseline()}
    if plan.noise.gyro:
        out["gyro"] = gyro_summary(plan)
    if target is not None:
        out["target_std"] = dict(target)
        out["time_needed_s"] = time_needed_s
    return out


def gyro_summary(plan: Plan) -> dict[str, Any]:
    """The ``gyro`` section of ``plan.json``: what the gyro buys (empty without a gyro).

    ``sigma_radps``, ``rate_hz`` and ``step_s`` are the gyro and the knot spacing the bound
    assumes. ``plan_without`` holds the predicted std (report units) of the plan made without
    the gyro, and ``ratio`` this plan's predicted std over it, per model parameter: what the
    gyro buys. ``same_runs_without`` holds these runs' predicted std without the gyro and the
    ratio to it: how much this plan relies on the gyro. ``nuisance_std`` is the bound of the
    gyro's own entries, named as :func:`calib.estimate.cramer_rao_bound` names them, each in
    its unit (scale error dimensionless, each run's bias rad/s), which the calibration
    estimates too.
    """
    if not plan.noise.gyro:
        return {}
    out: dict[str, Any] = {"sigma_radps": plan.noise.gyro_sigma_radps,
                           "rate_hz": plan.noise.gyro_rate_hz,
                           "step_s": plan.noise.options(plan.reference).gyro_step_s}
    if plan.without_gyro is not None:
        out["plan_without"] = {"predicted_std": plan.without_gyro.std_report(),
                               "duration_s": plan.without_gyro.duration_s,
                               "pattern": plan.without_gyro.pattern.tolist()}
        out["ratio"] = plan.ratio_to_no_gyro()
    same = plan.std_same_runs_without_gyro()
    if same is not None:
        out["same_runs_without"] = {
            "predicted_std": report_std(np.diag(np.square(same)), plan.names),
            "ratio": plan.ratio_to_same_runs_without_gyro()}
    out["nuisance_std"] = dict(plan.gyro.get("nuisance_std", {}))
    return out


def plan_notes(plan: Plan) -> list[str]:
    """What a reader of the plan should know about how it was bounded."""
    notes = ["bound: Cramer-Rao bound of the factor graph at the nominal robot, from a "
             "noise-free log of the planned motion"]
    if plan.reference == "fixes":
        notes.append("fixes: the estimator has one ground-truth noise, so the fix noise is "
                     "given as its mocap noise (sigma_pos_m, sigma_yaw_deg)")
        notes.append("fixes: the bound is cramer_rao_bound on the runs declared as pose fixes "
                     "(sim.plan.fixes_bound), what omnical calibrate --fixes / --reference "
                     "fixes fits")
    if plan.noise.gyro:
        notes.append("gyro: the runs are planned for the bound with the yaw-rate gyro "
                     "(calibrate --reference fixes --gyro); its scale error, delay and a bias "
                     "per run are estimated too, and predicted_std is the model parameters' "
                     "bound with them unknown; gyro.ratio compares it with the plan made "
                     "without the gyro (what the gyro buys), gyro.same_runs_without with these "
                     "runs without it (how much they rely on it: log the gyro on every run)")
    if any(r.accel_mps2 != 0.5 for r in plan.runs):
        notes.append("drive the waypoints with the speed-ramp acceleration in their header "
                     "(omnical simulate --waypoints FILE --waypoint-accel MPS2)")
    return notes


def write_plan(plan: Plan, folder: PathLike, target: Mapping[str, float] | None = None,
               time_needed_s: float | None = None) -> dict[str, Any]:
    """Write every file of a plan into ``folder`` (which must exist); returns the summary.

    Each file is written whole or not at all (:func:`calib.files.atomic_write`); the caller
    makes the set all or none by staging ``folder``.
    """
    out = Path(folder)
    files: dict[str, list[str]] = {}
    for r in plan.runs:
        wp_path = out / f"{r.name}.waypoints.txt"
        with atomic_write(wp_path) as fh:
            fh.write(waypoint_text(r, plan))
        t, pose = r.reference(REFERENCE_RATE_HZ)
        tum = write_tum(out / f"{r.name}.tum", t, pose)
        files[r.name] = [wp_path.name, Path(tum).name]
    plot_plan(plan, out / PNG_NAME)
    summary = plan_summary(plan, files, target, time_needed_s)
    summary["files"] = sorted([f for v in files.values() for f in v] + [PNG_NAME, JSON_NAME])
    text = json.dumps(to_json_types(summary, nonfinite="null"), indent=2, allow_nan=False)
    with atomic_write(out / JSON_NAME) as fh:
        fh.write(text + "\n")
    return summary


def plot_plan(plan: Plan, path: PathLike) -> Path:
    """``plan.png``: the paths, the wheel speeds against the limit, the predicted std."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    ax_path, ax_w, ax_s = axes
    colors = plt.get_cmap("tab10")
    t0 = 0.0
    w_mat = plan.robot.wheel_matrix()
    for k, r in enumerate(plan.runs):
        t, pose = r.reference(REFERENCE_RATE_HZ)
        c = colors(k % 10)
        ax_path.plot(pose[:, 0], pose[:, 1], color=c, lw=1.0, label=r.name if k < 10 else None)
        step = max(len(t) // 40, 1)
        ax_path.quiver(pose[::step, 0], pose[::step, 1], np.cos(pose[::step, 2]),
                       np.sin(pose[::step, 2]), color=c, scale=30, width=0.003, alpha=0.6)
        if plan.reference == "fixes":
            ax_path.plot(pose[-1, 0], pose[-1, 1], "x", color=c, ms=8)
        w = r.trajectory.twist(t) @ w_mat.T
        ax_w.plot(t0 + t, np.max(np.abs(w), axis=1), color=c, lw=0.8)
        t0 += r.duration_s
    lim = plan.limits
    circle = plt.Circle((0.0, 0.0), lim.max_extent_m, fill=False, ls="--", color="0.5")
    ax_path.add_patch(circle)
    ax_path.set_aspect("equal")
    ax_path.set_xlabel("x (m)")
    ax_path.set_ylabel("y (m)")
    ax_path.set_title(f"{plan.reference} plan: {len(plan.runs)} run(s), {plan.duration_s:.0f} s"
                      + ("; x = end mark" if plan.reference == "fixes" else ""))
    if plan.reference == "fixes":
        ax_path.legend(fontsize=7, loc="upper right")
    ax_w.axhline(lim.max_wheel_speed_radps, color="r", ls="--", lw=1.0, label="limit")
    ax_w.set_xlabel("time (s)" + (", runs one after another" if len(plan.runs) > 1 else ""))
    ax_w.set_ylabel("largest wheel speed (rad/s)")
    ax_w.legend(fontsize=8)
    ax_w.set_title(f"limits: {lim.max_wheel_speed_radps:.1f} rad/s, "
                   f"{lim.max_accel_mps2:.2f} m/s^2")
    rep = plan.std_report()
    labels = list(rep)
    vals = np.array([rep[k] * (1e3 if k.endswith("_deg") else 1e6) for k in labels])
    x = np.arange(len(labels))
    ax_s.bar(x, vals, color="C0", label="planned")
    if plan.baseline:
        base = np.asarray(plan.baseline["std"], dtype=float)
        base_rep = np.where([k.endswith("_deg") for k in labels], np.degrees(base) * 1e3,
                            base * 1e6)
        ax_s.plot(x, base_rep, "o", color="C3", label=plan.baseline["name"])
    others = []
    if plan.without_gyro is not None:
        others.append((plan.without_gyro.std, "s", "C1", "plan without the gyro"))
    same = plan.std_same_runs_without_gyro()
    if same is not None:
        others.append((same, "^", "C2", "these runs without the gyro"))
    for std, marker, color, label in others:
        rep_o = np.where([k.endswith("_deg") for k in labels], np.degrees(std) * 1e3, std * 1e6)
        ax_s.plot(x, rep_o, marker, color=color, label=label)
    if plan.baseline or others:
        ax_s.legend(fontsize=8)
    ax_s.set_xticks(x, [k.replace("_deg", "\n(mdeg)").replace("_m", "\n(um)") for k in labels],
                    fontsize=8)
    ax_s.set_yscale("log")
    ax_s.set_title("predicted standard deviation (Cramer-Rao bound)")
    fig.tight_layout()
    return save_png(fig, path)
