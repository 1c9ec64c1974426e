# SPDX-License-Identifier: Apache-2.0
"""
The slot-built sample messages equal rosidl's constructed ones, also through CDR.

Not compared as bytes: rmw leaves the CDR alignment padding uninitialised.
"""

import math
import random

from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.time import Time
from rosgraph_msgs.msg import Clock

from ccc_common import messages


def _constructed(cls, ns, frame, x, y, z):
    msg = cls()
    msg.header.stamp = Time(nanoseconds=ns).to_msg()
    msg.header.frame_id = frame
    field = msg.point if cls is PointStamped else msg.vector
    field.x, field.y, field.z = x, y, z
    return msg


def test_stamps_split_nanoseconds_as_rclpy_does():
    rng = random.Random(3)
    randoms = [rng.randrange(2**63) for _ in range(200)]
    for ns in [0, 1, 999_999_999, 1_000_000_000, 2**62, *randoms]:
        built = messages.stamp(ns)
        assert built == Time(nanoseconds=ns).to_msg()
        assert built.sec * 1_000_000_000 + built.nanosec == ns


def test_point_and_vector_messages_equal_the_constructed_ones_and_serialize_alike():
    rng = random.Random(7)
    builders = ((PointStamped, messages.point_stamped), (Vector3Stamped, messages.vector3_stamped))
    for cls, build in builders:
        for _ in range(100):
            ns = rng.randrange(2**31 * 1_000_000_000)  # int32 seconds
            x, y, z = (rng.uniform(-1e-4, 1e-4) for _ in range(3))
            frame = rng.choice(["stage", "", "stage_2/xy"])
            built = build(messages.stamp(ns), frame, x, y, z)
            expected = _constructed(cls, ns, frame, x, y, z)
            assert built == expected
            assert deserialize_message(serialize_message(built), cls) == expected


def test_built_messages_stay_ordinary_messages():
    msg = messages.vector3_stamped(messages.stamp(5), "stage", 1.0, 2.0)
    msg.vector.z = 3.0  # the setters work on a slot-built message
    msg.header.frame_id = "other"
    assert (msg.vector.z, msg.header.frame_id) == (3.0, "other")
    assert math.isclose(messages.point_stamped(messages.stamp(5), "s", 0.5, -0.5).point.y, -0.5)
    tick = messages.clock(messages.stamp(1_250_000_000))
    assert tick == Clock(clock=TimeMsg(sec=1, nanosec=250_000_000))
    assert deserialize_message(serialize_message(tick), Clock) == tick
