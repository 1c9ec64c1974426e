# SPDX-License-Identifier: Apache-2.0
"""The struct-packed CDR of the stamped sample messages against rclpy's, both ways."""

import random

from geometry_msgs.msg import PointStamped, Vector3Stamped
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from ccc_common import messages
from ccc_common.cdr import serialize, stamped_xyz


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
