# SPDX-License-Identifier: Apache-2.0
"""
The managed stage driver and its safety functions, through the interfaces ``ros2`` uses.

``ros2 lifecycle get/set`` call ``~/get_state`` and ``~/change_state``; ``ros2 service call`` the
``~/stop`` and ``~/reset`` triggers; ``ros2 param set`` the parameter services. The driver runs
alone in real time as its own process; this process answers its samples (a stand-in controller).
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticStatus
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableStates, GetAvailableTransitions, GetState
import numpy as np
import pytest
from std_srvs.srv import Trigger

from ccc_bringup.suite import SUITE
from ccc_bringup.testing import (
    driver_output as out,
    DriverResponder as Responder,
    GraphClient,
    private_ros_env,
    start_suite,
    stop_all,
    wait_until,
)

pytestmark = pytest.mark.ros
DRIVER = [spec for spec in SUITE if spec.executable == "stage_driver"]


@pytest.fixture
def inactive_driver():
    env = private_ros_env()
    client = GraphClient(env)
    responder = Responder(client)
    processes = start_suite(
        env=env,
        echo=False,
        specs=DRIVER,
        overrides={"stage_driver": {"initial_state": "inactive", "command_timeout": 1.0}},
    )
    yield client, responder
    stop_all(processes)
    client.close()


def lifecycle_state(client: GraphClient) -> str:
    response = client.call_idempotent(GetState, "/stage_driver/get_state", GetState.Request())
    return response.current_state.label


def change_state(client: GraphClient, transition: int) -> bool:
    request = ChangeState.Request(transition=Transition(id=transition))
    return client.call(ChangeState, "/stage_driver/change_state", request).success


def trigger(client: GraphClient, name: str) -> Trigger.Response:
    return client.call(Trigger, f"/stage_driver/{name}", Trigger.Request())


def available_transitions(client: GraphClient) -> set[str]:
    response = client.call(
        GetAvailableTransitions,
        "/stage_driver/get_available_transitions",
        GetAvailableTransitions.Request(),
    )
    return {t.transition.label for t in response.available_transitions}


def test_the_lifecycle_services_ros2_lifecycle_calls(inactive_driver):
    """``ros2 lifecycle nodes/get/list/set`` find and call these four services of the node."""
    client, responder = inactive_driver
    wait_until(
        lambda: "/stage_driver/get_state"
        in {name for name, _ in client.node.get_service_names_and_types()},
        15.0,
        "the driver's lifecycle services",
    )
    services = dict(client.node.get_service_names_and_types())
    assert services["/stage_driver/get_state"] == ["lifecycle_msgs/srv/GetState"]
    assert services["/stage_driver/change_state"] == ["lifecycle_msgs/srv/ChangeState"]
    assert services["/stage_driver/get_available_states"] == [
        "lifecycle_msgs/srv/GetAvailableStates"
    ]
    assert services["/stage_driver/get_available_transitions"] == [
        "lifecycle_msgs/srv/GetAvailableTransitions"
    ]
    states = client.call(
        GetAvailableStates, "/stage_driver/get_available_states", GetAvailableStates.Request()
    )
    labels = {state.label for state in states.available_states}
    assert {"unconfigured", "inactive", "active", "finalized"} <= labels
    assert {"configuring", "activating", "deactivating", "cleaningup", "errorprocessing"} <= labels
    assert lifecycle_state(client) == "inactive"
    assert available_transitions(client) == {"activate", "cleanup", "shutdown"}
    assert change_state(client, Transition.TRANSITION_ACTIVATE)
    assert available_transitions(client) == {"deactivate", "shutdown"}
    # not from active: refused (rclpy alone raises out of the executor and the driver dies)
    assert not change_state(client, Transition.TRANSITION_CLEANUP)
    request = ChangeState.Request(transition=Transition(label="configure"))
    assert not client.call(ChangeState, "/stage_driver/change_state", request).success
    assert lifecycle_state(client) == "active"
    responder.wait_for(lambda d: int(d["samples"]) > 0, 5.0, "the driver still sampling")


def test_lifecycle_transitions_start_and_stop_sampling_and_ramp_to_safe(inactive_driver):
    client, responder = inactive_driver
    wait_until(lambda: responder.latest(), 15.0, "the driver's /diagnostics")
    assert lifecycle_state(client) == "inactive"
    idle = responder.wait_for(lambda d: d["lifecycle"] == "inactive", 5.0, "inactive")
    assert int(idle["samples"]) == 0 and out(idle) == (0.0, 0.0)

    responder.command = (3.0, 2.0)
    assert change_state(client, Transition.TRANSITION_ACTIVATE)
    assert lifecycle_state(client) == "active"
    active = responder.wait_for(lambda d: out(d) == (3.0, 2.0), 10.0, "commands applied")
    assert active["level"] == DiagnosticStatus.OK and int(active["samples"]) > 0

    assert change_state(client, Transition.TRANSITION_DEACTIVATE)  # ramps to safe, then stops
    assert lifecycle_state(client) == "inactive"
    stopped = responder.wait_for(lambda d: d["lifecycle"] == "inactive", 5.0, "inactive again")
    assert out(stopped) == (0.0, 0.0)
    samples = int(stopped["samples"])
    again = responder.wait_for(lambda d: True, 3.0, "a later report")
    assert int(again["samples"]) == samples, "an inactive driver must not sample"

    assert change_state(client, Transition.TRANSITION_CLEANUP)
    assert lifecycle_state(client) == "unconfigured"
    assert change_state(client, Transition.TRANSITION_CONFIGURE)
    assert change_state(client, Transition.TRANSITION_ACTIVATE)
    responder.wait_for(lambda d: out(d) == (3.0, 2.0), 10.0, "commands after re-activation")


def test_faults_latch_safe_output_and_reset_resumes(inactive_driver):
    client, responder = inactive_driver
    responder.command = (3.0, 2.0)
    wait_until(lambda: responder.latest(), 15.0, "the driver's /diagnostics")
    assert change_state(client, Transition.TRANSITION_ACTIVATE)
    responder.wait_for(lambda d: out(d) == (3.0, 2.0), 10.0, "commands applied")

    # emergency stop: ERROR at once (not at the next 1 Hz report), ramp to safe, latched
    before, stopped = len(responder.diagnostics), time.monotonic()
    assert trigger(client, "stop").success
    wait_until(
        lambda: any(d["level"] == DiagnosticStatus.ERROR for d in responder.diagnostics[before:]),
        2.0,
        "ERROR on ~/stop",
    )
    assert time.monotonic() - stopped < 0.3, "the fault waited for the periodic report"
    d = next(d for d in responder.diagnostics[before:] if d["level"] == DiagnosticStatus.ERROR)
    assert d["state"] == "fault" and "emergency stop" in d["fault"]
    responder.wait_for(lambda d: out(d) == (0.0, 0.0), 5.0, "the safe value")
    refused = int(responder.latest()["refused_commands"])
    assert refused > 0, "commands during a fault are refused"
    assert trigger(client, "reset").success
    responder.wait_for(lambda d: out(d) == (3.0, 2.0), 10.0, "commands followed again")
    assert not trigger(client, "reset").success  # nothing latched any more

    # soft position limit: x at 3 V is about 15 um; a 10 um limit is a fault
    accepted = client.set_parameters("stage_driver", {"position_max_x": 10e-6})
    assert accepted[0].successful, accepted[0].reason
    d = responder.wait_for(lambda d: d["state"] == "fault", 5.0, "the soft limit fault")
    assert "outside the soft limits" in d["fault"] and d["level"] == DiagnosticStatus.ERROR
    responder.wait_for(lambda d: out(d) == (0.0, 0.0), 5.0, "the safe value")
    client.set_parameters("stage_driver", {"position_max_x": 51e-6})
    assert trigger(client, "reset").success
    responder.wait_for(lambda d: out(d) == (3.0, 2.0), 10.0, "commands followed after reset")
    bad = client.set_parameters("stage_driver", {"position_min_x": 60e-6})
    assert not bad[0].successful and "position_min_x" in bad[0].reason

    # x past the sensor's 50 um full scale: its reading stops moving while the output moves
    responder.command = (9.9, 2.0)
    d = responder.wait_for(lambda d: d["state"] == "fault", 10.0, "the sensor fault")
    assert "sensor x stuck" in d["fault"]


def test_commands_for_another_frame_are_refused_and_a_second_commander_is_a_fault(
    inactive_driver,
):
    client, responder = inactive_driver
    responder.command = (2.0, 2.0)
    wait_until(lambda: responder.latest(), 15.0, "the driver's /diagnostics")
    assert change_state(client, Transition.TRANSITION_ACTIVATE)
    responder.wait_for(lambda d: out(d) == (2.0, 2.0), 10.0, "commands applied")
    responder.frame_id = "other_stage"
    responder.command = (4.0, 4.0)
    since = len(responder.diagnostics)
    responder.wait_for(
        lambda d: int(d["foreign_frame_commands"]) > 100, 5.0, "foreign frames counted"
    )
    # never applied: the output holds 2 V, then (no command of its own for command_timeout,
    # sooner than 100 foreign ones arrive on a loaded machine) ramps to the safe 0 V
    outputs = [out(d) for d in responder.diagnostics[since:]]
    assert all(0.0 <= x <= 2.0 and 0.0 <= y <= 2.0 for x, y in outputs), outputs
    responder.frame_id, responder.command = None, (2.0, 2.0)

    from geometry_msgs.msg import Vector3Stamped

    from ccc_common.qos import STREAM

    second = client.node.create_publisher(Vector3Stamped, "/stage/command", STREAM)
    d = responder.wait_for(lambda d: d["state"] == "fault", 5.0, "the second commander")
    assert "2 publishers on /stage/command" in d["fault"]
    assert d["level"] == DiagnosticStatus.ERROR
    refused = int(d["refused_commands"])
    later = responder.wait_for(
        lambda d: int(d["refused_commands"]) > refused + 100, 5.0, "commands refused"
    )
    assert out(later) == (0.0, 0.0)  # ramped to the safe value, the controller's refused
    client.node.destroy_publisher(second)

    # a second driver on the position topic (here: this test publishing positions)
    wait_until(lambda: client.node.count_publishers("/stage/command") == 1, 5.0, "one commander")
    time.sleep(1.0)  # the driver's view of the graph, checked every 0.2 s, catches up
    assert trigger(client, "reset").success
    responder.wait_for(
        lambda d: d["state"] == "ok" and out(d) == (2.0, 2.0), 10.0, "commands followed again"
    )
    from geometry_msgs.msg import PointStamped

    impostor = client.node.create_publisher(PointStamped, "/stage/position", STREAM)
    d = responder.wait_for(lambda d: d["state"] == "fault", 5.0, "the second driver")
    assert "a second stage driver publishes /stage/position" in d["fault"]
    assert "ccc_test_client" in d["fault"] and d["level"] == DiagnosticStatus.ERROR
    client.node.destroy_publisher(impostor)


def test_shutdown_ramps_to_and_writes_the_safe_value_last():
    """SIGINT ends in destroy_node: the output ramps at ramp_rate and the last write is safe."""
    import rclpy

    from ccc_bringup.container import compose

    env = private_ros_env()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    try:
        nodes, _ = compose(
            specs=DRIVER,
            lockstep=True,
            overrides={"stage_driver": {"wait_for_subscribers": 0, "start_delay": 0.0}},
            context=context,
        )
        driver = nodes[0]
        driver.guard.output = np.array([4.0, 3.0])  # where a run left it
        backend = driver.backend
        written = []
        original = backend.write
        backend.write = lambda volts: (written.append(np.array(volts)), original(volts))
        driver.destroy_node()
        assert driver.backend is None
        np.testing.assert_array_equal(written[-1], [0.0, 0.0])
        steps = np.abs(np.diff(np.array(written), axis=0))
        assert len(written) >= 190 and steps.max() <= 20.0 * 1e-3 + 1e-12  # 4 V at 20 V/s
        assert np.array_equal(backend.last_written, [0.0, 0.0])
    finally:
        rclpy.try_shutdown(context=context)
