# SPDX-License-Identifier: Apache-2.0
"""
The trajectory publisher with ``path_file``: a G-code program through the node.

The planned speed reaches ``/ccc/reference``; a bad program stops the node with one error line.
"""

import json
from pathlib import Path
import re
import subprocess

import numpy as np
import pytest
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ccc_bringup.suite import command_line, SUITE
from ccc_bringup.testing import GraphClient, private_ros_env, start_suite, stop_all, wait_until
from ccc_common.qos import LATCHED, REFERENCE
from ccc_paths.path import ContourPath
from ccc_paths.reference_codec import reference_from_message

pytestmark = pytest.mark.ros
PUBLISHER = [spec for spec in SUITE if spec.executable == "trajectory_publisher"]
SQUARE = Path(__file__).resolve().parents[4] / "examples" / "square_corners.ngc"


@pytest.mark.skipif(not SQUARE.exists(), reason="examples/square_corners.ngc not in this tree")
def test_a_gcode_program_is_published_with_its_planned_speed() -> None:
    env = private_ros_env()
    client = GraphClient(env)
    overrides = {"path_file": str(SQUARE), "start_mode": "service"}
    processes = start_suite(
        env=env, echo=False, specs=PUBLISHER, overrides={"trajectory_publisher": overrides}
    )
    try:
        descriptions = client.collect(String, "/ccc/path_description", LATCHED)
        chunks = client.collect(MultiDOFJointTrajectory, "/ccc/reference", REFERENCE)
        response = client.call(Trigger, "/trajectory_publisher/start", Trigger.Request())
        assert response.success, response.message
        found = re.match(r"square_corners\.ngc: (\d+) samples", response.message)
        assert found, response.message
        count = int(found.group(1))
        wait_until(
            lambda: descriptions and sum(len(c.points) for c in chunks) == count,
            10.0,
            f"the description and {count} reference samples",
        )
    finally:
        stop_all(processes)
        client.close()
    description = json.loads(descriptions[-1].data)
    assert description["preset"] == "square_corners.ngc"
    assert description["preset_params"]["limits"]["max_speed"] == 10e-6
    path = ContourPath.from_dict(description)
    assert {s["profile"] for s in description["segments"] if s["kind"] != "dwell"} == {"planned"}
    refs = [reference_from_message(chunk) for chunk in chunks]
    t_ns = np.concatenate([ref.t_ns for ref in refs])
    velocity = np.concatenate([ref.velocity for ref in refs])
    order = np.argsort(t_ns)
    expected = path.sample(t_ns[order] / 1e9)
    # The planned S-curve is what the controller's feed-forward receives (float time: 1e-12 m/s).
    np.testing.assert_allclose(velocity[order], expected.velocity, rtol=0, atol=1e-12)
    contour = np.isin(path.label_at(t_ns[order] / 1e9), ["contour"])
    speed = np.hypot(velocity[order][:, 0], velocity[order][:, 1])
    assert speed[contour].max() == pytest.approx(2.5e-6, rel=1e-3)  # F150: 2.5 um/s


def test_a_bad_program_stops_the_node_with_one_error_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.ngc"
    bad.write_text("G21 G90\nG1 X1 F60\nG1 X2 Q5\n", encoding="utf-8")
    result = subprocess.run(
        command_line(PUBLISHER[0], {"path_file": str(bad)}),
        env=private_ros_env(),
        capture_output=True,
        text=True,
        timeout=20,
    )
    assert result.returncode == 1
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert re.search(r"cannot run path_file: .*bad\.ngc:3:\d+: ", lines[0]), lines[0]
