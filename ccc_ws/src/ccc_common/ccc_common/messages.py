# SPDX-License-Identifier: Apache-2.0
"""
The per-sample messages, built without rosidl's generated constructors.

A rosidl Python constructor checks its keyword arguments and builds every nested field through
its own constructor and type-checking setter: a ``Vector3Stamped`` with its stamp, frame and three
numbers costs about 10 us here, and a lockstep sample builds two to five such messages (the
position, the command, the error topics). These functions fill the generated classes' slots
(``_stamp``, ``_frame_id``, ``_x`` ...) directly, about 1 us each, giving objects equal to the
constructed ones (``test_messages.py`` compares them field by field and through serialization).
The slot layout is rosidl_generator_py's; ``_check_fields`` is set False, as the constructors set
it unless ``ROS_PYTHON_CHECK_FIELDS=1``. Only fixed-layout types are built this way; the caller
passes Python floats, ints and a str, as the setters would require.
"""

from __future__ import annotations

from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, PointStamped, Quaternion, Vector3, Vector3Stamped
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header

from ccc_common.stamps import NS_PER_S

_new = object.__new__


def stamp(ns: int) -> Time:
    """``builtin_interfaces/Time`` of integer nanoseconds (``Time(nanoseconds=ns).to_msg()``)."""
    msg = _new(Time)
    msg._check_fields = False
    msg._sec, msg._nanosec = divmod(ns, NS_PER_S)
    return msg


def duration(ns: int) -> Duration:
    """``builtin_interfaces/Duration`` of integer nanoseconds >= 0."""
    msg = _new(Duration)
    msg._check_fields = False
    msg._sec, msg._nanosec = divmod(ns, NS_PER_S)
    return msg


def vector3(x: float, y: float, z: float = 0.0) -> Vector3:
    msg = _new(Vector3)
    msg._check_fields = False
    msg._x, msg._y, msg._z = x, y, z
    return msg


def point(x: float, y: float, z: float = 0.0) -> Point:
    msg = _new(Point)
    msg._check_fields = False
    msg._x, msg._y, msg._z = x, y, z
    return msg


def quaternion(x: float, y: float, z: float, w: float) -> Quaternion:
    msg = _new(Quaternion)
    msg._check_fields = False
    msg._x, msg._y, msg._z, msg._w = x, y, z, w
    return msg


def header(stamp_msg: Time, frame_id: str) -> Header:
    msg = _new(Header)
    msg._check_fields = False
    msg._stamp = stamp_msg
    msg._frame_id = frame_id
    return msg


def point_stamped(
    stamp_msg: Time, frame_id: str, x: float, y: float, z: float = 0.0
) -> PointStamped:
    """``geometry_msgs/PointStamped`` (m)."""
    msg = _new(PointStamped)
    msg._check_fields = False
    msg._header = header(stamp_msg, frame_id)
    msg._point = point(x, y, z)
    return msg


def vector3_stamped(
    stamp_msg: Time, frame_id: str, x: float, y: float, z: float = 0.0
) -> Vector3Stamped:
    """``geometry_msgs/Vector3Stamped``."""
    msg = _new(Vector3Stamped)
    msg._check_fields = False
    msg._header = header(stamp_msg, frame_id)
    msg._vector = vector3(x, y, z)
    return msg


def clock(stamp_msg: Time) -> Clock:
    """``rosgraph_msgs/Clock``."""
    msg = _new(Clock)
    msg._check_fields = False
    msg._clock = stamp_msg
    return msg
