# SPDX-License-Identifier: Apache-2.0
"""The harness's view of ROS processes on this machine: domains in use are never handed out."""

import os
import subprocess

import pytest

from ccc_bringup import ros_processes as processes
from ccc_bringup.ros_processes import ros_processes, RosProcess
from ccc_bringup.testing import wait_until

pytestmark = pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs Linux's /proc")


def sleeper(domain: str) -> subprocess.Popen:
    return subprocess.Popen(["sleep", "60"], env=dict(os.environ, ROS_DOMAIN_ID=domain))


def test_a_process_in_a_domain_is_listed_with_it_and_a_zombie_is_not():
    process = sleeper("205")
    expected = {process.pid: RosProcess("205", "sleep 60")}
    try:  # from fork to exec its command line is still this process's
        wait_until(lambda: ros_processes({process.pid}) == expected, 10.0, "the exec")
    finally:
        process.kill()
    os.waitid(os.P_PID, process.pid, os.WEXITED | os.WNOWAIT)  # killed, not reaped: a zombie
    assert ros_processes({process.pid}) == {}
    process.wait()


def test_free_domain_skips_every_domain_something_runs_in():
    domains = [str(d) for d in processes.PRIVATE_DOMAINS]
    sleepers = [sleeper(domain) for domain in domains[:-2]]
    try:
        assert {processes.free_domain() for _ in range(6)} == set(domains[-2:])
    finally:
        for process in sleepers:
            process.kill()
            process.wait()


def test_free_domain_says_what_to_do_when_every_domain_is_taken(monkeypatch):
    every = {-d: RosProcess(str(d), "ccc_controller") for d in processes.PRIVATE_DOMAINS}
    monkeypatch.setattr(processes, "ros_processes", lambda: every)
    with pytest.raises(RuntimeError, match="stop the ROS processes left running"):
        processes.free_domain()


#: Processes a test leaves for the next one to look at (the guard acts between tests).
LEFT: dict[str, subprocess.Popen] = {}


def test_leaves_a_process_in_its_own_domain_and_one_in_another():
    LEFT["own"] = sleeper(processes.free_domain())
    LEFT["other"] = sleeper("0")  # not handed out: a lab's own graph, say


def test_the_guard_killed_the_one_in_the_test_domain_and_left_the_other():
    own, other = LEFT.pop("own"), LEFT.pop("other")
    try:
        assert own.wait(5.0) == -9  # killed after the test that left it (and warned)
        assert other.poll() is None and ros_processes({other.pid})[other.pid].domain == "0"
    finally:
        other.kill()
        other.wait()
