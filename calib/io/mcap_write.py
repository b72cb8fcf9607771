"""Writing bare ``.mcap`` logs and odometry tracks with the ``mcap`` library's writer (``ros2``
profile, schemas and CDR from the rosbags type store)."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    pass

from calib import __version__
from calib.errors import (
    InputError,
)
from calib.files import atomic_write
from calib.io.records import (
    NS_PER_S,
    record_strings,
    run_record,
    s_to_ns,
)
from calib.io.ros_types import (
    IMU,
    JOINT_STATE,
    ODOMETRY,
    POSE_STAMPED,
    TF_MESSAGE,
    topic_names,
    typestore,
)
from calib.odometry.track import BASE_FRAME, OdometryTrack, covariance_6x6
from calib.robot import Robot
from calib.runlog import RunLog
from calib.se2 import quaternion_from_yaw
from calib.types import IntArray, PathLike

#: Topic of the odom -> base_link transforms written beside an odometry track.
TF_TOPIC = "/tf"

#: Frame ids of the written messages.
WORLD_FRAME = "world"

#: Uncompressed bytes per MCAP chunk the writer aims at (the mcap library's default).
CHUNK_SIZE = 1 << 20


# ============================================================================ writing
@dataclass(frozen=True)
class _Stream:
    topic: str
    typename: str
    stamps_ns: IntArray
    build: Callable[[int], Any]


def _types() -> dict[str, Any]:
    return typestore().types


def _header(t_ns: int, frame_id: str) -> Any:
    T = _types()
    sec, nsec = divmod(int(t_ns), NS_PER_S)
    if not -(2**31) <= sec < 2**31:
        raise InputError(f"stamp {t_ns} ns does not fit a ROS time (int32 seconds)")
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame_id
    )


def _pose_msg(x: float, y: float, q: Sequence[float]) -> Any:
    T = _types()
    return T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
        orientation=T["geometry_msgs/msg/Quaternion"](
            x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])
        ),
    )


def _run_streams(run: RunLog, tpr: float, topics: Mapping[str, str]) -> list[_Stream]:
    T = _types()
    origin = int(run.meta.get("time_origin_ns", 0))
    streams = []
    names = list(run.wheel_names)
    angles = run.ticks * (2.0 * np.pi / tpr)
    empty = np.zeros(0)

    def joint(i: int, ns: IntArray) -> Any:
        return T[JOINT_STATE](header=_header(ns[i], ""), name=names,
                              position=angles[i].copy(), velocity=empty, effort=empty)

    enc_ns = s_to_ns(run.enc_t, origin)
    streams.append(_Stream(topics["joints"], JOINT_STATE, enc_ns, lambda i: joint(i, enc_ns)))
    if run.gt_t.size:
        gt_ns = s_to_ns(run.gt_t, origin)
        quat = quaternion_from_yaw(run.gt_pose[:, 2])

        def pose(i: int) -> Any:
            return T[POSE_STAMPED](header=_header(gt_ns[i], WORLD_FRAME),
                                   pose=_pose_msg(run.gt_pose[i, 0], run.gt_pose[i, 1], quat[i]))

        streams.append(_Stream(topics["pose"], POSE_STAMPED, gt_ns, pose))
    if run.gyro_t.size:
        gy_ns = s_to_ns(run.gyro_t, origin)
        unknown = np.zeros(9)
        unknown[0] = -1.0  # sensor_msgs/Imu: element 0 = -1 means "not provided"
        vec = T["geometry_msgs/msg/Vector3"]

        def imu(i: int) -> Any:
            return T[IMU](
                header=_header(gy_ns[i], BASE_FRAME),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=unknown,
                angular_velocity=vec(x=0.0, y=0.0, z=float(run.gyro_z[i])),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=vec(x=0.0, y=0.0, z=0.0),
                linear_acceleration_covariance=unknown,
            )

        streams.append(_Stream(topics["imu"], IMU, gy_ns, imu))
    return streams


def _odometry_stream(track: OdometryTrack, origin_ns: int) -> _Stream:
    T = _types()
    ns = s_to_ns(track.t, origin_ns)
    quat = quaternion_from_yaw(track.pose[:, 2])
    pcov = covariance_6x6(track.pose_cov)
    tcov = covariance_6x6(track.twist_cov)
    vec = T["geometry_msgs/msg/Vector3"]

    def odom(i: int) -> Any:
        return T[ODOMETRY](
            header=_header(ns[i], track.frame_id),
            child_frame_id=track.child_frame_id,
            pose=T["geometry_msgs/msg/PoseWithCovariance"](
                pose=_pose_msg(track.pose[i, 0], track.pose[i, 1], quat[i]),
                covariance=pcov[i].copy()),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](
                    linear=vec(x=float(track.twist[i, 0]), y=float(track.twist[i, 1]), z=0.0),
                    angular=vec(x=0.0, y=0.0, z=float(track.twist[i, 2]))),
                covariance=tcov[i].copy()),
        )

    return _Stream(track.topic, ODOMETRY, ns, odom)


def _tf_stream(track: OdometryTrack, origin_ns: int) -> _Stream:
    """``/tf``: the track's ``frame_id -> child_frame_id`` transform at each of its stamps."""
    T = _types()
    ns = s_to_ns(track.t, origin_ns)
    quat = quaternion_from_yaw(track.pose[:, 2])
    vec = T["geometry_msgs/msg/Vector3"]

    def tf(i: int) -> Any:
        transform = T["geometry_msgs/msg/Transform"](
            translation=vec(x=float(track.pose[i, 0]), y=float(track.pose[i, 1]), z=0.0),
            rotation=T["geometry_msgs/msg/Quaternion"](
                x=float(quat[i, 0]), y=float(quat[i, 1]), z=float(quat[i, 2]),
                w=float(quat[i, 3])))
        stamped = T["geometry_msgs/msg/TransformStamped"](
            header=_header(ns[i], track.frame_id), child_frame_id=track.child_frame_id,
            transform=transform)
        return T[TF_MESSAGE](transforms=[stamped])

    return _Stream(TF_TOPIC, TF_MESSAGE, ns, tf)


def _write(path: PathLike, streams: Sequence[_Stream], record: Mapping[str, Any] | None,
           chunk_size: int = CHUNK_SIZE) -> Path:
    """Write streams merged in stamp order (log time = header stamp), atomically."""
    target = Path(path)
    topics = [s.topic for s in streams]
    if len(set(topics)) != len(topics):
        raise InputError(f"{target}: two streams share a topic: {topics}")
    stamps = np.concatenate([s.stamps_ns for s in streams])
    which = np.concatenate([np.full(s.stamps_ns.shape[0], k) for k, s in enumerate(streams)])
    within = np.concatenate([np.arange(s.stamps_ns.shape[0]) for s in streams])
    order = np.argsort(stamps, kind="stable")
    from mcap.writer import CompressionType, Writer  # here: reading never needs the writer

    with atomic_write(target, "wb") as fh:
        writer = Writer(fh, chunk_size=int(chunk_size), compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library=f"omnical {__version__}")
        schema_ids: dict[str, int] = {}
        channels = []
        for s in streams:
            if s.typename not in schema_ids:
                msgdef, _ = typestore().generate_msgdef(s.typename, ros_version=2)
                schema_ids[s.typename] = writer.register_schema(
                    name=s.typename, encoding="ros2msg", data=msgdef.encode())
            channels.append(writer.register_channel(
                topic=s.topic, message_encoding="cdr", schema_id=schema_ids[s.typename]))
        for j in order:
            k, i = int(which[j]), int(within[j])
            s = streams[k]
            data = typestore().serialize_cdr(s.build(i), s.typename)
            t = int(stamps[j])
            writer.add_message(channels[k], log_time=t, data=bytes(data), publish_time=t,
                               sequence=i)
        if record is not None:
            writer.add_metadata("omnical", record_strings(record))
        writer.finish()
    return target


def write_mcap(
    path: PathLike,
    run: RunLog,
    robot: Robot | None = None,
    *,
    topics: Mapping[str, str] | None = None,
    odometry: OdometryTrack | None = None,
    chunk_size: int = CHUNK_SIZE,
) -> Path:
    """Write a run as a bare MCAP file (ROS 2 profile, CDR), whole or not at all.

    Parameters
    ----------
    path : path-like
        The ``.mcap`` file.
    run : RunLog
        Its stamps are offset by ``meta["time_origin_ns"]`` if present.
    robot : Robot, optional
        ``ticks_per_rev`` for the joint positions and topic names; default the run's own.
    topics : mapping, optional
        Overrides for ``joints``, ``pose``, ``imu`` (and ``odom``, default the track's topic).
    odometry : OdometryTrack, optional
        Written on its topic, on the run's time base.
    chunk_size : int
        Uncompressed bytes per zstd chunk; a reader holds about one chunk at a time.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        Without a tick resolution (no robot and ``run.ticks_per_rev`` is None).
    """
    tpr = robot.ticks_per_rev if robot is not None else run.ticks_per_rev
    if tpr is None:
        raise InputError(
            f"{run.source}: writing MCAP joint positions needs ticks_per_rev; pass a robot "
            "(--robot)"
        )
    names = topic_names(robot, topics)
    streams = _run_streams(run, float(tpr), names)
    if odometry is not None:
        origin = int(run.meta.get("time_origin_ns", 0))
        odo = _odometry_stream(odometry, origin)
        if "odom" in names:
            odo = _Stream(names["odom"], odo.typename, odo.stamps_ns, odo.build)
        streams += [odo, _tf_stream(odometry, origin)]
    return _write(path, streams, run_record(run, float(tpr)), chunk_size)


def write_odometry_mcap(path: PathLike, track: OdometryTrack, *, time_origin_ns: int = 0) -> Path:
    """Write an odometry track alone as a bare MCAP file: ``nav_msgs/msg/Odometry`` on the
    track's topic and ``tf2_msgs/msg/TFMessage`` on ``/tf`` (odom -> base_link), same stamps.

    Parameters
    ----------
    path : path-like
    track : OdometryTrack
    time_origin_ns : int
        Added to the track's stamps.
    """
    return _write(path, [_odometry_stream(track, time_origin_ns),
                         _tf_stream(track, time_origin_ns)], None)
