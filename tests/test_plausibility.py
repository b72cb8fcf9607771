"""Unit mistakes are named before anything is fitted, gaps split runs (issue 11, item 2).

Planted mistakes on a run whose wheels and ground truth agree (:func:`moving_run`, exact
kinematics of the nominal robot): positions in millimetres or centimetres, headings in degrees,
MCAP joint angles in degrees, tick columns holding degrees, times in milliseconds or
microseconds. Each must be refused with the unit named; the bundled datasets, every run of the
shared OptiOdom sessions and simulated logs must pass with ratios near 1. A 10 s mocap dropout
splits a run into ``NAME#1``, ``NAME#2`` (said on stderr) and calibrates.
"""

from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calib import kinematics, se2
from calib.cli.main import main
from calib.errors import LogFormatError, OmnicalError, RobotMismatchError, TimestampError
from calib.io import read_log, read_logs, read_optiodom_robot, write_log
from calib.plausibility import (
    DataWarning,
    check_motion_units,
    check_run,
    check_time_units,
    find_gaps,
    findings,
    median,
    motion_ratios,
    split_at_gaps,
)
from calib.robot import Robot
from calib.runlog import RunLog

ROOT = Path(__file__).resolve().parents[1]
OMR4 = Robot.nominal_omr4()
OPTI = Robot.optiodom_omni3()


def moving_run(robot: Robot = OMR4, seconds: float = 30.0, rate_hz: float = 100.0,
               name: str = "m") -> RunLog:
    """A run whose ticks are exactly the nominal robot's wheels along its ground truth.

    The body twist mixes translation and rotation (vx, vy up to 0.3 m/s, omega up to
    0.8 rad/s); the ticks are the inverse kinematics integrated and rounded to whole ticks.
    """
    dt = 1.0 / rate_hz
    t = np.arange(round(seconds * rate_hz) + 1) * dt
    mid = t[:-1] + 0.5 * dt
    twist = np.column_stack([0.3 * np.sin(0.5 * mid), 0.2 * np.cos(0.3 * mid),
                             0.8 * np.sin(0.4 * mid)])
    poses = se2.integrate((0.0, 0.0, 0.0), twist * dt)
    poses[:, 2] = np.concatenate([[0.0], np.cumsum(twist[:, 2] * dt)])
    angles = np.vstack([np.zeros(robot.n_wheels),
                        np.cumsum(kinematics.inverse_kinematics(robot.wheel_matrix(), twist)
                                  * dt, axis=0)])
    ticks = np.rint(kinematics.angles_to_ticks(angles, robot.ticks_per_rev, robot.encoder_sign))
    return RunLog(name, robot.wheel_names, t, ticks, float(robot.ticks_per_rev), t.copy(), poses,
                  source=f"{name}.log", meta={"format": "csv", "warnings": []})


def scaled(run: RunLog, *, xy: float = 1.0, yaw: float = 1.0, time: float = 1.0,
           ticks: float = 1.0, fmt: str | None = None) -> RunLog:
    pose = run.gt_pose * np.array([xy, xy, yaw])
    meta = dict(run.meta, format=fmt or run.meta["format"])
    return replace(run, gt_pose=pose, enc_t=run.enc_t * time, gt_t=run.gt_t * time,
                   ticks=np.rint(run.ticks * ticks) if fmt != "mcap" else run.ticks * ticks,
                   meta=meta)


@pytest.fixture(scope="module")
def run() -> RunLog:
    return moving_run()


# ---------------------------------------------------------------------- the planted mistakes
def test_a_consistent_run_passes_with_ratios_near_one(run: RunLog) -> None:
    m = motion_ratios(run, OMR4)
    assert m.position == pytest.approx(1.0, abs=0.02) and m.n_position >= 10
    assert m.heading == pytest.approx(1.0, abs=0.02) and m.n_heading >= 5
    assert findings(run, OMR4) == []
    check_run(run, OMR4)


@pytest.mark.parametrize(("factor", "unit"), [(1000.0, "millimetres"), (100.0, "centimetres"),
                                               (1 / 0.3048, "feet")])
def test_positions_in_another_unit_are_named(run: RunLog, factor: float, unit: str) -> None:
    bad = scaled(run, xy=factor)
    assert motion_ratios(bad, OMR4).position == pytest.approx(factor, rel=0.03)
    with pytest.raises(LogFormatError, match=rf"m\.log: ground-truth positions look like {unit}:"
                       r" they move [0-9.]+x as far as the wheels of robot 'omr4' imply "
                       r"\(median over \d+ windows\); give them in metres"):
        check_run(bad, OMR4)


def test_headings_in_degrees_are_named(run: RunLog) -> None:
    with pytest.raises(LogFormatError, match=r"ground-truth headings look like degrees: they "
                       r"turn 5[67]\.\d+x as far .*; give them in radians"):
        check_motion_units(scaled(run, yaw=180 / math.pi), OMR4)


def test_mcap_joint_angles_in_degrees_are_named(run: RunLog, tmp_path: Path) -> None:
    """JointState positions in degrees (r would come out as 0.7 mm): refused by read_logs."""
    path = write_log(tmp_path / "deg.mcap", scaled(run, ticks=180 / math.pi, fmt="mcap"),
                     OMR4)[0]
    with pytest.raises(RobotMismatchError, match=r"the ground truth moves 0\.01\d+x and turns "
                       r"0\.01\d+x as far as the wheels of robot 'omr4' imply .*: the joint "
                       r"positions look like degrees, not radians \(and they are not whole "
                       r"ticks\)"):
        read_logs([path], OMR4)


def test_tick_columns_holding_degrees_are_named(run: RunLog) -> None:
    with pytest.raises(RobotMismatchError, match=r"the tick columns look like wheel angles in "
                       r"degrees \(360 per revolution, the robot counts 28000\)"):
        check_run(scaled(run, ticks=360 / 28000), OMR4)


def test_a_wrong_radius_is_a_robot_mismatch(run: RunLog) -> None:
    robot = OMR4.with_params("shared", [0, 0, 0, 0.4, 0.2])
    with pytest.raises(RobotMismatchError, match=r"the wheels imply 10x the motion: is "
                       r"ticks_per_rev \(28000\) or radius_m of the robot file this robot's"):
        check_run(run, robot)


@pytest.mark.parametrize(("factor", "unit"), [(1e3, "milliseconds"), (1e6, "microseconds")])
def test_times_in_another_unit_are_named(run: RunLog, factor: float, unit: str) -> None:
    bad = scaled(run, time=factor)
    for robot in (OMR4, None):
        with pytest.raises(TimestampError, match=rf"encoder samples are [0-9.e+]+ s apart "
                           rf"\([0-9.e-]+ Hz\) over [0-9.e+]+ s; times look like {unit} \(100 Hz "
                           r"over 30 s if they are\); give times in seconds"):
            check_time_units(bad, robot)


def test_ground_truth_times_in_milliseconds_are_named(run: RunLog) -> None:
    bad = replace(run, gt_t=run.gt_t * 1000)
    with pytest.raises(TimestampError, match=r"ground-truth poses are 10 s apart over 3e\+04 s, "
                       r"the encoders span 30 s; ground-truth times look like milliseconds"):
        check_run(bad, OMR4)


def test_a_slow_encoder_that_moves_is_not_called_milliseconds(run: RunLog) -> None:
    """Encoders at 1 Hz whose wheels move at a real robot's speed keep their seconds."""
    every = replace(run, enc_t=run.enc_t[::100], ticks=run.ticks[::100])
    check_time_units(every, OMR4)


def test_a_few_seconds_or_sparse_poses_are_not_judged(run: RunLog) -> None:
    """Too little motion to judge: no error either way (a known limit of the check)."""
    short = run.between(0.0, 4.0)
    check_run(scaled(short, xy=1000.0), OMR4)
    sparse = replace(run, gt_t=run.gt_t[[0, -1]], gt_pose=run.gt_pose[[0, -1]])
    check_run(sparse, OMR4)
    # Poses measured by hand every 2 s are judged with a wider band: millimetres still show.
    every = replace(run, gt_t=run.gt_t[::200], gt_pose=run.gt_pose[::200] * [1000, 1000, 1])
    assert not motion_ratios(every, OMR4).dense
    with pytest.raises(LogFormatError, match="look like millimetres"):
        check_run(every, OMR4)


# ---------------------------------------------------------------------- no false alarms
def test_bundled_datasets_pass() -> None:
    for path in sorted((ROOT / "datasets").glob("*.mcap")):
        (got,) = read_logs([path], OMR4, check=False)
        m = motion_ratios(got, OMR4)
        assert 0.9 < m.position < 1.1 and m.n_position >= 10, (path.name, m)
        assert math.isnan(m.heading) or 0.9 < m.heading < 1.1, (path.name, m)
        assert findings(got, OMR4) == [] and find_gaps(got) == [], path.name


def test_every_shared_optiodom_run_passes(optiodom_dir: Path) -> None:
    sessions = sorted(p.parent for p in optiodom_dir.glob("*/*/*_metadata.csv"))
    assert len(sessions) == 5
    n = 0
    for session in sessions:
        robot = read_optiodom_robot(session)
        for got in read_logs([session], robot, check=False, split_gaps=False):
            m = motion_ratios(got, robot)
            assert 0.85 < m.position < 1.15 and 0.85 < m.heading < 1.15, (got.name, m)
            assert findings(got, robot) == [] and find_gaps(got) == [], got.name
            n += 1
    assert n == 35


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("sim") / "sim.mcap"
    assert main(["simulate", "--robot", "omr4", "--duration", "40", "--seed", "11", "-o",
                 str(path), "--mocap-noise-mm", "3", "--mocap-offset-mm", "50", "--quiet"]) == 0
    return path


@pytest.mark.parametrize("trajectory", ["rotation", "square"])
def test_simulated_logs_pass(sim_log: Path, tmp_path: Path, trajectory: str) -> None:
    """The simulator's default (with 3 mm mocap noise, a 50 mm marker offset), a rotation on
    the spot with a 100 mm marker offset (the marker moves, the wheels barely) and a square
    (the nominal robot's skew turns, the ground truth does not)."""
    path = tmp_path / "t.mcap"
    assert main(["simulate", "--robot", "optiodom-omni3", "--duration", "30", "--seed", "2",
                 "--trajectory", trajectory, "--mocap-offset-mm", "100", "-o", str(path),
                 "--quiet"]) == 0
    for log, robot in ((sim_log, OMR4), (path, OPTI)):
        (got,) = read_logs([log], robot, check=False)
        assert findings(got, robot) == [], log
        m = motion_ratios(got, robot)
        for ratio in (m.position, m.heading):
            assert math.isnan(ratio) or 0.9 < ratio < 1.1, (log, m)


# ---------------------------------------------------------------------- gaps
def dropout(run: RunLog, start_s: float, length_s: float) -> RunLog:
    keep = (run.gt_t <= start_s) | (run.gt_t >= start_s + length_s)
    return replace(run, gt_t=run.gt_t[keep], gt_pose=run.gt_pose[keep])


def test_a_mocap_dropout_splits_the_run(run: RunLog) -> None:
    parts, notes = split_at_gaps(dropout(run, 10.0, 10.0))
    assert [p.name for p in parts] == ["m#1", "m#2"]
    assert notes == ["m.log: a 10 s gap in the ground truth at 10.000 s; run 'm' split into "
                     "m#1, m#2"]
    for part, (lo, hi) in zip(parts, [(0.0, 10.0), (20.0, 30.0)], strict=True):
        assert part.gt_t[0] == pytest.approx(lo) and part.gt_t[-1] == pytest.approx(hi)
        assert part.enc_t[0] >= part.gt_t[0] - 1e-12 and part.enc_t[-1] <= part.gt_t[-1] + 1e-12
        assert part.enc_t.size == pytest.approx(1001, abs=1)
        assert part.meta["split"]["run"] == "m" and notes[0] in part.meta["warnings"]
    assert find_gaps(parts[0]) == [] and find_gaps(parts[1]) == []


def test_a_part_too_short_is_dropped_with_a_note(run: RunLog) -> None:
    parts, notes = split_at_gaps(dropout(run, 1.0, 10.0))
    assert [p.name for p in parts] == ["m#1"] and parts[0].gt_t[0] == pytest.approx(11.0)
    assert notes[1] == ("m.log: dropped 0.000-1.000 s of run 'm' between gaps (1 s of ground "
                        "truth, less than 2 s)")
    with pytest.raises(LogFormatError, match=r"has a 28\.5 s gap in the ground truth at 1\.000 s"
                       r", and no part between them holds 2 s of ground truth"):
        split_at_gaps(dropout(run, 1.0, 28.5))


def test_an_encoder_gap_splits_too_and_short_intervals_do_not(run: RunLog) -> None:
    keep = (run.enc_t <= 12.0) | (run.enc_t >= 13.0)
    parts, _ = split_at_gaps(replace(run, enc_t=run.enc_t[keep], ticks=run.ticks[keep]))
    assert [p.name for p in parts] == ["m#1", "m#2"]
    # An encoder gap that starts before the ground truth does leaves one part after it.
    late = replace(run, gt_t=run.gt_t[300:], gt_pose=run.gt_pose[300:])
    keep = (run.enc_t <= 2.0) | (run.enc_t >= 5.0)
    parts, notes = split_at_gaps(replace(late, enc_t=run.enc_t[keep], ticks=run.ticks[keep]))
    assert [p.name for p in parts] == ["m#1"] and parts[0].enc_t[0] == pytest.approx(5.0)
    assert notes == ["m.log: a 3 s gap in the encoders at 2.000 s; run 'm' split into m#1"]
    # 0.3 s without mocap is 30 intervals, below the 0.5 s floor: no gap.
    assert find_gaps(dropout(run, 5.0, 0.3)) == []
    # Sparse poses (measured by hand, irregular) are never gaps.
    sparse = replace(run, gt_t=run.gt_t[[0, 500, 1000, 3000]],
                     gt_pose=run.gt_pose[[0, 500, 1000, 3000]])
    assert find_gaps(sparse) == []


def test_read_logs_splits_with_a_warning_and_convert_keeps_the_run(
        run: RunLog, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = write_log(tmp_path / "gap.mcap", dropout(run, 10.0, 10.0), OMR4)[0]
    with pytest.warns(DataWarning, match=r"a 10 s gap in the ground truth at 10\.000 s"):
        parts = read_logs([log], OMR4)
    assert [p.name for p in parts] == ["m#1", "m#2"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert read_log(log, OMR4).name == "m"
        assert [r.name for r in read_logs([log], OMR4, split_gaps=False)] == ["m"]
    capsys.readouterr()
    assert main(["convert", str(log), "-o", str(tmp_path / "whole.mcap"), "--robot", "omr4",
                 "-q"]) == 0
    assert capsys.readouterr().err == ""
    assert read_log(tmp_path / "whole.mcap", OMR4).gt_t.size == run.gt_t.size - 999
    assert main(["info", str(log), "--robot", "omr4"]) == 0
    out = capsys.readouterr().out
    assert ("warning: m: a 10 s gap in the ground truth at 10.000 s: calibrate and evaluate "
            "split the run there") in out


def test_info_lists_unit_findings_as_warnings(run: RunLog, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    log = write_log(tmp_path / "mm.mcap", scaled(run, xy=1000.0), OMR4)[0]
    capsys.readouterr()
    assert main(["info", str(log), "--robot", "omr4"]) == 0
    assert "warning: m: " in (out := capsys.readouterr().out) and "look like millimetres" in out
    assert main(["evaluate", str(log), "--robot", "omr4"]) == 2
    assert "look like millimetres" in capsys.readouterr().err


def test_a_dropout_no_longer_blames_the_robot_file(sim_log: Path, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """A 10 s mocap dropout: calibrate says where it split the run and converges (it once
    answered "check encoder_sign and beta_deg"); evaluate reports each part."""
    whole = read_log(sim_log, OMR4)
    log = write_log(tmp_path / "drop.mcap", dropout(whole, 15.0, 10.0), OMR4)[0]
    capsys.readouterr()
    code = main(["calibrate", str(log), "--robot", "omr4", "-o", str(tmp_path / "c.yaml")])
    err = capsys.readouterr().err
    assert code == 0, err
    assert err.splitlines()[0] == (f"omnical: warning: {log}: a 10 s gap in the ground truth "
                                   "at 15.000 s; run 'sim' split into sim#1, sim#2")
    assert "encoder_sign" not in err
    assert main(["evaluate", str(log), "--robot", str(tmp_path / "c.yaml"), "--json"]) == 0
    out = capsys.readouterr().out
    assert '"sim#1"' in out and '"sim#2"' in out


def test_joint_positions_off_whole_ticks_are_said_by_evaluate(
        run: RunLog, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A third of a tick off everywhere (a ticks_per_rev that is not quite the log's) fits the
    motion, so it is not an error, but evaluate and calibrate say it, as info does."""
    log = write_log(tmp_path / "frac.mcap", replace(run, ticks=run.ticks + 0.3), OMR4)[0]
    capsys.readouterr()
    assert main(["evaluate", str(log), "--robot", "omr4"]) == 0
    first = capsys.readouterr().err.splitlines()[0]
    assert first == (f"omnical: warning: {log}: joint positions are not whole ticks of the "
                     "robot's resolution (28000 ticks/rev; largest residual 0.30 ticks): is "
                     "ticks_per_rev right, and are the positions in rad?")
    with pytest.warns(DataWarning, match="not whole ticks"):
        read_logs([log], OMR4)


def test_a_flipped_encoder_sign_is_left_to_the_estimators(run: RunLog) -> None:
    """Translation only, one wheel's sign flipped: the wheels imply turns the ground truth
    does not make. Not a unit: the linear initialiser names the wheel (check encoder_sign)."""
    still = replace(run, gt_pose=run.gt_pose * [1, 1, 0])
    flipped = replace(OMR4, wheels=(replace(OMR4.wheels[0], encoder_sign=-1), *OMR4.wheels[1:]))
    m = motion_ratios(still, flipped)
    assert m.heading < 0.3 and m.n_heading >= 3
    check_motion_units(still, flipped)


def test_a_frozen_ground_truth_is_named(run: RunLog) -> None:
    frozen = replace(run, gt_pose=np.zeros_like(run.gt_pose))
    with pytest.raises(LogFormatError, match=r"m\.log: the ground truth stands still where the "
                       r"wheels of robot 'omr4' move \(\d+ windows\); is it this robot's pose"):
        check_run(frozen, OMR4)


@settings(max_examples=150, deadline=None)
@given(n_enc=st.integers(1, 300), n_gt=st.integers(0, 300),
       enc_dt=st.floats(1e-6, 1e4), gt_dt=st.floats(1e-6, 1e4), gt_shift=st.floats(-1e3, 1e3),
       xy=st.floats(1e-6, 1e6), step=st.integers(-50, 50), seed=st.integers(0, 2**32 - 1))
def test_the_checks_never_crash(n_enc: int, n_gt: int, enc_dt: float, gt_dt: float,
                                gt_shift: float, xy: float, step: int, seed: int) -> None:
    """Any valid run: the checks pass or raise an OmnicalError; the parts of a split lie in
    the run, in order, and keep their streams' samples."""
    rng = np.random.default_rng(seed)
    enc_t = np.cumsum(rng.uniform(0.5, 1.5, n_enc) * enc_dt)
    gt_t = gt_shift + np.cumsum(rng.uniform(0.5, 1.5, n_gt) * gt_dt)
    ticks = np.cumsum(rng.integers(-abs(step) - 1, abs(step) + 2, (n_enc, 3)), axis=0)
    pose = np.cumsum(rng.normal(0, 1, (n_gt, 3)), axis=0) * [xy, xy, 1]
    drop = rng.uniform(size=n_gt) < 0.02
    pose[drop] = 0.0
    run = RunLog("f", OMR4.wheel_names, enc_t, ticks.astype(float), 28000, gt_t, pose)
    for robot in (OMR4, None):
        try:
            check_run(run, robot)
        except OmnicalError:
            pass
    try:
        parts, _ = split_at_gaps(run)
    except LogFormatError:
        return
    for a, b in itertools.pairwise(parts):
        assert a.gt_t[-1] < b.gt_t[0] and a.enc_t[-1] < b.enc_t[0]
    for part in parts:
        assert part.gt_t.size == 0 or run.gt_t[0] <= part.gt_t[0] <= part.gt_t[-1] <= run.gt_t[-1]


def test_median_is_numpys() -> None:
    rng = np.random.default_rng(4)
    for n in (1, 2, 3, 10, 11, 200):
        x = rng.normal(size=n) * 10.0 ** rng.integers(-6, 6)
        assert median(x) == float(np.median(x))
        x[0] = np.inf
        assert median(x) == float(np.median(x))
    assert median(np.ones((2, 3))) == 1.0  # flattened
    assert math.isnan(median([1.0, math.nan, 2.0])) and math.isnan(median([]))
