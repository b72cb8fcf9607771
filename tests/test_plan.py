"""``omnical plan`` (sim.plan, sim.plan_report, sim.cli.plan): fast versions of the issue-10 checks.

The full figures (60 s, 5 exciting draws, 30 seeds) are printed by ``benchmarks/bench_plan.py``;
these tests run the same code on shorter motions and fewer seeds, with thresholds a bound twice
too optimistic (or a planner no better than ``exciting``) would fail.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from calib.errors import EstimateUnreliable, InputError, OmnicalError
from calib.estimate import calibrate
from calib.estimate.problem import as_fixes
from calib.evaluate import ape_rmse, dead_reckon_run
from calib.io import read_tum
from calib.robot import Robot
from sim.cli.plan import make_plan, parse_target, register
from sim.cli.simulate import read_waypoints
from sim.kinematic import SlipSettings
from sim.plan import (
    PlanLimits,
    PlannedRun,
    PlanNoise,
    baseline_bound,
    ends_only,
    limits_of,
    model_block,
    motion_peaks,
    objective,
    pattern_waypoints,
    plan_bound,
    plan_fixes,
    plan_for_target,
    plan_mocap,
    repeat_runs,
    robot_limits,
    segment_speed,
    target_factor,
)
from sim.power import max_admissible_accel
from sim.sensors import simulate_run
from sim.trajectories import exciting, square, waypoints
from sim.validation import shared_truth

NOMINAL = Robot.nominal_omr4()
NOISE = PlanNoise()


def _geo(r: np.ndarray) -> float:
    return float(np.exp(np.mean(np.log(r))))


@pytest.fixture(scope="module")
def mocap_case() -> dict:
    """A 20 s plan within the limits of a 20 s exciting draw, and that draw's bound."""
    d = 20.0
    ex = exciting(np.random.default_rng(1), d)
    lim = replace(limits_of(ex, NOMINAL), max_extent_m=1.5)
    plan = plan_mocap(NOMINAL, d, lim, NOISE, np.random.default_rng(1), max_evals=12,
                      baseline=False)
    base = np.asarray(baseline_bound(NOMINAL, ex, d, NOISE)["std"])
    return {"plan": plan, "limits": lim, "base": base}


@pytest.fixture(scope="module")
def fixes_plan():
    lim = robot_limits(NOMINAL, max_extent_m=3.0)
    return plan_fixes(NOMINAL, 8, 60.0, lim, NOISE, np.random.default_rng(0), max_evals=10)


# --------------------------------------------------------------------------- limits
def test_omr4_limits_come_from_the_drive_train():
    lim = robot_limits(NOMINAL)
    assert lim.max_wheel_speed_radps == pytest.approx(8000.0 / 14.0 * math.pi / 30.0)
    worst = max_admissible_accel(NOMINAL, None, 0.0, np.arange(0.0, 360.0, 5.0)).min()
    assert lim.max_accel_mps2 == pytest.approx(worst)
    assert 0.5 < lim.max_accel_mps2 < 2.0  # the RE 30's 83 mNm through 14:1 moves 30 kg
    flags = robot_limits(NOMINAL, 10.0, None)
    assert flags.max_wheel_speed_radps == 10.0 and flags.max_accel_mps2 == lim.max_accel_mps2


@pytest.mark.parametrize("speed, accel", [(0.0, 1.0), (-1.0, 1.0), (10.0, 0.0),
                                          (10.0, float("nan"))])
def test_limits_must_be_positive(speed, accel):
    with pytest.raises(InputError, match="must be positive"):
        robot_limits(NOMINAL, speed, accel)


def test_a_robot_without_drive_train_needs_both_limits():
    other = Robot.optiodom_omni3()
    with pytest.raises(InputError, match="no drive-train model"):
        robot_limits(other, 10.0, None)
    assert robot_limits(other, 10.0, 0.5).max_accel_mps2 == 0.5


@pytest.mark.parametrize("turn", [0.0, 2.0, -5.0])
def test_segment_speed_keeps_the_peak_wheel_rate_at_the_limit(turn):
    length, limit = 2.5, 15.0
    for body_dir in np.linspace(0.0, 2 * np.pi, 7):
        v = segment_speed(NOMINAL, body_dir, turn, length, limit)
        a = body_dir - np.linspace(0.0, turn * length, 20_001)
        twist = v * np.stack([np.cos(a), np.sin(a), np.full(a.shape, turn)], axis=1)
        peak = np.max(np.abs(twist @ NOMINAL.wheel_matrix().T))
        assert peak == pytest.approx(limit, rel=1e-6)


def test_pattern_motion_stays_within_the_limits_and_uses_them():
    lim = PlanLimits(15.0, 0.35, 1.5)
    rows, acc = pattern_waypoints(NOMINAL, [[2 * np.pi / 3, 4 * np.pi], [2 * np.pi / 3, 0.0]],
                                  30.0, lim)
    run = PlannedRun.make("r", rows, acc, 30.0)
    pk = motion_peaks(run.trajectory, NOMINAL)
    assert pk.within(lim)
    assert pk.wheel_speed_radps == pytest.approx(15.0, rel=1e-6)
    assert pk.accel_mps2 == pytest.approx(0.35, rel=1e-6)
    assert run.trajectory.duration_s == pytest.approx(30.0, abs=1e-6)


# --------------------------------------------------------------------------- mocap
def test_planned_excitation_beats_exciting_within_its_limits(mocap_case):
    plan, lim, base = mocap_case["plan"], mocap_case["limits"], mocap_case["base"]
    assert motion_peaks(plan.runs[0].trajectory, NOMINAL).within(lim)
    r = plan.std / base
    # 60 s with the full search (benchmark): geometric mean <= 0.75; here 20 s, 12 bounds.
    assert _geo(r) < 0.85, r
    assert r.max() < 1.3, r


def test_planned_excitation_rmse_matches_the_bound(mocap_case):
    plan = mocap_case["plan"]
    run = plan.runs[0]
    z = []
    for s in range(8):
        rng = np.random.default_rng(500 + s)
        truth = shared_truth(NOMINAL, rng)
        res = simulate_run(NOMINAL, truth, run.trajectory, run.duration_s, rng,
                           NOISE.sensors("mocap", True), SlipSettings(slip_sigma=0.01))
        sol = calibrate([res.log], NOMINAL, NOISE.options("mocap")).solution
        z.append((sol.p[:5] - truth.params("shared")) / plan.std)
    chi2 = float(np.mean(np.square(z)))  # 40 normalised errors: ~1 if the bound is right
    assert 0.25 < chi2 < 2.25, chi2  # RMSE within 1.5x; a bound 2x too small gives ~4


# --------------------------------------------------------------------------- fixes
def test_calibrate_refuses_start_and_end_poses_not_declared_as_fixes(fixes_plan):
    """Two ground-truth poses a run are mocap that stopped, unless declared as fixes
    (``as_fixes``, ``--reference fixes``): calibrate still needs 20 such poses per run."""
    rng = np.random.default_rng(3)
    logs = [ends_only(simulate_run(NOMINAL, NOMINAL, r.trajectory, r.duration_s, rng,
                                   NOISE.sensors("fixes", True), name=r.name).log)
            for r in fixes_plan.runs]
    with pytest.raises(EstimateUnreliable, match="at least 20"):
        calibrate(logs, NOMINAL, NOISE.options("fixes"))


def test_fixes_bound_matches_the_fit_and_beats_the_nominal_robot(fixes_plan):
    opts = NOISE.options("fixes")
    z, dr_nom, dr_fix = [], [], []
    for s in range(6):
        rng = np.random.default_rng(700 + s)
        truth = shared_truth(NOMINAL, rng)
        logs = [ends_only(simulate_run(NOMINAL, truth, r.trajectory, r.duration_s, rng,
                                       NOISE.sensors("fixes", True),
                                       SlipSettings(slip_sigma=0.01), name=r.name).log)
                for r in fixes_plan.runs]
        sol = calibrate([as_fixes(lg) for lg in logs], NOMINAL, opts, "graph").solution
        assert sol.success
        z.append((sol.p[:5] - truth.params("shared")) / fixes_plan.std)
        held = square(direction="both")
        hres = simulate_run(NOMINAL, truth, held, held.duration_s, rng,
                            NOISE.sensors("mocap", False), SlipSettings(slip_sigma=0.01))
        fitted = NOMINAL.with_params("shared", sol.p[:5])
        dr_nom.append(ape_rmse(*dead_reckon_run(hres.log, NOMINAL)[1:]))
        dr_fix.append(ape_rmse(*dead_reckon_run(hres.log, fitted)[1:]))
    chi2 = float(np.mean(np.square(z)))
    assert 0.25 < chi2 < 2.25, chi2
    assert np.mean(dr_fix) < 0.1 * np.mean(dr_nom), (np.mean(dr_fix), np.mean(dr_nom))


def test_repeated_fixes_runs_halve_the_variance(fixes_plan):
    twice = repeat_runs(fixes_plan, 2)
    assert len(twice.runs) == 16
    np.testing.assert_allclose(np.diag(twice.covariance), np.diag(fixes_plan.covariance) / 2,
                               rtol=1e-6)


def test_fixes_runs_are_open_and_short(fixes_plan):
    for r in fixes_plan.runs:
        assert r.duration_s <= 60.0
        end = r.reference()[1][-1]
        # as far as the floor allows (the 1 kHz midpoint path of the simulator: within 0.1 mm)
        assert np.hypot(end[0], end[1]) == pytest.approx(3.0, abs=1e-4)


# --------------------------------------------------------------------------- targets
def test_parse_target():
    assert parse_target("skew_deg=0.01,radius_m=2e-6") == {"skew_deg": 0.01, "radius_m": 2e-6}
    assert parse_target("skew_2_deg=0.1 arm_m=1e-5") == {"skew_2_deg": 0.1, "arm_m": 1e-5}
    for bad in ("", "skew_deg", "skew=1", "radius_m=-1", "arm_m=x", "arm_m=inf"):
        with pytest.raises(InputError):
            parse_target(bad)


def test_target_factor_is_the_worst_squared_ratio():
    rep = {"skew_1_deg": 0.02, "skew_2_deg": 0.04, "skew_3_deg": 0.01, "radius_m": 1e-6,
           "arm_m": 1e-5}
    assert target_factor(rep, {"skew_deg": 0.01}) == pytest.approx(16.0)
    assert target_factor(rep, {"skew_3_deg": 0.01, "arm_m": 2e-5}) == pytest.approx(1.0)


def test_plan_for_target_meets_it(fixes_plan):
    rep = fixes_plan.std_report()
    target = {"arm_m": rep["arm_m"] / 1.6}
    plan, needed = plan_for_target(fixes_plan, target)
    assert plan.std_report()["arm_m"] <= target["arm_m"]
    assert len(plan.runs) == 24  # 1.6^2 = 2.56 -> three sets of runs
    assert needed == pytest.approx(plan.duration_s)
    with pytest.raises(EstimateUnreliable, match="needs about"):
        plan_for_target(fixes_plan, {"arm_m": rep["arm_m"] / 100}, max_duration_s=600.0)


def test_mocap_plan_lengthened_for_a_target(mocap_case):
    plan = mocap_case["plan"]
    target = {"skew_deg": max(v for k, v in plan.std_report().items() if "skew" in k) / 1.5}
    longer, needed = plan_for_target(plan, target)
    assert target_factor(longer.std_report(), target) <= 1.0
    assert 1.5 * plan.duration_s < needed < 4.0 * plan.duration_s  # ~2.25x for 1/duration


# --------------------------------------------------------------------------- command line
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="omnical")
    register(p.add_subparsers())
    return p


def _run(argv: list[str]) -> int:
    args = _parser().parse_args(["plan", *argv])
    try:
        return int(args.func(args))
    except OmnicalError as exc:
        return exc.exit_code


def test_cli_writes_a_plan_the_simulator_follows(tmp_path, capsys):
    out = tmp_path / "plan"
    code = _run(["--robot", "omr4", "--reference", "mocap", "--duration", "12", "--evals", "4",
                 "--max-wheel-speed", "15", "--max-accel", "0.4", "-o", str(out), "--quiet"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "predicted std skew_1_deg" in printed and "x exciting" in printed
    names = sorted(p.name for p in out.iterdir())
    assert names == ["plan.json", "plan.png", "run_01.tum", "run_01.waypoints.txt"]
    summary = json.loads((out / "plan.json").read_text())
    assert set(summary["predicted_std"]) == {"skew_1_deg", "skew_2_deg", "skew_3_deg",
                                             "radius_m", "arm_m"}
    assert all(v > 0 for v in summary["predicted_std"].values())
    assert summary["runs"][0]["within_limits"]
    # The waypoint file is what the simulator reads; driven with the plan's ramps it gives
    # the reference poses of the TUM file.
    rows = read_waypoints(out / "run_01.waypoints.txt")
    accel = summary["runs"][0]["accel_mps2"]
    assert accel == 0.4
    traj = waypoints(rows, accel)
    t, pose = read_tum(out / "run_01.tum")
    assert t[1] == pytest.approx(0.01) and t[-1] == pytest.approx(12.0)
    _, path = traj.reference_path(1000.0)
    np.testing.assert_allclose(pose[-1, :2], path[-1, :2], atol=1e-6)
    assert (out / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_fixes_writes_one_pair_of_files_per_run(tmp_path, capsys):
    out = tmp_path / "fx"
    code = _run(["--robot", "omr4", "--reference", "fixes", "--runs", "3", "--evals", "2",
                 "-o", str(out), "--json", "--quiet"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert len(summary["runs"]) == 3
    assert len(list(out.glob("run_*.waypoints.txt"))) == 3
    assert all("end_pose" in r for r in summary["runs"])
    assert any("fix noise" in n for n in summary["notes"])


@pytest.mark.parametrize("argv, message", [
    (["--reference", "gyro"], "unknown reference"),
    (["--reference", "mocap", "--duration", "-5"], "--duration must be positive"),
    (["--reference", "mocap", "--max-accel", "0"], "--max-accel must be positive"),
    (["--reference", "mocap", "--max-wheel-speed", "-1"], "--max-wheel-speed must be positive"),
    (["--reference", "mocap", "--target-std", "skew=1"], "--target-std key"),
    (["--reference", "fixes", "--runs", "1"], "number of runs"),
])
def test_cli_bad_input_is_exit_2_and_writes_nothing(tmp_path, argv, message):
    out = tmp_path / "plan"
    args = _parser().parse_args(["plan", "--robot", "omr4", "--evals", "2", "-o", str(out),
                                 "--quiet", *argv])
    with pytest.raises(InputError, match=message) as info:
        args.func(args)
    assert info.value.exit_code == 2
    assert len(str(info.value).splitlines()) == 1
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_cli_unreachable_target_is_exit_1_and_writes_nothing(tmp_path):
    out = tmp_path / "plan"
    code = _run(["--robot", "omr4", "--reference", "fixes", "--runs", "2", "--evals", "1",
                 "--target-std", "skew_deg=1e-5", "--max-duration", "100", "-o", str(out),
                 "--quiet"])
    assert code == 1
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_make_plan_reads_the_noise_flags():
    args = _parser().parse_args(["plan", "--robot", "omr4", "--reference", "fixes", "--runs",
                                 "2", "--evals", "1", "--fix-sigma-mm", "4", "--max-extent",
                                 "2", "-o", "unused"])
    plan, target, needed = make_plan(args)
    assert plan.noise.fix_sigma_pos_m == pytest.approx(4e-3)
    assert plan.limits.max_extent_m == 2.0
    assert target is None and needed is None
    cov, _ = plan_bound(NOMINAL, plan.runs, replace(plan.noise, fix_sigma_pos_m=2e-3), "fixes")
    assert np.all(np.diag(cov) < np.diag(plan.covariance))  # better fixes, smaller bound
    assert Path("unused").exists() is False


# --------------------------------------------------------------------------- gyro (fixes)
GYRO_NOISE = replace(NOISE, gyro_sigma_radps=0.002)
MODEL_NAMES = ("skew_1", "skew_2", "skew_3", "radius", "arm")


def test_gyro_bound_is_below_the_bound_without_for_every_model_parameter(fixes_plan):
    runs = fixes_plan.runs
    cov0, names0 = plan_bound(NOMINAL, runs, NOISE, "fixes")
    cov1, names1 = plan_bound(NOMINAL, runs, GYRO_NOISE, "fixes")
    assert names0 == names1 == MODEL_NAMES  # the nuisance entries never reach a plan
    ratio = np.sqrt(np.diag(cov1) / np.diag(cov0))
    assert np.all(ratio < 1.0), ratio
    assert np.all(ratio > 0.5), ratio  # 4 m runs of a few seconds: a few % (skews ~0.96)
    full, names = plan_bound(NOMINAL, runs, GYRO_NOISE, "fixes", model_only=False)
    assert names[:5] == MODEL_NAMES
    assert all(n.startswith("gyro_") for n in names[5:])  # the gyro's own entries after them
    assert {"gyro_scale_error", *(f"gyro_bias_{k + 1}" for k in range(8))} <= set(names[5:])
    # The model block of the full bound is the bound with the gyro's entries unknown.
    np.testing.assert_array_equal(model_block(full, names)[0], cov1)
    assert objective(full, names) == objective(cov1)
    assert objective(full) != objective(cov1)  # all entries would count without the names


def test_plan_noise_gyro_settings():
    opts = GYRO_NOISE.options("fixes")
    assert opts.gyro and opts.noise.gyro_sigma_radps == 0.002
    assert not NOISE.options("fixes").gyro and NOISE.sensors("fixes", True).gyro is None
    quiet, noisy = GYRO_NOISE.sensors("fixes", False).gyro, GYRO_NOISE.sensors("fixes", True).gyro
    assert quiet is not None and noisy is not None
    assert (quiet.rate_hz, quiet.sigma_radps, quiet.bias_radps) == (200.0, 0.0, 0.0)
    assert (noisy.sigma_radps, noisy.bias_radps) == (0.002, 0.0)
    assert GYRO_NOISE.without_gyro() == NOISE
    with pytest.raises(InputError, match="between pose fixes"):
        GYRO_NOISE.options("mocap")
    for bad in ({"gyro_sigma_radps": 0.0}, {"gyro_sigma_radps": -1e-3},
                {"gyro_sigma_radps": float("nan")}, {"gyro_sigma_radps": float("inf")},
                {"gyro_rate_hz": 0.0}):
        with pytest.raises(InputError, match="must be positive"):
            PlanNoise(**bad)


def test_a_mocap_plan_refuses_a_gyro():
    with pytest.raises(InputError, match="between pose fixes"):
        plan_mocap(NOMINAL, 10.0, PlanLimits(15.0, 0.4, 1.5), GYRO_NOISE, max_evals=2)


@pytest.fixture(scope="module")
def gyro_plan():
    lim = robot_limits(NOMINAL, max_extent_m=3.0)
    return plan_fixes(NOMINAL, 3, 60.0, lim, GYRO_NOISE, np.random.default_rng(4), max_evals=8)


def test_gyro_plan_reports_model_parameters_and_the_plan_without_the_gyro(gyro_plan):
    plan = gyro_plan
    assert plan.names == MODEL_NAMES and plan.covariance.shape == (5, 5)
    assert set(plan.std_report()) == {"skew_1_deg", "skew_2_deg", "skew_3_deg", "radius_m",
                                      "arm_m"}
    # Its bound is the bound with the gyro of its runs.
    cov, _ = plan_bound(NOMINAL, plan.runs, GYRO_NOISE, "fixes")
    np.testing.assert_allclose(plan.covariance, cov, rtol=1e-12)
    # The comparison plan is what the same search gives without the gyro (same seed).
    lim = robot_limits(NOMINAL, max_extent_m=3.0)
    plain = plan_fixes(NOMINAL, 3, 60.0, lim, NOISE, np.random.default_rng(4), max_evals=8)
    assert plan.without_gyro is not None and not plan.without_gyro.noise.gyro
    np.testing.assert_allclose(plan.without_gyro.std, plain.std, rtol=1e-12)
    ratio = plan.ratio_to_no_gyro()
    assert set(ratio) == set(MODEL_NAMES)
    np.testing.assert_allclose([ratio[n] for n in MODEL_NAMES], plan.std / plain.std)
    # These runs without the gyro: one more bound, larger for every parameter.
    c0, _ = plan_bound(NOMINAL, plan.runs, NOISE, "fixes")
    same = plan.ratio_to_same_runs_without_gyro()
    np.testing.assert_allclose([same[n] for n in MODEL_NAMES],
                               plan.std / np.sqrt(np.diag(c0)), rtol=1e-12)
    assert all(v < 1.0 for v in same.values()), same
    nuisance = plan.gyro["nuisance_std"]
    assert {"gyro_scale_error", "gyro_bias_1", "gyro_bias_2", "gyro_bias_3"} <= set(nuisance)
    assert all(n.startswith("gyro_") and v > 0 for n, v in nuisance.items())
    assert nuisance["gyro_scale_error"] < 0.01 and nuisance["gyro_bias_1"] < 0.01  # 1, rad/s
    assert plan_fixes(NOMINAL, 3, 60.0, lim, GYRO_NOISE, np.random.default_rng(4),
                      max_evals=2, compare_without_gyro=False).without_gyro is None


def test_gyro_plan_repeated_and_lengthened_for_a_target(gyro_plan):
    twice = repeat_runs(gyro_plan, 2)
    assert twice.without_gyro is not None and len(twice.without_gyro.runs) == 6
    assert gyro_plan.without_gyro is not None
    np.testing.assert_allclose(np.diag(twice.without_gyro.covariance),
                               np.diag(gyro_plan.without_gyro.covariance) / 2, rtol=1e-6)
    # One gyro scale error for all runs: twice the runs bound it at least twice as well.
    assert np.all(np.diag(twice.covariance) <= np.diag(gyro_plan.covariance) / 2 * (1 + 1e-6))
    assert len(twice.gyro["std_same_runs"]) == 5
    target = {"skew_deg": max(v for k, v in gyro_plan.std_report().items() if "skew" in k)
              / 1.6}
    longer, needed = plan_for_target(gyro_plan, target)
    assert target_factor(longer.std_report(), target) <= 1.0
    assert len(longer.runs) == 9 and needed == pytest.approx(longer.duration_s)


def test_cli_gyro_writes_the_plan_and_prints_the_ratio(tmp_path, capsys):
    out = tmp_path / "gy"
    code = _run(["--robot", "omr4", "--reference", "fixes", "--runs", "2", "--evals", "3",
                 "--gyro", "--gyro-noise", "0.003", "--gyro-rate", "100", "-o", str(out),
                 "--quiet"])
    assert code == 0
    printed = capsys.readouterr().out
    lines = [ln for ln in printed.splitlines() if "predicted std" in ln]
    assert len(lines) == 5  # the model parameters only, no gyro entries
    assert all("x the plan without the gyro" in ln and "x these runs without it" in ln
               for ln in lines), printed
    assert "0.003 rad/s per sample at 100 Hz" in printed
    names = sorted(p.name for p in out.iterdir())
    assert names == ["plan.json", "plan.png", "run_01.tum", "run_01.waypoints.txt",
                     "run_02.tum", "run_02.waypoints.txt"]
    summary = json.loads((out / "plan.json").read_text())
    keys = {"skew_1_deg", "skew_2_deg", "skew_3_deg", "radius_m", "arm_m"}
    assert set(summary["predicted_std"]) == keys
    assert summary["covariance"]["order"] == list(MODEL_NAMES)
    gy = summary["gyro"]
    assert (gy["sigma_radps"], gy["rate_hz"]) == (0.003, 100.0)
    assert summary["noise"]["gyro_sigma_radps"] == 0.003
    assert set(gy["ratio"]) == set(gy["same_runs_without"]["ratio"]) == set(MODEL_NAMES)
    assert set(gy["plan_without"]["predicted_std"]) == keys
    for k in keys:
        n = k.rsplit("_", 1)[0]
        assert summary["predicted_std"][k] == pytest.approx(
            gy["ratio"][n] * gy["plan_without"]["predicted_std"][k], rel=1e-12)
    assert {"gyro_scale_error", "gyro_bias_1", "gyro_bias_2"} <= set(gy["nuisance_std"])
    assert any(n.startswith("gyro:") for n in summary["notes"])
    assert "yaw-rate gyro" in (out / "run_01.waypoints.txt").read_text()
    # Without --gyro the summary has no gyro section and the noise says so.
    plain = tmp_path / "plain"
    assert _run(["--robot", "omr4", "--reference", "fixes", "--runs", "2", "--evals", "1",
                 "-o", str(plain), "--quiet"]) == 0
    assert "without the gyro" not in capsys.readouterr().out
    s0 = json.loads((plain / "plan.json").read_text())
    assert "gyro" not in s0 and s0["noise"]["gyro_sigma_radps"] is None


@pytest.mark.parametrize("argv, message", [
    (["--reference", "mocap", "--gyro"], "--gyro is used between pose fixes"),
    (["--reference", "fixes", "--gyro", "--gyro-noise", "0"], "--gyro-noise must be positive"),
    (["--reference", "fixes", "--gyro", "--gyro-noise", "-0.002"],
     "--gyro-noise must be positive"),
    (["--reference", "fixes", "--gyro", "--gyro-noise", "nan"], "--gyro-noise must be positive"),
    (["--reference", "fixes", "--gyro", "--gyro-rate", "0"], "--gyro-rate must be positive"),
    (["--reference", "fixes", "--gyro-noise", "0.002"], "--gyro-noise is a setting of the gyro"),
])
def test_cli_gyro_bad_input_is_exit_2_one_line(tmp_path, capsys, argv, message):
    from calib.cli.main import main

    out = tmp_path / "plan"
    code = main(["plan", "--robot", "omr4", "--runs", "2", "--evals", "1", "-o", str(out),
                 "--quiet", *argv])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert not out.exists() and list(tmp_path.iterdir()) == []
