# SPDX-License-Identifier: Apache-2.0
"""The real-time policy applied and refused, with every OS call replaced (ccc_common.realtime)."""

from __future__ import annotations

import errno
import resource
from typing import Optional

import pytest

from ccc_common import realtime
from ccc_common.realtime import (
    apply_policy,
    apply_to_threads,
    CAP_IPC_LOCK,
    CAP_SYS_NICE,
    DeferredCollector,
    MCL_CURRENT,
    MCL_FUTURE,
    OsCalls,
    policy_from_parameters,
    RealtimePolicy,
    SCHED_FIFO,
    SCHED_OTHER,
    spin_window_ns,
    thread_report,
    threads_line,
)

INFINITY = resource.RLIM_INFINITY


class FakeOs(OsCalls):
    """A Linux whose answers each test sets; it records every call that would change something."""

    def __init__(
        self,
        capabilities: int = 0,
        rtprio: int = 0,
        memlock: int = 8 * 2**20,
        cores: tuple[int, ...] = (0, 1),
        files: Optional[dict[str, str]] = None,
        refuse_fifo: Optional[int] = None,
        mlock_errno: int = 0,
        threads: tuple[int, ...] = (100,),
    ) -> None:
        self.caps = capabilities
        self.limits = {resource.RLIMIT_RTPRIO: (rtprio, rtprio),
                       resource.RLIMIT_MEMLOCK: (memlock, memlock)}
        self.cores = set(cores)
        self.files = {"/proc/sys/kernel/sched_rt_runtime_us": "950000\n", **(files or {})}
        self.refuse_fifo = refuse_fifo
        self.mlock_errno = mlock_errno
        self.threads = list(threads)
        self.calls: list[tuple] = []
        self.scheduler: dict[int, tuple[int, int]] = {}
        self.affinity: dict[int, set[int]] = {}

    def sched_setscheduler(self, tid: int, policy: int, priority: int) -> None:
        self.calls.append(("sched_setscheduler", tid, policy, priority))
        if self.refuse_fifo is not None:
            raise OSError(self.refuse_fifo, "Operation not permitted")
        if not (self.caps >> CAP_SYS_NICE & 1) and priority > self.limits[
                resource.RLIMIT_RTPRIO][0]:
            raise PermissionError(errno.EPERM, "Operation not permitted")
        self.scheduler[tid] = (policy, priority)

    def sched_getscheduler(self, tid: int) -> tuple[int, int]:
        return self.scheduler.get(tid, (SCHED_OTHER, 0))

    def sched_setaffinity(self, tid: int, cores) -> None:
        self.calls.append(("sched_setaffinity", tid, tuple(cores)))
        if not set(cores) <= self.cores:
            raise OSError(errno.EINVAL, "Invalid argument")
        self.affinity[tid] = set(cores)

    def sched_getaffinity(self, tid: int) -> set[int]:
        return set(self.affinity.get(tid, self.cores))

    def mlockall(self, flags: int) -> int:
        self.calls.append(("mlockall", flags))
        return self.mlock_errno

    def getrlimit(self, which: int) -> tuple[int, int]:
        return self.limits[which]

    def capabilities(self) -> int:
        return self.caps

    def read(self, path: str) -> Optional[str]:
        return self.files.get(path)

    def thread_ids(self) -> list[int]:
        return list(self.threads)

    def thread_name(self, tid: int) -> str:
        return {100: "python3", 101: "dds.ev", 102: "dds.shm.7411"}.get(tid, "python3")

    def own_tid(self) -> int:
        return 100


ROOT = (1 << CAP_SYS_NICE) | (1 << CAP_IPC_LOCK)
FULL = RealtimePolicy(priority=80, cpu_affinity=(1,), lock_memory=True, gc_policy="deferred")


def test_the_defaults_are_off_and_touch_nothing() -> None:
    fake = FakeOs()
    policy = policy_from_parameters({})
    assert policy == RealtimePolicy() and policy.off
    outcome = apply_policy(policy, fake)
    assert fake.calls == [] and outcome.problems == [] and not outcome.fifo


def test_everything_applies_with_the_capabilities() -> None:
    fake = FakeOs(capabilities=ROOT)
    outcome = apply_policy(FULL, fake)
    assert fake.calls == [
        ("sched_setaffinity", 0, (1,)),
        ("mlockall", MCL_CURRENT | MCL_FUTURE),
        ("sched_setscheduler", 0, SCHED_FIFO, 80),
    ]
    assert outcome.problems == []
    assert (outcome.priority, outcome.cpu_affinity, outcome.memory_locked) == (80, (1,), True)
    assert outcome.summary() == (
        "real-time policy: SCHED_FIFO 80, cores 1, memory locked, gc deferred"
    )


def test_an_rtprio_limit_allows_fifo_up_to_it_without_privileges() -> None:
    fake = FakeOs(rtprio=95, memlock=INFINITY)
    outcome = apply_policy(RealtimePolicy(priority=80, lock_memory=True), fake)
    assert outcome.problems == [] and outcome.priority == 80 and outcome.memory_locked


def test_no_cap_sys_nice_says_what_is_missing_and_how_to_grant_it() -> None:
    fake = FakeOs(rtprio=0)
    outcome = apply_policy(RealtimePolicy(priority=80), fake)
    assert outcome.priority == 0 and len(outcome.problems) == 1
    line = outcome.problems[0]
    assert line.startswith("realtime_priority 80: SCHED_FIFO refused (Operation not permitted)")
    for needed in ("no CAP_SYS_NICE", "rtprio limit is 0", "@realtime - rtprio 95",
                   "/etc/security/limits.conf", "--cap-add SYS_NICE --ulimit rtprio=95",
                   "chrt -f 80", "running at normal priority"):
        assert needed in line
    assert "\n" not in line


def test_a_priority_above_the_rtprio_limit_names_the_limit() -> None:
    outcome = apply_policy(RealtimePolicy(priority=90), FakeOs(rtprio=50))
    assert "the rtprio limit is 50 (below 90)" in outcome.problems[0]


def test_a_cgroup_without_rt_runtime_is_named_as_the_cause() -> None:
    fake = FakeOs(capabilities=ROOT, refuse_fifo=errno.EPERM,
                  files={"/sys/fs/cgroup/cpu/cpu.rt_runtime_us": "0\n"})
    line = apply_policy(RealtimePolicy(priority=80), fake).problems[0]
    assert "cpu.rt_runtime_us is 0" in line and "--cpu-rt-runtime=950000" in line
    assert "CAP_SYS_NICE" not in line.split(":", 3)[-1].split("`docker")[0]


def test_rt_throttling_switched_off_is_warned_about_but_applied() -> None:
    fake = FakeOs(capabilities=ROOT, files={"/proc/sys/kernel/sched_rt_runtime_us": "-1\n"})
    outcome = apply_policy(RealtimePolicy(priority=80), fake)
    assert outcome.priority == 80
    assert outcome.problems == [
        "RT throttling is off (kernel.sched_rt_runtime_us = -1): a runaway SCHED_FIFO thread "
        "can lock up its core for good; keep 950000 unless the core is isolated"
    ]


def test_a_finite_memlock_limit_is_refused_before_mlockall_is_tried() -> None:
    fake = FakeOs(memlock=8 * 2**20)
    outcome = apply_policy(RealtimePolicy(lock_memory=True), fake)
    assert ("mlockall", MCL_CURRENT | MCL_FUTURE) not in fake.calls
    assert not outcome.memory_locked
    line = outcome.problems[0]
    for needed in ("memlock limit is 8 MiB", "CAP_IPC_LOCK", "@realtime - memlock unlimited",
                   "--ulimit memlock=-1", "memory stays pageable"):
        assert needed in line


def test_mlockall_failing_is_one_line_with_its_errno() -> None:
    fake = FakeOs(capabilities=ROOT, mlock_errno=errno.ENOMEM)
    outcome = apply_policy(RealtimePolicy(lock_memory=True), fake)
    assert not outcome.memory_locked
    assert outcome.problems[0].startswith("lock_memory: mlockall refused (ENOMEM: ")


def test_a_core_the_process_may_not_use_is_refused_and_the_rest_applies() -> None:
    fake = FakeOs(capabilities=ROOT, cores=(0, 1))
    outcome = apply_policy(RealtimePolicy(priority=70, cpu_affinity=(1, 3)), fake)
    assert not any(call[0] == "sched_setaffinity" for call in fake.calls)
    assert outcome.cpu_affinity == () and outcome.priority == 70
    assert outcome.problems == [
        "cpu_affinity [1, 3]: core(s) 3 not available to this process (it may use 0,1: a "
        "cpuset, `docker run --cpuset-cpus` or taskset limits it); running on every allowed core"
    ]


def test_lockstep_never_gets_fifo() -> None:
    fake = FakeOs(capabilities=ROOT)
    outcome = apply_policy(RealtimePolicy(priority=80, cpu_affinity=(0,)), fake, lockstep=True)
    assert not any(call[0] == "sched_setscheduler" for call in fake.calls)
    assert outcome.priority == 0 and outcome.cpu_affinity == (0,)
    assert outcome.problems[0].startswith("realtime_priority 80: not applied in lockstep")


def test_a_process_started_under_chrt_keeps_its_priority() -> None:
    fake = FakeOs()
    fake.scheduler[0] = (SCHED_FIFO, 60)
    outcome = apply_policy(RealtimePolicy(), fake)
    assert outcome.priority == 60 and fake.calls == []


@pytest.mark.parametrize(
    "values, message",
    [
        ({"realtime_priority": 100}, "realtime_priority=100: outside [0, 99]"),
        ({"realtime_priority": -1}, "realtime_priority=-1: outside [0, 99]"),
        ({"realtime_priority": "80"}, "realtime_priority='80': must be a int"),
        ({"cpu_affinity": 1}, "cpu_affinity=1: must be a list of integers"),
        ({"cpu_affinity": [1, "2"]}, "must be a list of integers"),
        ({"cpu_affinity": [True]}, "must be a list of integers"),
        ({"cpu_affinity": [2000]}, "cpu_affinity=[2000]: [2000] outside [0, 1023]"),
        ({"lock_memory": 1}, "lock_memory=1: must be a bool"),
        ({"gc_policy": "off"}, "gc_policy='off': use one of automatic, deferred"),
    ],
)
def test_bad_values_are_refused_in_one_line(values: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        policy_from_parameters(values)


def test_parameter_file_forms_of_an_empty_core_list_mean_every_core() -> None:
    for empty in (None, [], ()):
        assert policy_from_parameters({"cpu_affinity": empty}).cpu_affinity == ()
    assert policy_from_parameters({"cpu_affinity": [1, 0, 1]}).cpu_affinity == (0, 1)


def test_lockstep_is_recognised_from_either_nodes_parameters() -> None:
    assert realtime.is_lockstep({"mode": "lockstep"})
    assert realtime.is_lockstep({"use_sim_time": True})
    assert not realtime.is_lockstep({"mode": "realtime", "use_sim_time": False})


def test_threads_already_running_get_the_policy_and_the_report_lists_them() -> None:
    fake = FakeOs(capabilities=ROOT, threads=(100, 101, 102))
    outcome = apply_policy(RealtimePolicy(priority=80, cpu_affinity=(1,)), fake, tid=100)
    assert fake.sched_getscheduler(101) == (SCHED_OTHER, 0)  # started before: not inherited
    apply_to_threads(outcome, fake)
    states = thread_report(fake)
    assert [(s.name, s.scheduler, s.priority, s.cores) for s in states] == [
        ("python3", "SCHED_FIFO", 80, (1,)),
        ("dds.ev", "SCHED_FIFO", 80, (1,)),
        ("dds.shm.7411", "SCHED_FIFO", 80, (1,)),
    ]
    assert threads_line(states) == "threads: SCHED_FIFO 80: 3 (dds.ev, dds.shm.7411, python3)"


def test_threads_started_before_the_policy_keep_theirs_and_are_listed_apart() -> None:
    fake = FakeOs(capabilities=ROOT, threads=(99, 100))  # 99: an import's worker thread
    outcome = apply_policy(RealtimePolicy(priority=80), fake)
    assert outcome.earlier_threads == {99}
    fake.threads.append(101)
    fake.scheduler[101] = fake.scheduler[0]  # started after: inherits
    fake.scheduler[100] = fake.scheduler[0]
    assert threads_line(thread_report(fake), outcome.earlier_threads) == (
        "threads: SCHED_FIFO 80: 2 (dds.ev, python3); started before the policy (by imports), "
        "left as they were: SCHED_OTHER 0: 1 (python3)"
    )


def test_the_fifo_spin_is_bounded_to_tens_of_microseconds() -> None:
    assert spin_window_ns(True) <= 50_000 < spin_window_ns(False) + 1


class FakeGc:
    """The gc module's calls the collector makes, recorded."""

    def __init__(self) -> None:
        self.count = 0
        self.log: list = []
        self.enabled = True

    def collect(self, generation: int = 2) -> int:
        self.log.append(("collect", generation))
        self.count = 0
        return 0

    def freeze(self) -> None:
        self.log.append("freeze")

    def unfreeze(self) -> None:
        self.log.append("unfreeze")

    def disable(self) -> None:
        self.enabled = False

    def enable(self) -> None:
        self.enabled = True

    def get_count(self) -> tuple[int, int, int]:
        return (self.count, 0, 0)


def test_deferred_collection_freezes_at_activation_and_collects_only_in_slack() -> None:
    fake_gc = FakeGc()
    now = [0]
    collector = DeferredCollector(young_limit=100, gc_module=fake_gc, clock_ns=lambda: now[0])
    assert not collector.in_slack(None)  # not active yet: Python's collector
    collector.activate()
    assert fake_gc.log == [("collect", 2), "freeze"] and not fake_gc.enabled
    fake_gc.log.clear()
    fake_gc.count = 99
    assert not collector.in_slack(10**9)  # too few young objects
    fake_gc.count = 150
    assert not collector.in_slack(1_000)  # 1 us of slack cannot hold a ~20 us collection
    assert collector.in_slack(500_000)
    assert fake_gc.log == [("collect", 0)]
    # generation 1 every tenth time, 2 every hundredth
    for _ in range(99):
        fake_gc.count = 150
        assert collector.in_slack(None)
    assert collector.collections == [90, 9, 1]
    collector.between_runs()
    assert fake_gc.log[-2:] == [("collect", 2), "freeze"]
    collector.deactivate()
    assert fake_gc.enabled and fake_gc.log[-1] == "unfreeze"


def test_deferred_collection_is_forced_when_slack_never_comes_so_memory_stays_bounded() -> None:
    fake_gc = FakeGc()
    collector = DeferredCollector(young_limit=100, gc_module=fake_gc)
    collector.activate()
    fake_gc.count = 999
    assert not collector.in_slack(0)
    fake_gc.count = 1000
    assert collector.in_slack(0) and collector.forced == 1


def test_the_collection_cost_estimate_follows_what_was_measured() -> None:
    fake_gc = FakeGc()
    times = iter([0, 300_000])  # one collection took 300 us
    collector = DeferredCollector(young_limit=10, gc_module=fake_gc, clock_ns=lambda: next(times))
    collector.activate()
    fake_gc.count = 10
    assert collector.in_slack(None)
    assert collector.stats() == {"gc_collections": 1, "gc_forced": 0, "gc_max_us": 300.0}
    fake_gc.count = 10
    assert not collector.in_slack(200_000)  # the last one took 300 us: 200 us is too little


def test_the_real_os_calls_report_this_process() -> None:
    states = thread_report()
    assert states and all(state.cores for state in states)
    assert realtime.OS.getrlimit(resource.RLIMIT_MEMLOCK)[0] >= -1


def test_the_lateness_histogram_bounds_each_quantile_by_a_bin_edge() -> None:
    histogram = realtime.LatenessHistogram()
    for lateness_us in [0] * 980 + [15] * 10 + [150] * 9 + [20000]:
        histogram.add(lateness_us * 1000)
    counts = realtime.histogram_counts(histogram.to_json())
    assert counts == [980, 10, 0, 0, 9, 0, 0, 0, 0, 0, 1]
    assert realtime.histogram_quantile(counts, 0.5) == 10
    assert realtime.histogram_quantile(counts, 0.99) == 20  # 990 of 1000 within 20 us
    assert realtime.histogram_quantile(counts, 0.999) == 200
    assert realtime.histogram_quantile(counts, 1.0) == float("inf")
    # a window: the difference of two reports
    before = list(counts)
    histogram.add(3_000_000)
    window = [b - a for a, b in zip(before, realtime.histogram_counts(histogram.to_json()))]
    assert window == [0] * 8 + [1, 0, 0]
    edge = realtime.LatenessHistogram()
    edge.add(100_000)  # exactly 100 us is within 100 us
    assert realtime.histogram_counts(edge.to_json())[3] == 1


def test_the_real_os_calls_are_made_with_the_right_arguments(monkeypatch) -> None:
    """The real OsCalls, with os, ctypes and resource patched: what reaches the kernel."""
    import ctypes
    import os

    calls: list = []
    monkeypatch.setattr(os, "sched_setaffinity", lambda tid, cores: calls.append(
        ("affinity", tid, set(cores))))
    monkeypatch.setattr(os, "sched_getaffinity", lambda tid: {0, 1})
    monkeypatch.setattr(os, "sched_setscheduler", lambda tid, policy, param: calls.append(
        ("scheduler", tid, policy, param.sched_priority)))
    monkeypatch.setattr(os, "sched_getscheduler", lambda tid: SCHED_OTHER)
    monkeypatch.setattr(resource, "getrlimit", lambda which: (INFINITY, INFINITY))

    class Libc:
        """libc's mlockall, recorded."""

        def mlockall(self, flags: int) -> int:
            calls.append(("mlockall", flags))
            return 0

    monkeypatch.setattr(ctypes, "CDLL", lambda *args, **kwargs: Libc())
    outcome = apply_policy(RealtimePolicy(priority=70, cpu_affinity=(1,), lock_memory=True))
    assert calls == [("affinity", 0, {1}), ("mlockall", MCL_CURRENT | MCL_FUTURE),
                     ("scheduler", 0, SCHED_FIFO, 70)]
    assert outcome.problems == [] and outcome.fifo and outcome.memory_locked

    def refuse(tid, policy, param):
        raise PermissionError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(resource, "getrlimit", lambda which: (0, 0))
    monkeypatch.setattr(OsCalls, "capabilities", lambda self: 0)
    outcome = apply_policy(RealtimePolicy(priority=70))
    assert not outcome.fifo and "no CAP_SYS_NICE and the rtprio limit is 0" in outcome.problems[0]
