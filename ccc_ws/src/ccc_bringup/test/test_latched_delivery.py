# SPDX-License-Identifier: Apache-2.0
"""Latched (transient-local) messages reach a late subscriber even without executor events."""

import random
import time

import rclpy
from rclpy.node import Node
from std_msgs.msg import String

from ccc_common import qos
from ccc_common.node_main import latched_subscriptions, spin_nodes, take_unread

CHUNKS = 11  # a reference's chunks plus its description, as the trajectory publisher sends them


def test_unread_latched_messages_are_taken_and_handled():
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=random.randint(120, 230))
    try:
        publisher_node = Node("latched_publisher", context=context)
        publisher = publisher_node.create_publisher(String, "chunks", qos.REFERENCE)
        for index in range(CHUNKS):
            publisher.publish(String(data=str(index)))
        received: list[str] = []
        subscriber_node = Node("late_subscriber", context=context)
        subscriber_node.create_subscription(
            String, "chunks", lambda msg: received.append(msg.data), qos.REFERENCE
        )
        subscriber_node.create_subscription(String, "stream", lambda msg: None, qos.STREAM)
        assert [s.topic_name for s in latched_subscriptions([subscriber_node])] == ["/chunks"]
        # no executor has the subscriber: the burst waits in the reader, announced to nobody
        deadline = time.monotonic() + 5.0
        while len(received) < CHUNKS and time.monotonic() < deadline:
            take_unread(latched_subscriptions([subscriber_node]))
            time.sleep(0.05)
        assert received == [str(i) for i in range(CHUNKS)]
        assert take_unread(latched_subscriptions([subscriber_node])) == 0

        # and through spin_nodes a second late subscriber gets all of them once, in order
        again: list[str] = []
        second = Node("second_subscriber", context=context)
        second.create_subscription(
            String, "chunks", lambda msg: again.append(msg.data), qos.REFERENCE
        )
        deadline = time.monotonic() + 5.0
        spin_nodes(
            [second], until=lambda: len(again) >= CHUNKS or time.monotonic() > deadline
        )
        settle = time.monotonic() + 0.5
        spin_nodes([second], until=lambda: time.monotonic() > settle)
        assert again == [str(i) for i in range(CHUNKS)]
    finally:
        rclpy.try_shutdown(context=context)
