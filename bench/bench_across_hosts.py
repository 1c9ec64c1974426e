# SPDX-License-Identifier: Apache-2.0
"""
The suite and the bare pair at 1 kHz across two network namespaces, side by side (issue #8).

stage_driver runs in namespace a (the computer next to the stage), ccc_controller and
trajectory_publisher in namespace b (the tuning computer), joined by a veth pair
(ccc_bringup.netns): discovery and data go over UDP as between two hosts. In the same run: the
same suite on one "host" (localhost, the usual set-up), and the bare pair (bench/bare_pair.py:
PointStamped -> Vector3Stamped ping-pong, same QoS and executor) across the same namespaces and
locally, so the cost of the hop and of the suite's own work can be told apart.

Per suite run: the driver's /diagnostics over a measured window that starts 1.5 s after the
controller controls (late fraction from the late_commands and samples counters at the window's
ends, so start-up is excluded; round-trip and tick-lateness percentiles over the driver's last
5000 samples, i.e. inside the window), CPU per sample of each node process (/proc/<pid>/stat)
and the veth's packet counters. Needs root (``ip netns``). Results: docs/two_machines.md.

    python bench/bench_across_hosts.py [--seconds 10] [--rate 1000] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import queue
import subprocess
import sys
import threading
import time
from typing import Any, Mapping, Optional

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bare_pair  # noqa: E402  (bench/ is not a package)

DIAG_MARKER = "DIAG "
DRIVER_STATUS = "/stage_driver: stage"
CONTROLLER_STATUS = "/ccc_controller: law"
WARMUP_S = 1.5
CLK_TCK = os.sysconf("SC_CLK_TCK")


# the relay: runs in a namespace, prints every ccc status on /diagnostics as one JSON line --------
def relay() -> None:
    from diagnostic_msgs.msg import DiagnosticArray

    from ccc_bringup.testing import GraphClient

    client = GraphClient(os.environ, "ccc_bench_relay")

    def forward(array: DiagnosticArray) -> None:
        for status in array.status:
            if status.name in (DRIVER_STATUS, CONTROLLER_STATUS):
                line = {
                    "name": status.name,
                    "message": status.message,
                    "values": {kv.key: kv.value for kv in status.values},
                }
                print(DIAG_MARKER + json.dumps(line), flush=True)

    client.node.create_subscription(DiagnosticArray, "/diagnostics", forward, 10)
    try:
        sys.stdin.read()  # until the parent closes our stdin (or kills us)
    finally:
        client.close()


class Relay:
    """The relay process and the statuses it has printed (newest last)."""

    def __init__(self, argv: list[str], env: Mapping[str, str]) -> None:
        child_env = dict(env, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
        child_env["PYTHONUNBUFFERED"] = "1"
        self.popen = subprocess.Popen(
            argv, env=child_env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True,
        )
        self.lines: "queue.Queue[dict]" = queue.Queue()
        self.log: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            if line.startswith(DIAG_MARKER):
                self.lines.put(dict(json.loads(line[len(DIAG_MARKER):]), t=time.monotonic()))
            else:
                self.log.append(line)

    def next_status(self, name: str, timeout: float, condition=lambda s: True) -> dict:
        """The first status of ``name`` received from now on (older ones are dropped)."""
        now = time.monotonic()
        end = now + timeout
        while True:
            remaining = end - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(
                    f"no {name} status on /diagnostics in {timeout} s; relay output:\n"
                    + "".join(self.log[-30:])
                )
            try:
                status = self.lines.get(timeout=remaining)
            except queue.Empty:
                continue
            if status["t"] >= now and status["name"] == name and condition(status):
                return status

    def close(self) -> None:
        try:
            assert self.popen.stdin is not None
            self.popen.stdin.close()
            self.popen.wait(5.0)
        except (subprocess.TimeoutExpired, OSError):
            self.popen.kill()
            self.popen.wait()


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (all its threads), from /proc/<pid>/stat."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def suite_run(
    rate: float,
    seconds: float,
    pair: Any = None,
    base_env: Optional[Mapping[str, str]] = None,
) -> dict[str, Any]:
    """One real-time suite run, across ``pair`` (netns.NamespacePair) or locally (None)."""
    from ccc_bringup import netns
    from ccc_bringup.launcher import start_process, stop_all
    from ccc_bringup.suite import command_line, SUITE
    from ccc_bringup.testing import private_ros_env

    base = dict(base_env or private_ros_env())
    if pair is None:
        envs = {"a": base, "b": base}
        prefix = {"a": [], "b": []}
    else:
        envs = {side: netns.ros_env(base, pair, side) for side in "ab"}
        prefix = {side: pair.exec_prefix(side) for side in "ab"}
    specs = {spec.executable: spec for spec in SUITE}
    turns = int(math.ceil(seconds)) + 2  # the path outlasts warm-up + window (5 s + turns)
    layout = (
        ("trajectory_publisher", "b", {"turns": turns, "sample_rate": rate}),
        ("ccc_controller", "b", {"control_rate": rate}),
        ("stage_driver", "a", {"control_rate": rate}),
    )
    # read /diagnostics on the controller's side: the driver's statuses cross the veth
    relay_proc = Relay([*prefix["b"], sys.executable, __file__, "relay"], envs["b"])
    processes = []
    try:
        for name, side, overrides in layout:
            argv = prefix[side] + command_line(specs[name], overrides)
            processes.append(start_process(name, argv, envs[side], echo=False))
        pids = {p.name: p.popen.pid for p in processes}
        relay_proc.next_status(
            CONTROLLER_STATUS, 60.0, lambda s: s["message"] == "controlling"
        )
        time.sleep(WARMUP_S)
        links0 = pair.link_statistics("a") if pair else None
        first = relay_proc.next_status(DRIVER_STATUS, 5.0)
        cpu0 = {name: cpu_seconds(pid) for name, pid in pids.items()}
        time.sleep(seconds)
        last = relay_proc.next_status(DRIVER_STATUS, 5.0)
        cpu1 = {name: cpu_seconds(pid) for name, pid in pids.items()}
        links1 = pair.link_statistics("a") if pair else None
        for process in processes:
            if process.popen.poll() is not None:
                raise RuntimeError(f"{process.name} exited with {process.popen.returncode}")
    finally:
        stop_all(processes)
        relay_proc.close()
    v0, v1 = first["values"], last["values"]
    samples = int(v1["samples"]) - int(v0["samples"])
    late = int(v1["late_commands"]) - int(v0["late_commands"])
    wall = last["t"] - first["t"]
    row: dict[str, Any] = {
        "what": "suite",
        "across_namespaces": pair is not None,
        "rate_hz": rate,
        "samples": samples,
        "samples_per_s": round(samples / wall, 1),
        "late_fraction": round(late / samples, 5) if samples else None,
        "late_fraction_since_start": float(v1["late_fraction"]),
        "round_trip": {
            "p50_ms": float(v1.get("latency_p50_ms", "nan")),
            "p99_ms": float(v1.get("latency_p99_ms", "nan")),
            "max_ms": float(v1.get("latency_max_ms", "nan")),
        },
        "skipped_ticks": int(v1.get("skipped_ticks", v1.get("missed_ticks", 0)))
        - int(v0.get("skipped_ticks", v0.get("missed_ticks", 0))),
        "cpu_us_per_sample": {
            name: round((cpu1[name] - cpu0[name]) / samples * 1e6, 1) for name in pids
        },
        "loadavg": [round(x, 2) for x in os.getloadavg()],
    }
    if "tick_lateness_p50_ms" in v1:
        row["tick_lateness"] = {
            key: float(v1[f"tick_lateness_{key}"]) for key in ("p50_ms", "p99_ms", "max_ms")
        }
    if pair is not None:
        row["veth_packets_per_sample"] = {
            key: round((links1[key] - links0[key]) / samples, 2)
            for key in ("tx_packets", "rx_packets")
        }
    return row


def bare_run(
    mode: str, rate: float, seconds: float, steps: int, pair: Any = None
) -> dict[str, Any]:
    """The bare pair on one host or (sampler in a, echo in b) across ``pair``."""
    from ccc_bringup import netns
    from ccc_bringup.testing import private_ros_env

    base = private_ros_env()
    if pair is None:
        return bare_pair.run_bare_pair(mode, rate, seconds, steps, env=base)
    # the sampler plays the driver (namespace a), the echo the controller (namespace b)
    links0 = pair.link_statistics("a")
    row = bare_pair.run_bare_pair(
        mode, rate, seconds, steps, env=netns.ros_env(base, pair, "a"),
        echo_env=netns.ros_env(base, pair, "b"), netns=(pair.a, pair.b),
    )
    links1 = pair.link_statistics("a")
    n = row.get("samples") or (row.get("steps", 0) + 500)
    row["veth_packets_per_sample"] = {
        key: round((links1[key] - links0[key]) / n, 2) for key in ("tx_packets", "rx_packets")
    }
    return row


def suite_summary(row: Mapping[str, Any]) -> str:
    where = "across namespaces" if row["across_namespaces"] else "one host (localhost)"
    rt, cpu = row["round_trip"], row["cpu_us_per_sample"]
    lat = row.get("tick_lateness")
    ticks = (
        f"; tick lateness p50 {lat['p50_ms']:.3f} p99 {lat['p99_ms']:.3f} "
        f"max {lat['max_ms']:.3f} ms" if lat else ""
    )
    load = " ".join(f"{x:.2f}" for x in row["loadavg"])
    return (
        f"suite real time {row['rate_hz']:g} Hz, {where}: {row['samples_per_s']:,.0f} samples/s, "
        f"{100 * row['late_fraction']:.2f} % late, round trip p50 {rt['p50_ms']:.3f} p99 "
        f"{rt['p99_ms']:.3f} max {rt['max_ms']:.3f} ms{ticks}, {row['skipped_ticks']} skipped; "
        "CPU us/sample " + " / ".join(f"{k} {v:.0f}" for k, v in cpu.items())
        + f"; load {load}"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("role", nargs="?", choices=("bench", "relay"), default="bench")
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--seconds", type=float, default=10.0, help="measured s per run")
    parser.add_argument("--repeat", type=int, default=3,
                        help="real-time runs of each kind, interleaved (medians are printed)")
    parser.add_argument("--lockstep-steps", type=int, default=5000)
    parser.add_argument("--skip-local", action="store_true", help="only across the namespaces")
    parser.add_argument("--json", help="also write the results to this file")
    args = parser.parse_args()
    if args.role == "relay":
        relay()
        return 0
    from ccc_bringup import netns

    reason = netns.unavailable_reason()
    if reason:
        print(f"bench_across_hosts: network namespaces unavailable: {reason}", file=sys.stderr)
        return 1
    rows = []

    def show(row: dict) -> None:
        rows.append(row)
        line = suite_summary(row) if row.get("what") == "suite" else bare_pair.summary(row)
        if "veth_packets_per_sample" in row:
            line += f"; veth packets/sample {row['veth_packets_per_sample']}"
        print(line, flush=True)

    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
    with netns.namespace_pair() as pair:
        print(f"namespaces {pair.a} ({pair.address_a}) and {pair.b} ({pair.address_b})",
              flush=True)
        steps = args.lockstep_steps
        for _ in range(args.repeat):  # interleaved: a load change hits every kind alike
            show(suite_run(args.rate, args.seconds, pair))
            show(bare_run("realtime", args.rate, args.seconds, steps, pair))
            if not args.skip_local:
                show(suite_run(args.rate, args.seconds))
                show(bare_run("realtime", args.rate, args.seconds, steps))
        show(bare_run("lockstep", args.rate, args.seconds, steps, pair))
        if not args.skip_local:
            show(bare_run("lockstep", args.rate, args.seconds, steps))
    print_table(rows)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


def _kind(row: Mapping[str, Any]) -> tuple[str, str]:
    if row.get("what") == "suite":
        return f"suite {row['rate_hz']:g} Hz", (
            "2 namespaces" if row["across_namespaces"] else "localhost"
        )
    name = (
        "bare pair lockstep" if row["mode"] == "lockstep" else f"bare pair {row['rate_hz']:g} Hz"
    )
    return name, "2 namespaces" if row.get("netns") else "localhost"


def _median(values: list) -> float:
    ordered = sorted(values)
    n = len(ordered)
    return ordered[n // 2] if n % 2 else (ordered[n // 2 - 1] + ordered[n // 2]) / 2


def print_table(rows: list) -> None:
    """Median over the runs of each kind (range of the late fraction), Markdown."""
    kinds: dict = {}
    for row in rows:
        kinds.setdefault(_kind(row), []).append(row)
    print("\n| run | where | runs | samples/s | late (median, range) | round trip p50 / p99 "
          "(ms) | tick lateness p99 (ms) | CPU us/sample | load (1 min) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for (name, where), group in kinds.items():
        rt50 = _median([r["round_trip"]["p50_ms"] for r in group])
        rt99 = _median([r["round_trip"]["p99_ms"] for r in group])
        load_1min = [r["loadavg"][0] for r in group]
        loads = f"{min(load_1min):.2f}-{max(load_1min):.2f}"
        if group[0].get("what") == "suite":
            rate = _median([r["samples_per_s"] for r in group])
            cpu = " / ".join(
                f"{_median([r['cpu_us_per_sample'][node] for r in group]):.0f}"
                for node in group[0]["cpu_us_per_sample"]
            )
            lat = [r["tick_lateness"]["p99_ms"] for r in group if "tick_lateness" in r]
        else:
            rate = _median([r.get("samples_per_s") or r["steps_per_s"] for r in group])
            cpu = (
                f"{_median([r['cpu_us_per_step'] for r in group]):.0f} / "
                f"{_median([r['echo']['cpu_us_per_step'] for r in group]):.0f}"
            )
            lat = [r["tick_lateness"]["p99_ms"] for r in group if "tick_lateness" in r]
        lates = [r["late_fraction"] for r in group if r.get("late_fraction") is not None]
        late = (
            f"{100 * _median(lates):.1f} % ({100 * min(lates):.1f}-{100 * max(lates):.1f})"
            if lates else "-"
        )
        ticks = f"{_median(lat):.2f}" if lat else "-"
        print(f"| {name} | {where} | {len(group)} | {rate:,.0f} | {late} | {rt50:.3f} / "
              f"{rt99:.3f} | {ticks} | {cpu} | {loads} |")
    print("CPU us/sample: suite trajectory_publisher / ccc_controller / stage_driver; "
          "bare pair sampler / echo")


if __name__ == "__main__":
    sys.exit(main())
