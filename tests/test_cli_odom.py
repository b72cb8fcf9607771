"""``omnical odom``: the EKF's /odom MCAP (rosbags, evo), summary, several runs, bad input."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader

from calib.cli.main import main
from calib.io import read_log, write_log, write_odometry
from calib.odometry import UNUSED_VARIANCE, covariance_3x3
from calib.robot import Calibration

ROOT = Path(__file__).resolve().parents[1]
TRUTH = ROOT / "datasets" / "omr4_a_exciting.truth.yaml"
PER_WHEEL = ("skew_1", "skew_2", "skew_3", "radius_1", "radius_2", "radius_3",
             "arm_1", "arm_2", "arm_3")


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    return err[0]


def _calibration(path: Path, *, cov: np.ndarray | None = None, slip: float | None = None,
                 rename: dict[str, str] | None = None) -> Path:
    """The simulated robot's truth as a calibration file, with a covariance / noise section."""
    data = yaml.safe_load(TRUTH.read_text())
    if cov is not None:
        data["covariance"] = {"order": list(PER_WHEEL), "matrix": cov.tolist()}
    if slip is not None:
        data["noise"] = {"slip": slip, "estimated": True}
    for w in data["wheels"]:
        w["name"] = (rename or {}).get(w["name"], w["name"])
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _param_cov() -> np.ndarray:
    """A per-wheel covariance in file units: skews 0.1 deg, radii 0.05 mm, arms 0.5 mm."""
    return np.diag([0.1**2] * 3 + [5e-5**2] * 3 + [5e-4**2] * 3)


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 12 s simulated log of the truth robot with a yaw gyro."""
    log = tmp_path_factory.mktemp("odom_sim") / "run.mcap"
    assert main(["simulate", "--robot", "omr4", "--truth", str(TRUTH), "--trajectory",
                 "exciting", "--duration", "12", "--seed", "7", "--slip", "0.01", "--gyro",
                 "-o", str(log), "--quiet"]) == 0
    return log


@pytest.fixture(scope="module")
def odom_out(sim_log: Path, tmp_path_factory: pytest.TempPathFactory
             ) -> tuple[Path, Path, dict]:
    """``omnical odom --json`` on the simulated log with a calibration that has a covariance."""
    folder = tmp_path_factory.mktemp("odom_out")
    cal = _calibration(folder / "cal.yaml", cov=_param_cov(), slip=0.01)
    out, tum = folder / "odom.mcap", folder / "odom.tum"
    argv = ["odom", str(sim_log), "--robot", str(cal), "-o", str(out), "--tum", str(tum),
            "--json"]
    so, se = io.StringIO(), io.StringIO()
    with redirect_stdout(so), redirect_stderr(se):
        assert main(argv) == 0
    assert "warning" not in se.getvalue()
    return out, tum, json.loads(so.getvalue())


def test_a_mocap_gap_does_not_split_the_odometry(sim_log, tmp_path, capsys):
    """calibrate and evaluate split a run at a ground-truth gap; odom keeps it whole."""
    cal = _calibration(tmp_path / "cal.yaml", slip=0.01)
    run = read_log(sim_log, Calibration.from_yaml(cal).robot)
    keep = (run.gt_t <= run.gt_t[0] + 3.0) | (run.gt_t >= run.gt_t[0] + 8.0)
    gap = tmp_path / "gap.mcap"
    write_log(gap, replace(run, gt_t=run.gt_t[keep], gt_pose=run.gt_pose[keep]))
    out = tmp_path / "odom.mcap"
    assert main(["odom", str(gap), "--robot", str(cal), "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert len(summary["runs"]) == 1, summary


def test_odom_mcap_has_tf(odom_out):
    out, _, _ = odom_out
    with AnyReader([out]) as reader:
        conns = [c for c in reader.connections if c.topic == "/tf"]
        assert conns and conns[0].msgtype == "tf2_msgs/msg/TFMessage"
        n_odom = sum(c.msgcount for c in reader.connections if c.topic == "/odom")
        assert conns[0].msgcount == n_odom
        _, _, raw = next(iter(reader.messages(connections=conns)))
        tf = reader.deserialize(raw, conns[0].msgtype).transforms[0]
        assert (tf.header.frame_id, tf.child_frame_id) == ("odom", "base_link")


def _read_odom(path: Path) -> list:
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == "/odom"]
        assert conns and conns[0].msgtype == "nav_msgs/msg/Odometry"
        return [(t, reader.deserialize(raw, c.msgtype))
                for c, t, raw in reader.messages(connections=conns)]


def test_odom_mcap_read_by_rosbags(odom_out, sim_log):
    out, _, doc = odom_out
    msgs = _read_odom(out)
    log = read_log(sim_log)
    assert len(msgs) == log.enc_t.size  # one Odometry per encoder sample
    assert doc["runs"][0]["samples"] == len(msgs)
    first, last = msgs[0][1], msgs[-1][1]
    assert first.header.frame_id == "odom" and first.child_frame_id == "base_link"
    assert (first.pose.pose.position.x, first.pose.pose.position.y) == (0.0, 0.0)
    pos = np.array([[m.pose.pose.position.x, m.pose.pose.position.y] for _, m in msgs])
    assert np.sum(np.hypot(*np.diff(pos, axis=0).T)) == pytest.approx(
        doc["runs"][0]["distance_m"], rel=1e-6)
    for _, m in msgs[1:]:
        for flat in (m.pose.covariance, m.twist.covariance):
            c = np.asarray(flat).reshape(6, 6)
            assert np.allclose(c, c.T)
            assert np.linalg.eigvalsh(c).min() > 0  # full and positive definite
            assert np.all(np.diag(c)[2:5] == UNUSED_VARIANCE)
    # the pose covariance grows with distance (encoders + gyro: it never shrinks much)
    p3 = covariance_3x3(np.array([m.pose.covariance for _, m in msgs]))
    trace_xy = p3[:, 0, 0] + p3[:, 1, 1]
    assert trace_xy[-1] > 10 * trace_xy[len(msgs) // 10] > 0
    assert np.allclose(covariance_3x3(np.asarray(last.pose.covariance)),
                       doc["runs"][0]["final_pose_cov"])


def test_odom_json_summary(odom_out):
    _, tum, doc = odom_out
    assert doc["slip_source"] == "calibration" and doc["slip_sigma"] == 0.01
    assert doc["consider"] is True
    row = doc["runs"][0]
    assert row["gyro"] is True and row["config"]["gating"] is True
    assert row["distance_m"] > 0.5
    assert row["dropped"]["total"] == 0 and row["gaps"] == 0
    assert row["tum"] == str(tum)
    c = np.array(row["final_pose_cov"])
    assert np.linalg.eigvalsh(c).min() > 0
    assert len(row["final_pose_cov_6x6"]) == 36


def test_consider_makes_covariance_larger(sim_log, tmp_path, capsys):
    cal = _calibration(tmp_path / "cal.yaml", cov=_param_cov() * 100, slip=0.01)
    finals = {}
    for flag in ([], ["--no-consider"]):
        assert main(["odom", str(sim_log), "--robot", str(cal), "-o",
                     str(tmp_path / f"o{len(flag)}.mcap"), "--no-gyro", "--json", *flag]) == 0
        finals[bool(flag)] = np.array(json.loads(capsys.readouterr().out)["runs"][0]
                                      ["final_pose_cov"])
    assert np.trace(finals[False][:2, :2]) > 1.5 * np.trace(finals[True][:2, :2])


def test_evo_reads_the_output(odom_out, tmp_path):
    out, tum, _ = odom_out
    evo = Path(sys.executable).with_name("evo_traj")
    env = {**os.environ, "HOME": str(tmp_path)}  # evo writes its settings under ~/.evo
    for argv in (["bag2", str(out), "/odom"], ["tum", str(tum)]):
        r = subprocess.run([str(evo), *argv], capture_output=True, text=True, env=env,
                           timeout=300)
        assert r.returncode == 0, r.stderr
        n = len(_read_odom(out))
        assert f"{n} poses" in r.stdout


def test_summary_on_stderr_and_default_noise_warning(sim_log, tmp_path, capsys):
    cal = _calibration(tmp_path / "cal.yaml")  # no noise section, no covariance
    out = tmp_path / "o.mcap"
    assert main(["odom", str(sim_log), "--robot", str(cal), "-o", str(out)]) == 0
    cap = capsys.readouterr()
    assert cap.out == ""
    assert "warning: " in cap.err and "no noise section" in cap.err
    assert "distance" in cap.err and "slip events" in cap.err
    assert "dropped messages 0" in cap.err and "final pose covariance" in cap.err
    assert out.is_file()


def test_slip_flag_overrides(sim_log, tmp_path, capsys):
    cal = _calibration(tmp_path / "cal.yaml", slip=0.01)
    assert main(["odom", str(sim_log), "--robot", str(cal), "-o", str(tmp_path / "o.mcap"),
                 "--slip", "0.03", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["slip_source"] == "flag" and doc["runs"][0]["config"]["slip_sigma"] == 0.03


# ---------------------------------------------------------------------- several runs
def test_session_needs_a_folder(optiodom_dir, tmp_path, capsys):
    session = optiodom_dir / "circular" / "221220201643"
    out = tmp_path / "odom.mcap"
    assert main(["odom", str(session), "--robot", "optiodom-omni3", "-o", str(out)]) == 2
    line = _one_line_error(capsys)
    assert "has 4 runs" in line and "-o DIR" in line
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_session_one_file_per_run(optiodom_dir, tmp_path, capsys):
    session = optiodom_dir / "circular" / "221220201643"
    out, tum = tmp_path / "odom", tmp_path / "tum"
    assert main(["odom", str(session), "--robot", "optiodom-omni3", "-o", str(out),
                 "--tum", str(tum), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["runs"]) == 4
    files = sorted(p.name for p in out.iterdir())
    assert len(files) == 4 and all(f.endswith(".mcap") for f in files)
    assert len(list(tum.glob("*.tum"))) == 4
    for row in doc["runs"]:
        assert Path(row["output"]).is_file()
        assert len(_read_odom(Path(row["output"]))) == row["samples"]


# ---------------------------------------------------------------------- bad input
def _bad_cases(sim_log: Path, tmp: Path) -> dict[str, tuple[list[str], str]]:
    good = _calibration(tmp / "good.yaml", slip=0.01)
    wheels = _calibration(tmp / "wheels.yaml", slip=0.01,
                          rename={"wheel_1": "front", "wheel_2": "left", "wheel_3": "right"})
    bad_cov = _param_cov()
    bad_cov[0, 1] = bad_cov[1, 0] = 1.0  # |corr| >> 1: an eigenvalue < 0
    not_psd = _calibration(tmp / "notpsd.yaml", slip=0.01, cov=bad_cov)
    no_enc = tmp / "no_encoders.mcap"  # an odometry file: a log without /joint_states
    n = 5
    write_odometry(no_enc, np.arange(n) * 0.01, np.zeros((n, 3)), np.zeros((n, 3)),
                   np.tile(np.eye(3), (n, 1, 1)), np.tile(np.eye(3), (n, 1, 1)))
    return {
        "wheels": (["--robot", str(wheels)], "wheel"),
        "no_encoders": (["--robot", str(good), "LOG", str(no_enc)], "joint_states"),
        "gyro_topic": (["--robot", str(good), "--imu-topic", "/gyro_missing"], "/gyro_missing"),
        "not_psd": (["--robot", str(not_psd)], "semi-definite"),
    }


@pytest.fixture(scope="module")
def bad_cases(sim_log, tmp_path_factory) -> dict[str, tuple[list[str], str]]:
    return _bad_cases(sim_log, tmp_path_factory.mktemp("bad"))


def _argv(case: tuple[list[str], str], log: Path, out: Path) -> list[str]:
    opts = list(case[0])
    if "LOG" in opts:
        k = opts.index("LOG")
        log = Path(opts[k + 1])
        del opts[k:k + 2]
    return ["odom", str(log), *opts, "-o", str(out)]


@pytest.mark.parametrize("name", ["wheels", "no_encoders", "gyro_topic", "not_psd"])
def test_bad_input_exit_2_one_line_no_output(name, bad_cases, sim_log, tmp_path, capsys):
    out = tmp_path / "odom.mcap"
    assert main(_argv(bad_cases[name], sim_log, out)) == 2
    line = _one_line_error(capsys)
    assert bad_cases[name][1] in line, line
    assert list(tmp_path.iterdir()) == []


def test_bad_input_subprocess(bad_cases, sim_log, tmp_path):
    out = tmp_path / "odom.mcap"
    omnical = Path(sys.executable).with_name("omnical")
    r = subprocess.run([str(omnical), *_argv(bad_cases["not_psd"], sim_log, out)],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "semi-definite" in lines[0] and "Traceback" not in lines[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_calibration_file_roundtrip_has_covariance(tmp_path):
    """The test calibrations carry what the command reads (guards the fixtures above)."""
    cal = Calibration.from_yaml(_calibration(tmp_path / "c.yaml", cov=_param_cov(), slip=0.02))
    assert cal.covariance is not None and cal.noise is not None and cal.noise.slip == 0.02
