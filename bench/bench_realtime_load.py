# SPDX-License-Identifier: Apache-2.0
"""
The real-time loop under load, with and without the real-time policy (issue 18).

A load on every core: ``stress-ng --cpu N`` plus allocation churn (``--vm``) and file I/O
(``--hdd``) where stress-ng is installed (``apt-get install stress-ng rt-tests``), else Python
spinners, an allocating process and a writer. Under it, each configuration runs without and with
the policy (``realtime_priority`` 80, ``lock_memory``, ``gc_policy: deferred``; no
``cpu_affinity``: two cores, none isolated), and a third time with the policy and the bench
subscribed to ``stage/position`` for the contour error (a subscriber in another process makes the
composed suite publish every sample to DDS too, which the first two runs leave out). Each run has
beside it, at the same time:

- a bare Python deadline loop at the same rate with the same policy (the driver's wait: sleep
  until the spin window before the deadline, then poll the clock), the floor the suite can reach;
- ``cyclictest`` (``-m -p 80`` with the policy, SCHED_OTHER without) where installed.

Configurations: the composed suite (``ccc_container``) at 1 and 2 kHz, the suite as separate
processes at 1 kHz, and the nidaqmx backend against the NI fake server on wall time (needs the
fake's ``--clock wall`` of issue 17; skipped with a note where it is missing).

Per run, over the paper's path (``line_circle``, PI + cross-coupling, the window from its start to
its end), from the driver's /diagnostics: tick lateness p50/p99/p99.9 (the bin edges of the
driver's lateness histogram that bound them, and the driver's exact percentiles of its last 5000
ticks), the max, late commands, skipped ticks, missed sample clocks; the CPU time of the suite's
processes per sample (/proc); in the observed run the contour error of the measured positions
(``ccc_tools.analysis``, the report's definition) against the same path run offline, which is
what lockstep gives.

    python bench/bench_realtime_load.py                 # every configuration (about 5 min)
    python bench/bench_realtime_load.py --short         # composed 1 kHz only (about 1.5 min)
    python bench/bench_realtime_load.py --cpu-only      # the CPU hogs alone (the goals' load)
    python bench/bench_realtime_load.py --only separate --json bench/realtime_load.json
"""

from __future__ import annotations

import argparse
from contextlib import contextmanager
import functools
import gc
import json
import math
import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any, Iterator, Optional, Sequence

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_middleware import cpu_seconds, driver_reports  # noqa: E402, I100

POLICY = {"realtime_priority": 80, "lock_memory": True, "gc_policy": "deferred"}
PRESET = "line_circle"
LOCKSTEP_SEEDS = 20  # noise seeds of the offline run a real-time contour error is set beside
LATE_MS = 0.5  # a wake-up this late is a missed sample clock on a card's clock


# --- the load --------------------------------------------------------------------------------
def _spinner() -> None:
    while True:
        pass


def _churner() -> None:
    blocks: list[bytearray] = []
    while True:
        blocks.append(bytearray(1 << 20))  # 1 MiB, touched
        blocks[-1][::4096] = b"x" * len(blocks[-1][::4096])
        if len(blocks) > 64:
            del blocks[:32]


def _writer(folder: str) -> None:
    path = Path(folder) / "load.bin"
    chunk = os.urandom(1 << 20)
    while True:
        with open(path, "wb") as handle:
            for _ in range(64):
                handle.write(chunk)
            handle.flush()
            os.fsync(handle.fileno())


@contextmanager
def load(cores: int, cpu_only: bool = False) -> Iterator[str]:
    """
    A CPU hog per core, allocation churn and file I/O, stopped (by our own pids) on exit.

    ``cpu_only``: the hogs alone.
    """
    folder = tempfile.mkdtemp(prefix="ccc_load_")
    processes: list[subprocess.Popen] = []
    if shutil.which("stress-ng"):
        extra = [] if cpu_only else ["--vm", "1", "--vm-bytes", "128M", "--hdd", "1",
                                     "--hdd-bytes", "128M"]
        argv = ["stress-ng", "--cpu", str(cores), *extra]
        what = " ".join(argv) + " (nice 0)"
        processes.append(subprocess.Popen(
            argv + ["--temp-path", folder, "--quiet"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
    else:
        what = f"{cores} Python spinners" + (
            "" if cpu_only else ", a 64 MiB allocation churn and a file writer (fsync)")
        code = "import sys; sys.path.insert(0, {!r}); import bench_realtime_load as b; b.{}"
        here = str(Path(__file__).resolve().parent)
        others = [] if cpu_only else ["_churner()", f"_writer({folder!r})"]
        for role in ["_spinner()"] * cores + others:
            processes.append(subprocess.Popen(
                [sys.executable, "-c", code.format(here, role)], start_new_session=True))
    try:
        time.sleep(1.0)
        yield what
    finally:
        for process in processes:
            try:
                os.killpg(process.pid, signal.SIGTERM)  # our own child's group
            except ProcessLookupError:
                pass
        for process in processes:
            try:
                process.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()
        shutil.rmtree(folder, ignore_errors=True)


# --- the bare deadline loop ------------------------------------------------------------------
def bare_loop(rate: float, seconds: float, policy: bool) -> dict[str, Any]:
    """
    A Python deadline loop at ``rate`` Hz: the stage driver's wait without ROS or work.

    Sleep until the spin window before deadline k, poll the clock to it, record how late the
    loop got there; a late wake-up takes every missed tick back to back (as the driver does).
    """
    from ccc_common import realtime
    from ccc_common.node_main import reduce_timer_slack

    outcome = realtime.apply_policy(
        realtime.policy_from_parameters(POLICY if policy else {})
    )
    collector = realtime.DeferredCollector() if policy else None
    if collector:
        collector.activate()
    reduce_timer_slack()
    window = realtime.spin_window_ns(outcome.fifo)
    period = round(1e9 / rate)
    count = round(seconds * rate)
    lateness = np.empty(count, dtype=np.int64)
    cpu0 = time.process_time()
    next_ns = time.monotonic_ns() + period
    for k in range(count):
        remaining = next_ns - time.monotonic_ns() - window
        if remaining > 0:
            if collector and collector.in_slack(remaining):
                remaining = next_ns - time.monotonic_ns() - window
            if remaining > 0:
                time.sleep(remaining / 1e9)
        while (now := time.monotonic_ns()) < next_ns:
            pass
        lateness[k] = now - next_ns
        _ = [k] * 8  # a little allocation per tick, as any Python loop makes
        next_ns += period
    cpu = time.process_time() - cpu0
    if collector:
        collector.deactivate()
    return dict(lateness_stats(lateness / 1e3), cpu_us_per_tick=cpu / count * 1e6,
                scheduler=f"SCHED_FIFO {outcome.priority}" if outcome.fifo else "SCHED_OTHER",
                problems=outcome.problems)


def lateness_stats(lateness_us: np.ndarray) -> dict[str, Any]:
    p50, p99, p999 = np.percentile(lateness_us, [50, 99, 99.9])
    return {"p50_us": round(float(p50), 1), "p99_us": round(float(p99), 1),
            "p999_us": round(float(p999), 1), "max_us": round(float(lateness_us.max()), 1),
            "over_0.5ms": round(float(np.mean(lateness_us > LATE_MS * 1e3)), 5),
            "ticks": int(lateness_us.size)}


def start_bare_loop(rate: float, seconds: float, policy: bool) -> subprocess.Popen:
    argv = [sys.executable, __file__, "bare-loop", "--rate", repr(rate), "--seconds",
            repr(seconds)] + (["--policy"] if policy else [])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    return subprocess.Popen(argv, stdout=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)


# --- cyclictest --------------------------------------------------------------------------------
def start_cyclictest(rate: float, seconds: float, policy: bool) -> Optional[subprocess.Popen]:
    if not shutil.which("cyclictest"):
        return None
    argv = ["cyclictest", "-q", "-t", "1", "-i", str(round(1e6 / rate)), "-D", f"{seconds:.0f}",
            "-h", "20000"]
    if policy:
        argv += ["-m", "-p", "80"]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def cyclictest_result(process: Optional[subprocess.Popen]) -> Optional[dict[str, Any]]:
    """p50/p99/p99.9/max (us) from cyclictest's histogram (1 us bins up to 20 ms)."""
    if process is None:
        return None
    out, _ = process.communicate(timeout=60)
    counts: dict[int, int] = {}
    overflow = 0
    maximum = None
    for line in out.splitlines():
        if re.match(r"^\d{6} ", line):
            bucket, count = line.split()[:2]
            counts[int(bucket)] = int(count)
        elif line.startswith("# Histogram Overflows:"):
            overflow = int(line.split(":")[1].split()[0])
        elif line.startswith("# Max Latencies:"):
            maximum = int(line.split(":")[1].split()[0])
    total = sum(counts.values()) + overflow
    if not total:
        return {"error": out.strip()[-300:]}
    buckets = sorted(counts)
    cumulative = np.cumsum([counts[b] for b in buckets])

    def quantile(q: float) -> float:
        index = int(np.searchsorted(cumulative, q * total))
        return float(buckets[index]) if index < len(buckets) else math.inf

    return {"p50_us": quantile(0.5), "p99_us": quantile(0.99), "p999_us": quantile(0.999),
            "max_us": maximum, "samples": total}


# --- one suite run ---------------------------------------------------------------------------
def contour_error(stamps_ns: np.ndarray, xy: np.ndarray, t0_ns: int, rate: float) -> dict:
    """Max and RMS contour error (nm) on the scored segments, real time and offline (lockstep)."""
    from ccc_paths.path import SCORED_LABELS
    from ccc_paths.presets import build_preset, PresetParams
    from ccc_tools.analysis import align_run, segment_metrics

    path = build_preset(PRESET, PresetParams())
    shift = round(path.t0 * 1e9) - t0_ns  # the run's stamps onto the built path's time
    overall = segment_metrics(align_run(path, stamps_ns + shift, xy), SCORED_LABELS)[-1]
    maxima, rms = lockstep_contour_errors(rate)
    return {
        "max_nm": round(overall.contour_max * 1e9, 2),
        "rms_nm": round(overall.contour_rms * 1e9, 2),
        "samples_scored": overall.samples,
        "lockstep_max_nm": maxima[0],
        "lockstep_rms_nm": rms[0],
        "lockstep_seeds": len(maxima),
        "lockstep_max_median_nm": round(float(np.median(maxima)), 2),
        "lockstep_max_range_nm": [min(maxima), max(maxima)],
        "lockstep_rms_median_nm": round(float(np.median(rms)), 2),
        "lockstep_rms_range_nm": [min(rms), max(rms)],
    }


@functools.lru_cache(maxsize=None)
def lockstep_contour_errors(rate: float) -> tuple[list[float], list[float]]:
    """
    The offline (lockstep) run's max and RMS contour error (nm) for sensor-noise seeds 0, 1, ...

    The max over a path is as much the sensor noise's as the loop's: a real-time run's noise
    falls on the path wherever its start lands among the samples, so it is one draw of the
    spread these seeds show (at 1 kHz, seeds 0-39: max 8.28-11.94 nm, RMS 1.90-2.04 nm), and is
    compared with their median, not with seed 0 alone.
    """
    from ccc_tools import offline_experiment

    scores = [
        offline_experiment.score(offline_experiment.run(PRESET, "pi+ccc", rate, seed=seed))
        for seed in range(LOCKSTEP_SEEDS)
    ]
    return (
        [round(s["max_contour_error_nm"], 2) for s in scores],
        [round(s["rms_contour_error_nm"], 2) for s in scores],
    )


def measure_suite(kind: str, rate: float, policy: bool, extra: Optional[dict] = None,
                  seconds: Optional[float] = None, observe: bool = True) -> dict[str, Any]:
    """
    One run of the suite in real time over the paper's path; the bare loop and cyclictest beside.

    ``kind``: ``composed`` or ``separate``. The window: the path, from its start to its end.
    ``observe``: subscribe to stage/position for the contour error (composed, this makes every
    sample also go out to DDS).
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped
    from std_msgs.msg import String

    from ccc_bringup.launcher import container_command, start_process, start_suite, stop_all
    from ccc_bringup.testing import GraphClient, private_ros_env, wait_until
    from ccc_common.qos import LATCHED, RECORD
    from ccc_common.realtime import histogram_counts, histogram_quantile, LATENESS_EDGES_US
    from ccc_paths.reference_codec import path_span_from_description

    env = private_ros_env()
    # a namespace of its own: another engineer's suite that happens to use the same ROS domain
    # must not be taken for this one (its /diagnostics status carries its own node names)
    ns = f"/ccc_load_{os.getpid()}_{time.monotonic_ns() % 10**6}"
    client = GraphClient(env, name="ccc_bench_load")
    arrays = client.collect(DiagnosticArray, "/diagnostics", 10)
    positions = (client.collect(PointStamped, f"{ns}/stage/position", RECORD) if observe
                 else [])
    descriptions = client.collect(String, f"{ns}/ccc/path_description", LATCHED)
    sets: dict[str, dict[str, Any]] = {
        "trajectory_publisher": {"sample_rate": rate, "preset": PRESET, "start_delay": 5.0},
        # 5 periods, as the shipped 5 ms at 1 kHz: at 100 Hz the shipped value is refused
        "ccc_controller": {"control_rate": rate, "tracking_time_constant": 5.0 / rate},
        "stage_driver": {"control_rate": rate},
    }
    for node, values in (extra or {}).items():
        sets[node].update(values)
    if policy:
        for node in ("ccc_controller", "stage_driver"):
            sets[node].update(POLICY)
    if kind == "composed":
        argv = ["--namespace", ns]
        for node, values in sets.items():
            for name, value in values.items():
                text = str(value).lower() if isinstance(value, bool) else str(value)
                argv += ["--set", f"{node}:{name}:={text}"]
        processes = [start_process("ccc_container", container_command(argv), env, echo=False)]
    else:
        processes = start_suite(overrides=sets, env=env, echo=False, namespace=ns)
    pids = [p.popen.pid for p in processes]
    marks: list[tuple[dict[str, str], float, float]] = []
    bare = cyclic = None
    try:
        wait_until(lambda: descriptions, 60.0, "the path description")
        t0_ns, _rate, duration = path_span_from_description(descriptions[-1].data)
        run_s = seconds or duration
        wall_t0 = t0_ns / 1e9  # real time: ROS time is the system clock
        wait_until(lambda: time.time() >= wall_t0 - 0.5, 60.0, "the path's start")
        bare = start_bare_loop(rate, run_s, policy)
        cyclic = start_cyclictest(rate, run_s, policy)
        end = wall_t0 + run_s
        seen = 0
        while time.time() < end + 1.2:
            reports = driver_reports(arrays, f"{ns}/stage_driver: stage")
            for report in reports[seen:]:
                marks.append((report, time.time(), cpu_seconds(pids)))
            seen = len(reports)
            time.sleep(0.02)
        bare_out, _ = bare.communicate(timeout=run_s + 60)
        bare_result = json.loads(bare_out.strip().splitlines()[-1])
        cyclic_result = cyclictest_result(cyclic)
        output = "".join(line for p in processes for line in p.output)
        ended = [p.name for p in processes if p.popen.poll() is not None]
    finally:
        for child in (bare, cyclic):
            if child is not None and child.poll() is None:
                child.kill()
                child.wait()
        stop_all(processes)
        client.close()
    if ended:  # a node that refused its parameters: the figures would be of a broken suite
        return {"kind": kind, "rate_hz": rate, "policy": policy,
                "error": f"{', '.join(ended)} ended during the run: {output[-600:]}"}
    inside = [m for m in marks if wall_t0 <= m[1] <= end + 1.1]
    if len(inside) < 2:
        return {"kind": kind, "rate_hz": rate, "policy": policy,
                "error": f"{len(inside)} driver reports during the path ({len(marks)} in all)"}
    first, last = inside[0], inside[-1]
    a, b = first[0], last[0]
    samples = int(b["samples"]) - int(a["samples"])

    def counts(report: dict[str, str]) -> list[int]:  # none before the first tick
        text = report.get("tick_lateness_histogram_us")
        return histogram_counts(text) if text else [0] * (len(LATENESS_EDGES_US) + 1)

    window = [bb - aa for aa, bb in zip(counts(a), counts(b))]
    received = list(positions)
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in received],
                      dtype=np.int64)
    xy = np.array([(m.point.x, m.point.y) for m in received], dtype=float).reshape(-1, 2)
    keep = (stamps >= t0_ns) & (stamps <= t0_ns + round(duration * 1e9))
    row = {
        "kind": kind,
        "rate_hz": rate,
        "policy": policy,
        "observed": observe,
        "window_s": round(last[1] - first[1], 2),
        "samples": samples,
        "late_commands": int(b["late_commands"]) - int(a["late_commands"]),
        "skipped_ticks": int(b["skipped_ticks"]) - int(a["skipped_ticks"]),
        "missed_sample_clocks": int(b["late_sample_clocks"]) - int(a["late_sample_clocks"]),
        "faults": int(b["faults"]) - int(a["faults"]),
        "lateness_bound_us": {f"p{q:g}": histogram_quantile(window, q / 100)
                              for q in (50, 99, 99.9)},
        "lateness_over_100us": round(sum(window[4:]) / max(sum(window), 1), 5),
        "lateness_over_0.5ms": round(sum(window[6:]) / max(sum(window), 1), 5),
        "lateness_last_5000_ms": {q: float(b.get(f"tick_lateness_{q}_ms", "nan"))
                                  for q in ("p50", "p99", "p999")},
        "lateness_max_bin_us": max_bin(window),
        "lateness_max_last_5000_ms": float(b.get("tick_lateness_max_ms", "nan")),
        "cpu_us_per_sample": round((last[2] - first[2]) / max(samples, 1) * 1e6, 1),
        "scheduler": b.get("scheduler", "?"),
        "gc": {k: b[k] for k in ("gc_collections", "gc_forced", "gc_max_us") if k in b},
        "contour": contour_error(stamps[keep], xy[keep], t0_ns, rate) if keep.any() else None,
        "bare_loop": bare_result,
        "cyclictest": cyclic_result,
        "policy_lines": [line.strip() for line in output.splitlines()
                         if "real-time policy" in line or "refused" in line
                         or "threads:" in line][:6],
    }
    return row


def max_bin(counts: Sequence[int]) -> str:
    """The latest non-empty lateness bin of a window, as 'a-b' us."""
    from ccc_common.realtime import LATENESS_EDGES_US

    edges = (0, *LATENESS_EDGES_US, math.inf)
    top = max((i for i, count in enumerate(counts) if count), default=0)
    return f"{edges[top]:g}-{edges[top + 1]:g}"


#: Every call to the fake card's server takes this long, as the NI-DAQmx issue (17) measured NI's
#: server over a network; the same as its real-time test (test_nidaqmx_realtime.LATENCY).
NI_CALL_LATENCY = ("--call-latency", "0.7ms", "--call-jitter", "0.2ms")


def nidaqmx_configuration() -> tuple[Optional[dict], str]:
    """The driver's overrides for the NI fake on wall time, or why it cannot run here."""
    try:
        help_text = subprocess.run(
            [sys.executable, "-m", "ccc_stage_driver.daqmx_fake_server", "--help"],
            capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.TimeoutExpired) as exc:
        return None, f"the NI fake server does not start: {exc}"
    if "--clock" not in help_text:
        return None, ("the NI fake server has no wall-clock mode (`--clock wall`, issue 17) on "
                      "this branch: rerun after it is merged")
    return {}, ""


def run_nidaqmx(policy: bool, seconds: float, rate: float, observe: bool) -> dict[str, Any]:
    """The nidaqmx backend against the fake server on wall time (issue 17's ``--clock wall``)."""
    from ccc_bringup.testing import fifo_prefix, start_fake_daq

    # the fake stands for hardware: the hog must not move its clock or its answers (FIFO 20
    # where granted, below the driver's policy), with or without the driver's policy; the rate
    # is the task's, set by the driver
    with tempfile.TemporaryDirectory() as folder:
        server, address = start_fake_daq(
            Path(folder) / "ao.jsonl", "--clock", "wall", *NI_CALL_LATENCY, prefix=fifo_prefix()
        )
        try:
            extra = {"stage_driver": {"backend": "nidaqmx", "daq_grpc_address": address}}
            return measure_suite("separate", rate, policy, extra, seconds=seconds, observe=observe)
        finally:
            server.terminate()
            server.wait(10)


# --- the report ------------------------------------------------------------------------------
def summary(row: dict[str, Any]) -> str:
    if "error" in row:
        return f"{row['kind']}: {row['error']}"
    bound = row["lateness_bound_us"]
    last = row["lateness_last_5000_ms"]
    bare = row["bare_loop"]
    cyc = row["cyclictest"]
    contour = row["contour"] or {}
    text = (
        f"{row['kind']} {row['rate_hz'] / 1000:g} kHz, "
        f"{'policy' if row['policy'] else 'no policy'}"
        f"{', observed' if row.get('observed') else ''}"
        f" ({row['scheduler']}): {row['samples']} samples in {row['window_s']} s; tick lateness "
        f"p50 <= {bound['p50']:g} us, p99 <= {bound['p99']:g} us, p99.9 <= {bound['p99.9']:g} us "
        f"(last 5000: {last['p50'] * 1e3:.0f} / {last['p99'] * 1e3:.0f} / {last['p999'] * 1e3:.0f}"
        f" us), max in {row['lateness_max_bin_us']} us (last 5000: "
        f"{row['lateness_max_last_5000_ms']:.3f} ms), {100 * row['lateness_over_0.5ms']:.2f} % "
        f"> 0.5 ms; late commands {row['late_commands']} "
        f"({100 * row['late_commands'] / max(row['samples'], 1):.2f} %), skipped "
        f"{row['skipped_ticks']}, missed sample clocks {row['missed_sample_clocks']}; CPU "
        f"{row['cpu_us_per_sample']:.0f} us/sample; contour max {contour.get('max_nm', '-')} nm "
        f"RMS {contour.get('rms_nm', '-')} nm (lockstep seed 0: {contour.get('lockstep_max_nm', '-')}"
        f" / {contour.get('lockstep_rms_nm', '-')}; {contour.get('lockstep_seeds', '-')} seeds: "
        f"max median {contour.get('lockstep_max_median_nm', '-')}, "
        f"{contour.get('lockstep_max_range_nm', '-')}, RMS median "
        f"{contour.get('lockstep_rms_median_nm', '-')}, {contour.get('lockstep_rms_range_nm', '-')})\n"
        f"   bare loop ({bare['scheduler']}): p50 {bare['p50_us']:.0f} p99 {bare['p99_us']:.0f} "
        f"p99.9 {bare['p999_us']:.0f} max {bare['max_us']:.0f} us, "
        f"{100 * bare['over_0.5ms']:.2f} % > 0.5 ms"
    )
    if cyc and "error" not in cyc:
        text += (f"\n   cyclictest{' -m -p 80' if row['policy'] else ''}: p50 {cyc['p50_us']:g} "
                 f"p99 {cyc['p99_us']:g} p99.9 {cyc['p999_us']:g} max {cyc['max_us']} us")
    return text


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("role", nargs="?", choices=("all", "bare-loop"), default="all")
    parser.add_argument("--short", action="store_true", help="composed 1 kHz only")
    parser.add_argument("--only", help="configurations whose label contains this")
    parser.add_argument("--no-load", action="store_true", help="the same runs without the load")
    parser.add_argument("--cpu-only", action="store_true",
                        help="the CPU hogs without the allocation churn and the file I/O")
    parser.add_argument("--json", type=Path, help="write every row to this file")
    parser.add_argument("--no-observe", action="store_true",
                        help="skip the observed run (the contour error)")
    parser.add_argument("--nidaqmx-seconds", type=float, default=60.0)
    parser.add_argument("--nidaqmx-rate", type=float, default=200.0)
    # bare-loop role
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--policy", action="store_true")
    args = parser.parse_args(argv)
    if args.role == "bare-loop":
        print(json.dumps(bare_loop(args.rate, args.seconds, args.policy)), flush=True)
        return 0
    gc.collect()
    configurations = [("composed 1 kHz", "composed", 1000.0), ("composed 2 kHz", "composed",
                      2000.0), ("separate processes 1 kHz", "separate", 1000.0),
                      ("nidaqmx fake on wall time", "nidaqmx", args.nidaqmx_rate)]
    if args.short:
        configurations = configurations[:1]
    if args.only:
        configurations = [c for c in configurations if args.only in c[0]]
    cores = os.cpu_count() or 1
    rows: list[dict[str, Any]] = []
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
    for label, kind, rate in configurations:
        if kind == "nidaqmx":
            _extra, reason = nidaqmx_configuration()
            if reason:
                print(f"{label}: skipped: {reason}", flush=True)
                rows.append({"kind": "nidaqmx", "skipped": reason})
                continue
        # timing unobserved (a subscriber to stage/position costs the composed loop a DDS
        # publish per sample), then the contour error with the policy, observed
        runs = [(False, False), (True, False)] + [(True, True)] * (
            not args.no_observe and kind != "nidaqmx")
        for policy, observe in runs:
            with (nullcontext() if args.no_load else load(cores, args.cpu_only)) as what:
                if what:
                    print(f"load: {what}", flush=True)
                if kind == "nidaqmx":
                    row = run_nidaqmx(policy, args.nidaqmx_seconds, rate, observe)
                else:
                    row = measure_suite(kind, rate, policy, observe=observe)
            row["label"] = label
            row["load"] = "none" if args.no_load else what
            row["loadavg"] = [round(x, 2) for x in os.getloadavg()]
            rows.append(row)
            print(summary(row) + f"\n   load average {row['loadavg']}", flush=True)
            for line in row.get("policy_lines", []):
                print(f"   | {line[:240]}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


@contextmanager
def nullcontext() -> Iterator[str]:
    yield ""


if __name__ == "__main__":
    sys.exit(main())
