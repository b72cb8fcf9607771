"""The command line on bags written by rosbags from a real session: what ``info`` lists, what
``calibrate`` and ``evaluate`` say, and calibrations that equal the session's."""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbag_support import write_ros_bag

from calib.cli.main import main
from calib.io import read_logs
from calib.plausibility import DataWarning
from calib.recording import recording_advice
from calib.report import clock_offset_lines
from calib.robot import load_robot
from calib.runlog import RunLog

SESSION = "circular/221220201643"
FAST = ["--estimator", "graph", "--model", "shared", "--quiet"]


@pytest.fixture(scope="module")
def session_files(optiodom_dir: Path) -> list[Path]:
    """Three runs of a short real session (a fast calibration that still holds)."""
    return [optiodom_dir / SESSION / f"221220201643_run-0{k}.csv" for k in (1, 2, 3)]


@pytest.fixture(scope="module")
def session_runs(session_files: list[Path]) -> list[RunLog]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataWarning)
        return read_logs(session_files, load_robot("optiodom-omni3"))


def _bags(folder: Path, runs: list[RunLog], **kw) -> Path:
    folder.mkdir()
    for r in runs:
        write_ros_bag(folder / r.name, r, **kw)
    return folder


def _calibrate(capsys, logs: list[str], out: Path, *extra: str) -> dict:
    capsys.readouterr()
    code = main(["calibrate", *logs, "-o", str(out), "--json", *FAST, *extra])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return json.loads(captured.out)


def _params(cal: dict) -> tuple[np.ndarray, np.ndarray]:
    keys = ("skew_deg", "radius_m", "arm_m")
    value = np.array([[w[k] for k in keys] for w in cal["wheels"]])
    std = np.array([[w["std"][k] for k in keys] for w in cal["wheels"]])
    return value, std


# ---------------------------------------------------------------- info
def test_info_lists_a_bag_with_other_topic_names(tmp_path: Path, session_runs: list[RunLog],
                                                 capsys) -> None:
    bag = write_ros_bag(tmp_path / "b", session_runs[0].between(0.0, 5.0), ground_truth="tf",
                        joints_topic="/wheels")
    capsys.readouterr()
    code = main(["info", str(bag), "--robot", "optiodom-omni3"])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert re.search(r"/wheels\s+sensor_msgs/msg/JointState", out.out)
    assert "joints  /joint_states: not in the log; could be /wheels (pick with --joints-topic" \
        in out.out
    assert "pose    /mocap/pose: not in the log; could be /tf (pick with --pose-topic" in out.out
    assert "pick the joint states with --joints-topic TOPIC" in out.out
    code = main(["info", str(bag), "--robot", "optiodom-omni3", "--joints-topic", "/wheels",
                 "--pose-topic", "/tf", "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    log = json.loads(out.out)["logs"][0]
    assert log["streams"]["joints"]["used"] and log["streams"]["pose"]["used"]
    assert log["runs"][0]["streams"]["ground_truth"]["samples"] == 126


# ---------------------------------------------------------------- calibrate / evaluate say
def test_calibrate_names_the_pose_topic_it_looked_for(tmp_path: Path,
                                                      session_runs: list[RunLog],
                                                      capsys) -> None:
    bag = write_ros_bag(tmp_path / "b", session_runs[0], ground_truth="odom")
    capsys.readouterr()
    code = main(["calibrate", str(bag), "--robot", "optiodom-omni3", "-o",
                 str(tmp_path / "c.yaml"), *FAST])
    err = capsys.readouterr().err.splitlines()
    assert code == 2 and len(err) == 1, err
    assert re.search(r"no ground-truth poses: no messages on '/mocap/pose' \(the pose topic "
                     r"looked for; .*topics present: /ground_truth/odom \(nav_msgs/msg/Odometry"
                     r"\), /joint_states.*pick one with --pose-topic", err[0])
    assert not (tmp_path / "c.yaml").exists()


def test_evaluate_names_two_bags_of_one_run_name_apart(tmp_path: Path,
                                                       session_runs: list[RunLog],
                                                       capsys) -> None:
    a = write_ros_bag(tmp_path / "a" / "run-01", session_runs[0].between(0.0, 20.0))
    b = write_ros_bag(tmp_path / "b" / "run-01", session_runs[1].between(0.0, 20.0))
    capsys.readouterr()
    code = main(["evaluate", str(a), str(b), "--robot", "optiodom-omni3", "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    names = [r["name"] for r in json.loads(out.out)["calibrated"]["runs"]]
    assert names == ["a/run-01", "b/run-01"]


def test_recording_advice_names_the_motion_for_each_undetermined_group() -> None:
    text = recording_advice(["skew_1", "radius", "arm", "marker_x", "clock_1"],
                            [0.1, 0.2, 3.0, 5.0, 0.3])
    assert text.startswith("record instead: (1) turns in place, a few full turns each way (2) "
                           "turns in place, around which the marker")
    assert "straight runs" not in text and "accelerations" not in text
    assert "accelerations" in recording_advice(["skew_1", "clock_1"], [0.1, 0.9])


def test_clock_offset_lines_say_the_sign_in_words() -> None:
    fit = {"clock_offsets_s": {"run-a": 0.0123, "run-b": -0.002}}
    lines = clock_offset_lines(fit, ("skew_1", "clock_1", "clock_2"),
                               np.diag([1.0, 0.0004**2, 0.001**2]))
    assert lines[0].startswith("clock offset of run-a: +12.30 +- 0.40 ms: its encoder stamps "
                               "are 12.30 ms later than the mocap's")
    assert "2.00 ms earlier than the mocap's" in lines[1]
    assert "encoder time = mocap time + offset" in lines[1]
    assert clock_offset_lines({}) == []


@pytest.mark.slow
def test_an_undetermined_fit_says_what_to_record(session_files: list[Path], tmp_path: Path,
                                                 capsys) -> None:
    capsys.readouterr()
    code = main(["calibrate", str(session_files[0]), "-o", str(tmp_path / "c.yaml"),
                 "--estimator", "graph", "--model", "per-wheel", "--marker-offset", "--quiet"])
    err = capsys.readouterr().err.splitlines()
    assert code == 1 and len(err) == 1
    assert re.search(r"cannot determine the calibration: .*; record instead: \(1\) straight "
                     r"runs .*turns in place.*omnical plan designs one", err[0])
    assert not (tmp_path / "c.yaml").exists()


# ---------------------------------------------------------------- the same calibration
def test_float_second_stamps_calibrate_as_the_session(tmp_path: Path, session_files: list[Path],
                                                      session_runs: list[RunLog],
                                                      capsys) -> None:
    """A folder of three bags (SQLite storage) with float-second ground-truth stamps (up to
    0.12 us off the encoder stamps): the session's numbers, to the last digit."""
    folder = _bags(tmp_path / "bags", session_runs, float_stamps=True, storage="sqlite3")
    direct = _calibrate(capsys, [str(f) for f in session_files], tmp_path / "d.yaml")
    bag = _calibrate(capsys, [str(folder)], tmp_path / "b.yaml", "--robot", "optiodom-omni3")
    (v0, s0), (v1, s1) = _params(direct), _params(bag)
    np.testing.assert_allclose(v1, v0, rtol=0, atol=1e-9 * np.abs(v0).max())
    np.testing.assert_allclose(s1, s0, rtol=1e-6)
    assert [r["name"] for r in bag["fit"].get("per_run", [])] == [
        r["name"] for r in direct["fit"].get("per_run", [])]


@pytest.mark.slow
def test_clock_offsets_are_printed_with_their_sign_in_words(
        tmp_path: Path, session_runs: list[RunLog], capsys) -> None:
    """Mocap stamps 60 ms early in run 1 (its encoders late) and 60 ms late in run 2: the
    offsets printed say so (the session's own are +12.2 and -20.3 ms; measured with the plant
    +37.4 and -79.8 ms)."""
    folder = tmp_path / "bags"
    folder.mkdir()
    for r, shift_ms in zip(session_runs[:2], (-60, 60), strict=True):
        write_ros_bag(folder / r.name, r, float_stamps=True,
                      gt_shift_ns=np.full(r.gt_t.size, shift_ms * 10**6))
    capsys.readouterr()
    code = main(["calibrate", str(folder), "--robot", "optiodom-omni3", "-o",
                 str(tmp_path / "c.yaml"), "--estimator", "windowed", "--model", "shared",
                 "--clock-offset", "--quiet"])
    out = capsys.readouterr()
    assert code == 0, out.err
    lines = [ln for ln in out.out.splitlines() if ln.startswith("clock offset of ")]
    assert len(lines) == 2, out.out
    late = re.search(r"of 221220201643_run-01: \+(\d+\.\d+) \+- \d+\.\d+ ms: its encoder "
                     r"stamps are (\d+\.\d+) ms later than the mocap's", lines[0])
    early = re.search(r"of 221220201643_run-02: -(\d+\.\d+) \+- .* ms earlier than the "
                      r"mocap's", lines[1])
    assert late and early, lines
    assert float(late[1]) > 25.0 and float(early[1]) > 60.0, lines


def _read_cal(path: Path) -> dict:
    data: dict = yaml.safe_load(path.read_text())
    return data


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "issue 17's 0.5-std criterion: with the noise levels estimated per log the velocity-only "
    "bag (central-difference rates integrated by the trapezoidal rule) lands 0.61 std from the "
    "session on the arm; open in issue 17 (strict: this xfail fails the run once it holds)"))
def test_velocity_only_joint_states_calibrate_near_the_session(
        tmp_path: Path, session_files: list[Path], session_runs: list[RunLog], capsys) -> None:
    folder = _bags(tmp_path / "bags", session_runs, velocities=True, ground_truth="posecov")
    direct = _calibrate(capsys, [str(f) for f in session_files], tmp_path / "d.yaml")
    vel = _calibrate(capsys, [str(folder)], tmp_path / "v.yaml", "--robot", "optiodom-omni3",
                     "--pose-topic", "/mocap/pose_cov")
    (v0, s0), (v1, _) = _params(direct), _params(vel)
    z = np.abs(v1 - v0) / s0
    assert np.all(z < 0.5), z
