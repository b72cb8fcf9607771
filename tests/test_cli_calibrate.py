"""``omnical calibrate`` and ``omnical evaluate``: real data, synthetic logs, exit codes."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
import yaml

from calib.cli.main import main
from calib.estimate import EstimationOptions, NoiseModel, calibrate
from calib.evaluate import ape_rmse, dead_reckon_run, rpe_rmse
from calib.html import read_page
from calib.io import read_log, read_logs, read_optiodom_robot, write_log
from calib.robot import Robot

TRAIN = ("square/221220201934", "circular/221220201701")
TEST = ("joystick/221220202228", "circular/221220201643", "circular/221220201716")


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    return err[0]


def test_real_robot_reference_split(optiodom_dir, tmp_path, capsys):
    """The reference split of the OptiOdom sample beats Lin et al. on every column."""
    cal = tmp_path / "omni3.yaml"
    code = main(["calibrate", *[str(optiodom_dir / s) for s in TRAIN], "--model", "per-wheel",
                 "--estimator", "windowed", "--mocap-sigma-mm", "1", "--mocap-sigma-deg", "0.3",
                 "--slip", "0.05", "-o", str(cal), "--quiet"])
    assert code == 0
    capsys.readouterr()
    code = main(["evaluate", *[str(optiodom_dir / s) for s in TEST], "--robot", str(cal),
                 "--baseline", "optiodom-omni3", "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    s = out["calibrated"]["summary"]
    assert s["runs"] == 12
    assert s["mean_final_position_m"] <= 0.065
    assert s["max_final_position_m"] <= 0.25
    assert s["mean_final_heading_deg"] <= 4.5
    b = out["baseline"]["summary"]
    assert b["mean_final_position_m"] == pytest.approx(0.159, abs=0.001)


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sim")
    log = folder / "run.mcap"
    assert main(["simulate", "--robot", "omr4", "--duration", "30", "--seed", "4",
                 "--radius-frac", "0", "--arm-frac", "0", "-o", str(log), "--quiet"]) == 0
    return log


def png_size(path: Path) -> tuple[int, int]:
    """Width and height of a PNG from its IHDR chunk, after checking the signature."""
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR", path
    return struct.unpack(">II", head[16:24])


def test_calibrate_synthetic_log_with_report(sim_log, tmp_path, capsys):
    out = tmp_path / "cal.yaml"
    rep = tmp_path / "rep"
    capsys.readouterr()
    code = main(["calibrate", str(sim_log), "--robot", "omr4", "-o", str(out), "--json",
                 "--report", str(rep), "--quiet"])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert data["format"] == "omnical-calibration/1"
    assert data == yaml.safe_load(out.read_text())
    truth = yaml.safe_load(sim_log.with_suffix(".truth.yaml").read_text())
    for w, t in zip(data["wheels"], truth["wheels"], strict=True):
        assert abs(w["skew_deg"] - t["skew_deg"]) < 5 * w["std"]["skew_deg"] + 1e-9
    # No model flag on mocap of a robot with one radius and one arm: the shared model with the
    # marker offset, chosen by the test on the per-wheel fit.
    assert data["model"] == "shared" and data["fit"]["model_selection"]["chosen"] == "shared"
    assert data["covariance"]["order"] == ["skew_1", "skew_2", "skew_3", "radius", "arm",
                                           "marker_x", "marker_y"]
    assert data["mocap_extrinsic"]["estimated"] is True

    # summary.json: the calibration file plus per-run errors, the same ones evaluate reports.
    summary = json.loads((rep / "summary.json").read_text())
    per_run = summary.pop("per_run")
    assert summary == data
    assert main(["evaluate", str(sim_log), "--robot", str(out), "--baseline", "omr4",
                 "--json"]) == 0
    evaluated = json.loads(capsys.readouterr().out)
    (row,) = per_run
    for label, block in (("calibrated", "calibrated"), ("nominal", "baseline")):
        ours, theirs = dict(row[label]), dict(evaluated[block]["runs"][0])
        assert ours.pop("name") == theirs.pop("name") == "run"
        assert ours == pytest.approx(theirs, rel=1e-9)  # the robot went through YAML
    assert row["calibrated"]["final_position_m"] < 0.2 * row["nominal"]["final_position_m"]

    # identifiability.md: one row per estimated parameter, the condition number, weak directions.
    text = (rep / "identifiability.md").read_text()
    header, rule, *rows = text.split("\n\n")[1].splitlines()
    assert (header, rule) == ("| parameter | std (natural units) |", "|---|---|")
    assert [r.split("|")[1].strip() for r in rows] == data["covariance"]["order"]
    assert all(float(r.split("|")[2]) < 1.0 for r in rows)  # every parameter determined
    fit = data["fit"]
    assert f"Condition number (natural units): {fit['condition_number']:.3g}\n" in text
    for weak in fit["weak_directions"]:
        assert f"- weakly observable: {weak}" in text

    # The figures: valid PNGs of a sensible size that are not blank.
    for name in ("noise_study.png", "trajectories.png", "residuals.png", "run_errors.png"):
        width, height = png_size(rep / name)
        assert 300 <= width <= 2000 and 250 <= height <= 2000, (name, width, height)
        pixels = matplotlib.image.imread(rep / name)
        assert pixels.shape[:2] == (height, width)
        assert np.ptp(pixels[..., :3]) > 0.5, name  # dark lines on a white background
    assert sorted(p.name for p in rep.iterdir()) == [
        "identifiability.md", "index.html", "noise_study.png", "residuals.png", "run_errors.png",
        "summary.json", "trajectories.png"]
    # The noise study opens the plots (dense mocap ground truth).
    assert read_page((rep / "index.html").read_text(encoding="utf-8")).images[0] == \
        "noise_study.png"


def test_straight_line_exits_1_and_writes_nothing(tmp_path, capsys):
    log = tmp_path / "line.mcap"
    assert main(["simulate", "--robot", "omr4", "--trajectory", "line", "--duration", "10",
                 "--seed", "1", "-o", str(log), "--quiet"]) == 0
    capsys.readouterr()
    out = tmp_path / "cal.yaml"
    assert main(["calibrate", str(log), "--robot", "omr4", "-o", str(out), "--quiet"]) == 1
    assert "too little rotation to separate L from the skews" in _one_line_error(capsys)
    assert not out.exists()


def test_no_overlap_exits_2(sim_log, tmp_path, capsys):
    run = read_log(sim_log, Robot.nominal_omr4())
    moved = replace(run, gt_t=run.gt_t + 500.0)
    path = tmp_path / "moved.mcap"
    write_log(path, moved, Robot.nominal_omr4())
    capsys.readouterr()
    assert main(["calibrate", str(path), "--robot", "omr4", "-o", str(tmp_path / "c.yaml"),
                 "--quiet"]) == 2
    assert "do not overlap" in _one_line_error(capsys)


def test_too_short_exits_1(sim_log, tmp_path, capsys):
    run = read_log(sim_log, Robot.nominal_omr4())
    short = replace(run, gt_t=run.gt_t[:10], gt_pose=run.gt_pose[:10])
    path = tmp_path / "short.mcap"
    write_log(path, short, Robot.nominal_omr4())
    capsys.readouterr()
    out = tmp_path / "c.yaml"
    assert main(["calibrate", str(path), "--robot", "omr4", "-o", str(out), "--quiet"]) == 1
    assert "too short to calibrate on" in _one_line_error(capsys)
    assert not out.exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["evaluate", "LOG"], "--robot is required"),
        (["calibrate", "LOG", "-o", "x.yaml"], "--robot is required"),
        (["calibrate", "LOG", "--robot", "omr4", "--slip", "-1", "-o", "x.yaml"], "--slip"),
        (["calibrate", "LOG", "--robot", "omr4", "-o", "/no/such/dir/x.yaml"], "does not exist"),
    ],
)
def test_bad_arguments_exit_2(sim_log, argv, message, capsys):
    argv = [str(sim_log) if a == "LOG" else a for a in argv]
    assert main(argv) == 2
    assert message in _one_line_error(capsys)


def test_evaluate_metrics_match_evo(sim_log, tmp_path):
    from evo.core import metrics  # GPL-3.0 dev-only cross-check, never imported by the package
    from evo.core.trajectory import PoseTrajectory3D

    robot = Robot.nominal_omr4()
    run = read_log(sim_log, robot)
    t, est, truth = dead_reckon_run(run, robot)

    def traj(p):
        q = np.stack([np.cos(p[:, 2] / 2), 0 * p[:, 0], 0 * p[:, 0], np.sin(p[:, 2] / 2)], 1)
        xyz = np.stack([p[:, 0], p[:, 1], 0 * p[:, 0]], 1)
        return PoseTrajectory3D(positions_xyz=xyz, orientations_quat_wxyz=q, timestamps=t)

    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((traj(truth), traj(est)))
    rpe = metrics.RPE(metrics.PoseRelation.translation_part, delta=1,
                      delta_unit=metrics.Unit.frames, all_pairs=False)
    rpe.process_data((traj(truth), traj(est)))
    rmse = metrics.StatisticsType.rmse
    assert ape_rmse(est, truth) == pytest.approx(ape.get_statistic(rmse), rel=1e-9)
    assert rpe_rmse(est, truth) == pytest.approx(rpe.get_statistic(rmse), rel=1e-6)


def test_evaluate_tum_output_and_subprocess(sim_log, tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "calib.cli.main", "evaluate", str(sim_log), "--robot", "omr4",
         "--tum", str(tmp_path / "tum")],
        capture_output=True, text=True, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "mean final" in proc.stdout
    names = sorted(p.name for p in (tmp_path / "tum").iterdir())
    assert names == ["run_calibrated.tum", "run_ground_truth.tum"]
    rows = np.loadtxt(tmp_path / "tum" / "run_ground_truth.tum")
    assert rows.shape[1] == 8


@pytest.mark.slow
def test_real_robot_uncertainty_is_honest_across_estimators(optiodom_dir):
    """On the real robot the runs disagree beyond the white-noise model; the run-to-run check
    inflates the graph's std so that graph and windowed estimates agree within it."""
    robot = read_optiodom_robot(optiodom_dir / TRAIN[0])
    runs = read_logs([optiodom_dir / s for s in TRAIN], robot)
    opts = EstimationOptions(model="per-wheel", noise=NoiseModel(1e-3, 0.3, 0.05))
    g = calibrate(runs, robot, opts, "graph").solution
    w = calibrate(runs, robot, opts, "windowed").solution
    assert np.all(g.extra["std_inflation"] >= 1.0)
    assert np.max(g.extra["std_inflation"]) > 2.0
    sd_g, sd_w = np.sqrt(np.diag(g.covariance)), np.sqrt(np.diag(w.covariance))
    sd = np.hypot(sd_g, sd_w)
    assert np.all(np.abs(g.p - w.p) < 3.0 * sd), (g.p - w.p) / sd
    # Without the check the graph claimed skews ten times as precise as the windowed fit's
    # (0.006 against 0.06 deg) although the two differ by 0.05 deg.
    assert np.all(sd_g[:3] > 0.3 * sd_w[:3]), sd_g[:3] / sd_w[:3]
