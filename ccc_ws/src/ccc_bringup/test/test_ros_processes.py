# SPDX-License-Identifier: Apache-2.0
"""The harness's view of ROS processes on this machine: domains in use are never handed out."""

import os
import subprocess

import pytest

from ccc_bringup import testing
from ccc_bringup.ros_processes import ros_processes, RosProcess

pytestmark = pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs Linux's /proc")


def sleeper(domain: str) -> subprocess.Popen:
    return subprocess.Popen(["sleep", "60"], env=dict(os.environ, ROS_DOMAIN_ID=domain))


def test_a_process_in_a_domain_is_listed_with_it_and_a_zombie_is_not():
    process = sleeper("205")
    expected = {process.pid: RosProcess("205", "sleep 60")}
    try:  # from fork to exec its command line is still this process's
        testing.wait_until(lambda: ros_processes({process.pid}) == expected, 10.0, "the exec")
    finally:
        process.kill()
    os.waitid(os.P_PID, process.pid, os.WEXITED | os.WNOWAIT)  # killed, not reaped: a zombie
    assert ros_processes({process.pid}) == {}
    process.wait()


def test_free_domain_skips_every_domain_something_runs_in():
    domains = [str(d) for d in testing.PRIVATE_DOMAINS]
    processes = [sleeper(domain) for domain in domains[:-2]]
    try:
        assert {testing.free_domain() for _ in range(6)} == set(domains[-2:])
    finally:
        for process in processes:
            process.kill()
            process.wait()


def test_free_domain_says_what_to_do_when_every_domain_is_taken(monkeypatch):
    every = {-d: RosProcess(str(d), "ccc_controller") for d in testing.PRIVATE_DOMAINS}
    monkeypatch.setattr(testing, "ros_processes", lambda: every)
    with pytest.raises(RuntimeError, match="stop the ROS processes left running"):
        testing.free_domain()
