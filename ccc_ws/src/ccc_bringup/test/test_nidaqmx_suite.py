# SPDX-License-Identifier: Apache-2.0
"""
The paper's experiment with ``backend:=nidaqmx`` through the nodes, against the fake NI device.

The fake NI gRPC device server (``ccc_stage_driver.daqmx_fake_server``) runs ccc_sim's stage on a
virtual sample clock behind the real ``nidaqmx`` library, so the whole chain (driver parameters,
lifecycle, HWTSP timing, volts <-> metres scaling, safe shutdown) runs without NI hardware.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
import subprocess
import sys

from geometry_msgs.msg import PointStamped
import numpy as np
import pytest

from ccc_bringup.testing import GraphClient, private_ros_env, start_suite, stop_all, wait_until
from ccc_common.qos import RECORD
from ccc_paths.presets import build_preset, PresetParams
from ccc_tools import offline_experiment as experiment

pytestmark = pytest.mark.ros
pytest.importorskip("nidaqmx", reason="nidaqmx (pip install 'nidaqmx[grpc]') is not installed")
pytest.importorskip("grpc", reason="grpcio (pip install 'nidaqmx[grpc]') is not installed")


@pytest.fixture
def fake_daq(tmp_path: Path):
    writes = tmp_path / "ao_writes.jsonl"
    server = subprocess.Popen(
        [sys.executable, "-m", "ccc_stage_driver.daqmx_fake_server", "--port", "0",
         "--seed", "0", "--record-writes", str(writes)],
        stdout=subprocess.PIPE,
        text=True,
    )
    address = server.stdout.readline().strip()
    assert ":" in address, f"the fake server printed {address!r} instead of its address"
    yield address, writes
    server.terminate()
    server.wait(10)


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
    last = json.loads(writes.read_text().strip().splitlines()[-1])
    assert np.allclose(last["values"], [0.0, 0.0]), last
