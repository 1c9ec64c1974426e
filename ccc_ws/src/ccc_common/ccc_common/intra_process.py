# SPDX-License-Identifier: Apache-2.0
"""
Intra-process delivery for nodes composed in one process (rclcpp's ``use_intra_process_comms``).

rclpy has no intra-process transport: a message between two nodes of one process is serialized,
handed through DDS and taken again, about 50-100 us of CPU per delivery here (docs/performance.md),
which is most of a lockstep step. Nodes composed by ``ccc_container`` share one
:class:`IntraProcessBus`; for the sample streams (volatile topics: positions, commands, errors)
a publisher hands the message object straight to the local subscribers' callbacks, queued and run
by the container's spin loop, and publishes to DDS only while a subscriber outside the process is
matched. Every node keeps its DDS endpoints, so the graph, ``ros2 topic echo``, a recorder in
another process and a sender from another process all see the topics as usual.

The one cost of that: when a local publisher also publishes to DDS (a remote subscriber exists),
the local subscribers' DDS subscriptions receive a second copy. rclpy exposes neither
``ignore_local_publications`` nor the publisher's GID, so such a copy is recognised by value
against the messages this process sent on that topic recently and dropped.

A publisher may publish message objects or their serialized bytes (the per-sample streams go as
:class:`ccc_common.cdr.StampedXyzCdr` bytes); each local subscriber gets what it asked for: bytes
when it is ``raw``, else the message object (deserialized once per delivery if bytes were sent).

Latched and transient-local topics (the path, the reference) stay on DDS only: they are rare, and
their late-joiner semantics are DDS's.
"""

from __future__ import annotations

from collections import defaultdict, deque
import math
import time
from typing import Any, Callable, Optional

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.serialization import deserialize_message

from ccc_common.cdr import serialize


def _as_bytes(msg: Any) -> bytes:
    return msg if isinstance(msg, bytes) else serialize(msg)


#: How long a publisher's matched-subscription count is reused before rmw is asked again (s).
SUBSCRIPTION_COUNT_PERIOD_S = 0.05

#: Messages remembered per local DDS subscription to recognise their DDS copies: the depth of the
#: stream QoS (1 s at 1 kHz), so a copy the subscription's history still holds is still known.
SENT_MEMORY = 1000


class _LocalSubscriber:
    __slots__ = ("callback", "keep_latest", "queued")

    def __init__(self, callback: Callable[[Any], None], keep_latest: bool) -> None:
        self.callback = callback
        self.keep_latest = keep_latest
        self.queued: Optional[list[Any]] = None  # the pending delivery of a depth-1 subscriber


class IntraProcessBus:
    """The shared in-process queue of one container (see the module docstring)."""

    def __init__(self) -> None:
        self._subscribers: dict[str, list[_LocalSubscriber]] = defaultdict(list)
        self._dds_subscriptions: dict[str, int] = defaultdict(int)
        # per local DDS subscription: what this process published on its topic that its DDS
        # copy may still bring
        self._sent: dict[str, list[deque[Any]]] = defaultdict(list)
        self._queue: deque[list[Any]] = deque()
        self.delivered = 0
        self.dropped_copies = 0

    # endpoints ------------------------------------------------------------------------------
    def create_publisher(
        self, node: Node, msg_type: Any, topic: str, qos: QoSProfile
    ) -> IntraProcessPublisher:
        return IntraProcessPublisher(self, node.create_publisher(msg_type, topic, qos))

    def create_subscription(
        self,
        node: Node,
        msg_type: Any,
        topic: str,
        callback: Callable[[Any], None],
        qos: QoSProfile,
        raw: bool = False,
    ) -> Any:
        """
        Subscribe locally and over DDS; return the DDS subscription.

        ``raw`` subscribers (a recorder) get the serialized bytes on both paths.
        """
        name = node.resolve_topic_name(topic)
        if raw:
            def local(msg: Any) -> None:
                callback(_as_bytes(msg))
        else:
            def local(msg: Any) -> None:
                callback(deserialize_message(msg, msg_type) if isinstance(msg, bytes) else msg)
        keep_latest = qos.depth <= 1
        self._subscribers[name].append(_LocalSubscriber(local, keep_latest))
        self._dds_subscriptions[name] += 1
        sent: deque[Any] = deque(maxlen=SENT_MEMORY)
        self._sent[name].append(sent)

        def from_dds(msg: Any) -> None:
            if not sent or not self._is_local_copy(sent, msg, msg_type):
                callback(msg)

        return node.create_subscription(msg_type, topic, from_dds, qos, raw=raw)

    def local_subscribers(self, topic: str) -> list[_LocalSubscriber]:
        return self._subscribers[topic]

    def dds_subscriptions(self, topic: str) -> int:
        return self._dds_subscriptions[topic]

    # delivery -------------------------------------------------------------------------------
    def enqueue(self, subscriber: _LocalSubscriber, msg: Any) -> None:
        if subscriber.keep_latest and subscriber.queued is not None:
            subscriber.queued[1] = msg  # best effort, depth 1: only the newest is wanted
            return
        entry = [subscriber, msg]
        if subscriber.keep_latest:
            subscriber.queued = entry
        self._queue.append(entry)
        self.delivered += 1

    def remember_sent(self, topic: str, msg: Any) -> None:
        for sent in self._sent[topic]:
            sent.append(msg)

    def _is_local_copy(self, sent: deque[Any], msg: Any, msg_type: Any) -> bool:
        """
        Whether ``msg`` (from DDS: bytes if the subscription is raw) is one this process sent.

        Bytes published as bytes arrive as they were sent. A message object published by rclpy
        is compared decoded, since rmw leaves its CDR padding bytes uninitialised; an object
        that arrives for bytes sent is compared as :func:`serialize` writes it (zero padding,
        as the sent bytes have).
        """
        decoded: Any = None
        encoded: Optional[bytes] = None
        # copies arrive in publication order, so the match is almost always the oldest entry
        for index, candidate in enumerate(sent):
            if isinstance(candidate, bytes) == isinstance(msg, bytes):
                same = candidate == msg
            elif isinstance(msg, bytes):
                if decoded is None:
                    decoded = deserialize_message(msg, msg_type)
                same = candidate == decoded
            else:
                if encoded is None:
                    encoded = serialize(msg)
                same = candidate == encoded
            if same:
                for _ in range(index + 1):
                    sent.popleft()
                self.dropped_copies += 1
                return True
        return False

    def pending(self) -> bool:
        return bool(self._queue)

    def drain(self, budget_s: float = 0.002) -> int:
        """
        Run queued callbacks for up to ``budget_s`` of wall time; return how many ran.

        Bounded, so a lockstep loop that keeps refilling the queue still lets the executor serve
        parameter services, timers and DDS subscriptions between slices.
        """
        end = time.perf_counter() + budget_s
        count = 0
        queue = self._queue
        while queue:
            entry = queue.popleft()
            subscriber = entry[0]
            if subscriber.queued is entry:
                subscriber.queued = None
            subscriber.callback(entry[1])
            count += 1
            if not count & 15 and time.perf_counter() > end:
                break
        return count


class CachedSubscriptionCount:
    """
    ``publisher.get_subscription_count()``, asked of rmw at most every ``period_s``.

    The per-sample topics check for subscribers on every sample (no message is built for a topic
    nobody reads); each ask is a call into rmw, about 2 us here, and a sample asks up to six
    times. Matching takes DDS discovery's tens of milliseconds anyway, so a subscriber that joins
    mid-run is seen at most ``period_s`` later; the first call always asks.
    """

    __slots__ = ("_ask", "_period_s", "_count", "_next_ask")

    def __init__(self, ask: Callable[[], int], period_s: float = SUBSCRIPTION_COUNT_PERIOD_S):
        self._ask = ask
        self._period_s = period_s
        self._count = 0
        self._next_ask = -math.inf

    def __call__(self) -> int:
        now = time.monotonic()
        if now >= self._next_ask:
            self._count = self._ask()
            self._next_ask = now + self._period_s
        return self._count


def subscription_count(publisher: Any) -> CachedSubscriptionCount:
    """A :class:`CachedSubscriptionCount` of an rclpy or intra-process publisher."""
    return CachedSubscriptionCount(publisher.get_subscription_count)


class IntraProcessPublisher:
    """A publisher that delivers locally first and to DDS only when someone outside listens."""

    def __init__(self, bus: IntraProcessBus, dds_publisher: Any) -> None:
        self._bus = bus
        self._dds = dds_publisher
        self.topic_name: str = dds_publisher.topic_name
        self._local = bus.local_subscribers(self.topic_name)  # the bus's list: sees later joins
        self._remote = CachedSubscriptionCount(self.remote_subscription_count)

    def remote_subscription_count(self) -> int:
        """Matched DDS subscriptions not of this process's local subscribers."""
        total = self._dds.get_subscription_count()
        return max(0, total - self._bus.dds_subscriptions(self.topic_name))

    def get_subscription_count(self) -> int:
        return len(self._local) + self.remote_subscription_count()

    def publish(self, msg: Any) -> None:
        for subscriber in self._local:
            self._bus.enqueue(subscriber, msg)
        if self._local:
            if self._remote():
                self._bus.remember_sent(self.topic_name, msg)
                self._dds.publish(msg)
        else:
            self._dds.publish(msg)

    def destroy(self) -> None:
        self._dds.destroy()


def create_publisher(
    node: Node, bus: Optional[IntraProcessBus], msg_type: Any, topic: str, qos: QoSProfile
) -> Any:
    """A stream publisher: intra-process when composed with a bus, else a plain rclpy one."""
    if bus is None or qos.durability == DurabilityPolicy.TRANSIENT_LOCAL:
        return node.create_publisher(msg_type, topic, qos)
    return bus.create_publisher(node, msg_type, topic, qos)


def create_subscription(
    node: Node,
    bus: Optional[IntraProcessBus],
    msg_type: Any,
    topic: str,
    callback: Callable[[Any], None],
    qos: QoSProfile,
    raw: bool = False,
) -> Any:
    """A stream subscription: also intra-process when composed with a bus."""
    if bus is None or qos.durability == DurabilityPolicy.TRANSIENT_LOCAL:
        return node.create_subscription(msg_type, topic, callback, qos, raw=raw)
    return bus.create_subscription(node, msg_type, topic, callback, qos, raw=raw)
