"""``omnical calibrate`` with pose fixes: two-line TUM files, a fixes file, errors, OptiOdom.

The runs are eight simulated open runs whose ground truth is only their start and end pose
(2 mm / 0.5 deg), written as CSV folders: once with a two-line ``groundtruth.tum`` each, once
without ground truth beside one fixes file.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from calib.cli.common import add_estimation_arguments, estimation_options
from calib.cli.fixes import add_fix_arguments, fix_ground_truth
from calib.cli.main import main
from calib.estimate.problem import is_fixes
from calib.io import read_logs, read_optiodom_robot
from calib.io.csv_io import write_csv_run
from calib.io.fixes import FixTable, write_fixes
from calib.noise_plots import FIXES_NOTE, NOISE_FIGURE
from calib.robot import Robot, load_robot
from calib.runlog import RunLog
from sim.kinematic import SlipSettings
from sim.plan import PlannedRun, PlanNoise, ends_only, line_waypoints, robot_limits
from sim.sensors import simulate_run
from sim.validation import shared_truth

NOMINAL = Robot.nominal_omr4()
NOISE = PlanNoise()
TRAIN = ("square/221220201934", "circular/221220201701")


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    return err[0]


@pytest.fixture(scope="module")
def fix_logs(tmp_path_factory) -> dict[str, Path | list[str]]:
    """Truth file, the runs with two-line TUM files, the bare runs and their fixes file."""
    root = tmp_path_factory.mktemp("fixes")
    rng = np.random.default_rng(20_001)
    truth = shared_truth(NOMINAL, rng)
    truth.write(root / "truth.yaml")
    lim = robot_limits(NOMINAL, max_extent_m=4.0)
    dense = []
    for i in range(8):
        turn = 0.0 if i % 2 == 0 else (0.8 if (i // 2) % 2 == 0 else -0.8)
        rows, acc = line_waypoints(NOMINAL, np.pi * i / 8, turn, lim, 60.0)
        run = PlannedRun.make(f"run_{i + 1:02d}", rows, acc)
        res = simulate_run(NOMINAL, truth, run.trajectory, run.duration_s, rng,
                           NOISE.sensors("fixes", True), SlipSettings(slip_sigma=NOISE.slip_sigma),
                           name=run.name)
        dense.append(res.log)
        write_csv_run(root / "tum" / run.name, ends_only(res.log))
        bare = RunLog(res.log.name, res.log.wheel_names, res.log.enc_t, res.log.ticks,
                      res.log.ticks_per_rev)
        write_csv_run(root / "bare" / run.name, bare)
    write_fixes(root / "fixes.csv", FixTable.from_runs(dense))
    return {"root": root, "truth": root / "truth.yaml",
            "tum": sorted(str(p) for p in (root / "tum").iterdir()),
            "bare": sorted(str(p) for p in (root / "bare").iterdir()),
            "fixes": root / "fixes.csv"}


def _within_3_std(data: dict, truth: Robot) -> None:
    for w, t in zip(data["wheels"], truth.wheels, strict=True):
        s = w["std"]
        assert abs(w["skew_deg"] - t.skew_deg) < 3 * s["skew_deg"], (w, t)
        assert abs(w["radius_m"] - t.radius_m) < 3 * s["radius_m"], (w, t)
        assert abs(w["arm_m"] - t.arm_m) < 3 * s["arm_m"], (w, t)


def test_two_line_tum_files_as_fixes(fix_logs, tmp_path, capsys):
    out = tmp_path / "cal.yaml"
    code = main(["calibrate", *fix_logs["tum"], "--robot", "omr4", "--reference", "fixes",
                 "--estimator", "graph", "-o", str(out), "--json", "--report",
                 str(tmp_path / "rep")])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "pose fixes at 2 mm / 0.5 deg" in captured.err
    data = json.loads(captured.out)
    assert data == yaml.safe_load(out.read_text())
    assert data["fit"]["samples"] == 16 and data["fit"]["estimator"] == "graph"
    assert data["noise"] == {"slip": 0.01, "wheel_walk": 0.0, "mocap_sigma_mm": 2.0,
                             "mocap_sigma_deg": 0.5, "stamp_jitter_ms": 0.0, "estimated": False}
    assert data["mocap_extrinsic"]["estimated"] is False
    _within_3_std(data, load_robot(fix_logs["truth"]))
    assert (tmp_path / "rep" / "identifiability.md").is_file()
    # No noise study of pose fixes: the report says so in its place.
    assert not (tmp_path / "rep" / NOISE_FIGURE).exists()
    assert FIXES_NOTE in (tmp_path / "rep" / "index.html").read_text(encoding="utf-8")


def test_fixes_file_and_its_noise(fix_logs, tmp_path, capsys):
    code = main(["calibrate", *fix_logs["bare"], "--robot", "omr4", "--fixes",
                 str(fix_logs["fixes"]), "--model", "shared", "--estimator", "graph",
                 "--fix-sigma-mm", "4", "--fix-sigma-deg", "1", "-o", str(tmp_path / "a.yaml"),
                 "--json", "--quiet"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    loose = json.loads(captured.out)
    assert loose["fit"]["estimator"] == "graph"
    assert loose["noise"]["mocap_sigma_mm"] == 4.0 and loose["noise"]["mocap_sigma_deg"] == 1.0
    code = main(["calibrate", *fix_logs["bare"], "--robot", "omr4", "--fixes",
                 str(fix_logs["fixes"]), "--model", "shared", "--estimator", "graph",
                 "-o", str(tmp_path / "b.yaml"), "--json", "--quiet"])
    tight = json.loads(capsys.readouterr().out)
    assert code == 0
    _within_3_std(tight, load_robot(fix_logs["truth"]))
    # Fixes twice as noisy: a larger reported std of every skew (slip shares the budget, and
    # the tight fit's std carries its variance factor of about 1.6).
    for a, b in zip(loose["wheels"], tight["wheels"], strict=True):
        assert a["std"]["skew_deg"] > 1.1 * b["std"]["skew_deg"]


def test_fixes_default_to_the_graph_back_end(fix_logs):
    """Without --estimator, fixes go to graph (no windowed refit of spans between fixes);
    mocap keeps the default, and an explicit choice is kept."""
    parser = argparse.ArgumentParser()
    add_estimation_arguments(parser)
    add_fix_arguments(parser)
    runs = read_logs(fix_logs["tum"], NOMINAL)
    default = str(parser.get_default("estimator"))
    for argv, expected in (([], default), (["--reference", "fixes"], "graph"),
                           (["--reference", "fixes", "--estimator", "lsq"], "lsq"),
                           (["--estimator", "windowed"], "windowed")):
        args = parser.parse_args(argv)
        got, options = fix_ground_truth(args, runs, estimation_options(args))
        assert args.estimator == expected and type(args.estimator) is str
        assert all(is_fixes(r) for r in got) == ("fixes" in argv)
        assert options.estimate_noise == ("fixes" not in argv)


def test_sparse_ground_truth_without_the_declaration_is_exit_1(fix_logs, tmp_path, capsys):
    code = main(["calibrate", *fix_logs["tum"], "--robot", "omr4", "-o",
                 str(tmp_path / "c.yaml")])
    assert code == 1
    assert "declare them as pose fixes" in capsys.readouterr().err
    assert not (tmp_path / "c.yaml").exists()


@pytest.mark.parametrize(("extra", "message"), [
    (["--fix-sigma-mm", "3"], "--fix-sigma-mm is the noise of pose fixes"),
    (["--reference", "mocap", "--fixes", "FIXES"], "cannot go with --reference mocap"),
    (["--fixes", "FIXES", "--clock-offset"], "--clock-offset cannot be estimated from pose"),
    (["--fixes", "FIXES", "--fix-sigma-deg", "nan"], "--fix-sigma-deg must be positive"),
    (["--fixes", "MISSING"], "cannot read"),
    (["--fixes", "BAD"], "line 3: x_m 'oops' is not a number"),
    (["--fixes", "SHORT"], "no fixes for run\\(s\\) run_08"),
])
def test_bad_fix_arguments_are_exit_2(fix_logs, tmp_path, capsys, extra, message):
    lines = Path(fix_logs["fixes"]).read_text().splitlines()
    (tmp_path / "bad.csv").write_text("\n".join([lines[1], lines[2], "run_01,end,oops,0,0"]))
    (tmp_path / "short.csv").write_text(
        "\n".join(r for r in lines if not r.startswith("run_08")) + "\n")
    subst = {"FIXES": str(fix_logs["fixes"]), "MISSING": str(tmp_path / "none.csv"),
             "BAD": str(tmp_path / "bad.csv"), "SHORT": str(tmp_path / "short.csv")}
    args = [subst.get(a, a) for a in extra]
    out = tmp_path / "d.yaml"
    code = main(["calibrate", *fix_logs["bare"], "--robot", "omr4", *args, "-o", str(out),
                 "--quiet"])
    assert code == 2
    err = _one_line_error(capsys)
    assert re.search(message, err), err
    assert not out.exists()


def test_output_never_lands_on_the_fixes_file(fix_logs, capsys):
    before = Path(fix_logs["fixes"]).read_bytes()
    code = main(["calibrate", *fix_logs["bare"], "--robot", "omr4", "--fixes",
                 str(fix_logs["fixes"]), "-o", str(fix_logs["fixes"]), "--quiet"])
    assert code == 2
    _one_line_error(capsys)
    assert Path(fix_logs["fixes"]).read_bytes() == before


def test_subprocess_with_a_fixes_file(fix_logs, tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "calib.cli.main", "calibrate", *fix_logs["bare"], "--robot",
         "omr4", "--fixes", str(fix_logs["fixes"]), "--model", "shared", "--estimator", "graph",
         "-o", str(tmp_path / "e.yaml")],
        capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("skew") == 3
    assert yaml.safe_load((tmp_path / "e.yaml").read_text())["fit"]["samples"] == 16


def test_optiodom_start_and_end_poses_through_the_cli(optiodom_dir, tmp_path, capsys):
    """Closed squares and circles, start and end poses only: exit 1 naming what they cannot
    determine, no calibration written."""
    robot = read_optiodom_robot(optiodom_dir / TRAIN[0])
    train = read_logs([optiodom_dir / s for s in TRAIN], robot)
    fixes = write_fixes(tmp_path / "fixes.csv", FixTable.from_runs(train))
    cal = tmp_path / "omni3.yaml"
    code = main(["calibrate", *[str(optiodom_dir / s) for s in TRAIN], "--fixes", str(fixes),
                 "--estimator", "graph", "-o", str(cal), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1, err
    assert "the pose fixes are on closed paths" in err
    assert "is weakly determined" in err
    assert not cal.exists()
