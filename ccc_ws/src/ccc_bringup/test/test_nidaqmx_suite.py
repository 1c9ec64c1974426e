# SPDX-License-Identifier: Apache-2.0
"""
The paper's experiment with ``backend:=nidaqmx`` through the nodes, against the fake NI device.

The fake NI gRPC device server (``ccc_stage_driver.daqmx_fake_server``) runs ccc_sim's stage on a
virtual sample clock behind the real ``nidaqmx`` library, so the whole chain (driver parameters,
lifecycle, HWTSP timing, volts <-> metres scaling, safe shutdown) runs without NI hardware.
"""

from __future__ import annotations

import ctypes.util
import dataclasses
import json
from pathlib import Path
import signal
import subprocess
import sys

from geometry_msgs.msg import PointStamped
import numpy as np
import pytest

from ccc_bringup.suite import SUITE
from ccc_bringup.testing import (
    diagnostic_status,
    GraphClient,
    private_ros_env,
    start_fake_daq,
    start_suite,
    stop_all,
    wait_until,
)
from ccc_common.qos import RECORD
from ccc_paths.presets import build_preset, PresetParams
from ccc_tools import offline_experiment as experiment

pytestmark = pytest.mark.ros
pytest.importorskip("nidaqmx", reason="nidaqmx (pip install 'nidaqmx[grpc]') is not installed")
pytest.importorskip("grpc", reason="grpcio (pip install 'nidaqmx[grpc]') is not installed")


@pytest.fixture
def fake_daq(tmp_path: Path):
    writes = tmp_path / "ao_writes.jsonl"
    server, address = start_fake_daq(writes)
    yield address, writes
    server.terminate()
    server.wait(10)


def driver_status(arrays) -> dict:
    return diagnostic_status(arrays, "/stage_driver: stage")


def last_write(writes: Path) -> list[float]:
    return json.loads(writes.read_text().strip().splitlines()[-1])["values"]


@pytest.mark.parametrize(
    "options, fragment",
    [
        (("--fail-after", "300", "--error", "-200088"), "-200088"),  # a DAQmx error mid-run
        (("--fail-after", "300", "--error", "-200088", "--fail-call", "ReadAnalogF64"), "-200088"),
        (("--late-after", "300"), "missed sample clock"),  # -209802: the loop missed an edge
    ],
)
def test_a_daqmx_error_mid_run_is_a_latched_fault_with_safe_outputs(tmp_path, options, fragment):
    """The driver reports ERROR at once, says what happened, and leaves the outputs safe."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    writes = tmp_path / "ao_writes.jsonl"
    server, address = start_fake_daq(writes, *options)
    env = private_ros_env()
    client = GraphClient(env)
    arrays = client.collect(DiagnosticArray, "/diagnostics", 50)
    processes = start_suite(
        env=env,
        echo=False,
        overrides={"stage_driver": {"backend": "nidaqmx", "daq_grpc_address": address}},
    )

    try:
        wait_until(lambda: driver_status(arrays).get("state") == "fault", 60.0, "the fault")
        status = driver_status(arrays)
        assert status["level"] == DiagnosticStatus.ERROR and fragment in status["fault"]
        wait_until(lambda: last_write(writes) == [0.0, 0.0], 10.0, "the safe value written")
    finally:
        stop_all(processes)
        client.close()
        server.terminate()
        server.wait(10)
    assert last_write(writes) == [0.0, 0.0]


def test_the_papers_experiment_through_the_nodes_on_the_nidaqmx_backend(fake_daq):
    """
    line_circle, PI + cross-coupling, lockstep, seed 0: the same figures as the sim backend.

    Not bit for bit: the card outputs a value written after sample k at sample clock k + 1 (AO
    timed off the AI clock), one period later than the sim backend, which the controller sees as
    one period more of delay (9.06 -> about 9.6 nm max in the offline model with that delay).
    """
    address, writes = fake_daq
    env = private_ros_env()
    client = GraphClient(env)
    positions = client.collect(PointStamped, "/stage/position", RECORD)
    preset = "line_circle"
    path = build_preset(preset, PresetParams())
    n = experiment.sample_count(path, 1000.0)
    processes = start_suite(
        lockstep=True,
        env=env,
        echo=False,
        overrides={
            "trajectory_publisher": {"preset": preset},
            "stage_driver": {
                "backend": "nidaqmx",
                "daq_grpc_address": address,
                "duration": path.duration,
                "wait_for_subscribers": 2,
            },
        },
    )
    try:
        wait_until(lambda: len(positions) >= n, 120.0, f"{n} samples through the fake card")
    finally:
        stop_all(processes)
        client.close()
    by_stamp = {}
    for msg in positions:
        key = round((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9) * 1000.0)
        by_stamp.setdefault(key, (msg.point.x, msg.point.y))
    assert sorted(by_stamp) == list(range(n))
    offline = experiment.run(preset, "pi+ccc", 1000.0, seed=0)
    # scored as ccc_report scores a bag: the offline record with the card's measurements
    nodes = experiment.score(
        dataclasses.replace(offline, measured=np.array([by_stamp[k] for k in range(n)]))
    )
    sim = experiment.score(offline)
    print(
        f"nidaqmx through the nodes: max {nodes['max_contour_error_nm']:.2f} nm, RMS "
        f"{nodes['rms_contour_error_nm']:.2f} nm; the sim backend offline: max "
        f"{sim['max_contour_error_nm']:.2f} nm, RMS {sim['rms_contour_error_nm']:.2f} nm"
    )
    assert nodes["max_contour_error_nm"] < 1.25 * sim["max_contour_error_nm"]
    assert abs(nodes["rms_contour_error_nm"] - sim["rms_contour_error_nm"]) < 0.5
    # stopping the driver wrote the safe value last
    assert np.allclose(last_write(writes), [0.0, 0.0]), last_write(writes)


@pytest.mark.parametrize(
    "address, words",
    [
        ("", ("NI-DAQmx driver not found", "install NI-DAQmx for Linux", "daq_grpc_address")),
        ("127.0.0.1:1", ("127.0.0.1:1 is unreachable", "fix daq_grpc_address")),
        # YAML reads "127.0.0.1:" as a mapping: rcl itself refused it with an RCLError traceback
        ("127.0.0.1:", ("cannot parse the parameter override", "daq_grpc_address:=127.0.0.1:")),
    ],
    ids=["no NI driver", "no device server", "no port"],
)
def test_the_driver_says_what_is_missing_in_one_line_without_a_traceback(address, words):
    if not address and ctypes.util.find_library("nidaqmx"):
        pytest.skip("this machine has the NI-DAQmx driver")
    env = private_ros_env()
    argv = [sys.executable, "-m", "ccc_stage_driver.driver_node", "--ros-args",
            "-p", "backend:=nidaqmx"] + (["-p", f"daq_grpc_address:={address}"] if address else [])
    done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=60)
    text = done.stdout + done.stderr
    assert done.returncode == 1 and "Traceback" not in text, text
    lines = [line for line in text.splitlines() if words[0] in line]
    assert lines and all(word in lines[0] for word in words), text
    # the log line and the exit message: the same one line, and nothing else
    assert all(words[0] in line for line in text.splitlines() if line.strip()), text


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_ramps_the_card_to_the_safe_value_and_writes_it_last(fake_daq, sig):
    from ccc_bringup.testing import driver_output, DriverResponder

    address, writes = fake_daq
    env = private_ros_env()
    client = GraphClient(env)
    responder = DriverResponder(client)
    responder.command = (3.0, 2.0)
    processes = start_suite(
        env=env,
        echo=False,
        specs=[spec for spec in SUITE if spec.executable == "stage_driver"],
        overrides={"stage_driver": {"backend": "nidaqmx", "daq_grpc_address": address,
                                    "command_timeout": 1.0}},
    )
    try:
        responder.wait_for(lambda d: driver_output(d) == (3.0, 2.0), 30.0, "3 V / 2 V applied")
        driver = processes[0].popen
        driver.send_signal(sig)
        assert driver.wait(20) == 0
    finally:
        stop_all(processes)
        client.close()
    values = [json.loads(line) for line in writes.read_text().splitlines()]
    timed = np.array([w["values"] for w in values if w["timed"]])
    last_command = max(i for i, v in enumerate(timed) if v.tolist() == [3.0, 2.0])
    ramp = timed[last_command:]
    assert len(ramp) >= 150  # 3 V at 20 V/s and 1 kHz
    assert np.abs(np.diff(ramp, axis=0)).max() <= 20.0 * 1e-3 + 1e-12
    assert ramp[-1].tolist() == [0.0, 0.0]
    assert values[-1]["timed"] is False and values[-1]["values"] == [0.0, 0.0]


def test_a_killed_device_server_is_a_latched_fault_said_in_one_line(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    writes = tmp_path / "ao_writes.jsonl"
    server, address = start_fake_daq(writes)
    env = private_ros_env()
    client = GraphClient(env)
    arrays = client.collect(DiagnosticArray, "/diagnostics", 50)
    processes = start_suite(
        env=env,
        echo=False,
        specs=[spec for spec in SUITE if spec.executable == "stage_driver"],
        overrides={"stage_driver": {"backend": "nidaqmx", "daq_grpc_address": address}},
    )

    try:
        wait_until(lambda: int(driver_status(arrays).get("samples", 0)) > 100, 30.0, "sampling")
        server.kill()
        server.wait(10)
        wait_until(lambda: driver_status(arrays).get("state") == "fault", 15.0, "the fault")
        status = driver_status(arrays)
        assert status["level"] == DiagnosticStatus.ERROR
        assert "\n" not in status["fault"] and "nidaqmx" in status["fault"], status["fault"]
        assert all(p.popen.poll() is None for p in processes), "the driver must stay up"
    finally:
        stop_all(processes)
        client.close()
