"""Pose fixes: the fixes file, sparse ground truth in the estimators, fixes-only calibrations.

A simulated robot on eight open runs with only its start and end poses (2 mm / 0.5 deg) is
recovered within 3 of the reported standard deviations; closed paths are named as what their
fixes cannot determine (the OptiOdom sample's start and end poses: ``tests/test_cli_fixes.py``);
the OptiOdom sample with a fix every 10 s beats Lin et al.'s mocap calibration held out.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calib import kinematics
from calib.errors import EstimateUnreliable, EstimationError, InputError, LogFormatError
from calib.estimate import EstimationOptions, NoiseModel, calibrate, cramer_rao_bound
from calib.estimate.identifiability import motion_summary
from calib.estimate.initial import linear_forward_matrix
from calib.estimate.problem import (
    GROUND_TRUTH_KEY,
    MIN_SAMPLES,
    RunData,
    as_fixes,
    is_fixes,
    prepare_runs,
)
from calib.evaluate import dead_reckon_run, summarise, track_errors
from calib.io import read_logs, read_optiodom_robot
from calib.io.fixes import FixTable, PoseFix, apply_fixes, read_fixes, write_fixes
from calib.robot import Robot
from calib.runlog import RunLog
from sim.kinematic import SlipSettings
from sim.plan import (
    PlanNoise,
    ends_only,
    fixes_bound,
    open_line_runs,
)
from sim.sensors import simulate_run
from sim.trajectories import circle, square
from sim.validation import shared_truth

NOMINAL = Robot.nominal_omr4()
NOISE = PlanNoise()  # fixes at 2 mm / 0.5 deg, 1 % slip
FIX_OPTIONS = EstimationOptions(noise=NoiseModel(NOISE.fix_sigma_pos_m, NOISE.fix_sigma_yaw_deg,
                                                 NOISE.slip_sigma), estimate_noise=False)
TRAIN = ("square/221220201934", "circular/221220201701")
TEST = ("joystick/221220202228", "circular/221220201643", "circular/221220201716")


@pytest.fixture(scope="module")
def fix_scenario():
    """A simulated robot, its eight open runs with start and end fixes, and their dense logs."""
    rng = np.random.default_rng(20_001)
    truth = shared_truth(NOMINAL, rng)
    dense, true_ends = [], []
    for r in open_line_runs(NOMINAL):
        res = simulate_run(NOMINAL, truth, r.trajectory, r.duration_s, rng,
                           NOISE.sensors("fixes", True), SlipSettings(slip_sigma=NOISE.slip_sigma),
                           name=r.name)
        dense.append(res.log)
        true_ends.append(res.truth_pose[[0, -1]])
    return truth, dense, [as_fixes(ends_only(lg)) for lg in dense], true_ends


@pytest.fixture(scope="module")
def fix_result(fix_scenario):
    _, _, logs, _ = fix_scenario
    return calibrate(logs, NOMINAL, FIX_OPTIONS, "graph")


# --------------------------------------------------------------------- the estimators
def test_simulated_fixes_recover_the_robot_within_3_std(fix_scenario, fix_result):
    truth, _, logs, true_ends = fix_scenario
    assert fix_result.reliable, fix_result.messages
    p, cov = fix_result.solution.p, fix_result.solution.covariance
    z = (p - truth.params("shared")) / np.sqrt(np.diag(cov))
    assert np.all(np.abs(z) < 3.0), z
    # The information at the estimate is the Cramer-Rao bound of these fixes (at the truth);
    # the reported std is that, or more (variance factor, run-to-run inflation), never less.
    bound, names = fixes_bound(logs, truth, FIX_OPTIONS, true_ends)
    assert names == fix_result.layout.names
    # calibrate's own run preparation gives plan's bound of these fixes.
    crb, _ = cramer_rao_bound(logs, truth, FIX_OPTIONS, true_ends)
    np.testing.assert_allclose(np.sqrt(np.diag(crb)), np.sqrt(np.diag(bound)), rtol=1e-6)
    noise_std = np.sqrt(np.diag(np.linalg.inv(fix_result.solution.information)))
    np.testing.assert_allclose(noise_std, np.sqrt(np.diag(bound)), rtol=0.05)
    ratio = np.sqrt(np.diag(cov)) / noise_std
    assert np.all((ratio > 0.999) & (ratio < 2.0)), ratio
    assert all(r.fixes and r.gt_t.size == 2 for r in fix_result.runs)
    # The given noise levels are kept (no variance components on two poses a run).
    noise = fix_result.calibration.noise
    assert noise is not None and not noise.estimated
    assert noise.mocap_sigma_mm == pytest.approx(2.0)


def test_fixes_start_at_the_nominal_robot(fix_scenario, fix_result):
    _, _, logs, _ = fix_scenario
    runs, _ = prepare_runs(logs, NOMINAL, FIX_OPTIONS)
    f_nom = kinematics.forward_matrix(NOMINAL.wheel_matrix())
    np.testing.assert_allclose(linear_forward_matrix(runs), f_nom)
    np.testing.assert_allclose(fix_result.initial.params("shared"), NOMINAL.params("shared"),
                               atol=1e-12)


def test_fixes_the_nominal_robot_misses_by_far_are_named(fix_scenario):
    _, _, logs, _ = fix_scenario
    wheels = list(NOMINAL.wheels)
    wheels[1] = replace(wheels[1], encoder_sign=-wheels[1].encoder_sign)
    flipped = replace(NOMINAL, wheels=tuple(wheels))
    with pytest.raises(EstimationError, match=r"misses the pose fixes by .* check encoder_sign"):
        calibrate(logs, flipped, FIX_OPTIONS, "graph")
    # Fixes written in millimetres where metres are expected.
    mm = [replace(lg, gt_pose=lg.gt_pose * [1e3, 1e3, 1.0]) for lg in logs]
    with pytest.raises(EstimationError, match="fixes \\(units, runs, stamps\\)"):
        calibrate(mm, NOMINAL, FIX_OPTIONS, "graph")


def test_motion_summary_of_fixes_follows_the_encoders(fix_scenario):
    _, dense, logs, _ = fix_scenario
    fixes, _ = prepare_runs(logs, NOMINAL, FIX_OPTIONS)
    mocap, _ = prepare_runs(dense, NOMINAL, EstimationOptions())
    m_fix, m_mocap = motion_summary(fixes), motion_summary(mocap)
    # The ground truth of two poses would say only the net turn and chord; the nominal dead
    # reckoning sees the path, within a few percent of the mocap's.
    net_turn = sum(abs(r.gt_pose[-1, 2] - r.gt_pose[0, 2]) for r in fixes)
    assert m_fix["rotation_rad"] == pytest.approx(m_mocap["rotation_rad"], rel=0.05)
    assert m_fix["translation_m"] == pytest.approx(m_mocap["translation_m"], rel=0.05)
    assert m_fix["rotation_rad"] > 1.5 * net_turn


def test_nominal_path_is_the_dead_reckoning(fix_scenario):
    _, _, logs, _ = fix_scenario
    run = RunData.from_log(logs[1], NOMINAL)
    path = run.nominal_path(0.5)
    dr = kinematics.dead_reckon(NOMINAL.wheel_matrix(), np.diff(logs[1].ticks, axis=0),
                                NOMINAL.ticks_per_rev, NOMINAL.encoder_sign,
                                start=run.gt_pose[0], continuous_heading=True)
    np.testing.assert_allclose(path[-1], dr[-1], atol=1e-9)
    assert path.shape[0] == round((run.gt_t[-1] - run.gt_t[0]) / 0.5) + 1


def test_sparse_ground_truth_needs_the_fixes_declaration(fix_scenario):
    _, dense, logs, _ = fix_scenario
    short = ends_only(dense[0])
    with pytest.raises(EstimateUnreliable, match=f"at least {MIN_SAMPLES}.*pose fixes"):
        RunData.from_log(short, NOMINAL)
    assert RunData.from_log(short, NOMINAL, fixes=True).gt_t.size == 2
    assert is_fixes(logs[0]) and not is_fixes(short)
    one = replace(logs[0], gt_t=logs[0].gt_t[:1], gt_pose=logs[0].gt_pose[:1])
    with pytest.raises(EstimateUnreliable, match="1 pose fix; at least 2"):
        RunData.from_log(one, NOMINAL)
    bad = replace(short, meta={**short.meta, GROUND_TRUTH_KEY: "tape"})
    with pytest.raises(EstimationError, match="'tape'"):
        RunData.from_log(bad, NOMINAL)
    with pytest.raises(EstimationError, match="clock offset"):
        prepare_runs(logs, NOMINAL, replace(FIX_OPTIONS, clock_offset=True))


def test_closed_paths_name_what_their_fixes_cannot_determine():
    """Circles and rotating squares back to their start: exit 1 naming the weak directions."""
    rng = np.random.default_rng(3)
    truth = shared_truth(NOMINAL, rng)
    lap = 2 * np.pi * 1.0 / 0.3
    logs = []
    for k, traj in enumerate((circle(lap, heading="tangent"),
                              circle(lap, clockwise=True, heading="tangent"),
                              square(direction="cw", yaw_rate_radps=0.3),
                              square(direction="ccw", yaw_rate_radps=-0.3))):
        res = simulate_run(NOMINAL, truth, traj, traj.duration_s, rng,
                           NOISE.sensors("fixes", True), SlipSettings(slip_sigma=0.01),
                           name=f"closed_{k}")
        logs.append(as_fixes(ends_only(res.log)))
    result = calibrate(logs, NOMINAL, FIX_OPTIONS, "graph")
    assert not result.reliable
    text = "; ".join(result.messages)
    assert "the mean skew (a rotation of all drive directions) is weakly determined" in text
    assert "common scale of the radius and the arm" in text
    assert "the pose fixes are on closed paths" in text
    # What it cannot determine is indeed off: the mean skew by more than a degree.
    mean_err = np.degrees(np.mean(result.solution.p[:3] - truth.params("shared")[:3]))
    assert abs(mean_err) > 1.0


def test_optiodom_fixes_every_10_s_beat_the_linear_calibration(optiodom_dir):
    """Fixes every 10 s (seven a run) are open spans: a calibration that dead-reckons the
    held-out runs better than Lin et al.'s mocap calibration (0.077 m; measured 0.063 m)."""
    robot = read_optiodom_robot(optiodom_dir / TRAIN[0])
    train = read_logs([optiodom_dir / s for s in TRAIN], robot)
    test = read_logs([optiodom_dir / s for s in TEST], robot)
    fixes = []
    for r in train:
        idx = sorted({*range(0, r.gt_t.size, 250), r.gt_t.size - 1})  # 25 Hz
        fixes += [as_fixes(x) for x in apply_fixes([r], FixTable.from_runs([r], idx))]
    result = calibrate(fixes, robot, FIX_OPTIONS, "graph")
    assert result.reliable, result.messages
    fitted = summarise([track_errors(r.name, *dead_reckon_run(r, result.calibration.robot))
                        for r in test])
    nominal = summarise([track_errors(r.name, *dead_reckon_run(r, robot)) for r in test])
    assert nominal["mean_final_position_m"] == pytest.approx(0.159, abs=0.001)
    assert fitted["mean_final_position_m"] <= 0.077
    assert fitted["mean_final_heading_deg"] <= 5.5


# --------------------------------------------------------------------- the fixes file
GOOD = ("\ufeff# fixes measured on the floor\n"
        "run,t_s,x_m,y_m,yaw_deg\n"
        "\n"
        "a, start, 0, 0, 0\n"
        "a,2.5,1.0,0.5,90\n"
        "# a comment between rows\n"
        "a,end,2.0,1.0,450\n"
        "b,end,1,1,-30\n"
        "b,start,0,0,0\n")


def _run(name: str, t0: float = 0.0, t1: float = 5.0, origin_ns: int = 0) -> RunLog:
    t = np.linspace(t0, t1, 11)
    meta = {"time_origin_ns": origin_ns} if origin_ns else {}
    return RunLog(name, ("w1", "w2", "w3"), t, np.zeros((11, 3)), meta=meta)


def test_read_and_apply_fixes(tmp_path):
    path = tmp_path / "fixes.csv"
    path.write_text(GOOD, encoding="utf-8")
    table = read_fixes(path)
    assert table.runs == ("a", "b")
    assert [f.line for f in table.for_run("a")] == [4, 5, 7]
    assert table.for_run("a")[1].stamp == 2_500_000_000
    runs = apply_fixes([_run("a"), _run("b")], table)
    np.testing.assert_allclose(runs[0].gt_t, [0.0, 2.5, 5.0])
    np.testing.assert_allclose(runs[0].gt_pose[:, 2], np.radians([0.0, 90.0, 90.0]))
    np.testing.assert_allclose(runs[1].gt_pose, [[0, 0, 0], [1, 1, np.radians(-30)]])
    assert runs[0].meta["fixes"] == str(path)
    # Write and read back.
    again = read_fixes(write_fixes(tmp_path / "again.csv", table))
    assert [(f.run, f.stamp, f.x_m, f.y_m) for f in again.fixes] == \
        [(f.run, f.stamp, f.x_m, f.y_m) for f in table.fixes]
    np.testing.assert_allclose([f.yaw_rad for f in again.fixes],
                               [f.yaw_rad for f in table.fixes], rtol=1e-15)


def test_fix_stamps_on_the_logs_own_clock(tmp_path):
    origin = 1_700_000_000 * 10**9
    path = tmp_path / "fixes.csv"
    path.write_text("run,t_s,x_m,y_m,yaw_deg\nr,1700000001.25,0,0,0\nr,end,1,0,0\n")
    run = apply_fixes([_run("r", 0.0, 5.0, origin)], read_fixes(path))[0]
    np.testing.assert_allclose(run.gt_t, [1.25, 5.0])
    table = FixTable.from_runs([run])
    assert table.fixes[0].stamp == origin + 1_250_000_000
    # A stamp that rounds just past the end of the encoder span is its end.
    path.write_text("run,t_s,x_m,y_m,yaw_deg\nr,start,0,0,0\nr,1700000005.000000001,1,0,0\n")
    run = apply_fixes([_run("r", 0.0, 5.0, origin)], read_fixes(path))[0]
    assert run.gt_t[-1] == run.enc_t[-1]


@pytest.mark.parametrize(("text", "message"), [
    ("", "empty fixes file"),
    ("# only a comment\n", "empty fixes file"),
    ("run,t,x,y,yaw\na,start,0,0,0\n", "header run,t_s,x_m,y_m,yaw_deg, got 'run,t,x,y,yaw' "
     "at line 1"),
    ("run,t_s,x_m,y_m,yaw_deg\n", "no fixes after the header"),
    ("run,t_s,x_m,y_m,yaw_deg\na,start,0,0\n", "5 entries .*got 4 at line 2"),
    ("run,t_s,x_m,y_m,yaw_deg\na,start,0,0,0,1\n", "got 6 at line 2"),
    ("run,t_s,x_m,y_m,yaw_deg\na,start,nan,0,0\na,end,0,0,0\n", "line 2: x_m is nan"),
    ("run,t_s,x_m,y_m,yaw_deg\na,start,0,0,0\na,end,0,inf,0\n", "line 3: y_m is inf"),
    ("run,t_s,x_m,y_m,yaw_deg\na,start,0,0,0\na,end,0,0,NaN\n", "line 3: yaw_deg is NaN"),
    ("run,t_s,x_m,y_m,yaw_deg\na,later,0,0,0\n", "line 2: time 'later' is not a number"),
    ("run,t_s,x_m,y_m,yaw_deg\na,nan,0,0,0\n", "line 2: time 'nan'"),
    ("run,t_s,x_m,y_m,yaw_deg\na,start,0,0,0\na,1,0,x,0\n", "line 3: y_m 'x' is not a number"),
    ("run,t_s,x_m,y_m,yaw_deg\n,start,0,0,0\n", "line 2: empty run name"),
    ("run,t_s,x_m,y_m,yaw_deg\na,start,0,0,0\na,start,1,0,0\n",
     "line 3: run 'a' already has a fix at t_s = start \\(line 2\\)"),
    ("run,t_s,x_m,y_m,yaw_deg\na,1.0,0,0,0\na,1.000000000,1,0,0\n", "line 3: .*line 2"),
    ("run,t_s,x_m,y_m,yaw_deg\na,start,0,0,0\na,end,1,0,0\nb,start,0,0,0\n",
     "line 4: run 'b' has 1 fix; expected at least 2"),
    ("run,t_s,x_m,y_m,yaw_deg\na,start,2e9,0,0\na,end,0,0,0\n", "line 2: position x = 2e\\+09"),
    ("run,t_s,x_m,y_m,yaw_deg\na,start,0,0,1e7\na,end,0,0,0\n", "line 2: yaw_deg = 1e\\+07"),
])
def test_bad_fixes_files_are_one_line_errors(tmp_path, text, message):
    path = tmp_path / "fixes.csv"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(LogFormatError, match=message) as info:
        read_fixes(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_fixes_that_do_not_match_the_runs(tmp_path):
    path = tmp_path / "fixes.csv"
    path.write_text(GOOD, encoding="utf-8")
    table = read_fixes(path)
    with pytest.raises(InputError, match="no fixes for run\\(s\\) c"):
        apply_fixes([_run("a"), _run("b"), _run("c")], table)
    with pytest.raises(InputError, match="line 8: run 'b' is not among the logs' runs \\(a\\)"):
        apply_fixes([_run("a")], table)
    with pytest.raises(InputError, match="appear more than once"):
        apply_fixes([_run("a"), _run("a"), _run("b")], table)
    with pytest.raises(InputError, match=r"line 5: t_s = 2\.500000000 is outside the encoder span"):
        apply_fixes([_run("a", 3.0, 9.0), _run("b")], table)
    clash = FixTable("mem", (PoseFix("a", "start", 0, 0, 0, 1), PoseFix("a", 0, 1, 0, 0, 2)))
    with pytest.raises(InputError, match="mem: line 2: run 'a' already has a fix at this stamp "
                                         "\\(line 1\\)"):
        apply_fixes([_run("a")], clash)
    with pytest.raises(InputError, match="cannot be written"):
        write_fixes(tmp_path / "x.csv", FixTable("mem", (PoseFix("a,b", "start", 0, 0, 0),)))
