# SPDX-License-Identifier: Apache-2.0
"""The intra-process bus with publishers of bytes and of objects, subscribers raw and typed."""

from __future__ import annotations

from collections import deque

from geometry_msgs.msg import PointStamped
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message

from ccc_common import messages
from ccc_common.cdr import StampedXyzCdr
from ccc_common.intra_process import IntraProcessBus


class FakeNode:
    """The two node calls the bus makes; the DDS subscription's callback is kept to call."""

    def __init__(self) -> None:
        self.dds_callbacks: list = []

    def resolve_topic_name(self, topic: str) -> str:
        return "/" + topic

    def create_subscription(self, msg_type, topic, callback, qos, raw=False):
        self.dds_callbacks.append(callback)
        return object()


def sample(k: int) -> tuple[bytes, PointStamped]:
    ns, x, y = 1_000_000 * k, 1e-6 * k, -2e-6 * k
    return (StampedXyzCdr("stage").pack(ns, x, y),
            messages.point_stamped(messages.stamp(ns), "stage", x, y))


def test_each_local_subscriber_gets_what_it_asked_for_whatever_was_published() -> None:
    bus, node = IntraProcessBus(), FakeNode()
    raw, typed = [], []
    bus.create_subscription(node, PointStamped, "stage/position", raw.append, QoSProfile(depth=10),
                            raw=True)
    bus.create_subscription(node, PointStamped, "stage/position", typed.append,
                            QoSProfile(depth=10))
    data, msg = sample(3)
    for published in (data, msg):
        for subscriber in bus.local_subscribers("/stage/position"):
            bus.enqueue(subscriber, published)
    bus.drain()
    assert raw == [data, data] and typed == [msg, msg]


def test_dds_copies_of_what_this_process_sent_are_recognised_in_every_form() -> None:
    bus = IntraProcessBus()
    data, msg = sample(5)
    other_data, other_msg = sample(6)
    # sent as bytes: the copy arrives as the same bytes (raw) or decoded (typed)
    for arriving in (data, msg):
        assert bus._is_local_copy(deque([data]), arriving, PointStamped)
    # sent as an object: its raw copy has rmw's padding, compared decoded
    assert bus._is_local_copy(deque([msg]), serialize_message(msg), PointStamped)
    assert bus._is_local_copy(deque([msg]), msg, PointStamped)
    # another process's sample is delivered
    for arriving in (other_data, other_msg):
        assert not bus._is_local_copy(deque([data, msg]), arriving, PointStamped)
    assert bus.dropped_copies == 4
