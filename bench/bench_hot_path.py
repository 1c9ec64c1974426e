# SPDX-License-Identifier: Apache-2.0
"""
What one per-sample message costs to publish and to take, typed against raw CDR (issue 18).

The loop across processes sends each sample and each command through rclpy. Typed, a publish
converts the Python message into its C struct and rmw serializes that; a take deserializes into
a C struct and rosidl converts it into a Python object (``convert_to_py``). Raw, the driver and
the controller publish the bytes of :class:`ccc_common.cdr.StampedXyzCdr` and take bytes that
:func:`ccc_common.cdr.decode_stamped_xyz` reads. Measured in one process, on the calling
thread's CPU time (``time.thread_time``: DDS's own threads excluded, so another engineer's load
changes the figures little), best block of ``--blocks``:

- publish: building the message and ``Publisher.publish`` (a subscription of another process
  matched, so the message really goes out);
- take: ``take_message`` of a waiting message and reading stamp, frame and x, y from it.

    python bench/bench_hot_path.py [--count 900] [--blocks 7]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from typing import Any, Callable, Optional, Sequence

FRAME = "stage"


def best_us(run: Callable[[int], None], count: int, blocks: int) -> float:
    results = []
    for _ in range(blocks):
        start = time.thread_time()
        run(count)
        results.append((time.thread_time() - start) / count * 1e6)
    return min(results)


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--count", type=int, default=900)
    parser.add_argument("--blocks", type=int, default=7)
    parser.add_argument("--listen", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    import rclpy
    from geometry_msgs.msg import PointStamped
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    from ccc_common import messages, qos
    from ccc_common.cdr import decode_stamped_xyz, StampedXyzCdr

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # SIGTERM ends the listener
    node = Node("ccc_bench_hot_path")
    if args.listen:  # the remote subscriber: matched, never spun (its reader takes the data)
        node.create_subscription(PointStamped, "bench/hot", lambda _m: None, qos.STREAM)
        time.sleep(3600)
        return 0
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    listener = subprocess.Popen([sys.executable, __file__, "--listen"], env=env)
    try:
        publisher = node.create_publisher(PointStamped, "bench/hot", qos.STREAM)
        deadline = time.monotonic() + 30
        while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        codec = StampedXyzCdr(FRAME)
        typed_sub = node.create_subscription(PointStamped, "bench/take_typed", lambda _m: None,
                                             qos.RECORD)
        raw_sub = node.create_subscription(PointStamped, "bench/take_raw", lambda _m: None,
                                           qos.RECORD, raw=True)
        feeders = {typed_sub: node.create_publisher(PointStamped, "bench/take_typed", qos.STREAM),
                   raw_sub: node.create_publisher(PointStamped, "bench/take_raw", qos.STREAM)}

        def publish_typed(n: int) -> None:
            for k in range(n):
                stamp = messages.stamp(k * 1_000_000)
                publisher.publish(messages.point_stamped(stamp, FRAME, 1e-6 * k, 2e-6))

        def publish_raw(n: int) -> None:
            for k in range(n):
                publisher.publish(codec.pack(k * 1_000_000, 1e-6 * k, 2e-6))

        def fill(subscription: Any, n: int) -> None:
            for k in range(n):
                feeders[subscription].publish(codec.pack(k * 1_000_000, 1e-6 * k, 2e-6))
            time.sleep(0.3)  # delivered into both readers' histories

        def take(subscription: Any, read: Callable[[Any], Any]) -> Callable[[int], None]:
            def run(n: int) -> None:
                handle = subscription.handle
                for _ in range(n):
                    with handle:
                        taken = handle.take_message(subscription.msg_type, subscription.raw)
                    if taken:
                        read(taken[0])
            return run

        def read_typed(msg: Any) -> Any:
            stamp = msg.header.stamp
            return stamp.sec, stamp.nanosec, msg.header.frame_id, msg.point.x, msg.point.y

        def read_raw(data: bytes) -> Any:
            return decode_stamped_xyz(data, PointStamped)

        results = {
            "publish, typed (build + publish)": best_us(publish_typed, args.count, args.blocks),
            "publish, raw CDR (pack + publish)": best_us(publish_raw, args.count, args.blocks),
        }
        for label, subscription, read in (("take, typed (take + read)", typed_sub, read_typed),
                                          ("take, raw CDR (take + decode)", raw_sub, read_raw)):
            blocks = []
            for _ in range(args.blocks):
                fill(subscription, min(args.count, 900))  # within the reader's keep-all depth
                blocks.append(best_us(take(subscription, read), min(args.count, 900), 1))
            results[label] = min(blocks)
    finally:
        listener.terminate()
        try:
            listener.wait(10)
        except subprocess.TimeoutExpired:
            listener.kill()
            listener.wait()
        node.destroy_node()
        rclpy.shutdown()
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for label, us in results.items():
        print(f"{label:40s} {us:7.2f} us per message")
    return 0


if __name__ == "__main__":
    sys.exit(main())
