"""The ROS 2 message types omnical reads and writes, and the type store written messages are
serialised with (loaded on first use)."""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, cast

from rosbags.typesys import Stores, get_typestore

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

from calib.io.records import (
    NS_PER_S,
)
from calib.robot import DEFAULT_TOPICS, Robot


@functools.cache
def typestore() -> Typestore:
    """The type store every written message is serialised with (ROS 2 Humble's).

    Loaded on first use (a few tenths of a second): reading a bag that carries its own message
    definitions (every MCAP file, rosbag2 since Iron) never needs it, so ``omnical info`` on such
    a bag does not load it. The module attribute ``TYPESTORE`` is the same object.
    """
    return get_typestore(Stores.ROS2_HUMBLE)


class _TypestoreOnUse:
    """Stands for :func:`typestore` as AnyReader's ``default_typestore``, which AnyReader reads
    only for a bag without message definitions of its own: loaded then, not before."""

    def __getattr__(self, name: str) -> Any:
        return getattr(typestore(), name)


#: What the readers give AnyReader as ``default_typestore``.
DEFAULT_TYPESTORE = cast("Typestore", _TypestoreOnUse())

JOINT_STATE = "sensor_msgs/msg/JointState"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
IMU = "sensor_msgs/msg/Imu"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"

#: The message types a ground-truth (pose) topic may have.
GROUND_TRUTH_TYPES = (POSE_STAMPED, POSE_COV_STAMPED, ODOMETRY, TRANSFORM_STAMPED, TF_MESSAGE)
#: The types each stream key accepts.
STREAM_TYPES = {"joints": (JOINT_STATE,), "pose": GROUND_TRUTH_TYPES, "imu": (IMU,)}
#: The flag that picks each stream's topic.
TOPIC_FLAGS = {"joints": "--joints-topic", "pose": "--pose-topic", "imu": "--imu-topic"}


def stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def topic_names(robot: Robot | None, topics: Mapping[str, str] | None) -> dict[str, str]:
    """Topic per stream key: the defaults, then the robot's, then the overrides."""
    names = dict(DEFAULT_TOPICS)
    if robot is not None:
        names.update(joints=robot.topics.joints, pose=robot.topics.pose, imu=robot.topics.imu)
    names.update(topics or {})
    return names


def __getattr__(name: str) -> Any:
    """``TYPESTORE``, the former module constant, now :func:`typestore` (PEP 562)."""
    if name == "TYPESTORE":
        return typestore()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
