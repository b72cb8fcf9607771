"""``omnical info`` and ``omnical convert`` on the shared OptiOdom sample and synthetic logs."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from calib.cli.convert import output_paths
from calib.cli.info import stream_stats
from calib.cli.main import main
from calib.errors import InputError
from calib.io import read_log, read_logs, read_optiodom_robot
from calib.io.csv_io import write_csv_run
from calib.robot import Robot

SESSION = "square/221220201934"


@pytest.fixture(scope="module")
def session(optiodom_dir: Path) -> Path:
    return optiodom_dir / SESSION


def test_info_table_lists_every_run(session: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(session)]) == 0
    out = capsys.readouterr().out
    runs = read_logs(session)
    assert "format optiodom, 11 runs" in out
    assert "ticks/rev 12288" in out
    rows = [line.split() for line in out.splitlines() if "_run-" in line]
    assert [r[0] for r in rows] == [r.name for r in runs]
    for row, run in zip(rows, runs, strict=True):
        assert row[1] == f"{run.duration:.2f}"
        assert row[3] == "25.00" and row[7] == "25.00"  # encoder and ground-truth rates


def test_info_json(session: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(session), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    (log,) = doc["logs"]
    assert log["format"] == "optiodom" and len(log["runs"]) == 11
    for r in log["runs"]:
        enc, gt = r["streams"]["encoders"], r["streams"]["ground_truth"]
        assert enc["rate_hz"] == pytest.approx(25.0) and gt["rate_hz"] == pytest.approx(25.0)
        assert enc["gaps"] == 0 and enc["largest_gap_s"] == pytest.approx(0.04)
        assert r["overlap"]["duration_s"] == pytest.approx(r["duration_s"])
        assert r["ticks_per_rev"] == 12288
        assert r["rad_per_tick"] == pytest.approx(2 * math.pi / 12288)
        assert r["streams"]["gyro"]["samples"] == 0 and r["streams"]["gyro"]["rate_hz"] is None
        assert set(r["meta"]) >= {"gt_ti", "gt_tf", "odo_ti", "odo_tf"}


def test_info_checks_the_motion_units_with_a_robot(session: Path, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """An OptiOdom session is judged with its own robot; another log's motion units need
    --robot, and without it a note says so (ground truth in mm: a warning with --robot)."""
    assert main(["info", str(session), "--json"]) == 0
    (log,) = json.loads(capsys.readouterr().out)["logs"]
    assert log["units_checked_with"] == "optiodom-omni3 (the session's own metadata)"
    assert "notes" not in log
    run = read_logs(session)[0]
    mm = replace(run, gt_pose=run.gt_pose * np.array([1000.0, 1000.0, 1.0]))
    write_csv_run(tmp_path / "mm", mm)
    assert main(["info", str(tmp_path / "mm")]) == 0
    out = capsys.readouterr().out
    assert "note: the motion units" in out and "give --robot R" in out
    assert "millimetres" not in out
    robot = tmp_path / "robot.yaml"
    read_optiodom_robot(session).write(robot)
    assert main(["info", str(tmp_path / "mm"), "--robot", str(robot)]) == 0
    out = capsys.readouterr().out
    assert "look like millimetres" in out and "note: the motion units" not in out


def test_stream_stats_counts_gaps() -> None:
    t = np.r_[np.arange(100) * 0.01, 1.5, 1.51, 1.52, 2.0]
    s = stream_stats(t)
    assert s["samples"] == 104 and s["rate_hz"] == pytest.approx(100.0)
    assert s["largest_gap_s"] == pytest.approx(1.5 - 0.99)
    assert s["gaps"] == 2
    assert stream_stats([])["samples"] == 0
    assert math.isnan(stream_stats([3.0])["rate_hz"])


def test_convert_session_to_mcap_reads_back_identically(
        session: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["convert", str(session), "-o", str(tmp_path / "sq.mcap"), "--json", "-q"]) == 0
    doc = json.loads(capsys.readouterr().out)
    runs = read_logs(session)
    assert [o["path"] for o in doc["outputs"]] == [
        str(tmp_path / f"sq_{r.name}.mcap") for r in runs]
    for run in runs:
        back = read_log(tmp_path / f"sq_{run.name}.mcap")
        raw = np.loadtxt(session / f"{run.name}.csv", delimiter=",")
        assert back.name == run.name and back.wheel_names == run.wheel_names
        assert back.ticks_per_rev == run.ticks_per_rev == 12288
        np.testing.assert_array_equal(back.ticks, run.ticks)
        np.testing.assert_array_equal(back.enc_t, run.enc_t)
        np.testing.assert_array_equal(back.gt_t, run.gt_t)
        np.testing.assert_allclose(back.enc_t, raw[:, 0], rtol=0, atol=5e-10)  # to the ns
        np.testing.assert_array_equal(back.gt_pose[:, :2], run.gt_pose[:, :2])
        np.testing.assert_allclose(back.gt_pose[:, 2], run.gt_pose[:, 2], rtol=0, atol=1e-12)
        for key in ("gt_ti", "gt_tf", "odo_ti", "odo_tf", "first_row_ticks", "session"):
            assert back.meta[key] == run.meta[key]


def test_convert_session_to_folders(session: Path, tmp_path: Path) -> None:
    assert main(["convert", str(session), "-o", f"{tmp_path / 'mc'}/", "--format", "mcap",
                 "-q"]) == 0
    assert sorted(p.name for p in (tmp_path / "mc").iterdir()) == [
        f"221220201934_run-{i:02d}.mcap" for i in range(1, 12)]
    assert main(["convert", str(session), "-o", str(tmp_path / "csv"), "-q"]) == 0
    first = read_logs(session)[0]
    back = read_log(tmp_path / "csv" / first.name)
    assert back.meta["format"] == "csv" and back.ticks_per_rev == 12288
    np.testing.assert_array_equal(back.ticks, first.ticks)
    np.testing.assert_array_equal(back.enc_t, first.enc_t)
    np.testing.assert_allclose(back.gt_pose, first.gt_pose, rtol=0, atol=1e-12)


def test_convert_mcap_to_csv_and_back(session: Path, tmp_path: Path) -> None:
    run_file = session / "221220201934_run-07.csv"
    ref = read_log(run_file)
    assert main(["convert", str(run_file), "-o", str(tmp_path / "a.mcap"), "-q"]) == 0
    assert main(["convert", str(tmp_path / "a.mcap"), "-o", str(tmp_path / "b"), "-q"]) == 0
    assert main(["convert", str(tmp_path / "b"), "-o", str(tmp_path / "c.mcap"), "-q"]) == 0
    back = read_log(tmp_path / "c.mcap")
    assert back.name == ref.name
    np.testing.assert_array_equal(back.ticks, ref.ticks)
    np.testing.assert_array_equal(back.enc_t, ref.enc_t)
    np.testing.assert_allclose(back.gt_pose, ref.gt_pose, rtol=0, atol=1e-12)


def test_csv_to_mcap_needs_a_tick_resolution(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "encoders.csv").write_text("t,ticks1,ticks2,ticks3\n0,0,0,0\n0.01,5,-3,2\n")
    capsys.readouterr()
    assert main(["convert", str(folder), "-o", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "need ticks_per_rev" in err and "--robot" in err
    assert not (tmp_path / "x.mcap").exists()
    assert main(["convert", str(folder), "-o", str(tmp_path / "x.mcap"), "--robot", "omr4",
                 "-q"]) == 0
    back = read_log(tmp_path / "x.mcap")
    assert back.wheel_names == Robot.nominal_omr4().wheel_names
    assert back.ticks_per_rev == 28000
    np.testing.assert_array_equal(back.ticks, [[0, 0, 0], [5, -3, 2]])


def test_info_on_a_converted_mcap_lists_topics(session: Path, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    run_file = session / "221220201934_run-02.csv"
    assert main(["convert", str(run_file), "-o", str(tmp_path / "r.mcap"), "-q"]) == 0
    capsys.readouterr()
    assert main(["info", str(tmp_path / "r.mcap"), "--json"]) == 0
    (log,) = json.loads(capsys.readouterr().out)["logs"]
    assert log["format"] == "mcap"
    assert log["topics"] == [
        {"topic": "/joint_states", "type": "sensor_msgs/msg/JointState", "count": 1305},
        {"topic": "/mocap/pose", "type": "geometry_msgs/msg/PoseStamped", "count": 1305}]
    assert main(["info", str(tmp_path / "r.mcap")]) == 0
    assert "/mocap/pose    geometry_msgs/msg/PoseStamped" in capsys.readouterr().out


def test_output_paths() -> None:
    names = ["s_run-01", "s_run-02"]
    assert output_paths("o/x.mcap", names[:1], "mcap") == [Path("o/x.mcap")]
    assert output_paths("o/x.mcap", names, "mcap") == [Path("o/x_s_run-01.mcap"),
                                                       Path("o/x_s_run-02.mcap")]
    assert output_paths("o/", names, "mcap") == [Path("o/s_run-01.mcap"), Path("o/s_run-02.mcap")]
    assert output_paths("o", names[:1], "csv") == [Path("o")]
    assert output_paths("o", names, "csv") == [Path("o/s_run-01"), Path("o/s_run-02")]
    with pytest.raises(InputError, match="same name"):
        output_paths("o", ["a", "a"], "csv")
    with pytest.raises(InputError, match=r"must end in \.mcap or be a folder"):
        output_paths("o/x.bag", names, "mcap")


@pytest.mark.parametrize("command", ["info", "convert"])
def test_help(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    assert "--robot" in capsys.readouterr().out


def test_info_as_a_real_subprocess(session: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "calib.cli.main", "info", str(session),
                           "--json"], capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert len(json.loads(proc.stdout)["logs"][0]["runs"]) == 11
