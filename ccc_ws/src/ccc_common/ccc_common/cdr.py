# SPDX-License-Identifier: Apache-2.0
"""
CDR serialization of the suite's stamped sample messages without rclpy's C conversion.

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

from rclpy.serialization import serialize_message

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
    x, y, z = _THREE_DOUBLES.unpack_from(data, 4 + offset)
    return sec * 1_000_000_000 + nanosec, x, y, z
