# SPDX-License-Identifier: Apache-2.0
"""
bag_recorder.

QoS adaptation, no loss at 1 kHz, clean close on SIGINT/SIGTERM, readable bag after SIGKILL.

The process tests start a real publisher and the real recorder as separate processes on a private
ROS_DOMAIN_ID restricted to localhost.
"""

from __future__ import annotations

import os
from pathlib import Path
import random
import re
import signal
import subprocess
import sys
import threading
import time
from typing import Iterator, Optional

import pytest

pytest.importorskip("rclpy")

from rclpy.duration import Duration  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.topic_endpoint_info import TopicEndpointInfo  # noqa: E402
from rosbags.interfaces import QosDurability, QosHistory, QosReliability, QosTime  # noqa: E402
import yaml  # noqa: E402

from ccc_tools.bag_recorder import offered_qos, SUBSCRIPTION_DEPTH, subscription_qos  # noqa: E402
from ccc_tools.bagio import BagReader  # noqa: E402

CONTROL_RATE_TOPICS = (
    "/stage/position",
    "/ccc/setpoint",
    "/stage/command",
    "/ccc/tracking_error",
    "/ccc/contour_error",
)
INFINITE = QosTime(9223372036, 854775807)  # 2^63 - 1 ns, as rosbag2 writes an infinite duration

PUBLISHER = r"""
import json, sys, time
import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import PointStamped, Vector3Stamped
from std_msgs.msg import String

rate, seconds, topics = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3].split(",")
rclpy.init()
node = Node("ccc_test_publisher")
latched = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
description = node.create_publisher(String, "/ccc/path_description", latched)
# before any recorder is there
description.publish(String(data=json.dumps({"format": "ccc_path/1"})))
point_topics = ("/stage/position", "/ccc/setpoint")
publishers = [
    node.create_publisher(PointStamped if t in point_topics else Vector3Stamped, t, 100)
    for t in topics
]
deadline = time.monotonic() + 15.0
while any(p.get_subscription_count() == 0 for p in publishers + [description]):
    if time.monotonic() > deadline:
        sys.exit("no recorder subscribed within 15 s")
    time.sleep(0.01)
count = int(round(rate * seconds))
start = time.monotonic()
for k in range(count):
    delay = start + k / rate - time.monotonic()
    if delay > 0.0:
        time.sleep(delay)
    stamp = node.get_clock().now().to_msg()
    for publisher in publishers:
        message = publisher.msg_type()
        message.header.stamp = stamp
        message.header.frame_id = "stage"
        publisher.publish(message)
acked = all(p.wait_for_all_acked(Duration(seconds=10.0)) for p in publishers)
elapsed = time.monotonic() - start
print(f"published {count} per topic in {elapsed:.3f} s, acked {acked}", flush=True)
node.destroy_node()
rclpy.shutdown()
"""


class Process:
    """A child process whose merged stdout/stderr lines are collected by a thread."""

    def __init__(self, args: list[str], env: dict[str, str]) -> None:
        self.popen = subprocess.Popen(
            args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_for(self, pattern: str, timeout: float) -> re.Match[str]:
        deadline = time.monotonic() + timeout
        seen = 0
        while time.monotonic() < deadline:
            for line in self.lines[seen:]:
                if match := re.search(pattern, line):
                    return match
            seen = len(self.lines)
            if self.popen.poll() is not None and seen == len(self.lines):
                self._reader.join(1.0)
                if not any(re.search(pattern, line) for line in self.lines):
                    break
            time.sleep(0.02)
        raise AssertionError(
            f"no line matching {pattern!r} within {timeout} s; output:\n" + "\n".join(self.lines)
        )

    def stop(self, sig: signal.Signals, timeout: float = 10.0) -> int:
        self.popen.send_signal(sig)
        code = self.popen.wait(timeout)
        self._reader.join(2.0)
        return code

    def kill(self) -> None:
        if self.popen.poll() is None:
            self.popen.kill()
            self.popen.wait(5.0)


@pytest.fixture
def ros_env() -> dict[str, str]:
    return dict(
        os.environ,
        ROS_DOMAIN_ID=str(random.randint(100, 200)),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        PYTHONUNBUFFERED="1",
        PYTHONPATH=os.pathsep.join(p for p in sys.path if p),
    )


@pytest.fixture
def processes() -> Iterator[list[Process]]:
    started: list[Process] = []
    yield started
    for process in started:
        process.kill()


def start_recorder(
    processes: list[Process], env: dict[str, str], bag: Path, *extra: str
) -> Process:
    recorder = Process(
        [
            sys.executable,
            "-m",
            "ccc_tools.bag_recorder",
            "--ros-args",
            "-p",
            f"output:={bag}",
            "-p",
            "flush_period:=0.5",
            *extra,
            "--log-level",
            "bag_recorder:=debug",
        ],
        env,
    )
    processes.append(recorder)
    return recorder


def start_publisher(
    processes: list[Process],
    env: dict[str, str],
    tmp_path: Path,
    rate: float,
    seconds: float,
    topics: tuple[str, ...],
) -> Process:
    script = tmp_path / "publisher.py"
    script.write_text(PUBLISHER)
    publisher = Process(
        [sys.executable, str(script), str(rate), str(seconds), ",".join(topics)], env
    )
    processes.append(publisher)
    return publisher


def wait_until_all_on_disk(
    recorder: Process, publisher: Process, per_topic: int, topics: int, timeout: float
) -> int:
    publisher.wait_for(rf"published {per_topic} per topic .* acked True", timeout)
    total = per_topic * topics + 1  # + the latched path description
    recorder.wait_for(rf"on disk: {total} messages \({total} received\)", 5.0)
    return total


def endpoint(reliability: ReliabilityPolicy, durability: DurabilityPolicy) -> TopicEndpointInfo:
    profile = QoSProfile(
        history=HistoryPolicy.UNKNOWN,
        depth=0,
        reliability=reliability,
        durability=durability,
        deadline=Duration(nanoseconds=2**63 - 1),
        lifespan=Duration(seconds=10),
    )
    return TopicEndpointInfo(qos_profile=profile)


def test_subscription_takes_the_strongest_qos_all_publishers_offer() -> None:
    latched = endpoint(ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
    reliable = endpoint(ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
    best_effort = endpoint(ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)
    qos = subscription_qos([latched])
    assert (qos.reliability, qos.durability) == (
        ReliabilityPolicy.RELIABLE,
        DurabilityPolicy.TRANSIENT_LOCAL,
    )
    assert (qos.history, qos.depth) == (HistoryPolicy.KEEP_ALL, SUBSCRIPTION_DEPTH)
    qos = subscription_qos([latched, reliable])
    assert (qos.reliability, qos.durability) == (
        ReliabilityPolicy.RELIABLE,
        DurabilityPolicy.VOLATILE,
    )
    qos = subscription_qos([latched, best_effort])
    assert (qos.reliability, qos.durability) == (
        ReliabilityPolicy.BEST_EFFORT,
        DurabilityPolicy.VOLATILE,
    )


def test_offered_qos_is_recorded_the_way_rosbag2_writes_it() -> None:
    qos = offered_qos(
        endpoint(ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL).qos_profile
    )
    assert (qos.history, qos.depth) == (QosHistory.UNKNOWN, 0)
    assert (qos.reliability, qos.durability) == (
        QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL,
    )
    assert qos.deadline == INFINITE
    assert qos.lifespan == QosTime(10, 0)


@pytest.mark.ros
def test_no_message_lost_at_1khz_and_sigint_closes_the_bag(
    tmp_path: Path, ros_env: dict[str, str], processes: list[Process]
) -> None:
    bag = tmp_path / "run"
    recorder = start_recorder(processes, ros_env, bag)
    recorder.wait_for("recording to", 10.0)
    assert not any("subscribed" in line for line in recorder.lines)
    # Every topic appears after the recorder started; the description is published once, at once,
    # before the recorder can have subscribed: only transient-local delivery brings it.
    publisher = start_publisher(processes, ros_env, tmp_path, 1000.0, 3.0, CONTROL_RATE_TOPICS)
    total = wait_until_all_on_disk(recorder, publisher, 3000, len(CONTROL_RATE_TOPICS), 20.0)
    assert recorder.stop(signal.SIGINT) == 0

    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (metadata["version"], metadata["storage_identifier"], metadata["message_count"]) == (
        9,
        "mcap",
        total,
    )
    topics = {t["topic_metadata"]["name"]: t for t in metadata["topics_with_message_count"]}
    assert {name: t["message_count"] for name, t in topics.items()} == {
        **dict.fromkeys(CONTROL_RATE_TOPICS, 3000),
        "/ccc/path_description": 1,
    }
    latched_qos = topics["/ccc/path_description"]["topic_metadata"]["offered_qos_profiles"][0]
    assert (latched_qos["reliability"], latched_qos["durability"]) == (
        "reliable",
        "transient_local",
    )
    assert all(
        t["topic_metadata"]["type_description_hash"].startswith("RIHS01_") for t in topics.values()
    )
    with BagReader(bag) as reader:
        stamps = [
            message.header.stamp.sec * 10**9 + message.header.stamp.nanosec
            for _, message in reader.messages(["/stage/position"])
        ]
    assert len(stamps) == 3000
    assert all(b > a for a, b in zip(stamps, stamps[1:]))  # every sample once, in order


@pytest.mark.ros
def test_sigterm_closes_the_bag_cleanly(
    tmp_path: Path, ros_env: dict[str, str], processes: list[Process]
) -> None:
    bag = tmp_path / "run"
    publisher = start_publisher(processes, ros_env, tmp_path, 1000.0, 0.5, ("/stage/position",))
    recorder = start_recorder(processes, ros_env, bag)
    total = wait_until_all_on_disk(recorder, publisher, 500, 1, 20.0)
    assert recorder.stop(signal.SIGTERM) == 0
    assert recorder.wait_for(rf"closed {re.escape(str(bag))}: {total} messages", 1.0)
    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert metadata["message_count"] == total
    with BagReader(bag) as reader:
        assert reader.info.message_count == total
        assert reader.info.notes == ("metadata.yaml version 9",)


@pytest.mark.ros
def test_sigkill_leaves_every_flushed_chunk_readable(
    tmp_path: Path, ros_env: dict[str, str], processes: list[Process]
) -> None:
    bag = tmp_path / "run"
    publisher = start_publisher(processes, ros_env, tmp_path, 1000.0, 1.0, ("/stage/position",))
    recorder = start_recorder(processes, ros_env, bag)
    flushed = wait_until_all_on_disk(recorder, publisher, 1000, 1, 20.0)
    assert recorder.stop(signal.SIGKILL) == -signal.SIGKILL
    assert not (bag / "metadata.yaml").exists()
    for opened in (bag, bag / "run.mcap"):
        with BagReader(opened) as reader:
            assert reader.info.message_count == flushed
            assert (
                sum(1 for _ in reader.messages(["/stage/position", "/ccc/path_description"]))
                == flushed
            )
            assert any("no MCAP summary/footer" in note for note in reader.info.notes)


@pytest.mark.ros
def test_existing_output_folder_is_refused_with_one_line(
    tmp_path: Path, ros_env: dict[str, str], processes: list[Process]
) -> None:
    recorder = start_recorder(processes, ros_env, tmp_path)
    code: Optional[int] = recorder.popen.wait(20.0)
    recorder._reader.join(2.0)
    assert code == 1
    assert recorder.lines == [
        f"bag_recorder: cannot create bag {tmp_path}: it exists already; "
        "choose a new output folder"
    ]


@pytest.mark.ros
def test_ctrl_c_in_the_recorders_start_up_leaves_a_readable_empty_bag(
    tmp_path: Path, ros_env: dict[str, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """SIGINT during start-up interrupts the constructor; the bag folder it made gets metadata."""
    import rclpy
    from rclpy.parameter import Parameter

    from ccc_tools.bag_recorder import BagRecorder

    monkeypatch.setenv("ROS_DOMAIN_ID", ros_env["ROS_DOMAIN_ID"])
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    def interrupted(_self: BagRecorder) -> None:
        raise KeyboardInterrupt  # what node_main's start-up signal handler raises

    monkeypatch.setattr(BagRecorder, "_discover", interrupted)
    bag = tmp_path / "run"
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        with pytest.raises(KeyboardInterrupt):
            BagRecorder(
                context=context, parameter_overrides=[Parameter("output", value=str(bag))]
            )
    finally:
        rclpy.try_shutdown(context=context)
    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert metadata["message_count"] == 0
    with BagReader(bag) as reader:
        assert reader.info.message_count == 0
