# SPDX-License-Identifier: Apache-2.0
"""The node suite as separate processes, driven through the interfaces the ros2 CLI uses."""

from __future__ import annotations

import json
import math

from geometry_msgs.msg import PointStamped
import numpy as np
import pytest
from std_msgs.msg import String

from ccc_bringup.testing import start_suite, wait_until
from ccc_common.qos import LATCHED, RECORD
from ccc_paths.path import SCORED_LABELS
from ccc_paths.presets import build_preset, PresetParams
from ccc_tools import offline_experiment as experiment

pytestmark = pytest.mark.ros
RATE = 1000.0


def stamp_s(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def lockstep_suite(env, processes, preset: str, cross_coupling: bool, duration: float):
    processes += start_suite(
        lockstep=True,
        env=env,
        echo=False,
        overrides={
            "trajectory_publisher": {"preset": preset},
            "ccc_controller": {"cross_coupling": cross_coupling},
            "stage_driver": {
                "duration": duration,
                "seed": 0,
                "wait_for_subscribers": 2,
            },  # the controller and us
        },
    )


def test_lockstep_run_reproduces_the_offline_experiment(ros):
    """
    Check a lockstep run through three processes against the offline core.

    Every measured sample equals the offline core's to 0.01 nm (the stage is deterministic, so
    equal samples also mean the controller sent the same commands).
    """
    env, client, processes = ros
    preset = "line_circle"
    path = build_preset(preset, PresetParams())
    positions = client.collect(PointStamped, "/stage/position", RECORD)
    lockstep_suite(env, processes, preset, True, path.duration)
    n = experiment.sample_count(path, RATE)
    wait_until(lambda: len(positions) >= n, 120.0, f"{n} samples on /stage/position")
    offline = experiment.run(preset, "pi+ccc", RATE, seed=0)
    by_stamp = {}
    for msg in positions:  # a retransmitted sample may appear twice: it must be identical
        key = round(stamp_s(msg) * RATE)
        xy = (msg.point.x, msg.point.y)
        assert by_stamp.setdefault(key, xy) == xy
    assert sorted(by_stamp) == list(range(n))
    measured = np.array([by_stamp[k] for k in range(n)])
    worst_nm = np.max(np.abs(measured - offline.measured)) * 1e9
    assert worst_nm < 0.01, f"lockstep differs from offline by {worst_nm:.4f} nm"


def test_switching_cross_coupling_on_mid_run_lowers_the_contour_error(ros):
    env, client, processes = ros
    preset = "tangent_circle"
    path = build_preset(preset, PresetParams())
    positions = client.collect(PointStamped, "/stage/position", RECORD)
    configs = client.collect(String, "/ccc/controller_config", LATCHED)
    lockstep_suite(env, processes, preset, False, path.duration)
    circle_start = path.segment_times[path.labels.index("circle")]
    switch_at = circle_start + 2.0
    wait_until(
        lambda: positions and stamp_s(positions[-1]) >= switch_at, 120.0, f"t >= {switch_at} s"
    )
    result = client.set_parameters("ccc_controller", {"cross_coupling": True})
    assert result[0].successful, result[0].reason
    wait_until(
        lambda: stamp_s(positions[-1]) >= path.duration - 1e-6, 120.0, "the end of the path"
    )
    switched = [json.loads(c.data) for c in configs if json.loads(c.data)["cross_coupling"]]
    assert switched, "the controller did not republish its configuration after the change"

    t = np.array([stamp_s(m) for m in positions])
    xy = np.array([(m.point.x, m.point.y) for m in positions])
    contour = path.distance(xy, SCORED_LABELS)
    before = contour[(t >= circle_start + 1.0) & (t < circle_start + 2.0)]
    after = contour[(t >= circle_start + 3.0) & (t < circle_start + 4.0)]
    rms = lambda a: math.sqrt(float(np.mean(a**2))) * 1e9  # noqa: E731
    assert rms(after) < 0.8 * rms(before), (
        f"RMS contour error {rms(before):.2f} nm (PI) -> {rms(after):.2f} nm (PI+CCC)"
    )
