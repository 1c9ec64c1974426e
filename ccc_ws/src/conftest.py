# SPDX-License-Identifier: Apache-2.0
"""
One guard for every test: no process a test started outlives it.

A node left running after its test (a launch whose child survived its Ctrl-C, a fake server
nobody stopped) keeps publishing in that test's ROS domain, and a later test given the same
domain would see two controllers, two drivers, doubled commands. So after each test, every
process created during it that still runs in a domain handed out to it (``free_domain``) gets a
moment to finish a shutdown already under way, then is killed and reported (a pytest warning
naming its command line). Processes in other domains (a lab's own graph, a benchmark running
beside the tests) are never touched.
"""

from __future__ import annotations

import os
import signal
import time
from typing import Iterator
import warnings

import pytest

from ccc_bringup import ros_processes as processes

#: A process that is ending (a launch's children after SIGINT) gets this long before it is killed.
GRACE_S = 3.0


@pytest.fixture(autouse=True)
def no_ros_process_outlives_its_test() -> Iterator[None]:
    before, first_domain = processes.pids(), len(processes.handed_out)
    yield
    ours = set(processes.handed_out[first_domain:])

    def leaked_among(pids: set[int]) -> dict[int, processes.RosProcess]:
        return {pid: p for pid, p in processes.ros_processes(pids).items() if p.domain in ours}

    leaked = leaked_among(processes.pids() - before - {os.getpid()}) if ours else {}
    deadline = time.monotonic() + GRACE_S
    while leaked and time.monotonic() < deadline:
        time.sleep(0.1)
        leaked = leaked_among(set(leaked))
    for pid, process in leaked.items():
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            continue
        warnings.warn(
            f"killed pid {pid} (ROS domain {process.domain}), left running by this test: "
            f"{process.command_line}",
            stacklevel=1,
        )
