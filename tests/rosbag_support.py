"""Bags written the way ROS 2 drivers write them, by rosbags itself (never by calib.io).

:func:`write_ros_bag` turns a :class:`calib.runlog.RunLog` (a real OptiOdom run, say) into a
rosbag2 bag (MCAP or SQLite storage) with rosbags' ``Writer`` and type-store serialisation:
joint states with positions (or velocities only) and the ground truth as one of the message
types mocap drivers and simulators publish, stamped from integer nanoseconds or, like a driver
that keeps float seconds, from ``float`` seconds since the epoch.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from calib.runlog import RunLog
from calib.se2 import quaternion_from_yaw

TS = get_typestore(Stores.ROS2_HUMBLE)
T = TS.types

#: A whole second in December 2022 (the OptiOdom recordings): the bags are epoch-stamped.
EPOCH_NS = 1_671_560_000 * 10**9

#: Ground-truth kinds: (message type, default topic).
GROUND_TRUTH = {
    "pose": ("geometry_msgs/msg/PoseStamped", "/mocap/pose"),
    "posecov": ("geometry_msgs/msg/PoseWithCovarianceStamped", "/mocap/pose_cov"),
    "odom": ("nav_msgs/msg/Odometry", "/ground_truth/odom"),
    "transform": ("geometry_msgs/msg/TransformStamped", "/vicon/robot/robot"),
    "tf": ("tf2_msgs/msg/TFMessage", "/tf"),
}


def stamp(ns: int) -> object:
    """``builtin_interfaces/Time`` of integer ns."""
    sec, nsec = divmod(int(ns), 10**9)
    return T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)


def float_stamp(ns: int) -> object:
    """The stamp a driver writes from float seconds: ``sec = int(t)``, ``nanosec`` from the
    float remainder (about 0.1 us off at epoch magnitudes)."""
    t = float(ns) / 1e9
    sec = int(t)
    nsec = int((t - sec) * 1e9)
    return T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)


def header(st: object, frame: str) -> object:
    return T["std_msgs/msg/Header"](stamp=st, frame_id=frame)


def _pose(x: float, y: float, q: Sequence[float]) -> object:
    return T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.3),
        orientation=T["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]),
                                                       z=float(q[2]), w=float(q[3])))


def _transform(parent: str, child: str, st: object, x: float, y: float,
               q: Sequence[float]) -> object:
    tr = T["geometry_msgs/msg/Transform"](
        translation=T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=0.3),
        rotation=T["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                                    w=float(q[3])))
    return T["geometry_msgs/msg/TransformStamped"](header=header(st, parent),
                                                   child_frame_id=child, transform=tr)


def ground_truth_message(kind: str, st: object, x: float, y: float, q: Sequence[float],
                         extra_tf: Sequence[object] = ()) -> object:
    """One ground-truth message of ``kind`` (a key of :data:`GROUND_TRUTH`)."""
    typ = GROUND_TRUTH[kind][0]
    if kind == "pose":
        return T[typ](header=header(st, "world"), pose=_pose(x, y, q))
    if kind in ("posecov", "odom"):
        pwc = T["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(x, y, q),
                                                        covariance=np.eye(6).ravel() * 1e-6)
        if kind == "posecov":
            return T[typ](header=header(st, "world"), pose=pwc)
        vec = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        twist = T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=vec, angular=vec),
            covariance=np.zeros(36))
        return T[typ](header=header(st, "world"), child_frame_id="robot", pose=pwc, twist=twist)
    if kind == "transform":
        return _transform("world", "robot", st, x, y, q)
    return T[typ](transforms=[*extra_tf, _transform("/world", "robot", st, x, y, q)])


def write_ros_bag(
    path: Path,
    run: RunLog,
    *,
    ground_truth: str = "pose",
    topic: str | None = None,
    storage: str = "mcap",
    float_stamps: bool = False,
    velocities: bool = False,
    gt_shift_ns: np.ndarray | None = None,
    odom_tf: bool = False,
    joints_topic: str = "/joint_states",
) -> Path:
    """Write ``run`` as a rosbag2 bag folder with rosbags' Writer.

    Parameters
    ----------
    path : Path
        The bag folder to create.
    run : RunLog
        Stamps in s from 0 (written from :data:`EPOCH_NS`), ticks, ground truth, ticks_per_rev.
    ground_truth : str
        A key of :data:`GROUND_TRUTH`; ``tf`` adds a static ``world -> table`` transform to
        every tenth message.
    topic : str, optional
        The ground-truth topic, default the kind's.
    storage : {"mcap", "sqlite3"}
    float_stamps : bool
        Ground-truth stamps from float seconds (:func:`float_stamp`).
    velocities : bool
        Joint states with velocities only (central differences of the wheel angles, rad/s).
    gt_shift_ns : ndarray of int, shape (M,), optional
        Added to each ground-truth stamp (ns).
    odom_tf : bool
        Also an ``odom -> base_link`` transform that moves (a second moving child on ``/tf``).
    joints_topic : str
        The joint states' topic.
    """
    assert run.ticks_per_rev is not None
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    enc_ns = EPOCH_NS + np.rint(run.enc_t * 1e9).astype(np.int64)
    gt_ns = EPOCH_NS + np.rint(run.gt_t * 1e9).astype(np.int64)
    if gt_shift_ns is not None:
        gt_ns = gt_ns + np.asarray(gt_shift_ns, dtype=np.int64)
    angles = run.ticks * (2.0 * np.pi / run.ticks_per_rev)
    rates = np.gradient(angles, run.enc_t, axis=0)
    quat = quaternion_from_yaw(run.gt_pose[:, 2])
    gt_type, gt_topic = GROUND_TRUTH[ground_truth]
    gt_topic = topic or gt_topic
    names = list(run.wheel_names)
    empty = np.zeros(0)
    static = _transform("world", "table", stamp(int(gt_ns[0])), 1.0, 2.0, (0.0, 0.0, 0.0, 1.0))
    with Writer(path, version=9, storage_plugin=plugin) as w:
        joints = w.add_connection(joints_topic, "sensor_msgs/msg/JointState", typestore=TS)
        gt = w.add_connection(gt_topic, gt_type, typestore=TS)
        i = j = 0
        while i < enc_ns.size or j < gt_ns.size:
            if j >= gt_ns.size or (i < enc_ns.size and enc_ns[i] <= gt_ns[j]):
                pos, vel = (empty, rates[i]) if velocities else (angles[i], empty)
                msg = T["sensor_msgs/msg/JointState"](
                    header=header(stamp(int(enc_ns[i])), ""), name=names,
                    position=np.array(pos, dtype=float), velocity=np.array(vel, dtype=float),
                    effort=empty)
                w.write(joints, int(enc_ns[i]), TS.serialize_cdr(msg, joints.msgtype))
                i += 1
                continue
            st = float_stamp(int(gt_ns[j])) if float_stamps else stamp(int(gt_ns[j]))
            extra: list[object] = []
            if ground_truth == "tf" and j % 10 == 0:
                extra.append(static)
            if odom_tf:
                extra.append(_transform("odom", "base_link", st, 0.9 * run.gt_pose[j, 0],
                                        0.9 * run.gt_pose[j, 1], quat[j]))
            msg = ground_truth_message(ground_truth, st, run.gt_pose[j, 0], run.gt_pose[j, 1],
                                       quat[j], extra)
            w.write(gt, int(gt_ns[j]), TS.serialize_cdr(msg, gt_type))
            j += 1
    return path
