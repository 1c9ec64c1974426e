# SPDX-License-Identifier: Apache-2.0
"""
The real-time policy on the real nodes: applied to every thread they start, or refused in one line.

The stage driver and ``ccc_container`` run as separate processes in real time; the test answers
the driver's samples (a stand-in controller) and reads its /diagnostics and /proc. Where this
process may not give SCHED_FIFO (no CAP_SYS_NICE, no rtprio limit), the applied case is skipped;
the refused case drops the capabilities with ``setpriv`` when run as root.
"""

from __future__ import annotations

import os
from pathlib import Path
import resource
import shutil

from diagnostic_msgs.msg import DiagnosticArray
import pytest

from ccc_bringup.launcher import container_command
from ccc_bringup.suite import command_line, SUITE
from ccc_bringup.testing import (
    diagnostic_status,
    DriverResponder,
    start_process,
    wait_until,
)
from ccc_common.realtime import CAP_SYS_NICE, OS

pytestmark = pytest.mark.ros
DRIVER = next(spec for spec in SUITE if spec.executable == "stage_driver")
POLICY = {"realtime_priority": 80, "lock_memory": True, "gc_policy": "deferred"}


def may_use_fifo(priority: int) -> bool:
    return bool(OS.capabilities() >> CAP_SYS_NICE & 1) or (
        resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= priority
    )


def thread_schedulers(pid: int) -> dict[str, set[tuple[int, int]]]:
    """
    Thread name -> {(policy, rt priority)} of a process, from /proc/<pid>/task/*/stat.

    The main thread is listed as ``main`` (its name is the executable's).
    """
    result: dict[str, set[tuple[int, int]]] = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
            name = "main" if task.name == str(pid) else (task / "comm").read_text().strip()
        except OSError:
            continue
        # fields after the comm: state is field 3 of stat; rt_priority 40, policy 41
        result.setdefault(name, set()).add((int(fields[38]), int(fields[37])))
    return result


def samples(diagnostics: dict) -> int:
    return int(diagnostics.get("samples", 0))


def test_a_refused_priority_is_one_line_and_the_driver_samples_on(ros):
    env, client, processes = ros
    argv = command_line(DRIVER, POLICY)
    if may_use_fifo(80):
        if os.geteuid() != 0 or shutil.which("setpriv") is None:
            pytest.skip("this process may use SCHED_FIFO and cannot drop the capability")
        argv = ["setpriv", "--bounding-set=-sys_nice,-ipc_lock",
                "--inh-caps=-sys_nice,-ipc_lock", *argv]
    responder = DriverResponder(client)
    processes.append(start_process("stage_driver", argv, env, echo=False))
    first = responder.wait_for(lambda d: samples(d) > 100, 30.0, "the driver sampling")
    later = responder.wait_for(lambda d: samples(d) > samples(first) + 500, 15.0, "more samples")
    assert later["scheduler"] == "SCHED_OTHER" and later["memory_locked"] == "False"
    assert later["fault"] == "", later["message"]  # (stale is possible: a loaded test process)
    output = "".join(processes[-1].output)
    refusals = [line for line in output.splitlines() if "SCHED_FIFO refused" in line]
    assert len(refusals) == 1, output
    for needed in ("realtime_priority 80", "@realtime - rtprio 95", "--cap-add SYS_NICE",
                   "chrt -f 80", "running at normal priority"):
        assert needed in refusals[0]
    assert sum("lock_memory:" in line for line in output.splitlines()) == 1
    assert "memlock unlimited" in output


def test_the_policy_reaches_every_thread_the_driver_starts(ros):
    if not may_use_fifo(80):
        pytest.skip("no CAP_SYS_NICE and an rtprio limit below 80 here")
    env, client, processes = ros
    responder = DriverResponder(client)
    process = start_process("stage_driver", command_line(DRIVER, POLICY), env, echo=False)
    processes.append(process)
    d = responder.wait_for(lambda d: samples(d) > 500, 30.0, "the driver sampling")
    assert d["scheduler"] == "SCHED_FIFO 80" and d["memory_locked"] == "True"
    assert "gc_collections" in d and d["fault"] == "", d
    threads = thread_schedulers(process.popen.pid)
    dds = {name: s for name, s in threads.items() if name.startswith("dds.")}
    assert dds and all(s == {(1, 80)} for s in dds.values()), threads  # SCHED_FIFO = 1
    assert threads["main"] == {(1, 80)}, threads
    output = "".join(process.output)
    assert "real-time policy: SCHED_FIFO 80, memory locked, gc deferred" in output, output
    assert "threads: SCHED_FIFO 80:" in output
    # the parameters say what the process runs with, read-only
    values = client.get_parameters("stage_driver", ["realtime_priority", "cpu_affinity",
                                                    "lock_memory", "gc_policy"])
    assert values["realtime_priority"] == 80 and values["gc_policy"] == "deferred"
    assert client.set_parameters("stage_driver", {"realtime_priority": 0})[0].successful is False


def test_the_container_runs_with_the_drivers_policy(ros):
    if not may_use_fifo(70):
        pytest.skip("no CAP_SYS_NICE and an rtprio limit below 70 here")
    env, client, processes = ros
    arrays = client.collect(DiagnosticArray, "/diagnostics", 10)
    argv = ["--set", "stage_driver:realtime_priority:=70",
            "--set", "stage_driver:gc_policy:=deferred",
            "--set", "ccc_controller:realtime_priority:=60"]
    process = start_process("ccc_container", container_command(argv), env, echo=False)
    processes.append(process)

    def driver() -> dict:
        return diagnostic_status(arrays, "/stage_driver: stage")

    wait_until(lambda: samples(driver()) > 1000, 60.0, "the composed driver sampling")
    assert driver()["scheduler"] == "SCHED_FIFO 70"
    threads = thread_schedulers(process.popen.pid)
    assert threads["main"] == {(1, 70)}, threads
    assert all(s == {(1, 70)} for name, s in threads.items() if name.startswith("dds.")), threads
    output = "".join(process.output)
    # the controller asked for another priority: said once, the process keeps the driver's
    assert sum("one process, one policy" in line for line in output.splitlines()) == 1, output
