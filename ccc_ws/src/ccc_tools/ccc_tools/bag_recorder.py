# SPDX-License-Identifier: Apache-2.0
"""
``bag_recorder``: record ROS 2 topics to a rosbag2 bag (MCAP, metadata version 9) without rosbag2.

For machines that have the rclpy wheels but no rosbag2 (``ros2 bag record`` is the tool of a full
install and writes the same format). The node subscribes to every wanted topic as soon as a
publisher of it appears, with a QoS compatible with all its publishers (reliable and
transient-local when all of them offer it, so latched topics are captured), takes the messages
serialized (``raw=True``: nothing is decoded or re-encoded) and appends them, stamped with the
node clock's time of reception, to :class:`ccc_tools.bagio.BagWriter`. Chunks are flushed to the
file when they reach ``max_cache_size`` bytes or are ``flush_period`` old; SIGINT/SIGTERM close the
bag (summary, footer, metadata.yaml); after SIGKILL every flushed chunk stays readable with
:class:`ccc_tools.bagio.BagReader` (there is no metadata.yaml then: ``ccc_reindex`` adds it, see
docs/recording.md). When the bag cannot be written (disk full, I/O error) the recorder stops
recording with one error line (the file, the bytes and messages on disk, what to do), keeps what
was flushed readable, and ``main`` exits with status 2.

Parameters: output (bag folder, read-only), topics (string array), storage ("mcap"),
max_cache_size (bytes), flush_period (s), discovery_period (s).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import importlib
from pathlib import Path
import signal
import sys
import time
from typing import Any, Optional

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.topic_endpoint_info import TopicEndpointInfo
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from ccc_common import topics
from ccc_common.intra_process import create_subscription, IntraProcessBus
from ccc_common.node_main import run
from ccc_common.parameter_table import ParameterSpec, ParameterTable
from ccc_common.ros_parameters import declare_table
from ccc_tools.bagio import (
    BagWriteError,
    BagWriter,
    DEFAULT_CHUNK_SIZE,
    DEFAULT_FLUSH_PERIOD,
    MAX_CHUNK_SIZE,
)

NODE_NAME = "bag_recorder"
TABLE: ParameterTable = (
    ParameterSpec(
        "output",
        "",
        "bag folder to create (must not exist); empty: ccc_bag_<date>-<time> in the "
        "working directory",
        read_only=True,
    ),
    ParameterSpec(
        "topics",
        topics.RECORDED,
        "topics to record (relative names resolve in the recorder's "
        "namespace); each is subscribed once a publisher appears",
        read_only=True,
    ),
    ParameterSpec(
        "storage",
        "mcap",
        "storage plugin: mcap (the only one this recorder writes)",
        choices=("mcap",),
        read_only=True,
    ),
    ParameterSpec(
        "max_cache_size",
        DEFAULT_CHUNK_SIZE,
        "bytes of messages held in memory before they are written and flushed as one MCAP chunk",
        unit="B",
        low=1,
        high=MAX_CHUNK_SIZE,
        read_only=True,
    ),
    ParameterSpec(
        "flush_period",
        DEFAULT_FLUSH_PERIOD,
        "longest time a received message stays in memory before "
        "its chunk is flushed; bounds what a SIGKILL loses",
        unit="s",
        low=0.01,
        high=60.0,
        read_only=True,
    ),
    ParameterSpec(
        "discovery_period",
        0.2,
        "how often the graph is searched for publishers of topics not yet subscribed",
        unit="s",
        low=0.01,
        high=10.0,
        read_only=True,
    ),
)
# Subscriber queue: 1 s of messages at the 1 kHz control rate, and more than any latched history
# (/ccc/reference keeps 256 chunks), so neither a slow callback nor a late join loses a sample.
SUBSCRIPTION_DEPTH = 1000
_NS_PER_S = 1_000_000_000
#: exit status of ``bag_recorder`` when the bag could not be written (1: bad parameters)
EXIT_WRITE_FAILED = 2


def _qos_time(nanoseconds: int) -> QosTime:
    """
    Rmw duration (ns) -> (sec, nsec), as rosbag2 writes it.

    Infinite is 2^63 - 1 ns = 9223372036 s 854775807 ns.
    """
    return QosTime(nanoseconds // _NS_PER_S, nanoseconds % _NS_PER_S)


def offered_qos(profile: QoSProfile) -> Qos:
    """A publisher's offered QoS as metadata.yaml records it (enum values are rmw's in both)."""
    return Qos(
        history=QosHistory(int(profile.history)),
        depth=int(profile.depth),
        reliability=QosReliability(int(profile.reliability)),
        durability=QosDurability(int(profile.durability)),
        deadline=_qos_time(profile.deadline.nanoseconds),
        lifespan=_qos_time(profile.lifespan.nanoseconds),
        liveliness=QosLiveliness(int(profile.liveliness)),
        liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def subscription_qos(publishers: Sequence[TopicEndpointInfo]) -> QoSProfile:
    """
    The strongest QoS every publisher can serve (what rosbag2's recorder requests).

    Reliable if all offer reliable, else best effort; transient-local if all offer it, else
    volatile.
    """
    reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
    latched = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
    return QoSProfile(
        # keep-all: a recorder that falls behind for a moment loses nothing from its own history
        history=HistoryPolicy.KEEP_ALL,
        depth=SUBSCRIPTION_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def message_class(msgtype: str) -> Any:
    """
    ``pkg/msg/Type`` -> the generated Python class.

    Only what create_subscription needs for its type support.
    """
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def default_output() -> str:
    return time.strftime("ccc_bag_%Y_%m_%d-%H_%M_%S")


class BagRecorder(Node):
    """Records the ``topics`` parameter's topics to the bag folder ``output``."""

    def __init__(
        self,
        intra_process: Optional[IntraProcessBus] = None,
        on_failure: Optional[Callable[[], None]] = None,
        **node_options: Any,
    ) -> None:
        """
        ``intra_process``: the container's bus when composed; ``node_options`` go to Node.

        ``on_failure``: called once when the bag cannot be written any more (standalone: ends the
        spin); :attr:`failure` then holds the error line.
        """
        super().__init__(NODE_NAME, **node_options)
        self._bus = intra_process
        self._on_failure = on_failure
        self.failure: Optional[str] = None
        declared = declare_table(self, TABLE)
        output = declared["output"] or default_output()
        # relative names resolve in the recorder's namespace, as the suite's own topics do
        self._wanted: tuple[str, ...] = tuple(
            self.resolve_topic_name(topic) for topic in declared["topics"]
        )
        flush_period = float(declared["flush_period"])
        self._bag: Optional[BagWriter] = BagWriter(
            Path(output),
            chunk_size=int(declared["max_cache_size"]),
            flush_period=flush_period,
            storage=str(declared["storage"]),
        )
        self._recorded: dict[str, Any] = {}
        self._skipped: set[str] = set()
        self._last_logged_on_disk = 0
        try:
            self._discover()
            self._discovery_timer = self.create_timer(
                float(declared["discovery_period"]), self._discover
            )
            self._flush_timer = self.create_timer(flush_period / 2.0, self._flush_if_due)
            self.get_logger().info(f"recording to {self._bag.folder}: {', '.join(self._wanted)}")
        except BaseException:
            # Ctrl-C during start-up interrupts this constructor: the folder is on disk already,
            # so leave it a readable (empty) bag rather than one without metadata.yaml
            self.close_bag()
            raise

    def _discover(self) -> None:
        bag = self._bag
        if bag is None:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic not in self._wanted or topic in self._recorded or topic in self._skipped:
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                # only subscribers so far: their QoS says nothing about what will be offered
                continue
            msgtype = types[0]
            if len(types) > 1:
                self.get_logger().warning(
                    f"{topic} is published with several types {types}; recording {msgtype}"
                )
            try:
                cls = message_class(msgtype)
            except (ImportError, AttributeError, ValueError) as error:
                self.get_logger().error(
                    f"not recording {topic}: no Python type support for {msgtype} ({error})"
                )
                self._skipped.add(topic)
                continue
            type_hash = str(publishers[0].topic_type_hash)
            try:
                bag.add_topic(
                    topic,
                    msgtype,
                    type_hash=type_hash if type_hash.startswith("RIHS01_") else "",
                    offered_qos=[offered_qos(p.qos_profile) for p in publishers],
                )
            except ValueError as error:
                self.get_logger().error(f"not recording {topic}: {error}")
                self._skipped.add(topic)
                continue
            qos = subscription_qos(publishers)
            self._recorded[topic] = create_subscription(
                self, self._bus, cls, topic, self._receiver(topic), qos, raw=True
            )
            self.get_logger().info(
                f"subscribed {topic} [{msgtype}] "
                f"{qos.reliability.name.lower()}/{qos.durability.name.lower()}"
            )

    def _receiver(self, topic: str) -> Any:
        def receive(data: bytes) -> None:
            bag = self._bag
            if bag is None:
                return
            log_time_ns = self.get_clock().now().nanoseconds
            try:
                bag.write(topic, log_time_ns, data)
                if composed:
                    return
                # Take what else is queued on this topic here: a round trip through the executor
                # per message costs several times the write, and a recorder that falls behind by
                # more than a publisher's history depth loses messages. Not when composed: the
                # samples come over the intra-process bus, and a DDS message taken here would
                # skip the bus's check for this process's own copies.
                subscription = self._recorded[topic]
                for _ in range(SUBSCRIPTION_DEPTH):
                    with subscription.handle:
                        taken = subscription.handle.take_message(subscription.msg_type, True)
                    if taken is None:
                        break
                    bag.write(topic, log_time_ns, taken[0])
            except BagWriteError as error:
                self._write_failed(error)

        composed = self._bus is not None
        return receive

    def _flush_if_due(self) -> None:
        bag = self._bag
        if bag is None:
            return
        try:
            bag.flush_if_due()
        except BagWriteError as error:
            self._write_failed(error)
            return
        if bag.messages_on_disk != self._last_logged_on_disk:
            self._last_logged_on_disk = bag.messages_on_disk
            self.get_logger().debug(
                f"on disk: {bag.messages_on_disk} messages ({sum(bag.counts.values())} received)"
            )

    def _write_failed(self, error: BagWriteError, closing: bool = False) -> None:
        """Stop recording after a write error: one error line, then ``on_failure``."""
        self._bag = None  # the writer closed the file; the callbacks now drop what arrives
        self.failure = str(error)
        self._report(self.failure, error=True)
        if self._on_failure is not None and not closing:
            self._on_failure()

    def _report(self, line: str, error: bool = False) -> None:
        if self.context.ok():
            logger = self.get_logger()
            (logger.error if error else logger.info)(line)
        else:  # after SIGINT/SIGTERM the logger can no longer publish to /rosout
            prefix = f"[{NODE_NAME}] " + ("error: " if error else "")
            print(prefix + line, file=sys.stderr, flush=True)

    def close_bag(self) -> None:
        """Write the last chunk, the MCAP summary and metadata.yaml (idempotent)."""
        bag, self._bag = self._bag, None
        if bag is None:
            return
        try:
            bag.close()
        except BagWriteError as error:
            self._write_failed(error, closing=True)
            return
        counts = ", ".join(f"{topic} {count}" for topic, count in bag.counts.items()) or "no topic"
        self._report(f"closed {bag.folder}: {sum(bag.counts.values())} messages ({counts})")

    def release_resources(self) -> None:
        """Close the bag (idempotent)."""
        self.close_bag()

    def destroy_node(self) -> None:
        self.release_resources()
        super().destroy_node()


def _stop_spinning() -> None:
    # run() installs a SIGINT/SIGTERM handler that ends the spin loop between callbacks, so the
    # node is destroyed on a valid context, as after Ctrl-C
    signal.raise_signal(signal.SIGTERM)


def main(args: Optional[list[str]] = None) -> int:
    """
    Record until SIGINT/SIGTERM.

    Exit status 0; 1 for bad parameters; 2 (:data:`EXIT_WRITE_FAILED`) when the bag could not be
    written (disk full): one error line says what is on disk and what to do.
    """
    created: list[BagRecorder] = []

    def create() -> BagRecorder:
        node = BagRecorder(on_failure=_stop_spinning)
        created.append(node)
        return node

    code = run(create, args, name=NODE_NAME)
    if code == 0 and created and created[0].failure is not None:
        return EXIT_WRITE_FAILED
    return code


if __name__ == "__main__":
    sys.exit(main())
