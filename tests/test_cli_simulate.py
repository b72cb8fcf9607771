"""``omnical simulate`` end to end: files, same bytes for the same seed, truth, CSV counters,
waypoints, dynamic mode, errors (exit 2, one line) and one real subprocess."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from calib import kinematics
from calib.cli.main import main
from calib.errors import InputError
from calib.io import read_log
from calib.robot import Calibration, Robot
from sim.cli.simulate import read_waypoints, truth_path


def simulate(*args: str) -> int:
    return main(["simulate", "--quiet", *args])


def test_writes_an_mcap_log_and_its_truth(tmp_path, capsys):
    out = tmp_path / "run.mcap"
    code = main(["simulate", "--robot", "omr4", "--trajectory", "square", "--duration", "40",
                 "--seed", "3", "--mocap-noise-mm", "0", "--mocap-noise-deg", "0",
                 "-o", str(out), "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    truth_file = tmp_path / "run.truth.yaml"
    assert summary["files"] == [str(out), str(truth_file)]
    assert summary["truth"] == "drawn" and summary["trajectory"] == "square"
    truth = Calibration.from_yaml(truth_file)
    assert truth.model == "per-wheel" and truth.fit["source"] == "simulated truth"
    assert [w["skew_deg"] for w in summary["wheels"]] == [w.skew_deg for w in truth.robot.wheels]
    nominal = Robot.nominal_omr4()
    log = read_log(out, nominal)
    assert log.enc_t.size == summary["encoder_samples"] == 4001
    assert log.gt_t.size == summary["mocap_samples"]
    assert np.all(log.ticks == np.round(log.ticks))
    # the truth file dead-reckons the logged ticks onto the logged ground truth; nominal drifts
    def err(robot: Robot) -> float:
        dr = kinematics.dead_reckon(robot.wheel_matrix(), log.tick_increments(),
                                    log.ticks_per_rev, robot.encoder_sign)
        return float(np.hypot(*(dr[:, :2] - log.gt_pose[:, :2]).T).max())
    assert err(truth.robot) < 1e-3
    assert err(nominal) > 0.05


def test_same_seed_same_bytes_other_seed_other_bytes(tmp_path):
    args = ["--robot", "omr4", "--duration", "8", "--gyro", "--slip", "0.01",
            "--mocap-dropout", "0.05"]
    for sub, seed in (("a", "5"), ("b", "5"), ("c", "6")):
        (tmp_path / sub).mkdir()
        assert simulate(*args, "--seed", seed, "-o", str(tmp_path / sub / "run.mcap")) == 0
    a, b, c = ((tmp_path / s / "run.mcap").read_bytes() for s in "abc")
    assert a == b and a != c
    ta, tb = ((tmp_path / s / "run.truth.yaml").read_bytes() for s in "ab")
    assert ta == tb


def test_given_truth_is_used_and_not_rewritten(tmp_path, capsys):
    given = tmp_path / "mine.yaml"
    base = Robot.nominal_omr4()
    truth = base.with_params("per-wheel", base.params("per-wheel") + np.r_[0.01, -0.02, 0.0,
                                                                           np.zeros(6)])
    truth.write(given)
    out = tmp_path / "run.mcap"
    assert main(["simulate", "--robot", "omr4", "--truth", str(given), "--duration", "5",
                 "--seed", "1", "-o", str(out), "--json", "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["truth"] == "given" and summary["files"] == [str(out)]
    assert not truth_path(out).exists()
    assert summary["wheels"][0]["skew_deg"] == pytest.approx(np.degrees(0.01))


def test_csv_counters_wrap_at_16_bits_and_read_back_unwrapped(tmp_path):
    out = tmp_path / "csvrun"
    assert simulate("--robot", "omr4", "--trajectory", "line", "--duration", "20", "--seed", "2",
                    "--format", "csv", "--counter-bits", "16", "-o", str(out)) == 0
    assert (tmp_path / "csvrun.truth.yaml").is_file()
    raw = np.loadtxt(out / "encoders.csv", delimiter=",", skiprows=1)[:, 1:]
    assert raw.min() >= 0 and raw.max() < 2**16
    log = read_log(out, Robot.nominal_omr4(), counter_bits=16)
    assert np.abs(log.ticks).max() > 2**16  # the 2 m line turns the wheels 8 times
    np.testing.assert_array_equal(np.mod(log.ticks, 2**16), raw)


def test_waypoint_file_drives_the_seed_form(tmp_path):
    wp = tmp_path / "path.csv"
    wp.write_text("x,y,v,omega\n0,0,0,0\n1.0,0,0.4,0.0  # forward\n1.0,1.0,0.4,0.5\n")
    np.testing.assert_array_equal(read_waypoints(wp)[2], [1.0, 1.0, 0.4, 0.5])
    out = tmp_path / "wp.mcap"
    assert simulate("--robot", "omr4", "--waypoints", str(wp), "--duration", "10", "--seed", "1",
                    "-o", str(out)) == 0
    assert out.stat().st_size > 0
    bad = tmp_path / "bad.csv"
    bad.write_text("0,0,0,0\n1,2,3\n")
    with pytest.raises(InputError, match="line 2: expected four numbers"):
        read_waypoints(bad)


@pytest.mark.parametrize("accel,x_at_1s", [("0.5", 0.25), ("2", 0.36)])
def test_waypoint_accel_sets_the_speed_ramp(tmp_path, accel, x_at_1s):
    # v = 0.4 m/s after a ramp of a m/s^2: at 1 s the robot has covered 0.25 m (a = 0.5,
    # still ramping) or 0.4 - 0.4^2 / (2 a) = 0.36 m (a = 2).
    wp = tmp_path / "path.csv"
    wp.write_text("0 0 0 0\n2.0 0 0.4 0.0\n")
    out = tmp_path / "wp.mcap"
    assert simulate("--robot", "omr4", "--waypoints", str(wp), "--waypoint-accel", accel,
                    "--duration", "3", "--seed", "1", "--mocap-noise-mm", "0",
                    "--mocap-noise-deg", "0", "-o", str(out)) == 0
    log = read_log(out, Robot.nominal_omr4())
    k = int(np.argmin(np.abs(log.gt_t - log.gt_t[0] - 1.0)))
    assert np.hypot(*(log.gt_pose[k, :2] - log.gt_pose[0, :2])) == pytest.approx(x_at_1s,
                                                                                abs=0.01)


def test_dynamic_mode_runs(tmp_path, capsys):
    out = tmp_path / "dyn.mcap"
    assert main(["simulate", "--robot", "omr4", "--mode", "dynamic", "--trajectory", "circle",
                 "--duration", "4", "--seed", "1", "-o", str(out), "--json", "--quiet"]) == 0
    assert json.loads(capsys.readouterr().out)["mode"] == "dynamic"


@pytest.mark.parametrize("extra,match", [
    (["--robot", "nope.yaml"], "no such robot file"),
    (["--duration", "-2"], "--duration must be positive"),
    (["--mocap-dropout", "1.5"], "dropout_prob"),
    (["--format", "csv"], "not a .mcap file"),
    (["--waypoints", "missing.csv"], "cannot read waypoint file"),
    (["--waypoint-accel", "0"], "--waypoint-accel must be positive"),
    (["-o", "no/such/dir/run.mcap"], "does not exist"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, monkeypatch, extra, match):
    monkeypatch.chdir(tmp_path)
    args = {"--robot": "omr4", "--duration": "2", "--seed": "1", "-o": "run.mcap"}
    for k, v in zip(extra[::2], extra[1::2], strict=True):
        args[k] = v
    argv = [x for kv in args.items() for x in kv]
    assert main(["simulate", "--quiet", *argv]) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1 and err.startswith("omnical: error:")
    assert not (tmp_path / "run.mcap").exists()


def test_unknown_trajectory_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--robot", "omr4", "--trajectory", "zigzag", "--duration", "1",
              "--seed", "1", "-o", "x.mcap"])
    assert exc.value.code == 2
    assert "invalid choice: 'zigzag'" in capsys.readouterr().err


def test_real_subprocess_run(tmp_path):
    out = tmp_path / "sub.mcap"
    proc = subprocess.run(
        [sys.executable, "-m", "calib.cli.main", "simulate", "--robot", "omr4", "--duration", "3",
         "--seed", "9", "-o", str(out), "--json"],
        capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["encoder_samples"] == 301
    assert "wrote" in proc.stderr
    assert out.is_file() and (tmp_path / "sub.truth.yaml").is_file()
