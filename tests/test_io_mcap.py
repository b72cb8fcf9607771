"""MCAP / rosbag2 reading and writing, checked against rosbags' AnyReader and evo.

Files written by :mod:`calib.io` are read back with our reader and independently with rosbags'
``AnyReader``; bags written by rosbags' own rosbag2 ``Writer`` (MCAP and SQLite storage) are read
with our reader; evo opens a written pose topic and an odometry topic.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import tempfile
import tracemalloc
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from calib.errors import InputError, OmnicalError, RobotMismatchError, WheelMismatchError
from calib.io import read_log, read_logs, read_tum, write_log, write_odometry
from calib.io.api import check_distinct, run_fingerprint
from calib.io.joint_states import infer_ticks_per_rev
from calib.io.mcap_write import write_mcap
from calib.io.records import StreamBuffer, check_wheel_speeds
from calib.odometry import UNUSED_VARIANCE, OdometryTrack, covariance_3x3, covariance_6x6
from calib.robot import Robot, Topics
from calib.runlog import RunLog

TS = get_typestore(Stores.ROS2_HUMBLE)
T = TS.types
TWO_PI = 2.0 * np.pi


# ---------------------------------------------------------------- helpers
def header(ns: int, frame: str = "") -> object:
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
        frame_id=frame)


def joint_state(ns: int, names: list[str], positions: np.ndarray) -> object:
    return T["sensor_msgs/msg/JointState"](header=header(ns), name=names,
                                           position=np.asarray(positions, dtype=float),
                                           velocity=np.zeros(0), effort=np.zeros(0))


def write_bag(path: Path, messages: list[tuple[str, str, int, object]],
              storage: StoragePlugin = StoragePlugin.MCAP) -> Path:
    """A rosbag2 folder written by rosbags itself (independent of calib.io)."""
    with Writer(path, version=9, storage_plugin=storage) as w:
        conns = {}
        for topic, typ, ns, msg in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=TS)
            w.write(conns[topic], ns, TS.serialize_cdr(msg, typ))
    return path


def sample_run(rng: np.random.Generator, n: int = 200, *, origin_ns: int = 0,
               ticks_per_rev: float = 28000.0) -> RunLog:
    enc_ns = np.cumsum(rng.integers(9_000_000, 11_000_000, n))
    gt_ns = np.cumsum(rng.integers(19_000_000, 21_000_000, n // 2))
    gy_ns = np.cumsum(rng.integers(4_000_000, 6_000_000, n + 50))
    ticks = np.cumsum(rng.integers(-300, 300, (n, 3)), axis=0).astype(float)
    yaw = np.cumsum(rng.normal(0.0, 0.3, n // 2))  # continuous, crosses +-pi
    yaw -= yaw[0] - rng.uniform(-3.0, 3.0)
    gt = np.column_stack([rng.normal(size=(n // 2, 2)), yaw])
    meta = {"note": "planted", "nested": {"k": [1, 2]}}
    if origin_ns:
        meta["time_origin_ns"] = origin_ns
    return RunLog("sample", ("wheel_1", "wheel_2", "wheel_3"), enc_ns / 1e9, ticks,
                  ticks_per_rev, gt_ns / 1e9, gt, gy_ns / 1e9, rng.normal(size=n + 50),
                  meta=meta)


def assert_same_run(a: RunLog, b: RunLog) -> None:
    assert b.wheel_names == a.wheel_names
    np.testing.assert_array_equal(b.ticks, a.ticks)
    np.testing.assert_array_equal(b.enc_t, a.enc_t)
    np.testing.assert_array_equal(b.gt_t, a.gt_t)
    np.testing.assert_array_equal(b.gyro_t, a.gyro_t)
    np.testing.assert_array_equal(b.gyro_z, a.gyro_z)
    np.testing.assert_array_equal(b.gt_pose[:, :2], a.gt_pose[:, :2])
    np.testing.assert_allclose(b.gt_pose[:, 2], a.gt_pose[:, 2], rtol=0, atol=1e-12)


def evo_traj() -> str:
    """evo_traj beside the running interpreter (the project's venv), else on PATH."""
    exe = shutil.which("evo_traj", path=str(Path(sys.executable).parent)) or shutil.which(
        "evo_traj")
    if exe is None:
        pytest.fail("evo_traj (evo, a dev dependency) is not installed beside the interpreter")
    return exe


# ---------------------------------------------------------------- round trips
def test_write_then_read_gives_the_same_run(tmp_path: Path, rng: np.random.Generator) -> None:
    run = sample_run(rng)
    robot = Robot.nominal_omr4()
    path = write_log(tmp_path / "run.mcap", run, robot)[0]
    back = read_log(path)
    assert_same_run(run, back)
    assert back.name == "sample"
    assert back.ticks_per_rev == 28000
    assert back.meta["note"] == "planted" and back.meta["nested"] == {"k": [1, 2]}
    assert back.meta["format"] == "mcap"
    assert {t["topic"]: t["count"] for t in back.meta["topics"]} == {
        "/joint_states": 200, "/mocap/pose": 100, "/imu": 250}


def test_written_file_decodes_with_anyreader(tmp_path: Path, rng: np.random.Generator) -> None:
    run = sample_run(rng)
    path = write_log(tmp_path / "run.mcap", run, Robot.nominal_omr4())[0]
    with AnyReader([path]) as reader:
        counts = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert counts == {"/joint_states": ("sensor_msgs/msg/JointState", 200),
                          "/mocap/pose": ("geometry_msgs/msg/PoseStamped", 100),
                          "/imu": ("sensor_msgs/msg/Imu", 250)}
        got: dict[str, list] = {"/joint_states": [], "/mocap/pose": [], "/imu": []}
        last_log_time = -1
        for conn, log_time, raw in reader.messages():
            assert log_time >= last_log_time  # merged in time order
            last_log_time = log_time
            msg = reader.deserialize(raw, conn.msgtype)
            ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            assert ns == log_time
            got[conn.topic].append((ns, msg))
    enc_ns = np.rint(run.enc_t * 1e9).astype(np.int64)
    js = got["/joint_states"]
    assert [ns for ns, _ in js] == enc_ns.tolist()
    assert all(m.name == ["wheel_1", "wheel_2", "wheel_3"] for _, m in js)
    pos = np.array([m.position for _, m in js])
    np.testing.assert_array_equal(pos, run.ticks * (TWO_PI / 28000))
    np.testing.assert_array_equal(np.rint(pos * 28000 / TWO_PI), run.ticks)
    poses = got["/mocap/pose"]
    assert all(m.header.frame_id == "world" for _, m in poses)
    xyz = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in poses])
    np.testing.assert_array_equal(xyz[:, :2], run.gt_pose[:, :2])
    np.testing.assert_array_equal(xyz[:, 2], 0.0)
    q = np.array([[m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
                   m.pose.orientation.w] for _, m in poses])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    yaw = np.arctan2(2 * q[:, 3] * q[:, 2], 1 - 2 * q[:, 2] ** 2)
    np.testing.assert_allclose(np.unwrap(yaw), run.gt_pose[:, 2], atol=1e-12)
    np.testing.assert_array_equal([m.angular_velocity.z for _, m in got["/imu"]], run.gyro_z)
    assert all(m.orientation_covariance[0] == -1 for _, m in got["/imu"])


@pytest.mark.parametrize("storage", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_rosbag2_folder_written_by_rosbags(tmp_path: Path, rng: np.random.Generator,
                                           storage: StoragePlugin) -> None:
    """Other joints are ignored and wheel order follows the robot, whatever the message order."""
    n = 120
    ticks = np.cumsum(rng.integers(-40, 40, (n, 3)), axis=0)
    robot = Robot.nominal_omr4()
    msgs = []
    for i in range(n):
        ns = 5 * 10**9 + i * 10_000_000
        # names in another order than the robot's, plus a joint that is not a wheel
        names = ["caster", "wheel_3", "wheel_1", "wheel_2"]
        pos = np.r_[0.123, ticks[i, 2], ticks[i, 0], ticks[i, 1]] * np.r_[1, [TWO_PI / 28000] * 3]
        msgs.append(("/joint_states", "sensor_msgs/msg/JointState", ns,
                     joint_state(ns, names, pos)))
        if i % 2 == 0:
            yaw = 0.05 * i
            pose = T["geometry_msgs/msg/PoseStamped"](
                header=header(ns + 1, "world"),
                pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=0.01 * i, y=-0.02 * i, z=0.3),
                    orientation=T["geometry_msgs/msg/Quaternion"](
                        x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))))
            msgs.append(("/mocap/pose", "geometry_msgs/msg/PoseStamped", ns + 1, pose))
    bag = write_bag(tmp_path / "bag", msgs, storage)
    run = read_log(bag, robot)
    assert run.meta["format"] == "rosbag2"
    assert run.wheel_names == robot.wheel_names
    np.testing.assert_array_equal(run.ticks, ticks)
    np.testing.assert_array_equal(run.enc_t, (5 * 10**9 + np.arange(n) * 10_000_000) / 1e9)
    np.testing.assert_allclose(run.gt_pose[:, 2], 0.05 * np.arange(0, n, 2), atol=1e-12)
    np.testing.assert_array_equal(run.gt_pose[:, 0], 0.01 * np.arange(0, n, 2))
    assert run.meta["ticks_per_rev_source"] == "robot 'omr4'"
    with pytest.raises(WheelMismatchError, match=r"\['left'\].*caster"):
        renamed = Robot("r", 28000, (robot.wheels[0], robot.wheels[1],
                                     type(robot.wheels[2])("left", 240.0, 1, 0.04, 0.2)))
        read_log(bag, renamed)


def test_ticks_per_rev_is_inferred_without_a_robot(tmp_path: Path,
                                                   rng: np.random.Generator) -> None:
    n = 80
    # odd offsets and steps of at least 3 ticks: the smallest change is a multiple of the step
    ticks = 1 + np.cumsum(rng.choice([3, 5, -7], size=(n, 3)), axis=0)
    msgs = [("/joint_states", "sensor_msgs/msg/JointState", 10**9 + i * 10**7,
             joint_state(10**9 + i * 10**7, ["a", "b", "c"], ticks[i] * TWO_PI / 12288))
            for i in range(n)]
    run = read_log(write_bag(tmp_path / "bag", msgs), None)
    assert run.ticks_per_rev == 12288
    assert "inferred" in run.meta["ticks_per_rev_source"]
    assert run.wheel_names == ("a", "b", "c")
    np.testing.assert_array_equal(run.ticks, ticks)
    assert "no ground truth" in run.meta["warnings"][0]
    assert run.meta["missing_topics"] == ["/mocap/pose", "/imu"]


@pytest.mark.parametrize("tpr", [28000, 12288, 4096, 1000])
def test_infer_ticks_per_rev_on_quantised_angles(rng: np.random.Generator, tpr: int) -> None:
    ticks = np.cumsum(rng.integers(-5, 6, (300, 3)), axis=0) + 10**6
    assert infer_ticks_per_rev(ticks * (TWO_PI / tpr)) == tpr


def test_topics_come_from_the_robot_and_overrides(tmp_path: Path,
                                                  rng: np.random.Generator) -> None:
    run = sample_run(rng)
    robot = Robot("r", 28000, Robot.nominal_omr4().wheels,
                  Topics(joints="/base/wheels", pose="/vicon/base", imu="/base/imu"))
    path = write_log(tmp_path / "run.mcap", run, robot)[0]
    with AnyReader([path]) as reader:
        assert {c.topic for c in reader.connections} == {"/base/wheels", "/vicon/base",
                                                          "/base/imu"}
    assert_same_run(run, read_log(path, robot))
    back = read_log(path, topics={"joints": "/base/wheels", "pose": "/vicon/base",
                                  "imu": "/base/imu"})
    assert_same_run(run, back)


def test_wall_clock_stamps_keep_nanoseconds(tmp_path: Path, rng: np.random.Generator) -> None:
    origin = 1_734_000_000 * 10**9
    run = sample_run(rng, origin_ns=origin)
    path = write_log(tmp_path / "run.mcap", run, Robot.nominal_omr4())[0]
    with AnyReader([path]) as reader:
        conn = next(c for c in reader.connections if c.topic == "/joint_states")
        stamps = [reader.deserialize(raw, conn.msgtype).header.stamp
                  for _, _, raw in reader.messages(connections=[conn])]
    ns = [s.sec * 10**9 + s.nanosec for s in stamps]
    assert ns == (np.rint(run.enc_t * 1e9).astype(np.int64) + origin).tolist()
    back = read_log(path)
    assert back.meta["time_origin_ns"] == origin
    assert_same_run(run, back)


# ---------------------------------------------------------------- odometry
def odometry_track(rng: np.random.Generator, n: int = 50) -> OdometryTrack:
    t = 0.02 * np.arange(1, n + 1)
    a = rng.normal(size=(n, 3, 3)) * 0.1
    b = rng.normal(size=(n, 3, 3)) * 0.2
    pose = np.column_stack([np.cumsum(rng.normal(size=(n, 2)), axis=0),
                            np.cumsum(rng.normal(0, 0.4, n))])
    return OdometryTrack(t, pose, rng.normal(size=(n, 3)), a @ np.swapaxes(a, 1, 2),
                         b @ np.swapaxes(b, 1, 2))


def test_covariance_6x6_layout(rng: np.random.Generator) -> None:
    c = rng.normal(size=(3, 3))
    c = c @ c.T
    m = covariance_6x6(c).reshape(6, 6)
    np.testing.assert_array_equal(m[np.ix_([0, 1, 5], [0, 1, 5])], c)
    np.testing.assert_array_equal(np.diag(m)[2:5], UNUSED_VARIANCE)
    assert np.count_nonzero(m[2:5, :]) == 3 and np.count_nonzero(m[:, 2:5]) == 3
    np.testing.assert_array_equal(covariance_3x3(covariance_6x6(c)), c)


def test_write_odometry_decodes_with_anyreader(tmp_path: Path, rng: np.random.Generator) -> None:
    track = odometry_track(rng)
    path = write_odometry(tmp_path / "odom.mcap", track.t, track.pose, track.twist,
                          track.pose_cov, track.twist_cov)
    with AnyReader([path]) as reader:
        conn, tf_conn = sorted(reader.connections, key=lambda c: c.topic)
        assert (conn.topic, conn.msgtype, conn.msgcount) == ("/odom", "nav_msgs/msg/Odometry", 50)
        assert (tf_conn.topic, tf_conn.msgtype, tf_conn.msgcount) == (
            "/tf", "tf2_msgs/msg/TFMessage", 50)
        msgs = [reader.deserialize(raw, conn.msgtype)
                for _, _, raw in reader.messages(connections=[conn])]
        tfs = [reader.deserialize(raw, tf_conn.msgtype).transforms[0]
               for _, _, raw in reader.messages(connections=[tf_conn])]
    assert all(m.header.frame_id == "odom" and m.child_frame_id == "base_link" for m in msgs)
    # /tf carries the same odom -> base_link pose at the same stamps (CONVENTIONS section 3).
    assert all((tf.header.frame_id, tf.child_frame_id) == ("odom", "base_link") for tf in tfs)
    assert [tf.header.stamp.nanosec for tf in tfs] == [m.header.stamp.nanosec for m in msgs]
    np.testing.assert_array_equal([[tf.transform.translation.x, tf.transform.translation.y]
                                   for tf in tfs], track.pose[:, :2])
    np.testing.assert_allclose([2 * np.arctan2(tf.transform.rotation.z, tf.transform.rotation.w)
                                for tf in tfs], track.pose[:, 2], atol=1e-12)
    np.testing.assert_array_equal([m.header.stamp.nanosec for m in msgs],
                                  np.rint(track.t * 1e9).astype(int) % 10**9)
    pc = np.array([m.pose.covariance for m in msgs]).reshape(-1, 6, 6)
    tc = np.array([m.twist.covariance for m in msgs]).reshape(-1, 6, 6)
    idx = np.ix_(range(50), [0, 1, 5], [0, 1, 5])
    np.testing.assert_array_equal(pc[idx], track.pose_cov)
    np.testing.assert_array_equal(tc[idx], track.twist_cov)
    np.testing.assert_array_equal(pc[:, 2, 2], UNUSED_VARIANCE)
    np.testing.assert_array_equal(
        [[m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.angular.z] for m in msgs],
        track.twist)
    np.testing.assert_array_equal([[m.pose.pose.position.x, m.pose.pose.position.y]
                                   for m in msgs], track.pose[:, :2])


def test_write_odometry_as_tum(tmp_path: Path, rng: np.random.Generator) -> None:
    track = odometry_track(rng)
    path = write_odometry(tmp_path / "odom.tum", track.t, track.pose, track.twist,
                          track.pose_cov, track.twist_cov)
    t, pose = read_tum(path)
    np.testing.assert_allclose(t, track.t, rtol=0, atol=5e-10)
    np.testing.assert_array_equal(pose[:, :2], track.pose[:, :2])
    np.testing.assert_allclose(np.angle(np.exp(1j * (pose[:, 2] - track.pose[:, 2]))), 0.0,
                               atol=1e-12)
    with pytest.raises(InputError, match=r"must end in \.mcap or \.tum"):
        write_odometry(tmp_path / "odom.txt", track.t, track.pose, track.twist,
                       track.pose_cov, track.twist_cov)


def test_odometry_track_checks_its_input(rng: np.random.Generator) -> None:
    tr = odometry_track(rng, 5)
    with pytest.raises(InputError, match=r"poses must have shape \(5, 3\)"):
        OdometryTrack(tr.t, tr.pose[:, :2], tr.twist, tr.pose_cov, tr.twist_cov)
    bad = tr.pose_cov.copy()
    bad[0, 0, 1] += 1.0
    with pytest.raises(InputError, match="symmetric"):
        OdometryTrack(tr.t, tr.pose, tr.twist, bad, tr.twist_cov)
    with pytest.raises(InputError, match="strictly increasing"):
        OdometryTrack(tr.t[::-1], tr.pose, tr.twist, tr.pose_cov, tr.twist_cov)


def test_evo_opens_written_pose_and_odometry_topics(tmp_path: Path,
                                                    rng: np.random.Generator) -> None:
    run = sample_run(rng)
    n = run.enc_t.size
    track = OdometryTrack(run.enc_t, np.column_stack([np.cumsum(rng.normal(size=(n, 2)), 0),
                                                      np.linspace(-4, 4, n)]),
                          np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)),
                          np.tile(np.eye(3), (n, 1, 1)))
    path = write_log(tmp_path / "run.mcap", run, Robot.nominal_omr4(), odometry=track)[0]
    home = tmp_path / "home"
    home.mkdir()
    env = {**os.environ, "HOME": str(home), "MPLBACKEND": "Agg"}
    proc = subprocess.run([evo_traj(), "mcap", str(path), "/mocap/pose", "/odom",
                           "--save_as_tum"], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    for name, t, pose in (("mocap_pose.tum", run.gt_t, run.gt_pose),
                          ("odom.tum", track.t, track.pose)):
        data = np.loadtxt(tmp_path / name)
        assert data.shape == (t.size, 8)
        np.testing.assert_allclose(data[:, 0], t, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(data[:, 1:3], pose[:, :2])
        yaw = np.arctan2(2 * data[:, 7] * data[:, 6], 1 - 2 * data[:, 6] ** 2)
        np.testing.assert_allclose(np.angle(np.exp(1j * (yaw - pose[:, 2]))), 0.0, atol=1e-12)


# ---------------------------------------------------------------- buffers and properties
def test_stream_buffer_grows_past_its_capacity() -> None:
    buf = StreamBuffer(2, 0, what="x", source="s", where="row {}")
    for i in range(5000):
        buf.append(i, (float(i), -float(i)), i)
    t, v = buf.arrays()
    np.testing.assert_array_equal(t, np.arange(5000))
    np.testing.assert_array_equal(v[:, 1], -np.arange(5000.0))
    assert v.base is None  # trimmed copy, the over-allocation is released


@st.composite
def small_runs(draw: st.DrawFn) -> RunLog:
    n = draw(st.integers(1, 25))
    m = draw(st.integers(0, 12))
    k = draw(st.integers(0, 12))
    wheels = draw(st.integers(3, 4))

    def stamps(count: int) -> np.ndarray:
        steps = draw(st.lists(st.integers(1, 10**9), min_size=count, max_size=count))
        return (np.cumsum(steps, dtype=np.int64) + draw(st.integers(0, 10**12))) / 1e9

    ticks = np.array(draw(st.lists(st.lists(st.integers(-2**40, 2**40), min_size=wheels,
                                            max_size=wheels), min_size=n, max_size=n)), float)
    finite = st.floats(-1e6, 1e6, allow_nan=False)
    gt = np.array(draw(st.lists(st.tuples(finite, finite, st.floats(-50, 50)), min_size=m,
                                max_size=m)), float).reshape(m, 3)
    if m:
        gt[:, 2] = np.unwrap(gt[:, 2])
        gt[:, 2] -= 2 * np.pi * np.round(gt[0, 2] / (2 * np.pi))  # first sample in [-pi, pi]
    gyro = np.array(draw(st.lists(finite, min_size=k, max_size=k)), float)
    return RunLog("prop", tuple(f"w{i}" for i in range(wheels)), stamps(n), ticks, 4096.0,
                  stamps(m), gt, stamps(k), gyro)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(run=small_runs())
def test_mcap_round_trip_property(run: RunLog) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = write_log(Path(d) / "p.mcap", run)[0]
        back = read_log(path)
    assert back.ticks_per_rev == 4096
    assert_same_run(run, back)


def test_reading_streams_instead_of_keeping_messages(tmp_path: Path,
                                                     rng: np.random.Generator) -> None:
    """Peak memory grows with the returned arrays, not with kept message objects.

    A reader that kept the deserialised messages (about 1 kB each) would add several MB between
    the two sizes; the arrays add 64 bytes per sample. Small chunks keep the reader's per-chunk
    buffers (a constant) small enough for short logs.
    """
    def peak(n: int) -> tuple[int, int]:
        t = np.arange(n) / 100.0
        run = RunLog("m", ("wheel_1", "wheel_2", "wheel_3"), t,
                     np.cumsum(rng.integers(-50, 50, (n, 3)), axis=0), 28000, t + 0.001,
                     rng.normal(size=(n, 3)))
        path = write_mcap(tmp_path / f"{n}.mcap", run, Robot.nominal_omr4(), chunk_size=32_768)
        read_log(path)  # warm the type store's generated code
        tracemalloc.start()
        try:
            back = read_log(path)
            _, top = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        arrays = sum(a.nbytes for a in (back.enc_t, back.ticks, back.gt_t, back.gt_pose))
        return top, arrays

    p1, a1 = peak(1000)
    p2, a2 = peak(4000)
    assert p2 - p1 < 3 * (a2 - a1) + 500_000, (p1, p2, a1, a2)


# ---------------------------------------------------------------- robots and logs that disagree
def test_a_robot_with_another_resolution_than_the_record_is_refused(
        tmp_path: Path, rng: np.random.Generator) -> None:
    path = write_log(tmp_path / "r.mcap", sample_run(rng), Robot.nominal_omr4())[0]
    other = Robot.optiodom_omni3()
    with pytest.raises(RobotMismatchError, match=r"records 28000 ticks per revolution \(its "
                       r"omnical record\), the robot 'optiodom-omni3' 12288"):
        read_log(path, other)
    assert read_log(path, Robot.nominal_omr4()).ticks_per_rev == 28000


def test_impossible_wheel_speeds_are_a_corrupt_log(rng: np.random.Generator) -> None:
    run = sample_run(rng)
    robot = Robot.nominal_omr4()
    check_wheel_speeds(run, robot)  # 300 ticks per 10 ms: 0.27 m/s
    ticks = run.ticks.copy()
    ticks[50:, 1] += 10**9
    with pytest.raises(RobotMismatchError, match=r"wheel wheel_2 counts 1000000\d\d\d ticks in "
                       r"[0-9.]+ ms at [0-9.]+ s, [0-9.e+]+ m/s at its rim"):
        check_wheel_speeds(replace(run, ticks=ticks), robot)
    # Two ticks of jitter are always allowed, however close the stamps.
    close = replace(run, enc_t=np.r_[run.enc_t[:1], run.enc_t[:1] + 1e-9, run.enc_t[2:]],
                    ticks=np.r_[run.ticks[:1], run.ticks[:1] + 2, run.ticks[2:]])
    check_wheel_speeds(close, robot)


def test_a_run_given_twice_is_refused(tmp_path: Path, rng: np.random.Generator) -> None:
    run = sample_run(rng)
    path = write_log(tmp_path / "a.mcap", run, Robot.nominal_omr4())[0]
    shutil.copy(path, tmp_path / "b.mcap")
    os.symlink(path, tmp_path / "c.mcap")
    write_log(tmp_path / "d.mcap", sample_run(rng), Robot.nominal_omr4())
    assert len(read_logs([path, tmp_path / "d.mcap"])) == 2
    for other, message in ((path, "a.mcap: given twice"),
                           (tmp_path / "c.mcap", "a.mcap and .*c.mcap are the same file"),
                           (tmp_path / "b.mcap", "a.mcap and .*b.mcap hold the same data")):
        with pytest.raises(InputError, match=message):
            read_logs([path, other])
    assert run_fingerprint(read_log(path)) == run_fingerprint(read_log(tmp_path / "b.mcap"))
    with pytest.raises(InputError, match="give each log once"):
        check_distinct([run, replace(run, name="renamed", source="elsewhere")])


def test_damaged_mcap_files_only_ever_raise_our_errors(tmp_path: Path,
                                                        rng: np.random.Generator) -> None:
    """Cut, bit-flipped and zeroed copies of a log (what fuzzing the CLI found: overflowing
    record lengths, undecodable names): each reads or raises an OmnicalError, never another."""
    good = write_log(tmp_path / "good.mcap", sample_run(rng), Robot.nominal_omr4())[0].read_bytes()
    outcomes = {"read": 0, "refused": 0}
    for k in range(120):
        data = bytearray(good)
        op = k % 3
        if op == 0:
            data = data[: int(rng.integers(1, len(data)))]
        elif op == 1:
            for i in rng.integers(0, len(data), int(rng.integers(1, 20))):
                data[int(i)] ^= 1 << int(rng.integers(0, 8))
        else:
            i = int(rng.integers(0, len(data)))
            data[i : i + 64] = bytes(len(data[i : i + 64]))
        path = tmp_path / f"d{k}.mcap"
        path.write_bytes(bytes(data))
        try:
            read_log(path)
            outcomes["read"] += 1
        except OmnicalError:
            outcomes["refused"] += 1
    assert outcomes["refused"] > 60, outcomes


# ---------------------------------------------------------------- the fast decoders
def _fields(msg: object) -> object:
    """A decoded message as nested plain values (either decoder's objects)."""
    if isinstance(msg, (int, float, str)):
        return msg
    if isinstance(msg, (list, tuple, np.ndarray)):
        return [_fields(v) for v in msg]
    return {k: _fields(v) for k, v in vars(msg).items() if not k.startswith("_")}


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frame=st.text(max_size=9), names=st.lists(st.text(min_size=0, max_size=7), max_size=4),
       n_pos=st.integers(0, 4), n_vel=st.integers(0, 4), n_eff=st.integers(0, 2),
       sec=st.integers(0, 2**31 - 1), nsec=st.integers(0, 999_999_999),
       values=st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=14,
                       max_size=14))
def test_fast_decoders_read_what_rosbags_reads(frame, names, n_pos, n_vel, n_eff, sec, nsec,
                                               values) -> None:
    """Every alignment of names, arrays and frame ids; anything else falls back (None)."""
    from calib.io.cdr import fast_decode as _fast_decode

    stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
    head = T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)
    v = np.array(values)
    js = T["sensor_msgs/msg/JointState"](header=head, name=names, position=v[:n_pos],
                                         velocity=v[4:4 + n_vel], effort=v[8:8 + n_eff])
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=v[0], y=v[1], z=v[2]),
        orientation=T["geometry_msgs/msg/Quaternion"](x=v[3], y=v[4], z=v[5], w=v[6]))
    ps = T["geometry_msgs/msg/PoseStamped"](header=head, pose=pose)
    for msg, typ in ((js, "sensor_msgs/msg/JointState"), (ps, "geometry_msgs/msg/PoseStamped")):
        raw = bytes(TS.serialize_cdr(msg, typ))
        fast = _fast_decode(raw, typ)
        assert fast is not None
        want, got = _fields(TS.deserialize_cdr(raw, typ)), _fields(fast)
        np.testing.assert_equal(got, want)  # NaN equal to NaN
        # Damaged bytes are left to the generic deserialiser, which says what is wrong.
        assert _fast_decode(raw[:-9], typ) is None
        assert _fast_decode(raw + b"\0" * 8, typ) is None
        assert _fast_decode(b"\x00\x00" + raw[2:], typ) is None  # big-endian
    assert _fast_decode(bytes(TS.serialize_cdr(head, "std_msgs/msg/Header")),
                        "std_msgs/msg/Header") is None  # no fast decoder for it
