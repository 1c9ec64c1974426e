# SPDX-License-Identifier: Apache-2.0
"""
The suite across two "hosts": the driver in one network namespace, the rest in another.

Namespace a holds stage_driver (real time, 1 kHz), as the computer next to the stage; namespace b
holds ccc_controller and trajectory_publisher, as the tuning computer. They are joined only by a
veth pair (:mod:`ccc_bringup.netns`), so DDS discovery and every sample and command go over UDP as
between two machines. A probe node in namespace b (this file run as a script under ``ip netns
exec``) reads the driver's /diagnostics and ccc/contour_error and tunes both nodes through their
parameter services, as ``ros2 param set`` on the tuning machine would. docs/two_machines.md.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest

from ccc_bringup import netns
from ccc_bringup.launcher import start_process, stop_all
from ccc_bringup.suite import command_line, SUITE

pytestmark = pytest.mark.ros
RATE = 1000.0
TURNS = 2  # line_circle with 2 circles: a 7 s path (approach 2 s, line 2 s, circles 2 s, settle)
KP_X = 1000.0  # V/m set live from namespace b (shipped 0): kp*g = 0.006, harmless to the loop
RAMP_RATE = 25.0  # V/s set on the driver across the veth (shipped 20)
# Contour error over the path (stamps t0 .. end): 90 % of the samples within P90_CONTOUR_NM and
# at least WITHIN_FRACTION within MAX_CONTOUR_NM. Measured on this VM (p50 / p90 / max / RMS): one
# host 1.1 / 12.5 / 17-18 / 6.3 nm, across the namespaces 1.1 / 12.6-12.8 / 18-30 / 6.4-7 nm (one
# run four samples reached 45 nm); docs/two_machines.md. A stage that is not controlled (commands
# lost, the driver ramping to its safe value) is micrometres off for most of the path. Not the max:
# one stall of the VM longer than the driver's command_timeout (50 ms, seen under a load of 3 on 2
# cores) trips the guard and costs a few hundred samples, whatever the network.
P90_CONTOUR_NM = 20.0
MAX_CONTOUR_NM = 40.0
WITHIN_FRACTION = 0.95
MAX_GAP_MS = 250.0  # longest stretch of the path without a law step (the driver catches up 100 ms)
MAX_ROUND_TRIP_P50_MS = 5.0  # measured 0.5-0.7 ms across the namespaces, 0.5-0.7 on one host
PROBE_RESULT = "ACROSS_HOSTS_PROBE "


def driver_values(arrays: list) -> list[dict]:
    return [
        dict(
            {kv.key: kv.value for kv in s.values},
            level=int.from_bytes(s.level, "little") if isinstance(s.level, bytes) else s.level,
            message=s.message,
        )
        for a in arrays
        for s in a.status
        if s.name == "/stage_driver: stage"
    ]


def probe(timeout: float) -> dict:
    """
    In namespace b: wait for control, tune both nodes, follow the path to its end, report.

    Run by the test as ``ip netns exec <b> python <this file> probe``; prints one JSON line.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from std_msgs.msg import String

    from ccc_bringup.testing import GraphClient, wait_until
    from ccc_common import topics
    from ccc_common.qos import LATCHED, STREAM

    client = GraphClient(os.environ, "ccc_remote_probe")
    try:
        arrays = client.collect(DiagnosticArray, topics.DIAGNOSTICS, 10)
        contour = client.collect(Vector3Stamped, topics.CONTOUR_ERROR, STREAM)
        configs = client.collect(String, topics.CONTROLLER_CONFIG, LATCHED)
        descriptions = client.collect(String, topics.PATH_DESCRIPTION, LATCHED)

        def controlling() -> bool:
            law = [
                s for a in arrays for s in a.status if s.name == "/ccc_controller: law"
            ]
            driver = driver_values(arrays)
            return bool(
                law and law[-1].message == "controlling" and driver
                and int(driver[-1]["samples"]) > 0
            )

        wait_until(controlling, timeout, "the driver sampling and the controller controlling")
        report: dict = {"driver_at_start": driver_values(arrays)[-1]}
        # the tuning machine's case: the controller's gain, then the driver's guard (in a)
        results = client.set_parameters("ccc_controller", {"kp_x": KP_X})
        report["kp_x_set"] = [r.successful for r in results]
        report["kp_x_read_back"] = client.get_parameters("ccc_controller", ["kp_x"])["kp_x"]
        wait_until(
            lambda: any(json.loads(m.data).get("kp_x") == KP_X for m in configs),
            10.0,
            "ccc/controller_config with the new kp_x",
        )
        report["kp_x_applied"] = True
        results = client.set_parameters("stage_driver", {"ramp_rate": RAMP_RATE})
        report["ramp_rate_set"] = [r.successful for r in results]
        report["ramp_rate_read_back"] = client.get_parameters("stage_driver", ["ramp_rate"])[
            "ramp_rate"
        ]

        wait_until(lambda: bool(descriptions), 10.0, "ccc/path_description")
        description = json.loads(descriptions[-1].data)
        t0_ns = int(description["t0_ns"])
        end_ns = t0_ns + round(sum(float(s["duration"]) for s in description["segments"]) * 1e9)

        def stamp_ns(msg) -> int:
            return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

        wait_until(
            lambda: bool(contour) and stamp_ns(contour[-1]) >= end_ns,
            timeout,
            "the contour error of the whole path",
        )
        on_path_msgs = [m for m in list(contour) if t0_ns <= stamp_ns(m) <= end_ns]
        on_path = [math.hypot(m.vector.x, m.vector.y) for m in on_path_msgs]
        stamps = [t0_ns] + sorted(stamp_ns(m) for m in on_path_msgs) + [end_ns]
        report["contour_max_gap_ms"] = max(b - a for a, b in zip(stamps, stamps[1:])) / 1e6
        report["contour_samples"] = len(on_path)
        report["path_samples"] = round((end_ns - t0_ns) * RATE / 1e9) + 1
        report["contour_max_nm"] = max(on_path, default=math.nan) * 1e9
        report["contour_rms_nm"] = (
            math.sqrt(sum(v * v for v in on_path) / len(on_path)) * 1e9 if on_path else math.nan
        )
        ordered = sorted(on_path) or [math.nan]
        report["contour_p50_nm"] = ordered[len(ordered) // 2] * 1e9
        report["contour_p90_nm"] = ordered[int(len(ordered) * 0.9)] * 1e9
        report["contour_within_bound"] = (
            sum(v * 1e9 < MAX_CONTOUR_NM for v in on_path) / len(on_path) if on_path else 0.0
        )
        seen = len(arrays)
        wait_until(lambda: len(driver_values(arrays[seen:])) > 0, 5.0, "fresh diagnostics")
        report["driver"] = driver_values(arrays)[-1]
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

    base = private_ros_env()  # a random ROS_DOMAIN_ID of this run's own; discovery set per side
    env_a, env_b = netns.ros_env(base, pair, "a"), netns.ros_env(base, pair, "b")
    specs = {spec.executable: spec for spec in SUITE}
    before = pair.link_statistics("a")
    probe_env = dict(env_b, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    probe_run = subprocess.Popen(
        [*pair.exec_prefix("b"), sys.executable, __file__, "probe", "30"],
        env=probe_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    processes = []
    try:
        for name, side, overrides in (
            ("trajectory_publisher", "b", {"turns": TURNS}),
            ("ccc_controller", "b", {}),
            ("stage_driver", "a", {"control_rate": RATE}),
        ):
            argv = pair.exec_prefix(side) + command_line(specs[name], overrides)
            processes.append(start_process(name, argv, env_a if side == "a" else env_b))
        try:
            output, _ = probe_run.communicate(timeout=60.0)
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
    print(json.dumps(report, indent=1))

    # everything crossed the veth: at least a sample out and a command back per 1 ms sample
    driver = report["driver"]
    samples = int(driver["samples"])
    assert after["tx_packets"] - before["tx_packets"] >= samples
    assert after["rx_packets"] - before["rx_packets"] >= samples // 2
    # the driver's samples are answered across the namespaces
    assert samples > 5000  # the 7 s path plus the start-up, at 1 kHz
    assert float(driver["late_fraction"]) < 1.0
    assert float(driver["latency_p50_ms"]) > 0.0 and float(driver["latency_p99_ms"]) > 0.0
    assert float(driver["latency_p50_ms"]) < MAX_ROUND_TRIP_P50_MS, driver
    assert driver["state"] == "ok", driver
    # the controller controls: the stage follows the path, with a law step (a contour error
    # message) for most samples all along it (the controller's best-effort, depth-1 subscription
    # takes only the newest of samples that arrive together: 1-20 % fewer measured)
    assert report["contour_samples"] >= 0.5 * report["path_samples"], report
    assert report["contour_max_gap_ms"] < MAX_GAP_MS, report
    assert report["contour_p90_nm"] < P90_CONTOUR_NM, report
    assert report["contour_within_bound"] >= WITHIN_FRACTION, report
    # tuned from namespace b: the controller (in b) and the driver (in a, across the veth)
    assert report["kp_x_set"] == [True] and report["kp_x_read_back"] == KP_X
    assert report["kp_x_applied"]
    assert report["ramp_rate_set"] == [True] and report["ramp_rate_read_back"] == RAMP_RATE


if __name__ == "__main__" and sys.argv[1:2] == ["probe"]:
    result = probe(float(sys.argv[2]) if len(sys.argv) > 2 else 30.0)
    print(PROBE_RESULT + json.dumps(result), flush=True)
