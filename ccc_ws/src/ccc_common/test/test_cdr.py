# SPDX-License-Identifier: Apache-2.0
"""The struct-packed CDR of the stamped sample messages against rclpy's, both ways."""

import random

from geometry_msgs.msg import PointStamped, Vector3Stamped
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from ccc_common import messages
from ccc_common.cdr import decode_stamped_xyz, serialize, stamped_xyz, StampedXyzCdr


@pytest.mark.parametrize("build, cls", [
    (messages.point_stamped, PointStamped),
    (messages.vector3_stamped, Vector3Stamped),
])
def test_encode_and_decode_agree_with_rclpy(build, cls):
    rng = random.Random(11)
    for _ in range(300):
        ns = rng.randrange(2**31 * 1_000_000_000)
        frame = "".join(rng.choice("stage_/2") for _ in range(rng.randrange(0, 12)))
        x, y, z = (rng.uniform(-1e-3, 1e-3) for _ in range(3))
        msg = build(messages.stamp(ns), frame, x, y, z)
        ours = serialize(msg)
        assert deserialize_message(ours, cls) == msg
        assert stamped_xyz(ours) == (ns, x, y, z)
        assert stamped_xyz(serialize_message(msg)) == (ns, x, y, z)


def test_bytes_that_cannot_be_a_stamped_xyz_are_refused():
    good = serialize(messages.point_stamped(messages.stamp(5), "stage", 1.0, 2.0))
    for bad, why in [
        (good[:-1], "truncated"),
        (b"\x00\x00\x00\x00" + good[4:], "little-endian"),
        (good[:4] + good[4:12] + (10**6).to_bytes(4, "little") + good[16:], "truncated"),
        (b"", "little-endian"),
    ]:
        with pytest.raises(ValueError, match=why):
            stamped_xyz(bad)


@pytest.mark.parametrize("cls, build", [
    (PointStamped, messages.point_stamped),
    (Vector3Stamped, messages.vector3_stamped),
])
def test_the_hot_paths_bytes_are_the_typed_messages_through_cdr(cls, build):
    """What the driver and the controller publish, and how they read it, equal the typed path."""
    rng = random.Random(18)
    for length in range(0, 17):  # every padding the frame_id's length can ask for
        frame = "".join(rng.choice("stage_/2ü") for _ in range(length))
        codec = StampedXyzCdr(frame)
        for _ in range(20):
            ns = rng.randrange(2**31 * 1_000_000_000)
            x, y, z = (rng.uniform(-1e-3, 1e-3) for _ in range(3))
            typed = build(messages.stamp(ns), frame, x, y, z)
            ours = codec.pack(ns, x, y, z)
            assert ours == serialize(typed)  # byte for byte, padding zero
            assert deserialize_message(ours, cls) == typed  # what every ROS tool reads
            rclpy_bytes = serialize_message(typed)  # a typed publisher's (padding undefined)
            assert decode_stamped_xyz(rclpy_bytes, cls) == (ns, frame, x, y, z)
            assert decode_stamped_xyz(ours, cls) == (ns, frame, x, y, z)


def test_a_layout_the_fast_reader_refuses_is_read_by_rclpy_or_refused_in_one_line():
    typed = messages.vector3_stamped(messages.stamp(7_000_000_001), "stage", 1.5, -2.5, 0.25)
    little = serialize_message(typed)
    # the same message in big-endian CDR (encapsulation 00 00), as another DDS vendor may send
    import struct
    frame = b"stage\0"
    body = struct.pack(">iII", 7, 1, len(frame)) + frame
    body += b"\0" * (-len(body) % 8) + struct.pack(">3d", 1.5, -2.5, 0.25)
    big = b"\x00\x00\x00\x00" + body
    assert deserialize_message(big, Vector3Stamped) == typed
    assert decode_stamped_xyz(big, Vector3Stamped) == (7_000_000_001, "stage", 1.5, -2.5, 0.25)
    with pytest.raises(ValueError, match="truncated"):
        decode_stamped_xyz(little[:-3], Vector3Stamped)
    with pytest.raises(ValueError):
        decode_stamped_xyz(b"\x00\x01\x00\x00\xff\xff", Vector3Stamped)
