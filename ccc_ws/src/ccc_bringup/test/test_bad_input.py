# SPDX-License-Identifier: Apache-2.0
"""
Bad messages and lost processes (issue #10): no message crashes a node, no fault goes unreported.

The trajectory publisher and the controller run as their own processes; this process plays the
stage driver (it publishes ``stage/position`` and reads ``stage/command``) and injects what a
broken or malicious publisher would send, on the same topics and QoS.
"""

from __future__ import annotations

import json
import math
import signal
import time

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, Vector3Stamped
import numpy as np
import pytest
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from ccc_bringup.suite import SUITE
from ccc_bringup.testing import (
    diagnostic_status,
    GraphClient,
    private_ros_env,
    start_suite,
    stop_all,
    wait_until,
)
from ccc_common.qos import LATCHED, REFERENCE, STREAM

pytestmark = pytest.mark.ros
CONTROLLER_AND_PATH = [s for s in SUITE if s.executable != "stage_driver"]
NS = 1_000_000_000


def stamp(t_ns: int) -> TimeMsg:
    return TimeMsg(sec=t_ns // NS, nanosec=t_ns % NS)


def controller_status(arrays) -> dict:
    return diagnostic_status(arrays, "/ccc_controller: law")


def driver_status(arrays) -> dict:
    return diagnostic_status(arrays, "/stage_driver: stage")


class FakeDriver:
    """Publishes positions stamped now (5 mm/s nowhere near a limit) and counts the answers."""

    def __init__(self, client: GraphClient) -> None:
        self.client = client
        self.positions = client.node.create_publisher(PointStamped, "/stage/position", STREAM)
        self.answers: dict[int, Vector3Stamped] = {}
        client.node.create_subscription(
            Vector3Stamped, "/stage/command", self._on_command, STREAM
        )

    def _on_command(self, msg: Vector3Stamped) -> None:
        self.answers[msg.header.stamp.sec * NS + msg.header.stamp.nanosec] = msg

    def send(self, x: float, y: float, t_ns: int) -> int:
        msg = PointStamped()
        msg.header.stamp, msg.header.frame_id = stamp(t_ns), "stage"
        msg.point.x, msg.point.y = x, y
        self.positions.publish(msg)
        return t_ns

    def send_valid(self, count: int) -> list[int]:
        sent = []
        for _ in range(count):
            sent.append(self.send(1e-6, 1e-6, time.time_ns()))
            time.sleep(0.005)
        return sent


@pytest.fixture
def controller():
    env = private_ros_env()
    client = GraphClient(env)
    arrays = client.collect(DiagnosticArray, "/diagnostics", 50)
    driver = FakeDriver(client)
    # this stand-in driver does not follow the path: no divergence watchdog for it
    processes = start_suite(
        env=env,
        echo=False,
        specs=CONTROLLER_AND_PATH,
        overrides={"ccc_controller": {"divergence_error": 1.0}},
    )
    wait_until(lambda: driver.positions.get_subscription_count() >= 1, 20.0, "the controller")
    yield env, client, arrays, driver, processes
    stop_all(processes)
    client.close()


def bad_descriptions() -> list[str]:
    good = {"t0_ns": 0, "sample_rate": 1000.0, "segments": [{"duration": 1.0}]}
    cases = [
        dict(good, sample_rate=0.0),
        dict(good, sample_rate=math.nan),
        dict(good, sample_rate=math.inf),
        dict(good, segments=[{"duration": -1.0}]),
        dict(good, t0_ns=1e30),
    ]
    return [json.dumps(case) for case in cases] + ["{not json", '{"t0_ns": "soon"}']


def test_malformed_paths_references_and_samples_are_refused_and_the_controller_goes_on(
    controller,
):
    env, client, arrays, driver, processes = controller
    wait_until(lambda: driver.send_valid(1) and driver.answers, 20.0, "the first answer")
    # best effort, depth 1: the controller answers the newest sample it has, so the last one
    # sent is always answered
    sent = driver.send_valid(20)
    wait_until(lambda: sent[-1] in driver.answers, 10.0, "the answer to the last valid sample")

    # 1: descriptions that cannot be a path, latched as the real one is
    # (one at a time: the controller keeps the newest description only, depth 1)
    description = client.node.create_publisher(String, "/ccc/path_description", LATCHED)
    for count, text in enumerate(bad_descriptions(), start=1):
        description.publish(String(data=text))
        wait_until(
            lambda: int(controller_status(arrays).get("refused_path_descriptions", 0)) >= count,
            5.0,
            f"the controller to refuse {text}",
        )
    # 2: a reference chunk with a point that has no transform
    reference = client.node.create_publisher(MultiDOFJointTrajectory, "/ccc/reference", REFERENCE)
    chunk = MultiDOFJointTrajectory()
    chunk.points = [MultiDOFJointTrajectoryPoint()]
    reference.publish(chunk)
    # 3: impossible but finite positions, and a sample older than the last one answered
    # (the controller takes the newest sample only, best effort depth 1: one at a time)
    impossible = []
    for x in (1.0, 1e300):
        impossible.append(driver.send(x, 1e-6, time.time_ns()))
        wait_until(lambda: impossible[-1] in driver.answers, 5.0, f"the answer to x={x} m")
    driver.send(1e-6, 1e-6, time.time_ns() - 10 * NS)  # from the past

    wait_until(
        lambda: int(controller_status(arrays).get("refused_reference_chunks", 0)) >= 1
        and int(controller_status(arrays).get("out_of_order_samples", 0)) >= 1,
        10.0,
        "the controller to count what it refused",
    )
    status = controller_status(arrays)
    assert int(status["rejected_samples"]) >= 2, status
    held = [(driver.answers[t].vector.x, driver.answers[t].vector.y) for t in impossible]
    assert held[0] == held[1], "an impossible sample is answered with the held command"
    assert all(p.popen.poll() is None for p in processes), "a node exited"
    later = driver.send_valid(20)
    wait_until(lambda: later[-1] in driver.answers, 10.0, "answers after the abuse")
    answered = [t for t in later if t in driver.answers]
    assert len(answered) >= 10, f"{len(answered)} of 20 valid samples answered"
    commands = np.array(
        [(driver.answers[t].vector.x, driver.answers[t].vector.y) for t in answered]
    )
    assert np.all(np.isfinite(commands)) and np.all(commands <= 10.0)

    # the bad description is still latched: a restarted controller must not crash on it
    controller_process = next(p for p in processes if p.name == "ccc_controller")
    controller_process.popen.send_signal(signal.SIGINT)
    controller_process.popen.wait(10)
    restarted = start_suite(
        env=env,
        echo=False,
        specs=[s for s in SUITE if s.executable == "ccc_controller"],
        overrides={"ccc_controller": {"divergence_error": 1.0}},
    )
    processes += restarted
    time.sleep(3.0)
    assert restarted[0].popen.poll() is None, "the controller crashed on the latched description"


def test_a_killed_driver_is_reported_by_the_controller():
    env = private_ros_env()
    client = GraphClient(env)
    arrays = client.collect(DiagnosticArray, "/diagnostics", 50)
    processes = start_suite(env=env, echo=False)
    try:
        wait_until(
            lambda: controller_status(arrays).get("message") == "controlling", 30.0, "controlling"
        )
        driver = next(p for p in processes if p.name == "stage_driver")
        driver.popen.send_signal(signal.SIGKILL)
        killed_at = time.monotonic()
        wait_until(
            lambda: controller_status(arrays).get("level") == DiagnosticStatus.ERROR,
            5.0,
            "ERROR from the controller",
        )
        status = controller_status(arrays)
        assert "no stage/position sample" in status["message"]
        assert time.monotonic() - killed_at < 2.5
        # and one line in the controller's log (issue #21), not one per report
        controller = next(p for p in processes if p.name == "ccc_controller")
        time.sleep(2.5)
        lost = [line for line in controller.output if "no stage/position sample for" in line]
        assert len(lost) == 1 and "[ERROR]" in lost[0], list(controller.output)[-10:]
    finally:
        stop_all(processes)
        client.close()


def test_gains_beyond_the_stability_bound_trip_the_watchdog_and_the_output_goes_safe():
    """
    A stage far more sensitive than configured: gains stable on paper bang between the limits.

    The controller refuses gain sets that are unstable on its configured plant (plant_*), so the
    way to an unstable loop is a wrong plant: here 1e-9 m/V (the table's lowest; a unit slip)
    while the simulated stage has 6e-6 m/V. kp = 8e7 V/m is kp g = 0.08 on the configured plant
    (accepted, its bound is 0.086) and 480 on the stage, where 0.09 is unstable: like any gain
    that large, it saturates within a few samples (a smaller mismatch diverges too, but slowly
    enough that a loaded machine's late commands can hide it for the 10 s this test waits).
    """
    env = private_ros_env()
    client = GraphClient(env)
    arrays = client.collect(DiagnosticArray, "/diagnostics", 50)
    wrong_plant = {"plant_gain_x": 1e-9, "plant_gain_y": 1e-9}
    processes = start_suite(env=env, echo=False, overrides={"ccc_controller": wrong_plant})

    try:
        wait_until(
            lambda: controller_status(arrays).get("message") == "controlling", 30.0, "controlling"
        )
        refused = client.set_parameters("ccc_controller", {"kp_x": 2e8})
        assert not refused[0].successful  # unstable even on the configured plant
        assert refused[0].reason.startswith("kp_x = 2e+08 V/m makes the x loop unstable")
        accepted = client.set_parameters("ccc_controller", {"kp_x": 8e7, "kp_y": 8e7})
        assert all(r.successful for r in accepted)
        wait_until(
            lambda: "diverging" in controller_status(arrays).get("message", ""),
            10.0,
            "the divergence watchdog",
        )
        assert controller_status(arrays)["level"] == DiagnosticStatus.ERROR
        wait_until(
            lambda: driver_status(arrays).get("state") == "stale", 5.0, "the driver going stale"
        )
        wait_until(
            lambda: (driver_status(arrays)["output_x"], driver_status(arrays)["output_y"])
            == ("0.0", "0.0"),
            5.0,
            "the safe output",
        )
        assert driver_status(arrays)["level"] == DiagnosticStatus.ERROR
    finally:
        stop_all(processes)
        client.close()


def test_a_restarted_trajectory_publisher_does_not_step_the_reference():
    """Its new path starts at the rest point, 25 um from the stage on the circle: refused."""
    env = private_ros_env()
    client = GraphClient(env)
    arrays = client.collect(DiagnosticArray, "/diagnostics", 50)
    setpoints = client.collect(PointStamped, "/ccc/setpoint", STREAM)
    processes = start_suite(env=env, echo=False)
    try:
        wait_until(
            lambda: controller_status(arrays).get("message") == "controlling", 30.0, "controlling"
        )
        time.sleep(5.0)  # the stage is on the circle now, far from the path's start point
        publisher = next(p for p in processes if p.name == "trajectory_publisher")
        publisher.popen.send_signal(signal.SIGINT)
        publisher.popen.wait(10)
        processes += start_suite(
            env=env, echo=False, specs=[s for s in SUITE if s.executable == "trajectory_publisher"]
        )
        before = len(setpoints)
        wait_until(
            lambda: int(controller_status(arrays).get("refused_reference_jumps", 0)) >= 1,
            15.0,
            "the new path refused",
        )
        # (under load a report in between may say something more urgent: wait for this one)
        seen = []

        def warned() -> bool:
            status = controller_status(arrays)
            seen.append((status.get("level"), status.get("message")))
            return status.get("level") == DiagnosticStatus.WARN and "refused a new path" in (
                status.get("message") or ""
            )

        try:
            wait_until(warned, 10.0, "the WARN saying so")
        except TimeoutError as exc:
            raise AssertionError(f"{exc}; the controller said instead: {sorted(set(seen))}")
        time.sleep(1.0)
        # the reference the law tracks moves on smoothly (the circle: ~5 nm per sample; a busy
        # controller answers the newest sample, so a few can be skipped: never a 35 um step)
        xy = np.array([(m.point.x, m.point.y) for m in list(setpoints)[before - 1:]])
        steps = np.hypot(*np.diff(xy, axis=0).T)
        assert len(steps) > 500 and steps.max() < 1e-6, f"a reference step of {steps.max():.3g} m"
    finally:
        stop_all(processes)
        client.close()
