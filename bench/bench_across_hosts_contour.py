# SPDX-License-Identifier: Apache-2.0
"""
Contour error in real time across two "hosts" (network namespaces), beside one host (issue #19).

The figure ``test_across_hosts`` used to assert (p90 of the contour error under 20 nm), which
depends on the machine being quiet: a stall longer than the driver's command_timeout trips the
guard whatever the network. The test now runs lockstep (docs/two_machines.md); this benchmark
keeps the real-time numbers, with the same suite on one host as the baseline of the same run.

    python bench/bench_across_hosts_contour.py [--repeat 3] [--json out.json]    # needs root

The suite across two "hosts": the driver in one network namespace, the rest in another.

Namespace a holds stage_driver (real time, 1 kHz), as the computer next to the stage; namespace b
holds ccc_controller and trajectory_publisher, as the tuning computer. They are joined only by a
veth pair (:mod:`ccc_bringup.netns`), so DDS discovery and every sample and command go over UDP as
between two machines. A probe node in namespace b (this file run as a script under ``ip netns
exec``) reads the driver's /diagnostics and ccc/contour_error and tunes both nodes through their
parameter services, as ``ros2 param set`` on the tuning machine would. docs/two_machines.md.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import subprocess
import sys
from typing import Any

from ccc_bringup import netns
from ccc_bringup.launcher import start_process, stop_all
from ccc_bringup.suite import command_line, SUITE

RATE = 1000.0
TURNS = 2  # line_circle with 2 circles: a 7 s path (approach 2 s, line 2 s, circles 2 s, settle)
KP_X = 1000.0  # V/m set live from namespace b (shipped 0): kp*g = 0.006, harmless to the loop
RAMP_RATE = 25.0  # V/s set on the driver across the veth (shipped 20)
# Measured on this VM (p50 / p90 / max / RMS): one host 1.1 / 12.5 / 17-18 / 6.3 nm, across the
# namespaces 1.1 / 12.6-12.8 / 18-30 / 6.4-7 nm; under other work (load ~3 on 2 cores) p90 23.6 nm
# across. A stage that is not controlled is micrometres off for most of the path.
MAX_CONTOUR_NM = 40.0  # the share of samples within it is reported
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


def run_once(pair: Any, across: bool) -> dict:
    """One real-time run of the 7 s path, the driver in a (across) or beside the others in b."""
    from ccc_bringup.testing import private_ros_env

    base = private_ros_env()
    env_a, env_b = netns.ros_env(base, pair, "a"), netns.ros_env(base, pair, "b")
    specs = {spec.executable: spec for spec in SUITE}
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
            ("stage_driver", "a" if across else "b", {"control_rate": RATE}),
        ):
            argv = pair.exec_prefix(side) + command_line(specs[name], overrides)
            env = env_a if side == "a" else env_b
            processes.append(start_process(name, argv, env, echo=False))
        try:
            output, _ = probe_run.communicate(timeout=60.0)
        except subprocess.TimeoutExpired:
            probe_run.kill()
            output, _ = probe_run.communicate()
    finally:
        stop_all(processes)
        if probe_run.poll() is None:
            probe_run.kill()
            probe_run.wait()
    lines = [line for line in output.splitlines() if line.startswith(PROBE_RESULT)]
    if not lines:
        raise RuntimeError(f"the probe reported nothing:\n{output[-3000:]}")
    report = json.loads(lines[-1][len(PROBE_RESULT):])
    driver = report.pop("driver")
    report.pop("driver_at_start", None)
    report["round_trip_p50_ms"] = float(driver["latency_p50_ms"])
    report["late_fraction"] = float(driver["late_fraction"])
    report["across_namespaces"] = across
    report["loadavg"] = [round(x, 2) for x in os.getloadavg()]
    return report


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs of each set-up, interleaved")
    parser.add_argument("--json", help="also write the results to this file")
    args = parser.parse_args()
    reason = netns.unavailable_reason()
    if reason:
        print(f"network namespaces unavailable: {reason}", file=sys.stderr)
        return 2
    rows = []
    with netns.namespace_pair() as pair:
        for _ in range(args.repeat):
            for across in (True, False):
                row = run_once(pair, across)
                rows.append(row)
                where = "across namespaces" if across else "one host        "
                print(
                    f"{where}: contour p50 {row['contour_p50_nm']:.1f} p90 "
                    f"{row['contour_p90_nm']:.1f} max {row['contour_max_nm']:.1f} RMS "
                    f"{row['contour_rms_nm']:.1f} nm, {100 * row['contour_within_bound']:.1f} % "
                    f"within {MAX_CONTOUR_NM:g} nm, round trip p50 "
                    f"{row['round_trip_p50_ms']:.2f} ms, {100 * row['late_fraction']:.2f} % late, "
                    f"load {row['loadavg'][0]:.2f}",
                    flush=True,
                )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__" and sys.argv[1:2] == ["probe"]:
    result = probe(float(sys.argv[2]) if len(sys.argv) > 2 else 30.0)
    print(PROBE_RESULT + json.dumps(result), flush=True)
elif __name__ == "__main__":
    sys.exit(main())
