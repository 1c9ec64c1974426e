# SPDX-License-Identifier: Apache-2.0
"""
The suite at the speed of the middleware (issue #8), each figure beside a bare pair of its run.

Measured on the real nodes (trajectory_publisher, ccc_controller, stage_driver; no recorder):

1. lockstep, separate processes (``ccc_bringup --lockstep``) and composed (``ccc_container
   --lockstep``): samples per second and CPU per sample of all the suite's processes;
2. real time at 1 kHz, separate processes, and at 2 kHz composed: samples per second, the fraction
   of commands that missed their period, tick lateness p50/p99/max, skipped ticks, CPU per sample;
3. ``make demo``'s wall time (composed, four recorded runs and the report).

Method: each suite run gets its own ROS domain. The numbers come from the driver's /diagnostics
(1 Hz): the steady-state window runs from the second report after the first sample to the last
report before the end; samples, late commands and CPU time (utime + stime of every suite process
from /proc) are differences over that window. The bare pair (bench/bare_pair.py) runs right after
each suite run in the same configuration; the ratio suite / bare pair is printed with the load
average.

    python bench/bench_middleware.py [--seconds 6] [--skip-demo] [--only LABEL] [--repeat N]
        [--json bench/middleware.json]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import random
import subprocess
import sys
import time
from typing import Any, Optional, Sequence

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bare_pair import run_bare_pair, summary  # noqa: E402
from ccc_bringup.launcher import container_command, start_process, start_suite, stop_all  # noqa: E402,E501
from ccc_bringup.testing import GraphClient, private_ros_env, wait_until  # noqa: E402

CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pids: Sequence[int]) -> float:
    """utime + stime of the processes (and their reaped children), from /proc/<pid>/stat."""
    total = 0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += sum(int(x) for x in fields[11:15])  # utime stime cutime cstime
    return total / CLOCK_TICKS


def driver_reports(arrays: list, name: str = "/stage_driver: stage") -> list[dict[str, str]]:
    return [
        {kv.key: kv.value for kv in status.values}
        for array in list(arrays)
        for status in array.status
        if status.name == name
    ]


def measure_suite(
    label: str, compose: bool, lockstep: bool, rate: float, seconds: float
) -> dict[str, Any]:
    from diagnostic_msgs.msg import DiagnosticArray

    env = private_ros_env()
    client = GraphClient(env, name="ccc_bench")
    arrays = client.collect(DiagnosticArray, "/diagnostics", 10)
    sets = {
        "trajectory_publisher": {"sample_rate": rate},
        "ccc_controller": {"control_rate": rate},
        "stage_driver": {"control_rate": rate},
    }
    if lockstep:
        sets["stage_driver"].update(duration=seconds * 20, wait_for_subscribers=1)
    if compose:
        argv = ["--lockstep"] if lockstep else []
        for node, values in sets.items():
            for name, value in values.items():
                argv += ["--set", f"{node}:{name}:={value}"]
        processes = [start_process("ccc_container", container_command(argv), env, echo=False)]
    else:
        processes = start_suite(lockstep=lockstep, overrides=sets, env=env, echo=False)
    pids = [p.popen.pid for p in processes]
    marks: list[tuple[dict[str, str], float]] = []
    seen = 0
    try:
        wait_until(
            lambda: any(int(r["samples"]) > 0 for r in driver_reports(arrays)),
            60.0,
            f"{label}: the first sample",
        )
        end = time.monotonic() + seconds + 2.0
        while time.monotonic() < end:
            reports = driver_reports(arrays)
            for report in reports[seen:]:
                marks.append((report, cpu_seconds(pids), [cpu_seconds([pid]) for pid in pids]))
            seen = len(reports)
            time.sleep(0.02)
    finally:
        stop_all(processes)
        client.close()
    (first, cpu0, each0), (last, cpu1, each1) = marks[1], marks[-1]
    samples = int(last["samples"]) - int(first["samples"])
    late = int(last["late_commands"]) - int(first["late_commands"])
    row = {
        "label": label,
        "compose": compose,
        "mode": "lockstep" if lockstep else "realtime",
        "rate_hz": rate,
        "samples": samples,
        "window_s": len(marks) - 2,
        "samples_per_s": samples / max(len(marks) - 2, 1),
        "cpu_us_per_sample": (cpu1 - cpu0) / max(samples, 1) * 1e6,
        "cpu_us_per_sample_by_process": {
            process.name: round((b - a) / max(samples, 1) * 1e6, 1)
            for process, a, b in zip(processes, each0, each1)
        },
        "loadavg": [round(x, 2) for x in os.getloadavg()],
    }
    if not lockstep:
        row.update(
            late_fraction=late / max(samples, 1),
            skipped_ticks=int(last["skipped_ticks"]) - int(first["skipped_ticks"]),
            tick_lateness_ms={
                q: float(last[f"tick_lateness_{q}_ms"]) for q in ("p50", "p99", "max")
            },
        )
    return row


def bare(mode: str, rate: float, seconds: float, one_process: bool) -> dict[str, Any]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(150, 199)))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    steps = int(seconds * 3000)
    row = run_bare_pair(mode, rate, seconds, steps, one_process, env)
    print("   " + summary(row), flush=True)
    return row


def bare_cpu_per_step(row: dict[str, Any]) -> float:
    return row["cpu_us_per_step"] + row.get("echo", {}).get("cpu_us_per_step", 0.0)


def compare(suite: dict[str, Any], pair: dict[str, Any]) -> dict[str, Any]:
    cpu_ratio = suite["cpu_us_per_sample"] / bare_cpu_per_step(pair)
    load = " ".join(f"{x:.2f}" for x in suite["loadavg"])
    if suite["mode"] == "lockstep":
        speed = suite["samples_per_s"] / pair["steps_per_s"]
        print(
            f"{suite['label']}: {suite['samples_per_s']:,.0f} samples/s ({speed:.2f}x the bare "
            f"pair's {pair['steps_per_s']:,.0f}); CPU {suite['cpu_us_per_sample']:.0f} us/sample "
            f"({cpu_ratio:.2f}x the pair's {bare_cpu_per_step(pair):.0f}{_by_process(suite)}); "
            f"load {load}",
            flush=True,
        )
        return {"suite": suite, "bare_pair": pair, "speed_ratio": speed, "cpu_ratio": cpu_ratio}
    lat = suite["tick_lateness_ms"]
    late_pp = 100 * (suite["late_fraction"] - pair["late_fraction"])
    print(
        f"{suite['label']}: {suite['samples_per_s']:,.1f} samples/s, "
        f"{100 * suite['late_fraction']:.2f} % late (bare pair {100 * pair['late_fraction']:.2f} "
        f"%: {late_pp:+.2f} pp), tick lateness p50 {lat['p50']:.3f} p99 {lat['p99']:.3f} max "
        f"{lat['max']:.3f} ms, {suite['skipped_ticks']} skipped; CPU "
        f"{suite['cpu_us_per_sample']:.0f} us/sample ({cpu_ratio:.2f}x the pair's "
        f"{bare_cpu_per_step(pair):.0f}{_by_process(suite)}); load {load}",
        flush=True,
    )
    return {"suite": suite, "bare_pair": pair, "late_pp_over_pair": late_pp, "cpu_ratio": cpu_ratio}


def _by_process(suite: dict[str, Any]) -> str:
    """'; driver 300, controller 250 ...' where the suite ran as several processes."""
    parts = suite["cpu_us_per_sample_by_process"]
    if len(parts) < 2:
        return ""
    return ": " + ", ".join(f"{name} {us:.0f}" for name, us in parts.items())


def demo_seconds() -> float:
    started = time.monotonic()
    out = Path(os.environ.get("TMPDIR", "/tmp")) / f"ccc_bench_demo_{os.getpid()}"
    subprocess.run(
        [sys.executable, "-m", "ccc_bringup.demo", "--out", str(out)],
        check=True,
        stdout=subprocess.DEVNULL,
        env=dict(os.environ, ROS_DOMAIN_ID=str(random.randint(150, 199))),
    )
    return time.monotonic() - started


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="steady-state window per run")
    parser.add_argument("--skip-demo", action="store_true")
    parser.add_argument(
        "--only", help="run only the configurations whose label contains this, e.g. 'separate'"
    )
    parser.add_argument("--repeat", type=int, default=1, help="run each configuration N times")
    parser.add_argument("--json", type=Path, help="write every row to this JSON file")
    args = parser.parse_args(argv)
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
    runs = (
        ("lockstep, separate processes", False, True, 1000.0, "lockstep", False),
        ("lockstep, composed", True, True, 1000.0, "lockstep", True),
        ("real time 1 kHz, separate processes", False, False, 1000.0, "realtime", False),
        ("real time 1 kHz, composed", True, False, 1000.0, "realtime", True),
        ("real time 2 kHz, composed", True, False, 2000.0, "realtime", True),
    )
    results = []
    for label, compose, lockstep, rate, mode, one_process in runs * args.repeat:
        if args.only and args.only not in label:
            continue
        suite = measure_suite(label, compose, lockstep, rate, args.seconds)
        results.append(compare(suite, bare(mode, rate, args.seconds, one_process)))
    if not args.skip_demo:
        seconds = demo_seconds()
        print(f"make demo (composed, four recorded runs and the report): {seconds:.1f} s")
        results.append({"demo_seconds": seconds})
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
