"""Small ``struct`` decoders of little-endian CDR ``JointState`` and ``PoseStamped`` messages,
most of a log: the fields the readers use, a few times faster than the generic deserialiser."""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    pass

from calib.io.ros_types import JOINT_STATE, POSE_STAMPED


class _Fields:
    """A decoded message's fields as attributes (what :func:`fast_decode` returns)."""

    def __init__(self, **fields: Any) -> None:
        self.__dict__.update(fields)


_HEADER_LE = struct.Struct("<iiI")  # stamp sec, nanosec (read signed, as a bound), frame_id length
_U32_LE = struct.Struct("<I")
_POSE_LE = struct.Struct("<7d")


def _cdr_header(b: memoryview) -> tuple[_Fields, int]:
    """A little-endian CDR ``std_msgs/Header`` at the start of ``b`` and the offset after it."""
    sec, nanosec, n = _HEADER_LE.unpack_from(b, 0)
    if n == 0 or nanosec < 0 or b[11 + n] != 0:
        raise ValueError("not a header")
    frame = bytes(b[12:11 + n]).decode("utf-8")
    return _Fields(stamp=_Fields(sec=sec, nanosec=nanosec), frame_id=frame), 12 + n


def _cdr_doubles(b: memoryview, pos: int) -> tuple[tuple[float, ...], int]:
    """A little-endian CDR ``float64[]`` at ``pos`` (aligned as CDR aligns it), and after it."""
    pos = (pos + 3) & ~3
    (m,) = _U32_LE.unpack_from(b, pos)
    pos += 4
    if not m:
        return (), pos
    pos = (pos + 7) & ~7
    if pos + 8 * m > len(b):
        raise ValueError("array beyond the message")
    return struct.unpack_from(f"<{m}d", b, pos), pos + 8 * m


def _joint_state_le(b: memoryview) -> tuple[_Fields, int]:
    header, pos = _cdr_header(b)
    pos = (pos + 3) & ~3
    (count,) = _U32_LE.unpack_from(b, pos)
    pos += 4
    if count > len(b):
        raise ValueError("more names than bytes")
    names = []
    for _ in range(count):
        pos = (pos + 3) & ~3
        (n,) = _U32_LE.unpack_from(b, pos)
        if n == 0 or b[pos + 3 + n] != 0:
            raise ValueError("not a string")
        names.append(bytes(b[pos + 4:pos + 3 + n]).decode("utf-8"))
        pos += 4 + n
    position, pos = _cdr_doubles(b, pos)
    velocity, pos = _cdr_doubles(b, pos)
    effort, pos = _cdr_doubles(b, pos)
    return _Fields(header=header, name=names, position=position, velocity=velocity,
                   effort=effort), pos


def _pose_stamped_le(b: memoryview) -> tuple[_Fields, int]:
    header, pos = _cdr_header(b)
    pos = (pos + 7) & ~7
    x, y, z, qx, qy, qz, qw = _POSE_LE.unpack_from(b, pos)
    pose = _Fields(position=_Fields(x=x, y=y, z=z),
                   orientation=_Fields(x=qx, y=qy, z=qz, w=qw))
    return _Fields(header=header, pose=pose), pos + _POSE_LE.size


#: Decoders of the two messages a log holds most of (little-endian CDR, the ROS 2 default):
#: several times faster than the generic deserialiser, which reads everything else.
_FAST_DECODERS = {JOINT_STATE: _joint_state_le, POSE_STAMPED: _pose_stamped_le}


def fast_decode(raw: bytes, msgtype: str) -> Any | None:
    """``raw`` decoded by :data:`_FAST_DECODERS` with the fields the readers use, or None
    when there is no fast decoder for the type or the bytes are anything but a well-formed
    little-endian message (the generic deserialiser then reads it, or says what is wrong)."""
    decoder = _FAST_DECODERS.get(msgtype)
    if decoder is None or raw[:4] != b"\x00\x01\x00\x00":
        return None
    try:
        msg, end = decoder(memoryview(raw)[4:])
    except (struct.error, ValueError, IndexError, UnicodeDecodeError):
        return None
    # The generic deserialiser's size check: at most the 3 bytes of padding CDR allows.
    return msg if end <= len(raw) - 4 <= end + 3 else None
