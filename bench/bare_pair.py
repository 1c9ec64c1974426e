# SPDX-License-Identifier: Apache-2.0
"""
The bare pair: the reference every suite benchmark is compared against (issue #8).

A two-process ping-pong of PointStamped -> Vector3Stamped with the suite's QoS and executor and
nothing else. The sampler publishes ``bare/sample`` (stamped k * period), the echo answers each
sample on ``bare/answer`` with the same stamp. No stage model, no control law: what is left is the
middleware hop, rclpy's callbacks and the scheduler, so the difference between a suite benchmark
and this pair, run beside it in the same run, is the suite's own work.

Modes:
- ``lockstep``: publish sample k, wait for its answer, then k + 1 (re-sent after 0.2 s without an
  answer). Steps/s and the round trip. QoS: ccc_common.qos.STREAM both ways.
- ``realtime``: a deadline loop at ``rate``, absolute deadlines t0 + k / rate. Between deadlines
  the sampler spins (``spin_once(timeout_sec=remaining)``) so answers are processed, and at
  deadline k it publishes sample k. It waits as the stage driver does
  (ccc_common.node_main.spin_nodes: 1 ns timer slack, wake EARLY_WAKE_NS early, poll the rest).
  A late wake-up still takes every tick, back to back (counted ``ticks_caught_up``), so no tick is
  skipped. The answer to sample k is on time when it arrives before deadline k + 1, as the driver
  counts it. QoS: the sampler subscribes STREAM, the echo LATEST (best effort, depth 1: the
  controller's subscription).

CPU per step: each process's own CPU time (``time.process_time``, all threads, DDS's included)
over the measured steps, warm-up excluded. Each role prints one line ``BARE_PAIR_RESULT {json}``
at the end. ``one`` runs both nodes in one process with one EventsExecutor.

    python bench/bare_pair.py [--across]            # every kind, printed with a Markdown table
    python bench/bare_pair.py echo --mode realtime   # one role (the sampler in another shell)
    python bench/bare_pair.py sampler --mode realtime --rate 2000 --seconds 5

From another benchmark, in the same run as its own measurement (bench/ on sys.path)::

    from bare_pair import run_bare_pair, summary
    row = run_bare_pair("realtime", rate=1000.0, seconds=5.0, env=env)
    print(summary(row))
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import time
from typing import Any, Mapping, Optional, Sequence

RESULT_MARKER = "BARE_PAIR_RESULT "
try:  # the stage driver's deadline loop settings, so both loops wait alike
    from ccc_common.node_main import EARLY_WAKE_NS
    from ccc_common.node_main import reduce_timer_slack as _reduce_timer_slack
except ImportError:  # an older ccc_common: the same values here
    EARLY_WAKE_NS = 60_000

    def _reduce_timer_slack() -> None:
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(29, 1, 0, 0, 0)  # PR_SET_TIMERSLACK, 1 ns
        except (OSError, AttributeError):
            pass
EARLY_WAKE_S = EARLY_WAKE_NS / 1e9
SAMPLE_TOPIC = "bare/sample"
ANSWER_TOPIC = "bare/answer"
RETRANSMIT_S = 0.2
# frame_id of a sample: warm-up, measured, the end of the run (the echo then reports) or a probe
# before the run; the echo's answer carries the same frame_id
WARMUP, MEASURED, DONE, PROBE = "w", "m", "done", "probe"


def _percentiles_ms(values: Sequence[float]) -> dict[str, Optional[float]]:
    import numpy as np

    if not len(values):
        return {"p50_ms": None, "p99_ms": None, "max_ms": None}
    array = np.asarray(values) * 1e3
    p50, p99 = np.percentile(array, [50, 99])
    return {
        "p50_ms": round(float(p50), 4),
        "p99_ms": round(float(p99), 4),
        "max_ms": round(float(array.max()), 4),
    }


def _stamp(k: int, period_ns: int):
    from builtin_interfaces.msg import Time

    ns = k * period_ns
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _stamp_key(stamp: Any, period_ns: int) -> int:
    return round((stamp.sec * 1_000_000_000 + stamp.nanosec) / period_ns)


class _Context:
    """An rclpy context, the nodes of one process and one EventsExecutor spinning them."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.experimental import EventsExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.executor = EventsExecutor(context=self.context)
        self.nodes: list = []

    def node(self, name: str):
        from rclpy.node import Node

        node = Node(name, context=self.context)
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (remaining := end - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=remaining)

    def spin_until(self, condition, timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while not condition():
            remaining = end - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"bare pair: timed out after {timeout} s waiting for {what}")
            self.executor.spin_once(timeout_sec=min(remaining, 0.05))

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _qos(mode: str) -> tuple[Any, Any]:
    """(the sampler's subscription QoS, the echo's subscription QoS); publishers use STREAM."""
    from ccc_common.qos import LATEST, STREAM

    return (STREAM, STREAM) if mode == "lockstep" else (STREAM, LATEST)


class Echo:
    """Answers every sample with a Vector3Stamped of the same stamp; counts its own CPU."""

    def __init__(self, ctx: _Context, mode: str) -> None:
        from geometry_msgs.msg import PointStamped, Vector3Stamped
        from ccc_common.qos import STREAM

        self.node = ctx.node("bare_echo")
        self._answer_type = Vector3Stamped
        self.pub = self.node.create_publisher(Vector3Stamped, ANSWER_TOPIC, STREAM)
        self.node.create_subscription(PointStamped, SAMPLE_TOPIC, self._on_sample, _qos(mode)[1])
        self.received = self.measured = 0
        self.cpu_start: Optional[float] = None
        self.cpu_end: Optional[float] = None
        self.done = False

    def _on_sample(self, msg) -> None:
        frame = msg.header.frame_id
        self.received += 1
        if frame == MEASURED:
            if self.cpu_start is None:
                self.cpu_start = time.process_time()
            self.measured += 1
        elif frame == DONE and not self.done:
            self.cpu_end = time.process_time()
            self.done = True
        answer = self._answer_type()
        answer.header.stamp = msg.header.stamp
        answer.header.frame_id = frame
        answer.vector.x, answer.vector.y = msg.point.x, msg.point.y
        self.pub.publish(answer)

    def result(self, steps: Optional[int] = None) -> dict[str, Any]:
        cpu = (self.cpu_end or time.process_time()) - (self.cpu_start or time.process_time())
        steps = steps or self.measured
        return {
            "role": "echo",
            "pid": os.getpid(),
            "samples_received": self.received,
            "samples_measured": self.measured,
            "cpu_s": round(cpu, 6),
            "cpu_us_per_step": round(cpu / steps * 1e6, 2) if steps else None,
        }


class Sampler:
    """Publishes samples and takes their answers (both modes' loops are methods)."""

    def __init__(self, ctx: _Context, mode: str, rate: float) -> None:
        from geometry_msgs.msg import PointStamped, Vector3Stamped
        from ccc_common.qos import STREAM

        self.ctx = ctx
        self.mode = mode
        self.rate = rate
        self.period_ns = round(1e9 / rate)
        self.node = ctx.node("bare_sampler")
        self._sample_type = PointStamped
        self.pub = self.node.create_publisher(PointStamped, SAMPLE_TOPIC, STREAM)
        self.sub = self.node.create_subscription(
            Vector3Stamped, ANSWER_TOPIC, self._on_answer, _qos(mode)[0]
        )
        self.answered_at: dict[int, float] = {}  # k -> monotonic time its answer was taken
        self.published_at: dict[int, float] = {}
        self.done_answered = self.probe_answered = False

    def _on_answer(self, msg) -> None:
        frame = msg.header.frame_id
        if frame in (DONE, PROBE):
            self.done_answered |= frame == DONE
            self.probe_answered |= frame == PROBE
            return
        k = _stamp_key(msg.header.stamp, self.period_ns)
        self.answered_at.setdefault(k, time.monotonic())

    def publish(self, k: int, frame: str) -> None:
        msg = self._sample_type()
        msg.header.stamp = _stamp(k, self.period_ns)
        msg.header.frame_id = frame
        msg.point.x = msg.point.y = k * 1e-9
        self.pub.publish(msg)
        self.published_at.setdefault(k, time.monotonic())

    def wait_for_echo(self, timeout: float) -> None:
        """Both directions matched (DDS level), then one probe answered (re-sent until it is)."""
        self.ctx.spin_until(
            lambda: self.pub.get_subscription_count() >= 1
            and self.sub.get_publisher_count() >= 1,
            timeout,
            "the echo to match both topics",
        )
        end = time.monotonic() + timeout
        while not self.probe_answered:
            if time.monotonic() > end:
                raise TimeoutError("bare pair: the echo matched but never answered")
            self.publish(0, PROBE)
            self.ctx.spin_for(0.05)
        self.published_at.clear()

    def finish(self, timeout: float = 5.0) -> None:
        """Tell the echo the run ended (re-sent until it answers: best effort may drop it)."""
        end = time.monotonic() + timeout
        while not self.done_answered and time.monotonic() < end:
            self.publish(0, DONE)
            self.ctx.spin_for(0.02)

    # lockstep -----------------------------------------------------------------------------------
    def lockstep(self, steps: int, warmup: int) -> dict[str, Any]:
        round_trips: list[float] = []
        t_start = cpu_start = 0.0
        retransmits = 0
        for k in range(warmup + steps):
            if k == warmup:
                t_start, cpu_start = time.perf_counter(), time.process_time()
            frame = WARMUP if k < warmup else MEASURED
            self.publish(k, frame)
            sent = time.monotonic()
            while k not in self.answered_at:
                self.ctx.executor.spin_once(timeout_sec=RETRANSMIT_S)
                if k not in self.answered_at and time.monotonic() - sent >= RETRANSMIT_S:
                    self.publish(k, frame)
                    sent = time.monotonic()
                    retransmits += 1
            if k >= warmup:
                round_trips.append(self.answered_at[k] - self.published_at[k])
            self.answered_at.pop(k - 2, None)
            self.published_at.pop(k - 2, None)
        elapsed = time.perf_counter() - t_start
        cpu = time.process_time() - cpu_start
        return {
            "role": "sampler",
            "pid": os.getpid(),
            "mode": "lockstep",
            "steps": steps,
            "warmup_steps": warmup,
            "seconds": round(elapsed, 4),
            "steps_per_s": round(steps / elapsed, 1),
            "round_trip": _percentiles_ms(round_trips),
            "retransmits": retransmits,
            "cpu_s": round(cpu, 6),
            "cpu_us_per_step": round(cpu / steps * 1e6, 2),
        }

    # real time ----------------------------------------------------------------------------------
    def realtime(self, seconds: float, warmup_s: float) -> dict[str, Any]:
        period = 1.0 / self.rate
        warmup = round(warmup_s * self.rate)
        total = warmup + round(seconds * self.rate)
        lateness = [0.0] * total
        executor = self.ctx.executor
        t0 = time.monotonic() + 0.01
        t_start = cpu_start = 0.0
        caught_up = 0  # ticks taken more than one period after their deadline (a stall)
        _reduce_timer_slack()
        for k in range(total):
            deadline = t0 + k * period
            # the stage driver's wait (ccc_common.node_main.spin_nodes): spin until EARLY_WAKE
            # before the deadline, then poll, and take the tick from a quarter of it before
            while (remaining := deadline - time.monotonic()) > EARLY_WAKE_S / 4:
                executor.spin_once(timeout_sec=max(remaining - EARLY_WAKE_S, 0.0))
            if k == warmup:
                t_start, cpu_start = time.perf_counter(), time.process_time()
            self.publish(k, WARMUP if k < warmup else MEASURED)
            late = self.published_at[k] - deadline
            lateness[k] = late
            caught_up += late > period
        # the answer to the last sample may arrive during the following period
        end = t0 + total * period
        while (remaining := end - time.monotonic()) > 0:
            executor.spin_once(timeout_sec=remaining)
        elapsed = time.perf_counter() - t_start
        cpu = time.process_time() - cpu_start
        measured = range(warmup, total)
        on_time = sum(
            1
            for k in measured
            if k in self.answered_at and self.answered_at[k] < t0 + (k + 1) * period
        )
        answered = sum(1 for k in measured if k in self.answered_at)
        n = len(measured)
        round_trips = [
            self.answered_at[k] - self.published_at[k] for k in measured if k in self.answered_at
        ]
        return {
            "role": "sampler",
            "pid": os.getpid(),
            "mode": "realtime",
            "rate_hz": self.rate,
            "samples": n,
            "warmup_samples": warmup,
            "seconds": round(elapsed, 4),
            "samples_per_s": round(n / elapsed, 1),
            "answered": answered,
            "late_fraction": round(1.0 - on_time / n, 5),
            "unanswered_fraction": round(1.0 - answered / n, 5),
            "round_trip": _percentiles_ms(round_trips),
            "tick_lateness": _percentiles_ms(lateness[warmup:]),
            "ticks_caught_up": int(caught_up),
            "skipped_ticks": n - sum(1 for k in measured if k in self.published_at),
            "cpu_s": round(cpu, 6),
            "cpu_us_per_step": round(cpu / n * 1e6, 2),
        }


def run_sampler(
    mode: str,
    rate: float = 1000.0,
    seconds: float = 5.0,
    steps: int = 5000,
    warmup: float = 0.5,
    match_timeout: float = 30.0,
) -> dict[str, Any]:
    """The sampler role (the echo runs in another process). ``warmup``: s (real time) / 1000s."""
    ctx = _Context()
    try:
        sampler = Sampler(ctx, mode, rate)
        sampler.wait_for_echo(match_timeout)
        if mode == "lockstep":
            result = sampler.lockstep(steps, max(1, round(warmup * 1000)))
        else:
            result = sampler.realtime(seconds, warmup)
        sampler.finish()
        result["echo_acknowledged_end"] = sampler.done_answered
        return result
    finally:
        ctx.close()


def run_echo(mode: str, idle_timeout: float = 60.0) -> dict[str, Any]:
    """The echo role: answer until the sampler says "done" (or nothing came for idle_timeout)."""
    ctx = _Context()
    try:
        echo = Echo(ctx, mode)
        last = (time.monotonic(), 0)
        while not echo.done:
            ctx.executor.spin_once(timeout_sec=0.1)
            if echo.received != last[1]:
                last = (time.monotonic(), echo.received)
            elif time.monotonic() - last[0] > idle_timeout:
                break
        if echo.done:
            ctx.spin_for(0.2)  # answer the re-sent "done"s until the sampler heard one
        return echo.result()
    finally:
        ctx.close()


def run_one_process(
    mode: str, rate: float = 1000.0, seconds: float = 5.0, steps: int = 5000, warmup: float = 0.5
) -> dict[str, Any]:
    """Both nodes in this process, one EventsExecutor; the CPU figure is the process's."""
    ctx = _Context()
    try:
        echo = Echo(ctx, mode)
        sampler = Sampler(ctx, mode, rate)
        sampler.wait_for_echo(30.0)
        if mode == "lockstep":
            result = sampler.lockstep(steps, max(1, round(warmup * 1000)))
        else:
            result = sampler.realtime(seconds, warmup)
        result["echo_samples_received"] = echo.received
        result["role"] = "one_process"
        return result
    finally:
        ctx.close()


def _child_env(env: Optional[Mapping[str, str]]) -> dict[str, str]:
    child = dict(os.environ if env is None else env)
    child["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
    child["PYTHONUNBUFFERED"] = "1"
    return child


def _role_argv(role: str, args: Sequence[str], netns: Optional[str]) -> list[str]:
    argv = [sys.executable, str(Path(__file__).resolve()), role, *args]
    return ["ip", "netns", "exec", netns, *argv] if netns else argv


def _parse_result(output: str, role: str) -> dict[str, Any]:
    for line in reversed(output.splitlines()):
        if line.startswith(RESULT_MARKER):
            return json.loads(line[len(RESULT_MARKER):])
    raise RuntimeError(f"bare pair: the {role} printed no result:\n{output[-2000:]}")


def run_bare_pair(
    mode: str = "lockstep",
    rate: float = 1000.0,
    seconds: float = 5.0,
    steps: int = 5000,
    one_process: bool = False,
    env: Optional[Mapping[str, str]] = None,
    netns: tuple[Optional[str], Optional[str]] = (None, None),
    warmup: float = 0.5,
    timeout: Optional[float] = None,
    echo_env: Optional[Mapping[str, str]] = None,
) -> dict[str, Any]:
    """
    Run the bare pair in child processes and return the numbers.

    ``mode``: ``lockstep`` (``steps`` after ``warmup`` * 1000 warm-up steps) or ``realtime``
    (``seconds`` at ``rate`` after ``warmup`` s). ``env``: the children's environment
    (ROS_DOMAIN_ID, discovery range, RMW settings; default this process's); ``echo_env``, if given,
    the echo's (its own ROS_STATIC_PEERS across namespaces). ``netns``: (sampler's, echo's) network
    namespace; a role with one runs under ``ip netns exec <ns>`` (root only). ``one_process``: both
    nodes in one child process (``netns[0]`` applies). ``timeout``: s for the whole run.

    Returns the sampler's result: ``mode``; lockstep ``steps``, ``steps_per_s``; real time
    ``rate_hz``, ``samples``, ``samples_per_s``, ``late_fraction`` (answer to k after deadline
    k + 1, or none), ``unanswered_fraction``, ``tick_lateness`` and ``skipped_ticks``,
    ``ticks_caught_up``; both ``round_trip`` ({p50,p99,max}_ms, sample sent -> answer taken),
    ``cpu_us_per_step`` (the sampler's; one process: both nodes'). Two processes add ``echo``
    (``cpu_us_per_step`` per sample sent, ``samples_received``...). Then ``one_process``,
    ``netns`` and ``loadavg`` (1, 5, 15 min at the end of the run).
    """
    if mode not in ("lockstep", "realtime"):
        raise ValueError(f"mode must be lockstep or realtime, not {mode!r}")
    args = [
        "--mode", mode, "--rate", repr(rate), "--seconds", repr(seconds), "--steps", str(steps),
        "--warmup", repr(warmup),
    ]
    child_env = _child_env(env)
    budget = timeout or (60.0 + (seconds + warmup if mode == "realtime" else steps / 200.0))
    if one_process:
        done = subprocess.run(
            _role_argv("one", args, netns[0]), env=child_env, capture_output=True, text=True,
            timeout=budget,
        )
        result = _parse_result(done.stdout + done.stderr, "one-process pair")
    else:
        echo = subprocess.Popen(
            _role_argv("echo", ["--mode", mode], netns[1]),
            env=child_env if echo_env is None else _child_env(echo_env), text=True,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
        )
        try:
            sampler = subprocess.run(
                _role_argv("sampler", args, netns[0]), env=child_env, capture_output=True,
                text=True, timeout=budget,
            )
            echo_out, _ = echo.communicate(timeout=10.0)
        finally:
            if echo.poll() is None:
                echo.kill()
                echo.wait()
        result = _parse_result(sampler.stdout + sampler.stderr, "sampler")
        echo_result = _parse_result(echo_out, "echo")
        # per sample of the run (the sampler's count): in real time the echo's depth-1 best-effort
        # subscription may take fewer than were sent
        n = result.get("samples") or result.get("steps")
        echo_result["cpu_us_per_received"] = echo_result["cpu_us_per_step"]
        echo_result["cpu_us_per_step"] = round(echo_result["cpu_s"] / n * 1e6, 2) if n else None
        result["echo"] = echo_result
    result["one_process"] = one_process
    result["netns"] = list(netns) if any(netns) else None
    result["loadavg"] = [round(x, 2) for x in os.getloadavg()]
    return result


def _ms(value: Optional[float]) -> str:
    return "-" if value is None else f"{value:.3f}"


def summary(row: Mapping[str, Any]) -> str:
    """One line of a result, as the benchmarks print it."""
    where = "one process" if row.get("one_process") else "two processes"
    if row.get("netns"):
        where += " across namespaces"
    echo_cpu = row.get("echo", {}).get("cpu_us_per_step")
    cpu = f"CPU {row['cpu_us_per_step']:.0f} us/step" + (
        f" sampler + {echo_cpu:.0f} echo" if echo_cpu is not None else " (both nodes)"
    )
    rt = row["round_trip"]
    load = " ".join(f"{x:.2f}" for x in row["loadavg"])
    if row["mode"] == "lockstep":
        return (
            f"bare pair lockstep, {where}: {row['steps_per_s']:,.0f} steps/s, round trip p50 "
            f"{_ms(rt['p50_ms'])} ms p99 {_ms(rt['p99_ms'])} ms; {cpu}; load {load}"
        )
    lat = row["tick_lateness"]
    return (
        f"bare pair real time {row['rate_hz']:g} Hz, {where}: {row['samples_per_s']:,.0f} "
        f"samples/s, {100 * row['late_fraction']:.2f} % late, round trip p50 "
        f"{_ms(rt['p50_ms'])} p99 {_ms(rt['p99_ms'])} ms; tick lateness p50 {_ms(lat['p50_ms'])} "
        f"p99 {_ms(lat['p99_ms'])} max {_ms(lat['max_ms'])} ms, {row['skipped_ticks']} skipped, "
        f"{row['ticks_caught_up']} caught up; {cpu}; load {load}"
    )


def run_all(
    steps: int, seconds: float, across: bool = False, json_path: Optional[str] = None
) -> int:
    """
    Lockstep and real time at 1 and 2 kHz: two processes, one process, (across) two namespaces.

    Every run gets a random ROS_DOMAIN_ID in 150-199 and this process's discovery range
    (LOCALHOST if unset); across the namespaces ccc_bringup.netns.ros_env's.
    """
    import random

    base = dict(os.environ)
    base.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    def domain_env() -> dict[str, str]:
        return dict(base, ROS_DOMAIN_ID=str(random.randint(150, 199)))

    kinds: list[tuple[str, float]] = [("lockstep", 1000.0), ("realtime", 1000.0),
                                      ("realtime", 2000.0)]
    rows = []
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
    for one in (False, True):
        for mode, rate in kinds:
            rows.append(run_bare_pair(mode, rate, seconds, steps, one, domain_env()))
            print(summary(rows[-1]), flush=True)
    if across:
        from ccc_bringup import netns

        reason = netns.unavailable_reason()
        if reason:
            print(f"across namespaces skipped: {reason}", flush=True)
        else:
            with netns.namespace_pair() as pair:
                for mode, rate in kinds:
                    env = domain_env()
                    rows.append(run_bare_pair(
                        mode, rate, seconds, steps, env=netns.ros_env(env, pair, "a"),
                        echo_env=netns.ros_env(env, pair, "b"), netns=(pair.a, pair.b),
                    ))
                    print(summary(rows[-1]), flush=True)
    print_table(rows)
    if json_path:
        Path(json_path).write_text(json.dumps(rows, indent=2))
    return 0


def print_table(rows: Sequence[Mapping[str, Any]]) -> None:
    """The results as a Markdown table."""
    print("\n| bare pair | where | steps or samples/s | late | round trip p50 / p99 (ms) "
          "| tick lateness p50 / p99 / max (ms) | skipped | CPU us/step sampler / echo | load |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for row in rows:
        where = "one process" if row["one_process"] else (
            "2 namespaces" if row.get("netns") else "2 processes"
        )
        rt = row["round_trip"]
        echo_cpu = row.get("echo", {}).get("cpu_us_per_step")
        cpu = f"{row['cpu_us_per_step']:.0f} / " + (
            f"{echo_cpu:.0f}" if echo_cpu is not None else "(one process)"
        )
        if row["mode"] == "lockstep":
            name, rate, late, ticks, skipped = "lockstep", row["steps_per_s"], "-", "-", "-"
        else:
            lat = row["tick_lateness"]
            name, rate = f"real time {row['rate_hz']:g} Hz", row["samples_per_s"]
            late = f"{100 * row['late_fraction']:.2f} %"
            ticks = f"{lat['p50_ms']:.3f} / {lat['p99_ms']:.3f} / {lat['max_ms']:.2f}"
            skipped = str(row["skipped_ticks"])
        print(f"| {name} | {where} | {rate:,.0f} | {late} | {rt['p50_ms']:.3f} / "
              f"{rt['p99_ms']:.3f} | {ticks} | {skipped} | {cpu} | "
              f"{row['loadavg'][0]:.2f} |")


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("role", nargs="?", choices=("all", "sampler", "echo", "one"),
                        default="all")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--seconds", type=float, default=5.0, help="real time: measured s")
    parser.add_argument("--steps", type=int, default=5000, help="lockstep: measured steps")
    parser.add_argument("--warmup", type=float, default=0.5,
                        help="s of warm-up (lockstep: 1000 steps per s)")
    parser.add_argument("--across", action="store_true",
                        help="role all: also across two network namespaces (root; veth pair)")
    parser.add_argument("--json", help="role all: also write the results to this file")
    args = parser.parse_args(argv)
    if args.role == "sampler":
        result = run_sampler(args.mode, args.rate, args.seconds, args.steps, args.warmup)
    elif args.role == "echo":
        result = run_echo(args.mode)
    elif args.role == "one":
        result = run_one_process(args.mode, args.rate, args.seconds, args.steps, args.warmup)
    else:
        return run_all(args.steps, args.seconds, args.across, args.json)
    result["loadavg"] = [round(x, 2) for x in os.getloadavg()]
    print(RESULT_MARKER + json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
