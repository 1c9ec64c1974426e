# SPDX-License-Identifier: Apache-2.0
"""
The ``ccc/reference`` wire format.

Encoder and decoder in one place (needs message types, not rclpy).

A chunk is a ``trajectory_msgs/MultiDOFJointTrajectory`` with one joint (``stage_xy``); per point:
``transforms[0].translation`` = P (m), ``transforms[0].rotation`` (z, w) = the unit tangent's
heading as a quaternion about z, ``velocities[0].linear`` = dP/dt (m/s),
``velocities[0].angular.z`` = the heading rate kappa |v| (rad/s), ``accelerations[0].linear`` =
d2P/dt2 (m/s^2); ``header.stamp + time_from_start`` = the sample's time. docs/interfaces.md has the
table. ``ccc/path`` (nav_msgs/Path) is the same samples as poses, for RViz.
"""

from __future__ import annotations

import json
import math
import struct
from typing import Optional

from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import Pose, PoseStamped, Transform, Twist, Vector3
from nav_msgs.msg import Path as PathMsg
import numpy as np
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from ccc_common import messages
from ccc_paths.reference import (
    decode_curvature,
    decode_heading,
    encode_heading,
    encode_heading_rate,
    NS_PER_S,
    Reference,
)

JOINT_NAME = "stage_xy"
_new = object.__new__


def time_message(t_ns: int) -> TimeMsg:
    """Integer ns as builtin_interfaces/Time (as ``Time(nanoseconds=...).to_msg()`` gives)."""
    return TimeMsg(sec=int(t_ns) // NS_PER_S, nanosec=int(t_ns) % NS_PER_S)


def time_ns(stamp: TimeMsg) -> int:
    return stamp.sec * NS_PER_S + stamp.nanosec


def reference_chunk_message(t0_ns: int, ref: Reference, frame_id: str) -> MultiDOFJointTrajectory:
    """
    One chunk of ``/ccc/reference`` (see docs/interfaces.md for the field meanings).

    Built with :mod:`ccc_common.messages` (slots filled directly, equal to the constructed
    messages): rosidl's constructors took 66 us per point, 66 ms for a 1000-sample chunk.
    """
    heading = encode_heading(ref.tangent).tolist()
    heading_rate = encode_heading_rate(ref.curvature, ref.velocity).tolist()
    offsets = (ref.t_ns - t0_ns).tolist()
    points = []
    for (x, y), (z, w), (vx, vy), rate, (ax, ay), offset in zip(
        ref.position.tolist(),
        heading,
        ref.velocity.tolist(),
        heading_rate,
        ref.acceleration.tolist(),
        offsets,
    ):
        transform = _new(Transform)
        transform._check_fields = False
        transform._translation = messages.vector3(x, y)
        transform._rotation = messages.quaternion(0.0, 0.0, z, w)
        velocity = _twist(messages.vector3(vx, vy), messages.vector3(0.0, 0.0, rate))
        acceleration = _twist(messages.vector3(ax, ay), messages.vector3(0.0, 0.0, 0.0))
        point = _new(MultiDOFJointTrajectoryPoint)
        point._check_fields = False
        point._transforms = [transform]
        point._velocities = [velocity]
        point._accelerations = [acceleration]
        point._time_from_start = messages.duration(offset)
        points.append(point)
    msg = MultiDOFJointTrajectory()
    msg.header.stamp = time_message(t0_ns)
    msg.header.frame_id = frame_id
    msg.joint_names = [JOINT_NAME]
    msg.points = points
    return msg


def _twist(linear: Vector3, angular: Vector3) -> Twist:
    twist = _new(Twist)
    twist._check_fields = False
    twist._linear, twist._angular = linear, angular
    return twist


def path_message(ref: Reference, frame_id: str) -> PathMsg:
    """``/ccc/path``: the samples as poses, for RViz (built as :func:`reference_chunk_message`)."""
    msg = PathMsg()
    msg.header.frame_id = frame_id
    msg.header.stamp = time_message(int(ref.t_ns[0]))
    poses = []
    for (x, y), (z, w), t_ns in zip(
        ref.position.tolist(), encode_heading(ref.tangent).tolist(), ref.t_ns.tolist()
    ):
        pose = _new(Pose)
        pose._check_fields = False
        pose._position = messages.point(x, y)
        pose._orientation = messages.quaternion(0.0, 0.0, z, w)
        stamped = _new(PoseStamped)
        stamped._check_fields = False
        stamped._header = messages.header(messages.stamp(t_ns), frame_id)
        stamped._pose = pose
        poses.append(stamped)
    msg.poses = poses
    return msg


#: Largest |t0| a path description may carry: int64 ns with room for the path itself (146 years).
MAX_ABS_T0_NS = 2**62


def path_span_from_description(text: str) -> tuple[int, float, float]:
    """
    ``/ccc/path_description`` JSON -> (t0_ns, sample_rate Hz, duration s), checked.

    ValueError with what is wrong: a description that cannot be a path is refused, not used (a
    latched bad one would otherwise stop the controller on every start).
    """
    try:
        description = json.loads(text)
        t0, rate = description["t0_ns"], float(description["sample_rate"])
        durations = [float(segment["duration"]) for segment in description["segments"]]
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"not a ccc path description ({type(exc).__name__}: {exc})") from None
    if isinstance(t0, bool) or not isinstance(t0, (int, float)) or not math.isfinite(t0):
        raise ValueError(f"t0_ns={t0!r} is not a finite number of nanoseconds")
    if abs(t0) > MAX_ABS_T0_NS:
        raise ValueError(f"t0_ns={t0!r} is beyond +/-2^62 ns")
    if not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"sample_rate={rate!r} must be a finite rate > 0 Hz")
    if not all(math.isfinite(d) and d >= 0 for d in durations) or not sum(durations) > 0:
        raise ValueError(f"segment durations {durations} must be finite, >= 0 s, and not all 0")
    return int(t0), rate, sum(durations)


def reference_from_message(msg: MultiDOFJointTrajectory) -> Reference:
    """
    Decode one ``/ccc/reference`` chunk (inverse of the trajectory publisher's encoding).

    ValueError when a point lacks its transform, velocity or acceleration, a value is not finite,
    or the times do not increase: such a chunk is refused whole.
    """
    t0_ns = time_ns(msg.header.stamp)
    n = len(msg.points)
    t_ns = np.empty(n, np.int64)
    values = np.empty((n, 9))
    for i, point in enumerate(msg.points):
        if not (point.transforms and point.velocities and point.accelerations):
            raise ValueError(
                f"point {i} has {len(point.transforms)} transforms, {len(point.velocities)} "
                f"velocities and {len(point.accelerations)} accelerations; the reference needs "
                "one of each"
            )
        tr, vel, acc = point.transforms[0], point.velocities[0], point.accelerations[0]
        t_ns[i] = t0_ns + point.time_from_start.sec * NS_PER_S + point.time_from_start.nanosec
        values[i] = (
            tr.translation.x,
            tr.translation.y,
            tr.rotation.z,
            tr.rotation.w,
            vel.linear.x,
            vel.linear.y,
            vel.angular.z,
            acc.linear.x,
            acc.linear.y,
        )
    return _checked_reference(t_ns, values)


def _checked_reference(t_ns: np.ndarray, values: np.ndarray) -> Reference:
    """The decoded chunk from its times (ns) and the nine numbers per point, checked."""
    if not np.all(np.isfinite(values)):
        bad = int(np.argmin(np.all(np.isfinite(values), axis=1)))
        raise ValueError(f"point {bad} has a value that is not finite")
    if len(t_ns) > 1 and not np.all(np.diff(t_ns) > 0):
        raise ValueError("the points' times do not increase")
    velocity = values[:, 4:6]
    return Reference(
        t_ns,
        values[:, 0:2],
        velocity,
        values[:, 7:9],
        decode_heading(values[:, 2:4]),
        decode_curvature(values[:, 6], velocity),
    )


_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_TRANSFORM = struct.Struct("<7d")
_TWIST = struct.Struct("<6d")
_LITTLE_ENDIAN_CDR = b"\x00\x01\x00\x00"


def _aligned(offset: int, alignment: int) -> int:
    return offset + (-offset % alignment)


def _points_start(body: memoryview) -> tuple[int, int, int]:
    """(t0 ns, number of points, offset of the first point) of a chunk's CDR body."""
    sec, nanosec = _STAMP.unpack_from(body, 0)
    (length,) = _U32.unpack_from(body, 8)
    offset = _aligned(12 + length, 4)
    (names,) = _U32.unpack_from(body, offset)
    offset += 4
    for _ in range(names):
        (length,) = _U32.unpack_from(body, offset)
        offset = _aligned(offset + 4 + length, 4)
    (n,) = _U32.unpack_from(body, offset)
    return sec * NS_PER_S + nanosec, n, offset + 4


def reference_head_from_cdr(
    data: bytes,
) -> Optional[tuple[int, Optional[tuple[int, float, float]]]]:
    """
    (t0 ns, the first point as (t ns, x m, y m), None for an empty chunk) of a serialized chunk.

    A few microseconds, where decoding the whole chunk takes about 2 ms: enough to judge a new
    path by where it starts, and to drop the chunks of a path already refused unread. None for
    a layout :func:`reference_from_cdr` does not take either; ValueError for bytes that end early.
    """
    if data[:4] != _LITTLE_ENDIAN_CDR:
        return None
    body = memoryview(data)[4:]
    try:
        t0_ns, n, offset = _points_start(body)
        if n == 0:
            return t0_ns, None
        offset = _aligned(offset, 4)
        if _U32.unpack_from(body, offset)[0] != 1:
            return None
        offset = _aligned(offset + 4, 8)
        x, y = _TRANSFORM.unpack_from(body, offset)[:2]
        # the point's time_from_start follows its transforms, velocities and accelerations
        offset += 56
        for _ in range(2):
            if _U32.unpack_from(body, offset)[0] != 1:
                return None
            offset = _aligned(offset + 4, 8) + 48
        dsec, dnanosec = _STAMP.unpack_from(body, offset)
    except struct.error:
        raise ValueError(f"a chunk of {len(data)} bytes ends inside its points") from None
    return t0_ns, (t0_ns + dsec * NS_PER_S + dnanosec, x, y)


def reference_from_cdr(data: bytes) -> Optional[tuple[int, Reference]]:
    """
    (t0 ns, chunk) of a serialized ``/ccc/reference`` chunk, read straight from its CDR bytes.

    rclpy's conversion of a 1000-sample ``MultiDOFJointTrajectory`` into Python objects takes
    about 32 ms here (eight messages per point, each built by its constructor), which stalled a
    real-time controller for longer than the driver's command timeout whenever a path arrived
    mid-run. This walks the XCDR1 little-endian layout (alignment counted after the 4-byte
    encapsulation header) with ``struct`` in about 2 ms. None for any other layout (another
    encoding, a point without exactly one transform, velocity and acceleration): decode those
    with rclpy and :func:`reference_from_message`, which names what is wrong. ValueError for bytes
    that end early, a value that is not finite, or times that do not increase.
    """
    if data[:4] != _LITTLE_ENDIAN_CDR:
        return None
    body = memoryview(data)[4:]
    try:
        t0_ns, n, offset = _points_start(body)
        t_ns = np.empty(n, np.int64)
        values = np.empty((n, 9))
        for i in range(n):
            offset = _aligned(offset, 4)
            if _U32.unpack_from(body, offset)[0] != 1:
                return None
            offset = _aligned(offset + 4, 8)
            tx, ty, _, _, _, qz, qw = _TRANSFORM.unpack_from(body, offset)
            offset += 56
            if _U32.unpack_from(body, offset)[0] != 1:
                return None
            offset = _aligned(offset + 4, 8)
            vx, vy, _, _, _, wz = _TWIST.unpack_from(body, offset)
            offset += 48
            if _U32.unpack_from(body, offset)[0] != 1:
                return None
            offset = _aligned(offset + 4, 8)
            ax, ay = _TWIST.unpack_from(body, offset)[:2]
            offset += 48
            dsec, dnanosec = _STAMP.unpack_from(body, offset)
            offset += 8
            t_ns[i] = t0_ns + dsec * NS_PER_S + dnanosec
            values[i] = (tx, ty, qz, qw, vx, vy, wz, ax, ay)
    except struct.error:
        raise ValueError(f"a chunk of {len(data)} bytes ends inside its points") from None
    return t0_ns, _checked_reference(t_ns, values)
