# SPDX-License-Identifier: Apache-2.0
"""The suite composed in one ``ccc_container`` process, driven from another like the ros2 CLI."""

from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, Vector3Stamped
import numpy as np
import pytest

from ccc_bringup.launcher import container_command
from ccc_bringup.testing import start_process, wait_until
from ccc_common.qos import RECORD, STREAM
from ccc_paths.presets import build_preset, PresetParams
from ccc_tools import offline_experiment as experiment

pytestmark = pytest.mark.ros
RATE = 1000.0


def start_container(env, processes, *arguments: str) -> None:
    processes.append(
        start_process("ccc_container", container_command(list(arguments)), env, echo=False)
    )


def stamp_key(msg) -> int:
    return round((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9) * RATE)


def statuses(arrays, name: str) -> list[dict[str, str]]:
    return [
        {kv.key: kv.value for kv in status.values} | {"level": status.level}
        for array in list(arrays)
        for status in array.status
        if status.name == name
    ]


def test_a_composed_lockstep_run_reproduces_the_offline_experiment_and_serves_other_processes(
    ros,
):
    """
    Composed with intra-process delivery, seen from another process.

    The samples equal the offline core's to 0.01 nm, and this process (a subscriber outside the
    container, so every message also goes to DDS and comes back to the container's own DDS
    subscriptions) sees each sample and each command once: the container recognises its own
    DDS copies instead of answering them again.
    """
    env, client, processes = ros
    preset = "line_circle"
    path = build_preset(preset, PresetParams())
    positions = client.collect(PointStamped, "/stage/position", RECORD)
    commands = client.collect(Vector3Stamped, "/stage/command", RECORD)
    n = experiment.sample_count(path, RATE)
    start_container(
        env,
        processes,
        "--lockstep",
        "--set",
        f"stage_driver:duration:={path.duration}",
        "--set",
        "stage_driver:wait_for_subscribers:=2",  # the composed controller and this client
    )
    wait_until(lambda: len(positions) >= n, 120.0, f"{n} samples on /stage/position")
    wait_until(lambda: len(commands) >= n, 10.0, f"{n} commands on /stage/command")
    offline = experiment.run(preset, "pi+ccc", RATE, seed=0)
    by_stamp = {}
    for msg in positions:  # a retransmitted sample may appear twice: it must be identical
        xy = (msg.point.x, msg.point.y)
        assert by_stamp.setdefault(stamp_key(msg), xy) == xy
    assert sorted(by_stamp) == list(range(n))
    worst_nm = np.max(np.abs(np.array([by_stamp[k] for k in range(n)]) - offline.measured)) * 1e9
    assert worst_nm < 0.01, f"composed lockstep differs from offline by {worst_nm:.4f} nm"
    # answering the container's own DDS copies too would double the commands
    assert n <= len(commands) <= n + 3, f"{len(commands)} commands for {n} samples"
    assert len(positions) <= n + 3, f"{len(positions)} positions for {n} samples"


def test_composed_nodes_keep_their_names_parameters_and_topics(ros):
    """Parameters through each node's own services; a sender from outside still reaches it."""
    env, client, processes = ros
    arrays = client.collect(DiagnosticArray, "/diagnostics", 10)
    start_container(env, processes)
    wait_until(
        lambda: statuses(arrays, "/stage_driver: stage")
        and statuses(arrays, "/ccc_controller: law"),
        30.0,
        "/diagnostics from the composed driver and controller",
    )
    names = {name for name, _ in client.node.get_node_names_and_namespaces()}
    assert {"stage_driver", "ccc_controller", "trajectory_publisher"} <= names

    accepted = client.set_parameters("ccc_controller", {"kp_x": 2.0e3})
    assert accepted[0].successful, accepted[0].reason
    assert client.get_parameters("ccc_controller", ["kp_x"]) == {"kp_x": 2.0e3}
    refused = client.set_parameters("ccc_controller", {"kp_x": math.nan})
    assert not refused[0].successful and "kp_x" in refused[0].reason
    assert client.get_parameters("stage_driver", ["control_rate"]) == {"control_rate": RATE}

    # a command from another process goes through the driver's DDS subscription and its guard
    sender = client.node.create_publisher(Vector3Stamped, "/stage/command", STREAM)
    wait_until(lambda: sender.get_subscription_count() >= 1, 10.0, "the driver's subscription")
    bad = Vector3Stamped()
    bad.header.frame_id = "stage"
    bad.vector.x = math.nan
    for _ in range(20):
        sender.publish(bad)
    arrays.clear()
    wait_until(
        lambda: any(
            int(s["unmatched_commands"]) >= 20 for s in statuses(arrays, "/stage_driver: stage")
        ),
        10.0,
        "the foreign commands counted by the driver",
    )
    driver = statuses(arrays, "/stage_driver: stage")[-1]
    # deadline-driven real time: the tick statistics are reported, every tick is taken
    assert {"tick_lateness_p50_ms", "tick_lateness_p99_ms", "skipped_ticks"} <= set(driver)
    assert float(driver["samples_per_s"]) > 0.9 * RATE, driver
    # and a second publisher on the command topic is a latched fault: one commander only
    wait_until(
        lambda: any(
            "publishers on /stage/command" in s["fault"]
            for s in statuses(arrays, "/stage_driver: stage")
        ),
        5.0,
        "the second commander reported",
    )
    assert statuses(arrays, "/stage_driver: stage")[-1]["state"] == "fault"
