# SPDX-License-Identifier: Apache-2.0
"""
``node_main.bounded_teardown``: a teardown that hangs with the GIL held still ends the process.

The hang is made as Fast DDS makes it (#19): a C call deadlocks without releasing the GIL
(a pthread mutex locked twice through ``ctypes.PyDLL``, which keeps the GIL; a signal does not
interrupt it), so no Python code, not even a signal handler, runs. A SIGINT sent meanwhile
changes nothing; the watchdog ends the process with the run's exit code and one line.
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("rclpy")  # node_main imports rclpy

COMMON = str(Path(__file__).resolve().parents[1])
HANG = """
import ctypes, sys, time
from ccc_common import exit_watchdog, node_main
if {no_watchdog}:
    exit_watchdog.arm = lambda *args: None
libc, mutex = ctypes.PyDLL(None), ctypes.create_string_buffer(64)  # PTHREAD_MUTEX_INITIALIZER
print("tearing down", flush=True)
with node_main.bounded_teardown("node", {code}, {limit}):
    for _ in range({locks}):
        libc.pthread_mutex_lock(mutex)
time.sleep({after})
print("after the teardown", flush=True)
sys.exit(5)
"""


def _start(
    limit: float, locks: int, after: float = 0.0, code: int = 0, no_watchdog: bool = False
) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([COMMON, os.environ.get("PYTHONPATH", "")]))
    script = HANG.format(limit=limit, locks=locks, after=after, code=code, no_watchdog=no_watchdog)
    return subprocess.Popen(
        [sys.executable, "-c", script],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _hang_ends(process: subprocess.Popen) -> tuple[str, str, float]:
    assert process.stdout.readline() == "tearing down\n"
    started = time.monotonic()
    time.sleep(0.3)
    process.send_signal(signal.SIGINT)  # no handler can run: the GIL is held
    out, err = process.communicate(timeout=30)
    return out, err, time.monotonic() - started


@pytest.mark.parametrize("code", [0, 1])
def test_a_teardown_that_hangs_holding_the_gil_ends_with_the_runs_code_and_one_line(code):
    process = _start(limit=1.0, locks=2, code=code)  # the second lock never returns
    out, err, elapsed = _hang_ends(process)
    assert process.returncode == code
    assert out.splitlines()[-1].startswith("[node] the DDS teardown did not end within 1 s")
    assert "after the teardown" not in out
    assert "Timeout (0:00:01)!" in err  # the Python stacks, for a bug report
    assert "Traceback" not in err
    assert elapsed < 20, f"ended {elapsed:.1f} s after the teardown began, not at its 1 s limit"


def test_without_the_watchdog_faulthandler_still_ends_a_hung_teardown():
    process = _start(limit=1.0, locks=2, no_watchdog=True)
    out, err, elapsed = _hang_ends(process)
    assert process.returncode == 1
    assert "Timeout (0:00:01)!" in err
    assert elapsed < 20


def test_a_teardown_that_ends_in_time_disarms_the_watchdog():
    # the process lives on for twice the limit after the with-block, then exits 5 itself
    process = _start(limit=1.0, locks=1, after=2.0)
    out, err = process.communicate(timeout=30)
    assert process.returncode == 5, err
    assert out.splitlines() == ["tearing down", "after the teardown"]
    assert "Timeout" not in err
