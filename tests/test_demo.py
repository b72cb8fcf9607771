"""calib.demo (``make demo``): the bundled logs calibrated, evaluated, filtered and reported."""

from __future__ import annotations

import contextlib
import io
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import calib.demo
from calib.demo import (
    BUNDLED_OPTIODOM,
    BUNDLED_TEST,
    BUNDLED_TRAIN,
    CALIBRATION_RUNS,
    DATASETS,
    HELD_OUT_RUN,
    LIN_ET_AL,
    OPTIODOM_TEST,
    OPTIODOM_TRAIN,
    TRUTH_FILE,
    DemoResult,
    default_split,
    filter_track_at_truth,
    main,
    optiodom_study,
    real_robot_section,
    run_demo,
)
from calib.html import Files, Table, read_page
from calib.odometry.runs import OdometryRun, OdometrySummary
from calib.odometry.track import OdometryTrack
from calib.robot import Calibration
from calib.runlog import RunLog
from calib.se2 import wrap_angle
from sim.datasets import Manifest

REPO = Path(__file__).resolve().parents[1]

FLOAT = r"([-+]?\d+\.\d+)"


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """``make demo`` as a fresh clone runs it: ``main`` with no shared sample beside the checkout
    (``OMNICAL_SHARED`` at an empty folder), so the real robot is the bundled part."""
    out = tmp_path_factory.mktemp("demo")
    stream = io.StringIO()
    made: list[DemoResult] = []

    def recorded(*args: Any, **kwargs: Any) -> DemoResult:
        made.append(run_demo(*args, **kwargs))
        return made[-1]

    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(stream):
        mp.setenv("OMNICAL_SHARED", str(tmp_path_factory.mktemp("no-shared")))
        mp.chdir(tmp_path_factory.mktemp("elsewhere"))  # not the repository's folder either
        mp.setattr(calib.demo, "run_demo", recorded)
        code = main(["-o", str(out)])
    assert code == 0, stream.getvalue()
    return out, made[0], stream.getvalue()


def test_demo_runs_on_the_manifest_logs() -> None:
    m = Manifest.read()
    assert [r.name for r in m.by_role("calibration")] == list(CALIBRATION_RUNS)
    assert [r.name for r in m.by_role("held-out")] == [HELD_OUT_RUN]
    assert {r.truth for r in m.runs} == {TRUTH_FILE}


def test_demo_prints_sane_headline_figures(demo) -> None:
    out, result, text = demo
    assert result.report == out / "report"
    assert f"report: {out / 'report' / 'index.html'}" in text
    assert result.seconds["total"] < 120.0

    # The calibration recovers the robot the logs were simulated from, within a few sigma.
    wheels = re.findall(r"(wheel_\d): skew " + FLOAT + r" \+- " + FLOAT + r" deg \(error "
                        + FLOAT + r" sigma\)", text)
    truth = Calibration.from_yaml(DATASETS / TRUTH_FILE).robot
    assert [w[0] for w in wheels] == list(truth.wheel_names)
    for (_, skew, std, sigma), t in zip(wheels, truth.wheels, strict=True):
        assert abs(float(skew) - t.skew_deg) < 4 * float(std)
        assert float(sigma) == pytest.approx((float(skew) - t.skew_deg) / float(std), abs=0.3)
    for row in result.headline["calibration"]["against_truth"]:
        assert all(abs(row[k]) < 4 for k in ("skew_error_sigma", "radius_error_sigma",
                                             "arm_error_sigma"))

    # Held-out dead reckoning: the calibrated robot is as good as the true one, the nominal
    # one far worse.
    synthetic, real_text = text.split("real robot (OptiOdom omni3")
    held = {m[0]: [float(v) for v in m[1:]] for m in re.findall(
        r"^  (nominal|calibrated|true robot)\s+" + FLOAT + " m / " + FLOAT + " m / " + FLOAT
        + " deg$", synthetic, flags=re.M)}
    assert set(held) == {"nominal", "calibrated", "true robot"}
    assert held["calibrated"][0] < 0.1 * held["nominal"][0]
    assert held["calibrated"][0] < 1.5 * held["true robot"][0]
    assert held["calibrated"][1] < 0.1 * held["nominal"][1]
    h = result.headline["held_out"]
    assert h["run"] == HELD_OUT_RUN
    assert h["calibrated"]["max_position_m"] == pytest.approx(held["calibrated"][0], abs=6e-5)
    assert h["nominal"]["ape_rmse_m"] == pytest.approx(held["nominal"][1], abs=6e-5)

    # The EKF with the calibrated robot stays within a few mm; with the nominal one its slip
    # gate fires all the time (the wheels disagree with the wrong geometry).
    cases = {c["label"]: c for c in result.headline["odometry_filter"]}
    assert list(cases) == ["nominal, encoders + gyro", "calibrated, encoders",
                           "calibrated, encoders + gyro"]
    for label, c in cases.items():
        line = re.search(re.escape(label) + r"\s+" + FLOAT + " m / " + FLOAT + r" m, std "
                         + FLOAT + r" m, gated (\d+)", text)
        assert line is not None, label
        assert float(line[2]) == pytest.approx(c["max_position_m"], abs=6e-5)
        assert int(line[4]) == c["gated_samples"]
    cal, nom = cases["calibrated, encoders + gyro"], cases["nominal, encoders + gyro"]
    assert cal["max_position_m"] < 0.01 < nom["max_position_m"]
    assert nom["gated_samples"] > 100 and cal["gated_samples"] < 0.1 * nom["gated_samples"]
    assert cases["calibrated, encoders"]["final_position_std_m"] > 0

    # The real robot, from the bundled part of the OptiOdom sample (nothing beside the
    # checkout): calibrated on the square session, better than nominal on the held-out joystick
    # runs it never saw; no Lin et al. (their figures are for other test runs).
    assert f"in {BUNDLED_OPTIODOM}/): calibrated on {BUNDLED_TRAIN[0]} (11 runs)" in real_text
    assert f"held-out runs of {BUNDLED_TEST[0]} (4 runs)" in real_text
    real = result.headline["real_robot"]
    assert set(real) == {"nominal", "calibrated"}
    printed = {m[0]: [float(v) for v in m[1:]] for m in re.findall(
        r"^  (nominal|calibrated)\s+" + FLOAT + " m / " + FLOAT + " m / " + FLOAT + " deg$",
        real_text, flags=re.M)}
    for label in ("nominal", "calibrated"):  # printed to 1 mm and 0.1 deg
        got = np.array(printed[label]) - [real[label][k] for k in LIN_ET_AL]
        assert np.all(np.abs(got) <= [6e-4, 6e-4, 0.06]), (label, got)
    for key in LIN_ET_AL:
        assert real["calibrated"][key] < 0.7 * real["nominal"][key], key


def test_demo_without_real_data_and_with_the_full_sample(monkeypatch) -> None:
    calls: list[Any] = []
    monkeypatch.setattr(calib.demo, "run_demo", lambda out, **kw: calls.append(kw["optiodom"]))
    assert main(["--no-real-data"]) == 0
    assert main(["--optiodom", str(REPO)]) == 0
    assert calls == [None, REPO]
    assert main(["--optiodom", str(REPO / "no-such-folder")]) == 2
    assert default_split(BUNDLED_OPTIODOM) == (BUNDLED_TRAIN, BUNDLED_TEST)


def test_bundled_real_data_are_the_shared_files_byte_for_byte(optiodom_dir) -> None:
    bundled = sorted(p.relative_to(BUNDLED_OPTIODOM) for p in BUNDLED_OPTIODOM.rglob("*")
                     if p.is_file() and p.name != "README.md")  # the README is ours
    sessions = {str(p.parent) for p in bundled if p.parent != Path(".")}
    assert sessions == set(BUNDLED_TRAIN + BUNDLED_TEST)
    assert set(BUNDLED_TRAIN + BUNDLED_TEST) <= set(OPTIODOM_TRAIN + OPTIODOM_TEST)
    for session in sessions:  # whole sessions, every run
        assert ({p.name for p in (optiodom_dir / session).iterdir()}
                == {p.name for p in bundled if str(p.parent) == session})
    assert Path("LICENSE") in bundled
    for rel in bundled:
        assert (BUNDLED_OPTIODOM / rel).read_bytes() == (optiodom_dir / rel).read_bytes(), rel
    text = (BUNDLED_OPTIODOM / "README.md").read_text(encoding="utf-8")
    for attribution in ("Sousa, Petry, Costa, Moreira", "10.1007/s10846-022-01630-3",
                        "sousarbarb/optiodom", "MIT", *BUNDLED_TRAIN, *BUNDLED_TEST):
        assert attribution in text
    assert default_split(optiodom_dir) == (OPTIODOM_TRAIN, OPTIODOM_TEST)


def test_demo_report_folder(demo) -> None:
    _, result, _ = demo
    folder = result.report
    page = read_page((folder / "index.html").read_text(encoding="utf-8"))
    assert page.headings[1:] == ["Plots", "Parameters", "Fit summary", "Identifiability", "Runs",
                                 "Against the true robot", f"Held-out run ({HELD_OUT_RUN})",
                                 "Odometry EKF on the held-out run",
                                 "Real robot (OptiOdom omni3, Sousa et al. 2022)",
                                 "Headline figures", "Files"]
    assert {"held_out.png", "odometry.png", "trajectories.png"} <= set(page.images)
    for ref in page.images + page.links:
        assert (folder / ref).is_file() and (folder / ref).stat().st_size > 0, ref
    assert not any(":" in ref for ref in page.images + page.links)  # no URL of any scheme
    doc = json.loads((folder / "headline.json").read_text())
    assert doc["seconds"]["total"] == pytest.approx(result.seconds["total"])
    assert doc["held_out"] == result.headline["held_out"]
    filt = page.table("Filter against ground truth")
    assert [r[0] for r in filt[1:]] == [c["label"] for c in doc["odometry_filter"]]
    assert Calibration.from_yaml(result.calibration_file).model == "per-wheel"
    runs = page.table("Dead-reckoning error per run (from the first ground-truth pose)")
    assert [r[0] for r in runs[1:]] == list(CALIBRATION_RUNS)
    real = page.table("Test runs: mean and max final position error, mean final heading error")
    assert real[0] == ["measure", "nominal", "calibrated"]
    assert [r[0] for r in real[1:]] == ["mean final position error (m)",
                                        "max final position error (m)",
                                        "mean final heading error (deg)"]
    omni3 = read_page((folder / "omni3" / "index.html").read_text(encoding="utf-8"))
    assert ([r[0] for r in omni3.table("Dead-reckoning error per test run")[1:]]
            == [f"{BUNDLED_TEST[0].split('/')[1]}_run-{k:02d}" for k in range(1, 5)])


def test_filter_track_at_truth_samples_the_track_at_truth_stamps() -> None:
    t = np.linspace(0.0, 2.0, 201)
    # The heading crosses +pi; the track is on another branch (2 pi lower) than the truth.
    pose = np.column_stack([t, 0.5 * t, 3.0 + 0.3 * t - 2 * np.pi])
    gt_t = np.linspace(-0.5, 2.5, 31)
    gt = np.column_stack([gt_t, 0.5 * gt_t, wrap_angle(3.0 + 0.3 * gt_t)])
    log = RunLog(name="r", wheel_names=("a", "b", "c"), enc_t=t, ticks=np.zeros((201, 3)),
                 gt_t=gt_t, gt_pose=gt)
    cov = np.tile(np.eye(3) * 1e-6, (201, 1, 1))
    run = OdometryRun(OdometryTrack(t, pose, np.zeros((201, 3)), cov, cov), OdometrySummary())
    ts, est, truth = filter_track_at_truth(log, run)
    np.testing.assert_allclose(ts, gt_t[5:26])
    np.testing.assert_allclose(est[:, :2], truth[:, :2], atol=1e-12)
    np.testing.assert_allclose(est[:, 2], truth[:, 2], atol=1e-9)  # unwrapped alike
    np.testing.assert_allclose(truth[:, 2], 3.0 + 0.3 * ts, atol=1e-12)


def test_optiodom_study_beats_the_nominal_robot_and_lin_et_al(optiodom_dir, tmp_path) -> None:
    study = optiodom_study(optiodom_dir)
    s = study.summary()
    assert len(study.test) == 12
    assert s["lin_et_al"] == LIN_ET_AL
    assert s["nominal"]["mean_final_position_m"] == pytest.approx(0.159, abs=0.001)
    for key, lin in LIN_ET_AL.items():
        assert s["calibrated"][key] < lin
        assert s["calibrated"][key] < 0.6 * s["nominal"][key]

    # Its report folder and the demo page's section.
    section = real_robot_section(tmp_path / "omni3", study)
    page = read_page((tmp_path / "omni3" / "index.html").read_text(encoding="utf-8"))
    rows = page.table("Dead-reckoning error per test run")[1:]
    assert [r[0] for r in rows] == [r.name for r in study.test]
    for row, a, b in zip(rows, study.errors["nominal"], study.errors["calibrated"], strict=True):
        assert float(row[3]) == pytest.approx(a.final_position_m, rel=1e-5)
        assert float(row[4]) == pytest.approx(b.final_position_m, rel=1e-5)
    table = next(i for i in section.items if isinstance(i, Table))
    assert table.columns[1:] == ("nominal", "calibrated", "Lin et al.")
    assert len(table.rows) == len(LIN_ET_AL)
    for key, (_, nominal, calibrated, lin) in zip(LIN_ET_AL, table.rows, strict=True):
        assert (nominal, calibrated, lin) == (s["nominal"][key], s["calibrated"][key],
                                              LIN_ET_AL[key])
    links = [p for i in section.items if isinstance(i, Files) for p in i.paths]
    assert links == ["omni3/index.html"]
