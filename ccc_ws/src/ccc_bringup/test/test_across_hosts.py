# SPDX-License-Identifier: Apache-2.0
"""
The suite across two "hosts": the driver in one network namespace, the rest in another.

Namespace a holds stage_driver, as the computer next to the stage; namespace b holds
ccc_controller and trajectory_publisher, as the tuning computer. They are joined only by a veth
pair (:mod:`ccc_bringup.netns`), so DDS discovery and every sample and command go over UDP as
between two machines. A probe node in namespace b (this file run as a script under ``ip netns
exec``) tunes both nodes through their parameter services, as ``ros2 param set`` on the tuning
machine would, then takes every sample the driver publishes.

Lockstep (the driver owns /clock and waits for each command), so what is asserted does not depend
on how busy the machine is: every sample across the namespaces equals the offline core's run with
the same gains to 0.01 nm, and the veth carried at least one packet per sample. The real-time
figures across the namespaces (contour error percentiles, round trip) depend on the load:
bench/bench_across_hosts_contour.py and docs/two_machines.md.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from ccc_bringup import netns
from ccc_bringup.launcher import start_process, stop_all
from ccc_bringup.suite import command_line, SUITE

pytestmark = pytest.mark.ros
RATE = 1000.0
TURNS = 2  # line_circle with 2 circles: a 7 s path (approach 2 s, line 2 s, circles 2 s, settle)
KP_X = 1000.0  # V/m set from namespace b before the first sample (shipped 0)
RAMP_RATE = 25.0  # V/s set on the driver across the veth (shipped 20)
PROBE_RESULT = "ACROSS_HOSTS_PROBE "


def probe(samples: int, timeout: float) -> dict:
    """
    In namespace b: tune both nodes, then subscribe to the samples (which starts the driver).

    The driver waits for two subscribers of stage/position (the controller and this probe), so
    every sample is taken with the new gains. Run by the test as ``ip netns exec <b> python
    <this file> probe N``; prints one JSON line.
    """
    from geometry_msgs.msg import PointStamped

    from ccc_bringup.testing import GraphClient, wait_until
    from ccc_common import topics
    from ccc_common.qos import RECORD

    client = GraphClient(os.environ, "ccc_remote_probe")
    try:
        report: dict = {}
        results = client.set_parameters("ccc_controller", {"kp_x": KP_X})
        report["kp_x_set"] = [r.successful for r in results]
        report["kp_x_read_back"] = client.get_parameters("ccc_controller", ["kp_x"])["kp_x"]
        results = client.set_parameters("stage_driver", {"ramp_rate": RAMP_RATE})
        report["ramp_rate_set"] = [r.successful for r in results]
        report["ramp_rate_read_back"] = client.get_parameters("stage_driver", ["ramp_rate"])[
            "ramp_rate"
        ]
        positions = client.collect(PointStamped, topics.POSITION, RECORD)
        wait_until(lambda: len(positions) >= samples, timeout, f"{samples} samples")
        report["positions"] = [
            (round((m.header.stamp.sec * 1e9 + m.header.stamp.nanosec) * RATE / 1e9),
             m.point.x, m.point.y)
            for m in list(positions)
        ]
        return report
    finally:
        client.close()


@pytest.fixture
def pair():
    reason = netns.unavailable_reason()
    if reason:
        pytest.skip(f"network namespaces unavailable: {reason}")
    with netns.namespace_pair() as created:
        yield created


def test_the_suite_runs_and_is_tuned_across_two_network_namespaces(pair):
    from ccc_bringup.testing import private_ros_env
    from ccc_paths.presets import build_preset, PresetParams
    from ccc_tools import offline_experiment as experiment

    params = PresetParams(turns=TURNS)
    n = experiment.sample_count(build_preset("line_circle", params), RATE)
    base = private_ros_env()  # a random ROS_DOMAIN_ID of this run's own; discovery set per side
    env_a, env_b = netns.ros_env(base, pair, "a"), netns.ros_env(base, pair, "b")
    specs = {spec.executable: spec for spec in SUITE}
    before = pair.link_statistics("a")
    probe_env = dict(env_b, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    probe_run = subprocess.Popen(
        [*pair.exec_prefix("b"), sys.executable, __file__, "probe", str(n), "120"],
        env=probe_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    processes = []
    try:
        for name, side, overrides in (
            ("trajectory_publisher", "b", {"turns": TURNS, "use_sim_time": True}),
            ("ccc_controller", "b", {"use_sim_time": True}),
            ("stage_driver", "a", {"mode": "lockstep", "wait_for_subscribers": 2}),
        ):
            argv = pair.exec_prefix(side) + command_line(specs[name], overrides)
            processes.append(start_process(name, argv, env_a if side == "a" else env_b))
        try:
            output, _ = probe_run.communicate(timeout=180.0)
        except subprocess.TimeoutExpired:
            probe_run.kill()
            output, _ = probe_run.communicate()
        for process in processes:
            assert process.popen.poll() is None, f"{process.name} exited early"
    finally:
        stop_all(processes)
        if probe_run.poll() is None:
            probe_run.kill()
            probe_run.wait()
    lines = [line for line in output.splitlines() if line.startswith(PROBE_RESULT)]
    assert lines, f"the probe in namespace b reported nothing:\n{output[-3000:]}"
    report = json.loads(lines[-1][len(PROBE_RESULT):])
    after = pair.link_statistics("a")

    # tuned from namespace b: the controller (in b) and the driver (in a, across the veth)
    assert report["kp_x_set"] == [True] and report["kp_x_read_back"] == KP_X
    assert report["ramp_rate_set"] == [True] and report["ramp_rate_read_back"] == RAMP_RATE
    # every sample crossed the veth: one out and (the command) one back per sample at least
    assert after["tx_packets"] - before["tx_packets"] >= n
    assert after["rx_packets"] - before["rx_packets"] >= n
    by_k: dict = {}
    for k, x, y in report["positions"]:  # a retransmitted sample appears twice: identical
        assert by_k.setdefault(k, (x, y)) == (x, y)
    assert sorted(by_k)[:n] == list(range(n))
    # the controller controlled with the gain set from b, sample for sample as offline
    values = {**experiment.controller_parameters("pi+ccc"), "kp_x": KP_X}
    offline = experiment.run("line_circle", "pi+ccc", RATE, 0, params, controller_values=values)
    measured = np.array([by_k[k] for k in range(n)])
    worst_nm = np.max(np.abs(measured - offline.measured)) * 1e9
    assert worst_nm < 0.01, f"across the namespaces differs from offline by {worst_nm:.4f} nm"


if __name__ == "__main__" and sys.argv[1:2] == ["probe"]:
    result = probe(int(sys.argv[2]), float(sys.argv[3]) if len(sys.argv) > 3 else 120.0)
    print(PROBE_RESULT + json.dumps(result), flush=True)
