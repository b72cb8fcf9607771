"""``omnical odom`` with a bad gyro (issue 18): refused with the fault named, or set aside.

A simulated 12 s run with a 200 Hz yaw gyro; its gyro is then inverted, read in deg/s, zeroed,
stamped 1 s late or early, or given one saturated sample or a burst of ten. The whole-log faults
exit 2 with one line naming the fault (the judgement of ``calibrate --gyro``,
:mod:`calib.gyro_check`); the few-sample faults are set aside by the filter's gate, which
counts them as gyro events, and the track stays within 3 sd of the truth.
"""

from __future__ import annotations

import io
import json
import math
import re
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from calib import se2
from calib.cli.main import main
from calib.gyro_check import gyro_lag_problem, gyro_turn_problem
from calib.io import read_log, write_log
from calib.robot import Calibration
from calib.runlog import RunLog

ROOT = Path(__file__).resolve().parents[1]
TRUTH = ROOT / "datasets" / "omr4_a_exciting.truth.yaml"
PER_WHEEL = ("skew_1", "skew_2", "skew_3", "radius_1", "radius_2", "radius_3",
             "arm_1", "arm_2", "arm_3")
SATURATED = math.radians(2000.0)  # a MEMS gyro's full scale, rad/s


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, RunLog]:
    """The simulated log, its calibration (truth with a covariance) and the run read back."""
    folder = tmp_path_factory.mktemp("odom_gyro")
    log = folder / "run.mcap"
    assert main(["simulate", "--robot", "omr4", "--truth", str(TRUTH), "--trajectory",
                 "exciting", "--duration", "12", "--seed", "7", "--slip", "0.01", "--gyro",
                 "-o", str(log), "--quiet"]) == 0
    data = yaml.safe_load(TRUTH.read_text())
    cov = np.diag([0.1**2] * 3 + [5e-5**2] * 3 + [5e-4**2] * 3)
    data["covariance"] = {"order": list(PER_WHEEL), "matrix": cov.tolist()}
    data["noise"] = {"slip": 0.01, "estimated": True}
    cal = folder / "cal.yaml"
    cal.write_text(yaml.safe_dump(data, sort_keys=False))
    return log, cal, read_log(log, Calibration.from_yaml(cal).robot)


def _burst(run: RunLog, n: int, value: float) -> RunLog:
    g = run.gyro_z.copy()
    k = g.size // 2
    g[k:k + n] = value
    return replace(run, gyro_z=g)


FAULTS = {
    "inverted": (lambda r: replace(r, gyro_z=-r.gyro_z),
                 r"the gyro turns the other way than the wheels .*upside down"),
    "degrees": (lambda r: replace(r, gyro_z=np.degrees(r.gyro_z)),
                r"the gyro turns 57\.\dx as far as the wheels: its rate looks like degrees per "
                r"second; give it in rad/s"),
    "zeros": (lambda r: replace(r, gyro_z=np.zeros_like(r.gyro_z)),
              r"the gyro turns 0x as far as the wheels, which turned \d+ deg: it reads "
              r"\(nearly\) nothing"),
    "late_1s": (lambda r: replace(r, gyro_t=r.gyro_t + 1.0),
                r"its stamps look 1\.00 s late; put the gyro on the encoders' clock"),
    "early_0.3s": (lambda r: replace(r, gyro_t=r.gyro_t[60:] - 0.3, gyro_z=r.gyro_z[60:]),
                   r"its stamps look 0\.30 s early"),
    "half_scale": (lambda r: replace(r, gyro_z=0.5 * r.gyro_z),
                   r"the gyro turns 0\.5\d*x as far as the wheels \(at most 1\.5x"),
}


def _odom(log: Path, cal: Path, out: Path, *extra: str) -> tuple[int, str, str]:
    so, se = io.StringIO(), io.StringIO()
    with redirect_stdout(so), redirect_stderr(se):
        code = main(["odom", str(log), "--robot", str(cal), "-o", str(out), *extra])
    return code, so.getvalue(), se.getvalue()


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_a_wrong_gyro_is_refused_with_its_fault_named(setup, tmp_path: Path, fault: str) -> None:
    _log, cal, run = setup
    make, pattern = FAULTS[fault]
    bad = tmp_path / "bad.mcap"
    write_log(bad, make(run))
    out = tmp_path / "odom.mcap"
    code, _stdout, stderr = _odom(bad, cal, out)
    lines = stderr.strip().splitlines()
    assert code == 2 and len(lines) == 1, stderr
    assert "Traceback" not in stderr and lines[0].endswith("(or --no-gyro)")
    assert re.search(pattern, lines[0]), lines[0]
    assert not out.exists()
    # the way out the message names works
    code, _, _ = _odom(bad, cal, out, "--no-gyro")
    assert code == 0 and out.exists()


def _final_error(row: dict, run: RunLog) -> tuple[np.ndarray, np.ndarray]:
    i = int(np.argmin(np.abs(run.gt_t - run.enc_t[-1])))
    err = np.asarray(row["final_pose"]) - run.gt_pose[i]
    err[2] = se2.wrap_angle(err[2])
    return err, np.asarray(row["final_pose_cov"])


@pytest.mark.parametrize(("name", "n", "value"), [("one_saturated", 1, SATURATED),
                                                  ("burst_of_ten", 10, SATURATED),
                                                  ("burst_negative", 10, -SATURATED)])
def test_saturated_samples_are_set_aside_and_counted(setup, tmp_path: Path, name: str, n: int,
                                                      value: float) -> None:
    log, cal, run = setup
    clean_code, clean_out, _ = _odom(log, cal, tmp_path / "clean.mcap", "--json")
    assert clean_code == 0
    clean = json.loads(clean_out)["runs"][0]
    assert clean["gyro"] and clean["gyro_events"] == [] and clean["gyro_gated_samples"] == 0
    bad = tmp_path / "bad.mcap"
    write_log(bad, _burst(run, n, value))
    code, stdout, stderr = _odom(bad, cal, tmp_path / "odom.mcap", "--json")
    assert code == 0, stderr
    row = json.loads(stdout)["runs"][0]
    err, cov = _final_error(row, run)
    sd = np.sqrt(np.diag(cov))
    assert np.all(np.abs(err) < 3 * sd), (err, sd)
    # the reported sd is the clean run's (the burst was set aside, not believed)
    np.testing.assert_allclose(sd, np.sqrt(np.diag(clean["final_pose_cov"])), rtol=0.05)
    assert len(row["gyro_events"]) == 1 and row["gyro_gated_samples"] >= 1
    t_burst = float(run.gyro_t[run.gyro_t.size // 2])
    event = row["gyro_events"][0]
    assert event["t_start_s"] <= t_burst + 0.02 and event["t_end_s"] >= t_burst
    # the wheels are not blamed
    assert row["slip_events"] == clean["slip_events"]
    # and the summary says so in words
    code, _, stderr = _odom(bad, cal, tmp_path / "odom2.mcap")
    assert code == 0 and "gyro events 1 (" in stderr


def test_the_turn_judgement() -> None:
    w = np.full(20, 0.2)
    assert gyro_turn_problem(1.02 * w, w) is None
    assert gyro_turn_problem(w * 0.0, w * 0.01) is None  # too little turn to judge
    assert "other way" in str(gyro_turn_problem(-w, w))
    assert "degrees per second" in str(gyro_turn_problem(np.degrees(w), w))
    assert "reads (nearly) nothing" in str(gyro_turn_problem(0.01 * w, w))
    assert "at most 1.5x" in str(gyro_turn_problem(2.0 * w, w))


def test_the_lag_judgement() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 20.0, 0.01)
    rate = np.convolve(rng.normal(size=t.size), np.ones(50) / 50 * 8, mode="same")
    gt = np.arange(0.0, 20.0, 0.005)
    gz = np.interp(gt, t, rate)
    assert gyro_lag_problem(t, rate, gt, gz) is None
    assert gyro_lag_problem(t, rate, gt + 0.02, gz) is None  # a filter delay, not a clock
    late = gyro_lag_problem(t, rate, gt + 0.5, gz)
    assert late is not None and "0.50 s late" in late
    early = gyro_lag_problem(t, rate, gt - 0.5, gz)
    assert early is not None and "0.50 s early" in early
    assert gyro_lag_problem(t, -rate, gt, -gz) is None  # inversion is the turn check's
    assert gyro_lag_problem(t, np.zeros_like(t), gt, gz) is None  # nothing to match


def _disorder(folder: Path, name: str, rows: list[int], *, swap: bool) -> None:
    """Repeat (``swap=False``) or swap with the next (``swap=True``) the given data rows."""
    path = folder / name
    lines = path.read_text().splitlines()
    head, body = lines[:1], lines[1:]
    for k in sorted(rows, reverse=True):
        if swap:
            body[k], body[k + 1] = body[k + 1], body[k]
        else:
            body.insert(k + 1, body[k])
    path.write_text("\n".join(head + body) + "\n")


def test_odom_drops_and_counts_disordered_stamps(setup, tmp_path: Path) -> None:
    _, cal, run = setup
    clean, bad = tmp_path / "clean", tmp_path / "bad"
    write_log(clean, run, fmt="csv")
    write_log(bad, run, fmt="csv")
    _disorder(bad, "encoders.csv", [100, 400], swap=False)  # 2 duplicates
    _disorder(bad, "encoders.csv", [700], swap=True)  # 1 out of order
    _disorder(bad, "imu.csv", [50, 60, 70], swap=False)  # 3 duplicates
    _disorder(bad, "imu.csv", [900, 1500], swap=True)  # 2 out of order
    code, stdout, stderr = _odom(bad, cal, tmp_path / "bad.mcap", "--json")
    assert code == 0, stderr
    row = json.loads(stdout)["runs"][0]
    assert row["dropped"] == {"duplicate": 5, "out_of_order": 3, "late_gyro": 0, "total": 8}
    code, stdout, _ = _odom(clean, cal, tmp_path / "clean.mcap", "--json")
    ref = json.loads(stdout)["runs"][0]
    assert ref["dropped"]["total"] == 0
    # one encoder and two gyro samples lost: the track barely moves
    np.testing.assert_allclose(row["final_pose"], ref["final_pose"], atol=2e-3)
    code, _, stderr = _odom(bad, cal, tmp_path / "bad2.mcap")
    assert code == 0 and "dropped messages 8 (duplicate 5, out of order 3" in stderr
    # other commands still refuse them, naming the first
    so, se = io.StringIO(), io.StringIO()
    with redirect_stdout(so), redirect_stderr(se):
        assert main(["evaluate", str(bad), "--robot", str(cal)]) == 2
    assert "duplicate encoder stamp" in se.getvalue()


def test_a_mostly_disordered_log_is_refused(setup, tmp_path: Path) -> None:
    _, cal, run = setup
    bad = tmp_path / "bad"
    write_log(bad, run, fmt="csv")
    path = bad / "encoders.csv"
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:1] + lines[:0:-1]) + "\n")  # backwards
    out = tmp_path / "odom.mcap"
    code, _, stderr = _odom(bad, cal, out)
    lines = stderr.strip().splitlines()
    assert code == 2 and len(lines) == 1, stderr
    assert re.search(r"encoders\.csv: 1200 of 1201 encoder samples have a stamp not later than "
                     r"the one before: the stream is mostly out of order", lines[0]), lines[0]
    assert not out.exists()
