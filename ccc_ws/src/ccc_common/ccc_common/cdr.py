# SPDX-License-Identifier: Apache-2.0
"""
CDR serialization of the suite's stamped sample messages without rclpy's C conversion.

The hot path across processes (issue 18): the driver and the controller publish their
per-sample messages as these bytes (rclpy's ``Publisher.publish`` takes ``bytes`` and hands them
to rmw as they are) and take ``stage/position`` and ``stage/command`` raw, decoding the bytes
here (:class:`StampedXyzCdr`, :func:`decode_stamped_xyz`). The wire carries the same typed CDR as
before, so ``ros2 topic echo``, a recorder and any typed subscriber read them unchanged; what is
saved per message is rosidl's conversion between Python objects and C structs and rmw's
(de)serialization of them.

A recorder composed with the nodes (``ccc_container --record``) receives message objects and
must write serialized bytes. ``rclpy.serialization.serialize_message`` costs about 20 us per
message here (Python object -> C struct -> CDR), and a run records six of them per sample; the
fixed layouts of ``PointStamped``, ``Vector3Stamped`` and ``rosgraph_msgs/Clock`` pack in about
2 us with :mod:`struct`. The bytes are rmw_fastrtps's (XCDR1, little endian, the 4-byte
encapsulation header ``00 01 00 00``; alignment counted from after it) except the alignment
padding, which rmw leaves uninitialised and this writes as zeros: a test compares them with
``serialize_message`` on random values. Any other type falls back to rclpy.
"""

from __future__ import annotations

import struct
from typing import Any, Callable

from rclpy.serialization import deserialize_message, serialize_message

from ccc_common.stamps import NS_PER_S

_ENCAPSULATION = b"\x00\x01\x00\x00"
_STAMP = struct.Struct("<iI")
_THREE_DOUBLES = struct.Struct("<3d")


def _header(msg: Any) -> bytes:
    """``std_msgs/Header``: int32 sec, uint32 nanosec, string frame_id (length with its NUL)."""
    stamp = msg.header.stamp
    frame = msg.header.frame_id.encode()
    length = struct.pack("<I", len(frame) + 1)
    return _STAMP.pack(stamp.sec, stamp.nanosec) + length + frame + b"\0"


def _header_and_xyz(msg: Any, xyz: Any) -> bytes:
    body = _header(msg)
    padding = b"\0" * (-len(body) % 8)  # doubles align to 8 bytes
    return _ENCAPSULATION + body + padding + _THREE_DOUBLES.pack(xyz.x, xyz.y, xyz.z)


_FAST: dict[str, Callable[[Any], bytes]] = {
    "geometry_msgs.msg._point_stamped.PointStamped": lambda m: _header_and_xyz(m, m.point),
    "geometry_msgs.msg._vector3_stamped.Vector3Stamped": lambda m: _header_and_xyz(m, m.vector),
    "rosgraph_msgs.msg._clock.Clock": lambda m: _ENCAPSULATION
    + _STAMP.pack(m.clock.sec, m.clock.nanosec),
}


def serialize(msg: Any) -> bytes:
    """CDR bytes of ``msg``, as ``serialize_message`` gives them."""
    cls = type(msg)
    fast = _FAST.get(f"{cls.__module__}.{cls.__name__}")
    return fast(msg) if fast is not None else serialize_message(msg)


_STAMP_AND_LENGTH = struct.Struct("<iII")
STAMPED_XYZ_TYPES = frozenset(
    {"geometry_msgs/msg/PointStamped", "geometry_msgs/msg/Vector3Stamped"}
)


def stamped_xyz(data: bytes) -> tuple[int, float, float, float]:
    """
    (stamp ns, x, y, z) of a serialized ``PointStamped`` or ``Vector3Stamped``.

    The reverse of :func:`serialize` for the report, which reads hundreds of thousands of them:
    about 1 us against 40 us for a generic decoder. ValueError on bytes that cannot be one
    (not little-endian CDR, truncated, a frame_id running past the end).
    """
    ns, _frame, x, y, z = stamped_frame_xyz(data)
    return ns, x, y, z


def stamped_frame_xyz(data: bytes) -> tuple[int, str, float, float, float]:
    """(stamp ns, frame_id, x, y, z) of a serialized stamped xyz message (:func:`stamped_xyz`)."""
    if len(data) < 16 or data[:4] != _ENCAPSULATION:
        raise ValueError(f"not a little-endian CDR message ({len(data)} bytes)")
    sec, nanosec, frame_length = _STAMP_AND_LENGTH.unpack_from(data, 4)
    offset = 12 + frame_length
    offset += -offset % 8
    if 4 + offset + 24 > len(data) or frame_length == 0:
        raise ValueError(
            f"truncated: a frame_id of {frame_length} bytes and three doubles do not fit in "
            f"{len(data)} bytes"
        )
    try:
        frame = data[16:15 + frame_length].decode()
    except UnicodeDecodeError as exc:
        raise ValueError(f"frame_id is not UTF-8: {exc}") from None
    x, y, z = _THREE_DOUBLES.unpack_from(data, 4 + offset)
    return sec * NS_PER_S + nanosec, frame, x, y, z


def decode_stamped_xyz(data: bytes, msg_type: Any) -> tuple[int, str, float, float, float]:
    """
    :func:`stamped_frame_xyz`, or rclpy's decoder for a layout it does not read (big endian).

    ``msg_type``: ``PointStamped`` or ``Vector3Stamped``. ValueError when neither can read it.
    """
    try:
        return stamped_frame_xyz(data)
    except ValueError as fast_error:
        try:
            msg = deserialize_message(data, msg_type)
        except Exception:  # rclpy raises RuntimeError (or worse) on bytes it cannot read
            raise fast_error from None
    xyz = msg.point if hasattr(msg, "point") else msg.vector
    stamp = msg.header.stamp
    return stamp.sec * NS_PER_S + stamp.nanosec, msg.header.frame_id, xyz.x, xyz.y, xyz.z


class StampedXyzCdr:
    """
    ``PointStamped`` / ``Vector3Stamped`` of one frame packed straight from numbers (m, V).

    Both types are laid out alike in CDR (XCDR1, little endian): the encapsulation ``00 01 00
    00``; ``int32 sec``, ``uint32 nanosec``, ``uint32`` length of frame_id with its NUL, the
    characters, the NUL; zeros to the next multiple of 8 counted from after the encapsulation;
    three ``float64``. One :mod:`struct` call per message (about 0.5 us), the bytes
    :func:`serialize` gives for the equal message object (tested).
    """

    def __init__(self, frame_id: str) -> None:
        frame = frame_id.encode() + b"\0"
        padding = -(12 + len(frame)) % 8
        self.frame_id = frame_id
        self._frame = frame
        self._pack = struct.Struct(f"<4siII{len(frame)}s{padding}x3d").pack

    def pack(self, stamp_ns: int, x: float, y: float, z: float = 0.0) -> bytes:
        """The message stamped ``stamp_ns`` (ns, >= 0) with (x, y, z)."""
        sec, nanosec = divmod(stamp_ns, NS_PER_S)
        return self._pack(_ENCAPSULATION, sec, nanosec, len(self._frame), self._frame, x, y, z)
