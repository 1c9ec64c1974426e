# SPDX-License-Identifier: Apache-2.0
"""
Faults round 2 (issue #21): impostors, restarts, safe holds, storms, through the real processes.

Each test drives the suite's nodes as separate processes and injects the fault as a user would
(a second process, SIGKILL, SIGSTOP, a parameter storm); the assertions are on states, counts and
log lines, not on timings.
"""

from __future__ import annotations

import os
import signal
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
import pytest
from std_srvs.srv import Trigger

from ccc_bringup.suite import SUITE
from ccc_bringup.testing import (
    diagnostic_status,
    GraphClient,
    private_ros_env,
    start_process,
    start_suite,
    stop_all,
    wait_until,
)

pytestmark = pytest.mark.ros


def spec(executable: str) -> list:
    return [s for s in SUITE if s.executable == executable]


def controller_status(arrays) -> dict:
    return diagnostic_status(arrays, "/ccc_controller: law")


def driver_status(arrays) -> dict:
    return diagnostic_status(arrays, "/stage_driver: stage")


def output_of(process) -> str:
    return "".join(process.output)


@pytest.fixture
def suite():
    env = private_ros_env()
    client = GraphClient(env)
    arrays = client.collect(DiagnosticArray, "/diagnostics", 50)
    processes = start_suite(env=env, echo=False)
    try:
        wait_until(
            lambda: controller_status(arrays).get("message") == "controlling", 40.0, "controlling"
        )
        yield env, client, arrays, processes
    finally:
        stop_all(processes)
        client.close()


def wait_for_line(process, line: str, timeout: float, what: str) -> None:
    """Wait for ``line`` in a process's output; its output's tail if it never comes."""
    try:
        wait_until(lambda: line in output_of(process), timeout, what)
    except TimeoutError as exc:
        raise AssertionError(f"{exc}; {process.name} said:\n{output_of(process)[-3000:]}")


def by_name(processes, name: str):
    return [p for p in processes if p.name == name]


def test_a_second_driver_with_the_same_node_name_is_a_fault_in_both(suite):
    """Item 1: the same parameter file, the same node name: both latch, both outputs go safe."""
    env, client, arrays, processes = suite
    first = by_name(processes, "stage_driver")[0]
    second = start_suite(env=env, echo=False, specs=spec("stage_driver"))[0]
    processes.append(second)
    for driver in (first, second):
        wait_for_line(
            driver,
            "FAULT: a second stage driver publishes /stage/position: 2 publishers",
            20.0,
            f"the fault in the log of the {'first' if driver is first else 'second'} driver",
        )
    wait_until(
        lambda: driver_status(arrays).get("state") == "fault"
        and (driver_status(arrays)["output_x"], driver_status(arrays)["output_y"])
        == ("0.0", "0.0"),
        10.0,
        "a latched fault at the safe output",
    )


def test_a_restarted_controller_is_not_a_second_commander_beside_its_dead_endpoint(suite):
    """Item 2: SIGKILL leaves its endpoint in the driver's graph; the restart tracks again."""
    env, client, arrays, processes = suite
    driver = by_name(processes, "stage_driver")[0]
    controller = by_name(processes, "ccc_controller")[0]
    controller.popen.send_signal(signal.SIGKILL)
    controller.popen.wait(10)
    wait_until(lambda: driver_status(arrays).get("state") == "stale", 10.0, "the driver stale")
    restarted = start_suite(env=env, echo=False, specs=spec("ccc_controller"))
    processes += restarted
    try:
        wait_until(
            lambda: driver_status(arrays).get("state") == "ok"
            and controller_status(arrays).get("message") == "controlling",
            20.0,
            "the restarted controller tracking",
        )
    except TimeoutError as exc:
        raise AssertionError(
            f"{exc}: driver {driver_status(arrays)}, controller {controller_status(arrays)};\n"
            f"driver said:\n{output_of(driver)[-2500:]}\nrestarted controller said:\n"
            f"{output_of(restarted[0])[-2500:]}"
        ) from None
    wait_until(
        lambda: "taken for a dead process's leftover endpoint" in output_of(driver),
        5.0,
        "the driver naming the leftover endpoint",
    )
    assert "FAULT" not in output_of(driver), output_of(driver)[-2000:]
    assert int(driver_status(arrays)["faults"]) == 0
    assert int(driver_status(arrays)["leftover_commanders"]) in (0, 1)


def trigger(client: GraphClient, service: str):
    return client.call(Trigger, service, Trigger.Request())


def test_a_safe_hold_of_the_driver_is_not_blamed_on_the_gains_and_one_reset_resumes(suite):
    """
    Item 3: a paused controller (the driver goes stale) and a latched driver fault (~/stop).

    The controller learns from stage/guard_state that the output was held safe: no "diverging",
    and the driver's ~/reset alone brings the loop back (the controller needs none).
    """
    env, client, arrays, processes = suite
    controller = by_name(processes, "ccc_controller")[0]
    controller.popen.send_signal(signal.SIGSTOP)
    time.sleep(2.0)
    controller.popen.send_signal(signal.SIGCONT)
    wait_for_line(controller, "the stage driver follows again", 15.0,
                  "the controller resuming after the stale hold")
    assert trigger(client, "/stage_driver/stop").success
    wait_for_line(controller, "holds its output safe (fault: emergency stop", 10.0,
                  "the controller naming the driver's fault")
    time.sleep(2.0)  # the output at the safe value, the stage at rest far from the path
    assert trigger(client, "/stage_driver/reset").success
    wait_until(
        lambda: driver_status(arrays).get("state") == "ok"
        and controller_status(arrays).get("message") == "controlling",
        20.0,
        "tracking again after one reset",
    )
    time.sleep(3.0)  # the watchdog's reacquisition time, and more
    status = controller_status(arrays)
    assert "diverging" not in output_of(controller), output_of(controller)[-3000:]
    # (a loaded machine adds stale holds of its own: at least the two injected)
    assert int(status["divergence_faults"]) == 0 and int(status["driver_holds"]) >= 2, status
    assert status["message"] == "controlling"


def ended(process, timeout: float) -> int:
    """The exit code; AssertionError with the output when the process does not end in time."""
    try:
        return process.popen.wait(timeout)
    except Exception:
        process.stop()
        raise AssertionError(f"{process.name} did not end; it said:\n{output_of(process)[-2000:]}")


def test_a_fifo_as_path_file_is_refused_in_one_line(tmp_path):
    """Item 8: the open no longer blocks for a writer that never comes."""
    fifo = tmp_path / "p.ngc"
    os.mkfifo(fifo)
    publisher = start_suite(
        env=private_ros_env(), echo=False, specs=spec("trajectory_publisher"),
        overrides={"trajectory_publisher": {"path_file": str(fifo)}},
    )[0]
    assert ended(publisher, 30.0) == 1
    lines = [line for line in output_of(publisher).splitlines() if line.strip()]
    assert lines == [f"trajectory_publisher: cannot run path_file: {fifo}: not a regular file "
                     "(a FIFO); give a G-code or CSV file"], lines


def test_ctrl_c_ends_a_node_that_is_still_starting(tmp_path):
    """Item 8: SIGINT during start-up (here: blocked opening a FIFO in create) ends the process."""
    fifo = tmp_path / "blocks"
    os.mkfifo(fifo)
    code = (
        "import sys; from ccc_common.node_main import run_nodes; "
        f"sys.exit(run_nodes(lambda: (open({str(fifo)!r}).read(), None), name='starting'))"
    )
    process = start_process("starting", [sys.executable, "-c", code], private_ros_env(),
                            echo=False)
    time.sleep(3.0)  # imported, initialised and blocked in the open
    process.popen.send_signal(signal.SIGINT)
    assert ended(process, 20.0) == 0
    assert "starting: stopped while starting" in output_of(process)


def test_a_preset_longer_than_the_sample_limit_is_refused_with_its_count():
    """Item 6: 1000 turns would be 1,005,001 samples (1.1 GiB): one line, exit 1."""
    publisher = start_suite(
        env=private_ros_env(), echo=False, specs=spec("trajectory_publisher"),
        overrides={"trajectory_publisher": {"turns": 1000}},
    )[0]
    assert ended(publisher, 30.0) == 1
    assert "the line_circle path is 1005001 samples (1005 s at 1000 Hz), limit 200000" in (
        output_of(publisher)
    ), output_of(publisher)


def test_a_parameter_storm_is_refused_beyond_the_stated_rate_and_the_loop_goes_on(suite):
    """
    Item 5: 200 valid kp_x/ki_x requests, ten at a time (400 sets in well under 18 s).

    Sets beyond 20 per second (bursts of 40) are refused at once with the rate in the reason;
    the accepted ones apply; the values read back are the last accepted; the loop keeps running.
    """
    env, client, arrays, processes = suite
    from rcl_interfaces.srv import SetParameters
    from rcl_interfaces.msg import Parameter as ParameterMsg

    from ccc_bringup.testing import parameter_value

    service = client.node.create_client(SetParameters, "/ccc_controller/set_parameters")
    assert service.wait_for_service(timeout_sec=10.0)
    samples_before = int(controller_status(arrays)["samples"])
    kp_values = [float(10 * (i + 1)) for i in range(200)]
    futures = []
    for batch in range(0, len(kp_values), 10):
        # ten at a time: a service client's requests are kept 10 deep, and more sent at once can
        # be overwritten before the node takes them (a DDS history, not the node's refusal)
        futures += [
            service.call_async(SetParameters.Request(parameters=[
                ParameterMsg(name="kp_x", value=parameter_value(kp)),
                ParameterMsg(name="ki_x", value=parameter_value(5.0e6)),
            ]))
            for kp in kp_values[batch:batch + 10]
        ]
        wait_until(lambda: all(f.done() for f in futures), 30.0, "the answers")
    results = [f.result().results for f in futures]
    accepted = [kp for kp, (kp_result, _) in zip(kp_values, results) if kp_result.successful]
    refused = [r for pair in results for r in pair if not r.successful]
    assert refused and all(
        r.reason.startswith("too many parameter sets: at most 20 per second (bursts of 40)")
        for r in refused
    ), sorted({r.reason for r in refused})
    assert 20 <= len(accepted) < 200
    assert client.get_parameters("ccc_controller", ["kp_x"])["kp_x"] == accepted[-1]
    wait_until(
        lambda: int(controller_status(arrays)["samples"]) > samples_before + 500
        and controller_status(arrays)["message"] == "controlling",
        20.0,
        "the loop running on",
    )
    assert all(p.popen.poll() is None for p in processes)


def test_a_refused_path_is_dropped_unread(suite):
    """
    Item 4: a restarted trajectory publisher's path (from the rest point) costs the loop nothing.

    Each of its chunks is judged by its head (a few us) and dropped unread: no 2-4 ms decode per
    chunk, no 18 ms first log call in the middle of the run.
    """
    env, client, arrays, processes = suite
    time.sleep(3.0)  # on the circle, far from the path's start point
    publisher = by_name(processes, "trajectory_publisher")[0]
    publisher.popen.send_signal(signal.SIGINT)
    publisher.popen.wait(10)
    restarted = start_suite(env=env, echo=False, specs=spec("trajectory_publisher"))[0]
    processes.append(restarted)
    wait_for_line(restarted, "published path", 30.0, "the new path")
    samples = int(output_of(restarted).split("published path line_circle: ")[1].split()[0])
    chunks = -(-samples // 1000)  # chunk_size 1000, shipped
    wait_until(
        lambda: int(controller_status(arrays).get("unread_refused_chunks", 0)) == chunks,
        15.0,
        f"all {chunks} chunks of the refused path dropped unread",
    )
    status = controller_status(arrays)
    assert int(status["refused_reference_jumps"]) == 1
    assert int(status["refused_reference_chunks"]) == 0


def ros2(env, *args: str, timeout: float = 60.0) -> str:
    """
    The real ``ros2`` command line (stdout and stderr together).

    Without the daemon it discovers the graph anew each time, and on a loaded machine it may not
    find the node in time ("Node not found"): asked again then, up to five times.
    """
    import subprocess

    for _ in range(5):
        done = subprocess.run(["ros2", *args], env=env, capture_output=True, text=True,
                              timeout=timeout)
        if "Node not found" not in done.stdout + done.stderr:
            break
    return done.stdout + done.stderr


def test_an_empty_or_unknown_parameter_name_is_refused_naming_it(tmp_path):
    """Item 10: on all four nodes (the recorder included), and through ``ros2 param set``."""
    env = private_ros_env()
    client = GraphClient(env)
    processes = start_suite(env=env, echo=False, record=str(tmp_path / "bag"))
    try:
        nodes = ["/bag_recorder", "/trajectory_publisher", "/ccc_controller", "/stage_driver"]
        for node in nodes:
            wait_until(lambda: node in [f"/{n}" for n in client.node.get_node_names()], 40.0,
                       f"{node} in the graph")
            for name in ("", "no_such_gain"):
                (result,) = client.set_parameters(node, {name: 1.0})
                described = "'' (an empty name)" if not name else f"'{name}'"
                assert not result.successful and result.reason == (
                    f"{described} is not a parameter of {node}; nothing changed "
                    f"(see: ros2 param list {node})"
                ), result.reason
        empty = ros2(env, "param", "set", "--no-daemon", "/ccc_controller", "", "1.0")
        assert ("Setting parameter failed: '' (an empty name) is not a parameter of "
                "/ccc_controller") in empty, empty
        listed = ros2(env, "param", "get", "--no-daemon", "/ccc_controller", "")
        assert "Parameter not set" in listed, listed  # nothing was set under the empty name
    finally:
        stop_all(processes)
        client.close()


@pytest.mark.parametrize("namespace", ["stage-2", "st age", "2stage", "a//b", "ns/../x", "a.b",
                                       "\u00e9", "~x", "$x", "a" * 300])
def test_an_invalid_namespace_is_refused_in_one_line_before_any_node_starts(namespace):
    """Item 9, the pip-only launcher: exit 2, one line naming the rule, no node started."""
    import subprocess

    done = subprocess.run(
        [sys.executable, "-m", "ccc_bringup.launcher", "--namespace", namespace],
        env=private_ros_env(), capture_output=True, text=True, timeout=60,
    )
    lines = (done.stdout + done.stderr).strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, lines
    assert lines[0].startswith(f"ccc_bringup: --namespace {namespace!r}: ")
    assert "is not allowed" in lines[0] or "starts with a digit" in lines[0] or (
        "too long" in lines[0]
    )


def test_an_invalid_namespace_of_the_launch_file_is_one_line():
    """Item 9, ``ros2 launch ... namespace:=stage-2``: one ERROR line, no traceback, no node."""
    import subprocess

    done = subprocess.run(
        ["ros2", "launch", "ccc_bringup", "ccc_suite.launch.py", "namespace:=stage-2"],
        env=private_ros_env(), capture_output=True, text=True, timeout=120,
    )
    output = done.stdout + done.stderr
    errors = [line for line in output.splitlines() if "[ERROR]" in line]
    assert done.returncode == 1 and len(errors) == 1, output
    assert "namespace:='stage-2': '-' is not allowed" in errors[0]
    assert "Traceback" not in output and "process started" not in output, output


def test_a_cut_bag_is_reported_with_the_messages_lost_and_ccc_reindex(tmp_path):
    """Item 11: the end of a closed bag's MCAP file cut off (a copy interrupted, a full disk)."""
    import re
    import subprocess

    from ccc_tools.bagio import open_bag

    env = private_ros_env()
    bag = tmp_path / "run"
    processes = start_suite(env=env, echo=False, record=str(bag))
    try:
        publisher = by_name(processes, "trajectory_publisher")[0]
        wait_for_line(publisher, "published path", 40.0, "the path")
        start_s = float(re.search(r"starting at t=([0-9.]+) s", output_of(publisher)).group(1))
        # well into the path's scored segments (ROS time is wall time in real time)
        wait_until(lambda: time.time() > start_s + 8.0, 60.0, "8 s of the path")
    finally:
        stop_all(processes)
    mcap = next(bag.glob("*.mcap"))
    with open(mcap, "r+b") as stream:
        stream.truncate(int(mcap.stat().st_size * 0.9))
    with open_bag(bag) as reader:
        readable = reader.info.message_count

    def report(*extra: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "ccc_tools.report", str(bag), "--out", str(tmp_path / "r"),
             *extra], env=env, capture_output=True, text=True, timeout=300,
        )

    done = report()
    assert done.returncode == 0, done.stderr
    warned = re.search(r"ccc_report: .*: (\d+) of (\d+) messages that metadata.yaml lists are "
                       r"not in the storage files \(their end is cut off\): lost; `ccc_reindex "
                       + re.escape(str(bag)) + "`", done.stderr)
    assert warned, done.stderr
    lost, listed = int(warned.group(1)), int(warned.group(2))
    assert lost > 0 and listed - lost == readable
    reindexed = subprocess.run([sys.executable, "-m", "ccc_tools.reindex", str(bag)], env=env,
                               capture_output=True, text=True, timeout=300)
    assert reindexed.returncode == 0, reindexed.stderr
    again = report()
    assert again.returncode == 0 and "lost" not in again.stderr, again.stderr
