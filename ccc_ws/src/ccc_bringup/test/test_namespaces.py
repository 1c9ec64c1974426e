# SPDX-License-Identifier: Apache-2.0
"""
Two suites in one ROS domain, under /stage1 and /stage2: no message or parameter crosses over.

Both run in lockstep with different controllers (PI + cross-coupling, PI alone), so a sample that
leaked from the other suite would differ from this suite's offline run by far more than 0.01 nm.
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
import numpy as np
import pytest
from rosgraph_msgs.msg import Clock

from ccc_bringup.testing import start_suite, wait_until
from ccc_common import topics
from ccc_common.qos import RECORD
from ccc_tools import offline_experiment as experiment

pytestmark = pytest.mark.ros
RATE = 1000.0
PRESET = "line_circle"
DURATION = 2.0  # s of stage time (approach, settle, start of the line): 2001 samples per suite
SUITES = {"/stage1": "pi+ccc", "/stage2": "pi"}  # namespace -> controller


def stamp_k(msg) -> int:
    return round((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9) * RATE)


def by_sample(messages: list, xy) -> dict[int, tuple[float, float]]:
    """Map sample index -> value; a retransmitted sample may come twice, and must be identical."""
    samples: dict[int, tuple[float, float]] = {}
    for msg in messages:
        value = xy(msg)
        assert samples.setdefault(stamp_k(msg), value) == value, f"two values for a sample: {msg}"
    return samples


def test_two_namespaced_lockstep_suites_in_one_domain_do_not_cross_talk(ros):
    env, client, processes = ros
    started = time.monotonic()
    positions = {
        ns: client.collect(PointStamped, topics.resolve(topics.POSITION, ns), RECORD)
        for ns in ("", *SUITES)
    }  # "": the root namespace, where nobody publishes
    root_clock = client.collect(Clock, topics.CLOCK, RECORD)  # the suites' clocks are /<ns>/clock
    arrays = client.collect(DiagnosticArray, topics.DIAGNOSTICS, 100)
    for ns, controller in SUITES.items():
        processes += start_suite(
            lockstep=True,
            env=env,
            echo=False,
            namespace=ns,
            overrides={
                "trajectory_publisher": {"preset": PRESET},
                "ccc_controller": {"cross_coupling": controller == "pi+ccc"},
                # its controller and this test subscribe to the samples
                "stage_driver": {"duration": DURATION, "seed": 0, "wait_for_subscribers": 2},
            },
        )
    n = round(DURATION * RATE) + 1

    def driver_status(ns: str) -> dict:
        """Return the newest status of the suite's driver, told apart by its full node name."""
        name = f"{ns}/stage_driver: stage"
        found = [s for a in list(arrays) for s in a.status if s.name == name]
        if not found:
            return {}
        return dict({kv.key: kv.value for kv in found[-1].values}, message=found[-1].message)

    for ns in SUITES:
        wait_until(
            lambda: driver_status(ns).get("message") == "finished",
            60.0,
            f"{ns}'s driver to finish",
        )
    offline = {
        controller: experiment.run(PRESET, controller, RATE, seed=0).measured[:n]
        for controller in set(SUITES.values())
    }
    apart_nm = np.max(np.abs(offline["pi+ccc"] - offline["pi"])) * 1e9
    assert apart_nm > 1.0, f"the two controllers' runs differ by only {apart_nm:.3f} nm"
    print(f"offline pi+ccc vs pi: up to {apart_nm:.2f} nm apart")

    for ns, controller in SUITES.items():
        assert int(driver_status(ns)["samples"]) == n
        samples = by_sample(positions[ns], lambda m: (m.point.x, m.point.y))
        assert sorted(samples) == list(range(n)), f"{ns}: samples other than the driver's {n}"
        measured = np.array([samples[k] for k in range(n)])
        worst_nm = np.max(np.abs(measured - offline[controller])) * 1e9
        assert worst_nm < 0.01, f"{ns} differs from offline {controller} by {worst_nm:.4f} nm"
        clock_publishers = client.node.get_publishers_info_by_topic(f"{ns}{topics.CLOCK}")
        publishers = [(p.node_namespace, p.node_name) for p in clock_publishers]
        assert publishers == [(ns, "stage_driver")]
        print(
            f"{ns}: {len(positions[ns])} position messages, {n} samples, driver's count "
            f"{driver_status(ns)['samples']}; max |lockstep - offline {controller}| = "
            f"{worst_nm:.2e} nm"
        )
    assert positions[""] == [] and root_clock == [], "a suite published in the root namespace"
    assert client.node.get_publishers_info_by_topic(topics.CLOCK) == []
    names = {s.name for a in arrays for s in a.status}
    parts = ("stage_driver: stage", "ccc_controller: law")
    assert {f"{ns}/{part}" for ns in SUITES for part in parts} <= names

    result = client.set_parameters("/stage2/ccc_controller", {"kp_x": 1234.0})
    assert result[0].successful, result[0].reason
    assert client.get_parameters("/stage2/ccc_controller", ["kp_x", "cross_coupling"]) == {
        "kp_x": 1234.0,
        "cross_coupling": False,
    }
    assert client.get_parameters("stage1/ccc_controller", ["kp_x", "cross_coupling"]) == {
        "kp_x": 0.0,
        "cross_coupling": True,
    }
    print(f"two suites side by side: {time.monotonic() - started:.1f} s")
