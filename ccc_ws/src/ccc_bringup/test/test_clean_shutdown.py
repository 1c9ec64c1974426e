# SPDX-License-Identifier: Apache-2.0
"""Ctrl-C in real time ends every node cleanly: exit code 0, no FATAL, no traceback (issue #10)."""

from __future__ import annotations

import os
import signal
import time

import pytest

from ccc_bringup.testing import private_ros_env, start_suite, wait_until

pytestmark = pytest.mark.ros
RUNS = int(os.environ.get("CCC_SHUTDOWN_RUNS", "8"))  # the issue asks 20 of 20: set it to 20


def test_ctrl_c_in_real_time_ends_every_node_cleanly():
    problems = []
    for run in range(RUNS):
        env = private_ros_env()
        processes = start_suite(env=env, echo=False)
        time.sleep(2.0 + 0.37 * run)  # Ctrl-C at a different phase of the loop each time
        for process in processes:
            process.popen.send_signal(signal.SIGINT)
        for process in processes:
            wait_until(lambda: process.popen.poll() is not None, 10.0, f"{process.name} to exit")
        time.sleep(0.2)  # the forwarding threads take the last lines
        for process in processes:
            text = "".join(process.output)
            if process.popen.returncode != 0 or "FATAL" in text or "Traceback" in text:
                problems.append(f"run {run} {process.name} ({process.popen.returncode}): {text}")
    assert not problems, "\n".join(problems)
