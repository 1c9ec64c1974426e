# SPDX-License-Identifier: Apache-2.0
"""
The nidaqmx backend on a card's clock: real time over gRPC, write failures, a dead server.

The fake NI gRPC Device Server (``ccc_stage_driver.daqmx_fake_server``) runs here on wall time
(``--clock wall``: the sample clock runs at the configured rate whoever waits, a write is latched
at the next edge, a late wait reports the missed edges) with a transport latency on every call
(``--call-latency``), or on virtual time where a run must be deterministic. Checked with counts and
states, not timings: missed sample clocks, FAULT lines, exit codes, the values the card was left
at, the driver's CPU while it is latched on a dead server.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
import pytest

from ccc_bringup.launcher import recorder_command, start_process
from ccc_bringup.suite import command_line, lockstep_overrides, SUITE
from ccc_bringup.testing import (
    diagnostic_status,
    DriverResponder,
    fifo_prefix,
    GraphClient,
    private_ros_env,
    start_fake_daq,
    start_suite,
    stop_all,
    wait_until,
)

pytestmark = pytest.mark.ros
pytest.importorskip("nidaqmx", reason="nidaqmx (pip install 'nidaqmx[grpc]') is not installed")
pytest.importorskip("grpc", reason="grpcio (pip install 'nidaqmx[grpc]') is not installed")

DRIVER = [spec for spec in SUITE if spec.executable == "stage_driver"]
#: Transport latency of every call, as the issue measured NI's server over a network.
LATENCY = ("--call-latency", "0.7ms", "--call-jitter", "0.2ms")


#: The driver's real-time policy (docs/realtime.md) as a lab sets it for a card's clock: FIFO above
#: the (fake) card's server, memory locked, Python's collector out of the loop. Where the OS
#: refuses a part the driver says so in one line and runs without it.
REAL_TIME_POLICY = {"realtime_priority": 80, "lock_memory": True, "gc_policy": "deferred"}


def recorded_writes(writes: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in writes.read_text().splitlines() if line.strip()]


def rate_overrides(rate: float) -> dict[str, dict[str, Any]]:
    """The suite at ``rate`` (Hz): driver, controller and reference at the same rate."""
    return {
        "ccc_controller": {"control_rate": rate, "tracking_time_constant": 5.0 / rate},
        "trajectory_publisher": {"sample_rate": rate, "preset": "line_circle"},
    }


def driver_status(arrays: Any) -> dict[str, Any]:
    return diagnostic_status(arrays, "/stage_driver: stage")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (s), from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def driver_lines(process: Any) -> list[str]:
    return [line.rstrip("\n") for line in process.output]


# ----------------------------------------------------------------------------- a dead server


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
@pytest.mark.parametrize(
    "call", ["WriteAnalogF64", "WaitForNextSampleClock", "ReadAnalogF64"],
    ids=["write", "wait", "read"],
)
def test_the_server_killed_in_a_call_is_one_fault_line_no_busy_loop_and_a_clean_exit(
    tmp_path, mode, call
):
    """
    ERROR at once, one FAULT line, no traceback; latched, the driver idles; Ctrl-C exits 0.

    The release line says what is known: the safe value could not be written, and the card
    holds the last output it acknowledged (the last write the server took).
    """
    writes = tmp_path / "ao.jsonl"
    server, address = start_fake_daq(writes, "--kill-after", "300", "--kill-call", call)
    env = private_ros_env()
    client = GraphClient(env)
    responder = DriverResponder(client)
    responder.command = (2.0, 1.5)
    processes = start_suite(
        env=env,
        echo=False,
        lockstep=mode == "lockstep",
        specs=DRIVER,
        overrides={"stage_driver": {"backend": "nidaqmx", "daq_grpc_address": address,
                                    "wait_for_subscribers": 1}},
    )
    driver = processes[0].popen
    try:
        latched = responder.wait_for(lambda d: d.get("state") == "fault", 60.0, "the fault")
        assert server.wait(10) == -signal.SIGKILL  # it died in the call, as asked
        assert latched["level"] == DiagnosticStatus.ERROR and "nidaqmx backend" in latched["fault"]
        assert "\n" not in latched["fault"]
        assert driver.poll() is None, "the driver must stay up"
        # no busy loop: latched on a dead server the driver takes a few percent of a core
        time.sleep(1.0)  # the retries back off to one a second
        before, started = cpu_seconds(driver.pid), time.monotonic()
        time.sleep(3.0)
        share = (cpu_seconds(driver.pid) - before) / (time.monotonic() - started)
        status = responder.latest()
        assert share < 0.05, f"the latched driver took {share:.0%} of a core"
        assert int(status["skipped_ticks"]) < 100, status
        driver.send_signal(signal.SIGINT)
        assert driver.wait(30) == 0
    finally:
        stop_all(processes)
        client.close()
        if server.poll() is None:
            server.kill()
    lines = driver_lines(processes[0])
    text = "\n".join(lines)
    assert "Traceback" not in text and "FATAL" not in text, text
    assert sum("FAULT:" in line for line in lines) == 1, text
    acknowledged = recorded_writes(writes)[-1]["values"]  # the last write the card took
    released = [line for line in lines if "released the nidaqmx backend" in line]
    assert released and "could not be written" in released[0], text
    held = f"({acknowledged[0]}, {acknowledged[1]}) V"
    assert f"acknowledged, {held}" in released[0], (held, released[0])


# ----------------------------------------------------------------------------- a failing write


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_failing_write_is_a_latched_fault_and_the_ramp_to_safe_finishes_on_its_own(
    tmp_path, mode
):
    """
    One AO write failing with DAQmx -200088: one FAULT line, the driver up, the card ramped to 0 V.

    In lockstep the commands stop after the fault (as the controller's watchdog stops them) and
    the ramp goes on at the control rate on the driver's own clock, to the safe value.
    """
    writes = tmp_path / "ao.jsonl"
    server, address = start_fake_daq(
        writes, "--fail-after", "1000", "--error", "-200088", "--fail-call", "WriteAnalogF64"
    )
    env = private_ros_env()
    client = GraphClient(env)
    responder = DriverResponder(client)
    responder.command = (3.0, 2.0)
    processes = start_suite(
        env=env,
        echo=False,
        lockstep=mode == "lockstep",
        specs=DRIVER,
        overrides={"stage_driver": {"backend": "nidaqmx", "daq_grpc_address": address,
                                    "wait_for_subscribers": 1, "command_timeout": 5.0}},
    )
    driver = processes[0].popen
    try:
        latched = responder.wait_for(lambda d: d.get("state") == "fault", 60.0, "the fault")
        responder.answering = False  # a watchdog stops commanding a faulted driver
        assert "-200088" in latched["fault"] and "write" in latched["fault"]
        # from up to 3 V at 20 V/s: up to 150 ms of ramp at 1 kHz, with no command coming in
        wait_until(
            lambda: recorded_writes(writes)[-1]["values"] == [0.0, 0.0], 20.0, "0 V on the card"
        )
        assert driver.poll() is None
        driver.send_signal(signal.SIGINT)
        assert driver.wait(30) == 0
    finally:
        stop_all(processes)
        client.close()
        server.terminate()
        server.wait(10)
    timed = np.array([w["values"] for w in recorded_writes(writes) if w["timed"]])
    peak = int(np.argmax(timed[:, 0]))  # where the ramp to safe began
    ramp = timed[peak:]
    assert timed[peak, 0] >= 1.0, timed[peak]  # it was following the 3 V command
    assert np.abs(np.diff(ramp, axis=0)).max() <= 20.0 * 1e-3 + 1e-12  # ramp_rate, per period
    assert len(ramp) >= timed[peak, 0] / (20.0 * 1e-3) and ramp[-1].tolist() == [0.0, 0.0]
    lines = driver_lines(processes[0])
    assert sum("FAULT:" in line for line in lines) == 1 and "Traceback" not in "\n".join(lines)
    assert any("last output (0.0, 0.0) V" in line for line in lines), lines


# ----------------------------------------------------------------------------- real time over gRPC


def recorded_run(tmp_path: Path, name: str, address: str, rate: float, lockstep: bool,
                 seconds: float) -> tuple[dict[str, Any], Path, list[str]]:
    """The suite at ``rate`` recorded: (the driver's last diagnostics, the bag, the lines)."""
    bag = tmp_path / name
    env = private_ros_env()
    client = GraphClient(env)
    arrays = client.collect(DiagnosticArray, "/diagnostics", 50)  # the controller commands
    overrides = rate_overrides(rate)
    overrides["stage_driver"] = {
        "backend": "nidaqmx", "daq_grpc_address": address, "control_rate": rate,
        "duration": seconds, "wait_for_subscribers": 2,
        **({} if lockstep else REAL_TIME_POLICY),
    }
    processes = [start_process("bag_recorder", recorder_command(str(bag)), env, echo=False)]
    for spec in SUITE:  # as start_suite
        node_overrides = dict(lockstep_overrides(spec)) if lockstep else {}
        node_overrides.update(overrides.get(spec.executable, {}))
        argv = command_line(spec, node_overrides)
        processes.append(start_process(spec.executable, argv, env, echo=False))
    try:
        driver = next(p for p in processes if p.name == "stage_driver").popen
        wait_until(
            lambda: driver.poll() is not None
            or driver_status(arrays).get("message") == "finished"
            or driver_status(arrays).get("state") == "fault",
            seconds + 90.0,
            f"{seconds} s of stage time at {rate:g} Hz",
        )
        status = driver_status(arrays)
        ended = [p for p in processes if p.name != "stage_driver" and p.popen.poll() is not None]
    finally:
        stop_all(processes)
        client.close()
    lines = [line for p in processes for line in driver_lines(p)]
    assert not ended, f"{[p.name for p in ended]} ended during the run: " + "\n".join(
        line for p in ended for line in driver_lines(p))
    return status, bag, lines


#: The 60 s real-time runs need the two cores to themselves more than CI gives them (Python gRPC
#: on both sides of the transport, answers up to 10 ms late here now and then). On this VM, quiet,
#: with the driver's real-time policy, 100 Hz and 200 Hz each held 60 s in 3 of 3 runs
#: (docs/hardware.md). Opt in where the machine is quiet: CCC_REALTIME_TESTS=1.
REALTIME_TESTS = os.environ.get("CCC_REALTIME_TESTS") == "1"


@pytest.mark.skipif(not REALTIME_TESTS, reason="60 s on the card's clock: CCC_REALTIME_TESTS=1")
@pytest.mark.parametrize("rate", [100.0, 200.0])
def test_real_time_over_grpc_on_the_cards_clock_misses_no_edge_and_tracks_as_lockstep(
    tmp_path, rate
):
    """
    The suite in real time over gRPC, 0.7 ms +/- 0.2 ms per call, 60 s: no missed sample clock.

    The paper's path (line_circle, PI + CCC) is tracked within 20 % of the same suite in
    lockstep at the same rate (the fake card on virtual time, deterministic).
    """
    from ccc_tools import report

    writes = tmp_path / "ao.jsonl"
    # the fake card's clock at FIFO 20, below the driver's policy; the controller stays at
    # normal priority: a late answer is a late command (counted), not a missed clock
    prefix = fifo_prefix()
    server, address = start_fake_daq(writes, "--clock", "wall", *LATENCY, prefix=prefix)
    try:
        status, bag, lines = recorded_run(tmp_path, "realtime", address, rate, False, 60.0)
    finally:
        server.terminate()
        server.wait(10)
    text = "\n".join(lines)
    configured = next(line for line in lines if "timing:" in line)
    print(f"\n{rate:g} Hz (SCHED_FIFO: {bool(prefix)}): {configured.split('timing: ')[1]}")
    refused = [line for line in lines if "activate refused" in line]
    if refused:
        # the calls measured at configure cost more than the period allows on this machine
        # now (other work on its cores): the driver said so instead of faulting, which is what
        # it must do; whether the loop then holds the clock cannot be checked here
        pytest.skip(f"{rate:g} Hz over gRPC cannot be held on this machine now: {refused[0]}")
    # a wait of the chain that reached the card after its edge but lost no sample is counted
    # (late_sample_clocks), not a fault; a lost sample is a latched fault (faults == 0) once
    # the reads and waits found each other (the first quarter second, counted only)
    print(f"{rate:g} Hz: {status['late_sample_clocks']} late waits, {status['lost_samples']} "
          f"lost samples, {status['skipped_ticks']} edges the loop took late; fault: "
          f"{status.get('fault') or 'none'}")
    assert status["faults"] == "0" and status["state"] == "ok", (status.get("fault"), text)
    assert int(status["samples"]) >= 60.0 * rate
    tracked = report.load_run(bag).overall
    server, address = start_fake_daq(tmp_path / "lockstep.jsonl")
    try:
        _, bag, _ = recorded_run(tmp_path, "lockstep", address, rate, True, 12.0)
    finally:
        server.terminate()
        server.wait(10)
    lockstep = report.load_run(bag).overall
    print(
        f"{rate:g} Hz contour error, real time: max {tracked.contour_max * 1e9:.2f} nm, RMS "
        f"{tracked.contour_rms * 1e9:.2f} nm; lockstep: max {lockstep.contour_max * 1e9:.2f}"
        f" nm, RMS {lockstep.contour_rms * 1e9:.2f} nm; late commands "
        f"{status['late_commands']} of {status['samples']}"
    )
    # the whole path (real-time stamps are not on the path's sample times: one at its ends)
    assert abs(tracked.samples - lockstep.samples) <= 2
    assert tracked.contour_max <= 1.2 * lockstep.contour_max
    assert tracked.contour_rms <= 1.2 * lockstep.contour_rms


def test_a_rate_the_transport_cannot_hold_is_refused_at_activate_in_one_line(tmp_path):
    """1 kHz over gRPC at 0.7 ms a call: refused, with the measured cost and the rate that fits."""
    server, address = start_fake_daq(tmp_path / "ao.jsonl", "--clock", "wall", *LATENCY)
    argv = [sys.executable, "-m", "ccc_stage_driver.driver_node", "--ros-args",
            "-p", "backend:=nidaqmx", "-p", f"daq_grpc_address:={address}",
            "-p", "control_rate:=1000.0"]
    try:
        done = subprocess.run(argv, env=private_ros_env(), capture_output=True, text=True,
                              timeout=60)
    finally:
        server.terminate()
        server.wait(10)
    text = done.stdout + done.stderr
    assert done.returncode == 1 and "Traceback" not in text, text
    refused = [line for line in text.splitlines() if "activate refused" in line]
    assert refused, text
    line = refused[-1]
    assert "control_rate 1000 Hz cannot be held" in line and "one call" in line, line
    assert "set control_rate to at most" in line and address in line, line
    assert "FAULT" not in text  # refused before the first edge, not faulted on the second
    records = recorded_writes(tmp_path / "ao.jsonl")
    assert records[-1]["values"] == [0.0, 0.0] and records[-1]["timed"] is False  # released
