# SPDX-License-Identifier: Apache-2.0
"""
The trajectory publisher as a process.

Start on ~/start, latched path, reference chunks, rejected parameters.
"""

import json

from nav_msgs.msg import Path as PathMsg
import pytest
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ccc_bringup.suite import SUITE
from ccc_bringup.testing import GraphClient, private_ros_env, start_suite, stop_all, wait_until
from ccc_common.qos import LATCHED, REFERENCE

pytestmark = pytest.mark.ros
PUBLISHER = [spec for spec in SUITE if spec.executable == "trajectory_publisher"]


@pytest.fixture
def publisher():
    env = private_ros_env()
    client = GraphClient(env)
    processes = start_suite(
        env=env,
        echo=False,
        specs=PUBLISHER,
        overrides={"trajectory_publisher": {"start_mode": "service", "preset": "tangent_circle"}},
    )
    yield client
    stop_all(processes)
    client.close()


def test_start_service_publishes_the_path_once_and_latched(publisher):
    descriptions = publisher.collect(String, "/ccc/path_description", LATCHED)
    chunks = publisher.collect(MultiDOFJointTrajectory, "/ccc/reference", REFERENCE)
    request = Trigger.Request()
    response = publisher.call(Trigger, "/trajectory_publisher/start", request)
    assert response.success and "tangent_circle: 9001 samples" in response.message
    wait_until(
        lambda: descriptions and len(chunks) == 10, 10.0, "the description and 10 reference chunks"
    )
    description = json.loads(descriptions[-1].data)
    assert description["preset"] == "tangent_circle" and description["format"] == "ccc_path/1"
    assert [s["label"] for s in description["segments"]] == [
        "approach",
        "settle",
        "line",
        "circle",
    ]
    assert sum(len(c.points) for c in chunks) == 9001
    # a late joiner still gets the whole path (transient-local)
    late = publisher.collect(PathMsg, "/ccc/path", LATCHED)
    wait_until(lambda: late, 10.0, "the latched /ccc/path")
    assert len(late[0].poses) == 9001


def test_invalid_preset_numbers_are_rejected(publisher):
    for values in ({"diameter": -1.0}, {"preset": "square"}, {"bias_x": 49.9e-6}):
        result = publisher.set_parameters_atomically("trajectory_publisher", values)
        assert not result.successful and result.reason
    assert publisher.get_parameters("trajectory_publisher", ["preset"]) == {
        "preset": "tangent_circle"
    }
