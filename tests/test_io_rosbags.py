"""Bags as ROS 2 drivers write them (rosbags' Writer, not calib.io's), read as the session.

A real OptiOdom run is written as rosbag2 bags with the ground truth as PoseStamped,
PoseWithCovarianceStamped, Odometry, TransformStamped or TFMessage, MCAP or SQLite storage,
float-second stamps, velocities only; each read must give the run read from the session
directly (the arrays the estimators see), so each calibrates to the same parameters.
"""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from rosbag_support import EPOCH_NS, GROUND_TRUTH, write_ros_bag

from calib.errors import InputError, LogError, LogFormatError, MissingTopicError
from calib.io import read_logs, write_tum
from calib.io.api import require_ground_truth, unique_run_names
from calib.io.detect import detect_format, expand_logs
from calib.io.mcap_io import integrate_rates, list_topics, parse_pose_frame, topic_choices
from calib.io.records import MERGE_TOLERANCE_S, merge_near_stamps
from calib.plausibility import DataWarning
from calib.robot import load_robot
from calib.runlog import RunLog

SESSION = "circular/221220201643"


@pytest.fixture(scope="module")
def robot():
    return load_robot("optiodom-omni3")


@pytest.fixture(scope="module")
def session_run(optiodom_dir: Path, robot) -> RunLog:
    """Run 1 of a short real session, read directly."""
    return read_logs([optiodom_dir / SESSION / "221220201643_run-01.csv"], robot)[0]


def read_bag(path: Path, robot, kind: str = "pose", **kw) -> RunLog:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataWarning)
        return read_logs([path], robot, topics={"pose": GROUND_TRUTH[kind][1]},
                         merge_stamps=True, **kw)[0]


def assert_same_arrays(bag: RunLog, direct: RunLog) -> None:
    """What the estimators see: stamps and ticks exactly, the ground truth to 1e-12."""
    np.testing.assert_array_equal(bag.enc_t, direct.enc_t)
    np.testing.assert_array_equal(bag.ticks, direct.ticks)
    np.testing.assert_array_equal(bag.gt_t, direct.gt_t)
    np.testing.assert_array_equal(bag.gt_pose[:, :2], direct.gt_pose[:, :2])
    np.testing.assert_allclose(bag.gt_pose[:, 2], direct.gt_pose[:, 2], rtol=0, atol=1e-12)
    assert bag.wheel_names == direct.wheel_names
    assert bag.ticks_per_rev == direct.ticks_per_rev


# ---------------------------------------------------------------- stamps within 1 us
def _tiny(gt_shift: np.ndarray) -> RunLog:
    enc_t = np.arange(10) * 0.04
    return RunLog("r", ("a", "b", "c"), enc_t, np.zeros((10, 3)), 100.0, enc_t[::2] + gt_shift,
                  np.zeros((5, 3)))


def test_merge_near_stamps_moves_only_stamps_within_a_microsecond() -> None:
    shift = np.array([0.0, 4.9e-7, -4.9e-7, 1.5e-6, -0.99e-6])
    out = merge_near_stamps(_tiny(shift))
    np.testing.assert_array_equal(out.gt_t[[0, 1, 2, 4]], (np.arange(10) * 0.04)[::2][[0, 1, 2,
                                                                                       4]])
    assert out.gt_t[3] == 0.24 + 1.5e-6  # 1.5 us is two instants
    assert out.meta["merged_stamps"] == 3
    assert MERGE_TOLERANCE_S == 1e-6


def test_merge_near_stamps_leaves_equal_stamps_alone() -> None:
    run = _tiny(np.zeros(5))
    assert merge_near_stamps(run) is run


def test_read_logs_merges_only_when_asked(tmp_path: Path, session_run: RunLog, robot) -> None:
    bag = write_ros_bag(tmp_path / "b", session_run, float_stamps=True)
    raw = read_logs([bag], robot)[0]
    assert not np.array_equal(raw.gt_t, session_run.gt_t)  # the file's stamps, as they are
    assert 0 < np.abs(raw.gt_t - session_run.gt_t).max() < 0.2e-6
    assert_same_arrays(read_bag(bag, robot), session_run)


@pytest.mark.parametrize("seed", [1, 2])
def test_stamps_shifted_half_a_microsecond_read_as_equal_stamps(
        tmp_path: Path, session_run: RunLog, robot, seed: int) -> None:
    rng = np.random.default_rng(seed)
    shift = rng.choice([-500, 500], session_run.gt_t.size)
    shift[0] = 500  # not before the epoch's whole second: the time origin stays the same
    bag = write_ros_bag(tmp_path / "b", session_run, gt_shift_ns=shift)
    assert_same_arrays(read_bag(bag, robot), session_run)


def test_stamps_two_microseconds_apart_stay_apart(tmp_path: Path, session_run: RunLog,
                                                  robot) -> None:
    shift = np.full(session_run.gt_t.size, 2000)
    run = read_bag(write_ros_bag(tmp_path / "b", session_run, gt_shift_ns=shift), robot)
    np.testing.assert_allclose(run.gt_t - session_run.gt_t, 2e-6, rtol=0, atol=1e-12)


# ---------------------------------------------------------------- ground-truth types
@pytest.mark.parametrize(("kind", "storage", "float_stamps"), [
    ("pose", "sqlite3", False),
    ("posecov", "mcap", True),
    ("odom", "mcap", False),
    ("odom", "sqlite3", True),
    ("transform", "mcap", True),
    ("tf", "mcap", True),
    ("tf", "sqlite3", False),
])
def test_ground_truth_types_read_as_the_session(tmp_path: Path, session_run: RunLog, robot,
                                                kind: str, storage: str,
                                                float_stamps: bool) -> None:
    bag = write_ros_bag(tmp_path / "b", session_run, ground_truth=kind, storage=storage,
                        float_stamps=float_stamps)
    run = read_bag(bag, robot, kind)
    assert_same_arrays(run, session_run)
    assert run.meta["time_origin_ns"] == EPOCH_NS
    assert run.meta["ground_truth_source"]["type"] == GROUND_TRUTH[kind][0]


def test_tf_names_the_moving_child_it_takes(tmp_path: Path, session_run: RunLog,
                                            robot) -> None:
    bag = write_ros_bag(tmp_path / "b", session_run, ground_truth="tf")
    with pytest.warns(DataWarning, match=r"ground truth from /tf: the transform world -> robot, "
                                         r"the only one that moves"):
        run = read_logs([bag], robot, topics={"pose": "/tf"})[0]
    assert run.meta["ground_truth_source"]["frames"] == ["world", "robot"]


def test_tf_with_two_moving_children_lists_them(tmp_path: Path, session_run: RunLog,
                                                robot) -> None:
    bag = write_ros_bag(tmp_path / "b", session_run, ground_truth="tf", odom_tf=True)
    with pytest.raises(MissingTopicError, match=r"several moving transforms on /tf.*"
                       r"odom:base_link \(1475 transforms, moving\).*world:robot \(1475 "
                       r"transforms, moving\).*world:table \(148 transforms\).*--pose-frame"):
        read_logs([bag], robot, topics={"pose": "/tf"})
    run = read_bag(bag, robot, "tf", pose_frame="/world:robot")
    assert_same_arrays(run, session_run)
    with pytest.raises(MissingTopicError, match=r"no transform world -> base on /tf.*"
                                                r"world:robot"):
        read_logs([bag], robot, topics={"pose": "/tf"}, pose_frame="world:base")


@pytest.mark.parametrize("spec", ["world", "a:b:c", ":robot", "world: "])
def test_bad_pose_frame_is_refused(spec: str) -> None:
    with pytest.raises(InputError, match=r"--pose-frame must be PARENT:CHILD"):
        parse_pose_frame(spec)


def test_a_pose_topic_of_another_type_names_the_types_and_the_candidates(
        tmp_path: Path, session_run: RunLog, robot) -> None:
    bag = write_ros_bag(tmp_path / "b", session_run, ground_truth="odom")
    with pytest.raises(LogFormatError, match=r"topic '/joint_states' has type sensor_msgs/msg/"
                       r"JointState, expected geometry_msgs/msg/PoseStamped or .*nav_msgs/msg/"
                       r"Odometry.*topics of a type it takes: /ground_truth/odom \(pick one "
                       r"with --pose-topic\)"):
        read_logs([bag], robot, topics={"pose": "/joint_states"})


# ---------------------------------------------------------------- velocities only
def test_integrate_rates_is_exact_for_linear_rates() -> None:
    t_ns = np.array([0, 10**9, 3 * 10**9])
    rates = np.array([[0.0], [1.0], [3.0]])  # rate = t: angle = t^2 / 2
    np.testing.assert_allclose(integrate_rates(t_ns, rates)[:, 0], [0.0, 0.5, 4.5])


def test_velocity_only_joint_states_are_integrated_with_a_warning(
        tmp_path: Path, session_run: RunLog, robot) -> None:
    bag = write_ros_bag(tmp_path / "b", session_run, velocities=True)
    with pytest.warns(DataWarning, match=r"velocities only: the wheel angles are integrated "
                                         r"from them .*positions, where the driver can publish "
                                         r"them, are better"):
        run = read_logs([bag], robot)[0]
    # central differences integrated again: within a few ticks per second of the counts
    drift = np.abs(run.ticks - session_run.ticks).max(axis=0)
    travel = np.abs(session_run.ticks).max(axis=0)
    assert np.all(drift < 0.02 * travel), (drift, travel)
    np.testing.assert_array_equal(run.gt_t, session_run.gt_t)
    with pytest.raises(LogFormatError, match=r"velocities only, which hold no tick resolution; "
                                             r"pass a robot \(--robot\)"):
        read_logs([bag])


# ---------------------------------------------------------------- TUM beside a bag
def test_a_tum_file_beside_a_bag_is_its_ground_truth(tmp_path: Path, session_run: RunLog,
                                                     robot) -> None:
    bag = write_ros_bag(tmp_path / "b", session_run, topic="/elsewhere")
    tum = write_tum(tmp_path / "gt.tum", session_run.gt_t, session_run.gt_pose,
                    time_origin_ns=EPOCH_NS)
    run = read_logs([bag], robot, ground_truth=tum, merge_stamps=True)[0]
    assert_same_arrays(run, session_run)
    assert run.meta["ground_truth_file"] == str(tum)
    assert not any(w.startswith("no ground truth") for w in run.meta["warnings"])
    with pytest.warns(DataWarning, match=r"the ground truth of .*gt.tum replaces the 1475 poses "
                                         r"on /mocap/pose"):
        read_logs([write_ros_bag(tmp_path / "c", session_run)], robot, ground_truth=tum)
    zero = write_tum(tmp_path / "zero.tum", session_run.gt_t, session_run.gt_pose)
    with pytest.raises(LogFormatError, match=r"zero.tum: its stamps .* do not overlap the "
                                             r"encoder stamps .*on the log's clock"):
        read_logs([bag], robot, ground_truth=zero)


def test_ground_truth_file_for_an_optiodom_session_is_refused(optiodom_dir: Path,
                                                              tmp_path: Path) -> None:
    tum = tmp_path / "x.tum"
    tum.write_text("0 0 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match=r"not to an OptiOdom session"):
        read_logs([optiodom_dir / SESSION], ground_truth=tum)


# ---------------------------------------------------------------- where the ground truth is
def test_no_ground_truth_names_the_topic_looked_for_and_those_there(
        tmp_path: Path, session_run: RunLog, robot) -> None:
    bag = write_ros_bag(tmp_path / "b", session_run, ground_truth="odom")
    runs = read_logs([bag], robot)
    with pytest.raises(MissingTopicError, match=r"has no ground-truth poses: no messages on "
                       r"'/mocap/pose' \(the pose topic looked for; .*\); topics present: "
                       r"/ground_truth/odom \(nav_msgs/msg/Odometry\), /joint_states .*; "
                       r"ground-truth topics there: /ground_truth/odom \(pick one with "
                       r"--pose-topic\); or give a TUM file"):
        require_ground_truth(runs)
    require_ground_truth([read_bag(bag, robot, "odom")])


def test_topic_choices_say_what_would_be_used(tmp_path: Path, session_run: RunLog) -> None:
    bag = write_ros_bag(tmp_path / "b", session_run, ground_truth="tf")
    choices = topic_choices(list_topics(bag))
    assert choices["joints"]["used"] and choices["joints"]["topic"] == "/joint_states"
    assert not choices["pose"]["used"] and choices["pose"]["candidates"] == ["/tf"]
    assert choices["pose"]["flag"] == "--pose-topic"
    assert topic_choices(list_topics(bag), {"pose": "/tf"})["pose"]["used"]


# ---------------------------------------------------------------- folders and names
def test_a_folder_of_bags_is_its_bags_with_distinct_names(tmp_path: Path, session_run: RunLog,
                                                          robot) -> None:
    folder = tmp_path / "bags"
    folder.mkdir()
    for k in (1, 2):
        write_ros_bag(folder / f"bag{k}", session_run.between(0.0, 10.0 * k))
    write_ros_bag(tmp_path / "tmp3", session_run.between(0.0, 30.0), storage="mcap")
    mcap = next((tmp_path / "tmp3").glob("*.mcap"))
    shutil.copy(mcap, folder / "bag3.mcap")
    assert [p.name for p in expand_logs(folder)] == ["bag1", "bag2", "bag3.mcap"]
    runs = read_logs([folder], robot)
    assert [r.name for r in runs] == ["bag1", "bag2", "bag3"]
    assert [r.enc_t[-1] for r in runs] == pytest.approx([10.0, 20.0, 30.0], abs=0.05)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert expand_logs(empty) == [empty]
    with pytest.raises(LogFormatError, match=r"not a log folder: .* or bags \(.mcap or .db3"):
        detect_format(empty)


def test_run_names_are_made_unique_across_logs(tmp_path: Path, session_run: RunLog,
                                               robot) -> None:
    a = write_ros_bag(tmp_path / "a" / "run-01", session_run.between(0.0, 10.0))
    b = write_ros_bag(tmp_path / "b" / "run-01", session_run.between(0.0, 20.0))
    runs = read_logs([a, b], robot)
    assert len({r.name for r in runs}) == 2
    assert [r.name for r in runs] == ["a/run-01", "b/run-01"]
    c = write_ros_bag(tmp_path / "c" / "a" / "run-01", session_run.between(0.0, 30.0))
    names = [r.name for r in read_logs([a, b, c], robot)]
    assert names == ["a/run-01 (1)", "b/run-01", "a/run-01 (2)"]
    two = [session_run, session_run.between(0.0, 5.0)]
    assert [r.name for r in unique_run_names(two, ["s1", "s2"])] == [
        f"s1/{session_run.name}", f"s2/{session_run.name}"]
    assert unique_run_names(two[:1], ["s1"])[0] is session_run


def test_missing_tum_for_a_bag_is_a_log_error(tmp_path: Path, session_run: RunLog,
                                              robot) -> None:
    bag = write_ros_bag(tmp_path / "b", session_run)
    with pytest.raises(LogError, match=r"nope.tum: no such ground-truth file"):
        read_logs([bag], robot, ground_truth=tmp_path / "nope.tum")
