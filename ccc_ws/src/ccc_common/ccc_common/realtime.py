# SPDX-License-Identifier: Apache-2.0
"""
The real-time policy of the processes that run the loop: scheduling, CPU affinity, memory, GC.

Four read-only parameters of the stage driver and the controller (:data:`REALTIME_TABLE`; in
``ccc_container`` the stage driver's, else the controller's, hold for the whole process):

- ``realtime_priority`` (0..99, 0 = off): ``SCHED_FIFO`` at that priority. Applied to the main
  thread before rclpy creates the DDS participant, so every thread started afterwards inherits
  it: the loop, the executor and all of Fast DDS's threads (event, discovery, the receive threads
  of the shared-memory and UDP transports) run at the same priority; :func:`thread_report` lists
  them as applied. Under it the deadline loop polls the clock for at most
  :data:`FIFO_SPIN_NS` before a tick (:func:`spin_window_ns`), never longer: a FIFO thread that
  spins starves everything below it on its core.
- ``cpu_affinity`` (a list of cores, [] = all): ``sched_setaffinity``, inherited the same way.
- ``lock_memory``: ``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page fault (a disk read when memory
  is short, a first touch of a fresh page) inside the loop. It costs resident memory: every
  thread's whole stack (8 MiB each by default) is faulted in and locked. Refused up front when the
  memlock limit is finite and the process lacks CAP_IPC_LOCK: with MCL_FUTURE every allocation
  beyond the limit would then fail.
- ``gc_policy``: ``automatic`` (Python's: a full collection, tens of ms in a process holding
  rclpy and numpy, whenever its counters say so) or ``deferred`` (:class:`DeferredCollector`:
  what exists at activation is collected once and frozen out of every later collection,
  automatic collection is off while active, and the young generations are collected in the
  loop's slack time, each collection tens of microseconds; a full collection between runs).

When the OS refuses a part (no CAP_SYS_NICE, an rtprio or memlock limit, a cgroup without
real-time runtime, a core the process may not use), :func:`apply_policy` returns one line for it
saying what is missing and how to grant it, and the rest applies: the node runs on without it.
The OS calls go through :class:`OsCalls` so that tests replace them. ROS-free.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import errno
import gc
import os
from pathlib import Path
import resource
import time
from typing import Any, Callable, Mapping, Optional, Sequence

from ccc_common.parameter_table import by_name, ParameterSpec, ParameterTable

GC_POLICIES = ("automatic", "deferred")

REALTIME_TABLE: ParameterTable = (
    ParameterSpec(
        "realtime_priority",
        0,
        "SCHED_FIFO priority of this process's threads (the loop and, inherited, the DDS "
        "threads), applied before the node starts; 0: the normal scheduler. Not applied in "
        "lockstep. Needs CAP_SYS_NICE or an rtprio limit (docs/realtime.md)",
        low=0,
        high=99,
        read_only=True,
    ),
    ParameterSpec(
        "cpu_affinity",
        (),
        "cores this process's threads may run on, e.g. [1]; []: every core",
        low=0,
        high=1023,
        read_only=True,
        integers=True,
    ),
    ParameterSpec(
        "lock_memory",
        False,
        "mlockall(MCL_CURRENT | MCL_FUTURE) before the node starts: no page faults in the loop "
        "(costs resident memory; needs CAP_IPC_LOCK or memlock unlimited)",
        read_only=True,
    ),
    ParameterSpec(
        "gc_policy",
        "automatic",
        "automatic: Python's garbage collector as is; deferred: freeze what exists at "
        "activation, no automatic collection while active, young generations collected in the "
        "loop's slack time, a full collection between runs",
        choices=GC_POLICIES,
        read_only=True,
    ),
)
REALTIME_PARAMETERS = tuple(spec.name for spec in REALTIME_TABLE)

#: The deadline loop's clock polling before a tick under SCHED_FIFO (ns): a FIFO wake-up is
#: late by a few us (tens under load, docs/realtime.md), and a FIFO thread must not spin long.
FIFO_SPIN_NS = 30_000
#: ... and under the normal scheduler, whose wake-ups overshoot by about 50 us here.
NORMAL_SPIN_NS = 60_000

SCHED_OTHER = getattr(os, "SCHED_OTHER", 0)
SCHED_FIFO = getattr(os, "SCHED_FIFO", 1)
MCL_CURRENT, MCL_FUTURE = 1, 2
CAP_IPC_LOCK, CAP_SYS_NICE = 14, 23
_POLICY_NAMES = {0: "SCHED_OTHER", 1: "SCHED_FIFO", 2: "SCHED_RR", 3: "SCHED_BATCH",
                 5: "SCHED_IDLE", 6: "SCHED_DEADLINE"}

GRANT_PRIORITY = (
    "grant it with '@realtime - rtprio 95' in /etc/security/limits.conf (user in group "
    "realtime, log in again), `docker run --cap-add SYS_NICE --ulimit rtprio=95`, or start the "
    "node under `chrt -f {priority}`"
)
GRANT_MEMLOCK = (
    "grant it with '@realtime - memlock unlimited' in /etc/security/limits.conf (log in again) "
    "or `docker run --ulimit memlock=-1`"
)


@dataclass(frozen=True)
class RealtimePolicy:
    """What the parameters ask for (see the module docstring)."""

    priority: int = 0
    cpu_affinity: tuple[int, ...] = ()
    lock_memory: bool = False
    gc_policy: str = "automatic"

    @property
    def off(self) -> bool:
        return self == RealtimePolicy()

    def describe(self) -> str:
        parts = [f"SCHED_FIFO {self.priority}" if self.priority else "normal scheduling"]
        if self.cpu_affinity:
            parts.append(f"cores {list(self.cpu_affinity)}")
        if self.lock_memory:
            parts.append("memory locked")
        parts.append(f"gc {self.gc_policy}")
        return ", ".join(parts)


def policy_from_parameters(values: Mapping[str, Any]) -> RealtimePolicy:
    """
    The policy of a node's parameter values (missing ones at their defaults).

    ValueError, in one line, for a value the table refuses.
    """
    specs = by_name(REALTIME_TABLE)
    merged: dict[str, Any] = {name: specs[name].default for name in REALTIME_PARAMETERS}
    merged.update({name: values[name] for name in REALTIME_PARAMETERS if name in values})
    problems = [p for name, value in merged.items() for p in [specs[name].problem(value)] if p]
    if problems:
        raise ValueError("; ".join(problems))
    return RealtimePolicy(
        priority=int(merged["realtime_priority"]),
        cpu_affinity=tuple(sorted(set(merged["cpu_affinity"] or ()))),
        lock_memory=bool(merged["lock_memory"]),
        gc_policy=str(merged["gc_policy"]),
    )


def is_lockstep(values: Mapping[str, Any]) -> bool:
    """A node's parameters say it runs in lockstep (driver ``mode``, the others' sim time)."""
    return values.get("mode") == "lockstep" or values.get("use_sim_time") is True


class OsCalls:
    """The OS calls the policy makes (Linux), one method each, so tests can replace them."""

    def sched_setscheduler(self, tid: int, policy: int, priority: int) -> None:
        os.sched_setscheduler(tid, policy, os.sched_param(priority))

    def sched_getscheduler(self, tid: int) -> tuple[int, int]:
        return os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority

    def sched_setaffinity(self, tid: int, cores: Sequence[int]) -> None:
        os.sched_setaffinity(tid, cores)

    def sched_getaffinity(self, tid: int) -> set[int]:
        return set(os.sched_getaffinity(tid))

    def mlockall(self, flags: int) -> int:
        """Lock the address space: 0, or the errno of the libc call."""
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return 0 if libc.mlockall(flags) == 0 else ctypes.get_errno()

    def getrlimit(self, which: int) -> tuple[int, int]:
        return resource.getrlimit(which)

    def capabilities(self) -> int:
        """The effective capability set (CapEff of /proc/self/status); 0 where unknown."""
        text = self.read("/proc/self/status") or ""
        for line in text.splitlines():
            if line.startswith("CapEff:"):
                return int(line.split()[1], 16)
        return 0

    def read(self, path: str) -> Optional[str]:
        try:
            return Path(path).read_text()
        except OSError:
            return None

    def thread_ids(self) -> list[int]:
        try:
            return sorted(int(tid) for tid in os.listdir("/proc/self/task"))
        except OSError:
            return [0]

    def thread_name(self, tid: int) -> str:
        return (self.read(f"/proc/self/task/{tid}/comm") or "?").strip()

    def own_tid(self) -> int:
        import threading

        return threading.get_native_id()


OS = OsCalls()


def _has(capabilities: int, capability: int) -> bool:
    return bool(capabilities >> capability & 1)


def _limit(value: int) -> str:
    if value == resource.RLIM_INFINITY:
        return "unlimited"
    return f"{value / 2**20:g} MiB" if value >= 2**20 else f"{value} B"


def _cores(cores: Sequence[int]) -> str:
    return ",".join(str(core) for core in sorted(cores))


@dataclass
class PolicyOutcome:
    """What is in force after :func:`apply_policy`, and one line per part the OS refused."""

    asked: RealtimePolicy
    priority: int = 0
    cpu_affinity: tuple[int, ...] = ()
    memory_locked: bool = False
    problems: list[str] = field(default_factory=list)
    #: threads that ran before the policy (started by imports: numpy's BLAS worker, two of
    #: rclpy's): they keep their scheduling, and a BLAS worker that spins must not be FIFO
    earlier_threads: frozenset[int] = frozenset()

    @property
    def fifo(self) -> bool:
        return self.priority > 0

    def summary(self) -> str:
        parts = [f"SCHED_FIFO {self.priority}" if self.priority else "normal scheduling"]
        if self.cpu_affinity:
            parts.append(f"cores {_cores(self.cpu_affinity)}")
        parts.append("memory locked" if self.memory_locked else "memory pageable")
        parts.append(f"gc {self.asked.gc_policy}")
        return "real-time policy: " + ", ".join(parts)


def apply_policy(
    policy: RealtimePolicy, os_calls: OsCalls = OS, lockstep: bool = False, tid: int = 0
) -> PolicyOutcome:
    """
    Apply ``policy`` to the calling thread (``tid`` 0; threads it starts later inherit it).

    Affinity first, then the memory lock, then the priority. Every refusal becomes one line in
    ``problems`` and leaves that part as it was; nothing raises.
    """
    own = os_calls.own_tid()
    outcome = PolicyOutcome(
        policy, earlier_threads=frozenset(t for t in os_calls.thread_ids() if t != own)
    )
    if policy.cpu_affinity:
        _apply_affinity(policy, os_calls, outcome, tid)
    if policy.lock_memory:
        _lock_memory(os_calls, outcome)
    if policy.priority:
        if lockstep:
            outcome.problems.append(
                f"realtime_priority {policy.priority}: not applied in lockstep (the loop never "
                "waits there, so at SCHED_FIFO it would take a whole core from everything "
                "else, and a lockstep run does not depend on timing)"
            )
        else:
            _apply_priority(policy.priority, os_calls, outcome, tid)
    else:
        scheduler, priority = os_calls.sched_getscheduler(tid)
        if scheduler == SCHED_FIFO:  # started under chrt: it stays
            outcome.priority = priority
    return outcome


def _apply_affinity(
    policy: RealtimePolicy, os_calls: OsCalls, outcome: PolicyOutcome, tid: int
) -> None:
    allowed = os_calls.sched_getaffinity(tid)
    missing = sorted(set(policy.cpu_affinity) - allowed)
    if missing:
        outcome.problems.append(
            f"cpu_affinity {list(policy.cpu_affinity)}: core(s) {_cores(missing)} not available "
            f"to this process (it may use {_cores(allowed)}: a cpuset, `docker run "
            "--cpuset-cpus` or taskset limits it); running on every allowed core"
        )
        return
    try:
        os_calls.sched_setaffinity(tid, policy.cpu_affinity)
    except OSError as exc:
        outcome.problems.append(
            f"cpu_affinity {list(policy.cpu_affinity)}: refused ({exc.strerror}); running on "
            f"cores {_cores(allowed)}"
        )
        return
    outcome.cpu_affinity = policy.cpu_affinity


def _lock_memory(os_calls: OsCalls, outcome: PolicyOutcome) -> None:
    soft, _hard = os_calls.getrlimit(resource.RLIMIT_MEMLOCK)
    if soft != resource.RLIM_INFINITY and not _has(os_calls.capabilities(), CAP_IPC_LOCK):
        outcome.problems.append(
            f"lock_memory: the memlock limit is {_limit(soft)} and this process lacks "
            "CAP_IPC_LOCK, so locking future memory would make every allocation beyond the "
            f"limit fail; {GRANT_MEMLOCK}; memory stays pageable"
        )
        return
    error = os_calls.mlockall(MCL_CURRENT | MCL_FUTURE)
    if error:
        outcome.problems.append(
            f"lock_memory: mlockall refused ({errno.errorcode.get(error, error)}: "
            f"{os.strerror(error)}); {GRANT_MEMLOCK}; memory stays pageable"
        )
        return
    outcome.memory_locked = True


def _rt_runtime_problem(os_calls: OsCalls) -> Optional[str]:
    """Why the kernel or the cgroup gives real-time threads no time, else None."""
    system = (os_calls.read("/proc/sys/kernel/sched_rt_runtime_us") or "").strip()
    if system == "0":
        return "kernel.sched_rt_runtime_us is 0 (no time for real-time threads: set 950000)"
    for path in ("/sys/fs/cgroup/cpu/cpu.rt_runtime_us",
                 "/sys/fs/cgroup/cpu,cpuacct/cpu.rt_runtime_us"):
        if (os_calls.read(path) or "").strip() == "0":
            return (
                f"this cgroup allows real-time threads no time ({path} is 0, RT throttling in "
                "a container): `docker run --cpu-rt-runtime=950000 --cap-add SYS_NICE "
                "--ulimit rtprio=95`, or run outside the container"
            )
    return None


def _apply_priority(priority: int, os_calls: OsCalls, outcome: PolicyOutcome, tid: int) -> None:
    try:
        os_calls.sched_setscheduler(tid, SCHED_FIFO, priority)
    except OSError as exc:
        outcome.problems.append(_priority_refusal(priority, exc, os_calls))
        scheduler, current = os_calls.sched_getscheduler(tid)
        outcome.priority = current if scheduler == SCHED_FIFO else 0
        return
    outcome.priority = priority
    if (os_calls.read("/proc/sys/kernel/sched_rt_runtime_us") or "").strip() == "-1":
        outcome.problems.append(
            "RT throttling is off (kernel.sched_rt_runtime_us = -1): a runaway SCHED_FIFO "
            "thread can lock up its core for good; keep 950000 unless the core is isolated"
        )


def _priority_refusal(priority: int, exc: OSError, os_calls: OsCalls) -> str:
    head = f"realtime_priority {priority}: SCHED_FIFO refused ({exc.strerror or exc})"
    tail = "; running at normal priority"
    if exc.errno == errno.EINVAL:
        return f"{head}: use 1..99{tail}"
    throttled = _rt_runtime_problem(os_calls)
    capable = _has(os_calls.capabilities(), CAP_SYS_NICE)
    soft, _hard = os_calls.getrlimit(resource.RLIMIT_RTPRIO)
    if throttled and (capable or soft >= priority):
        return f"{head}: {throttled}{tail}"
    if not capable:
        return (
            f"{head}: no CAP_SYS_NICE and the rtprio limit is {soft} (below {priority}); "
            f"{GRANT_PRIORITY.format(priority=priority)}{tail}"
        )
    return f"{head}: {throttled or 'the kernel refused it'}{tail}"


@dataclass(frozen=True)
class ThreadState:
    tid: int
    name: str
    scheduler: str
    priority: int
    cores: tuple[int, ...]


def thread_report(os_calls: OsCalls = OS) -> list[ThreadState]:
    """Scheduler, priority and cores of every thread of this process (/proc/self/task)."""
    states = []
    for tid in os_calls.thread_ids():
        try:
            scheduler, priority = os_calls.sched_getscheduler(tid)
            cores = tuple(sorted(os_calls.sched_getaffinity(tid)))
        except OSError:  # the thread ended meanwhile
            continue
        states.append(ThreadState(tid, os_calls.thread_name(tid),
                                  _POLICY_NAMES.get(scheduler, str(scheduler)), priority, cores))
    return states


def threads_line(states: Sequence[ThreadState], earlier: frozenset[int] = frozenset()) -> str:
    """
    One line: how many threads run under which scheduler and priority, with their names.

    ``earlier``: threads that ran before the policy was applied, listed apart.
    """

    def groups(subset: Sequence[ThreadState]) -> str:
        grouped: dict[tuple[str, int], list[str]] = {}
        for state in subset:
            grouped.setdefault((state.scheduler, state.priority), []).append(state.name)
        return "; ".join(
            f"{scheduler} {priority}: {len(names)} ({', '.join(sorted(set(names)))})"
            for (scheduler, priority), names in sorted(grouped.items())
        )

    line = "threads: " + groups([s for s in states if s.tid not in earlier])
    before = [s for s in states if s.tid in earlier]
    if before:
        line += f"; started before the policy (by imports), left as they were: {groups(before)}"
    return line


def apply_to_threads(
    outcome: PolicyOutcome, os_calls: OsCalls = OS, skip: frozenset[int] = frozenset()
) -> None:
    """
    Give the threads that already run the policy in force (a policy found only after start-up).

    ``sched_setscheduler`` and ``sched_setaffinity`` act on one thread; new threads inherit.
    ``skip``: threads to leave as they are (:attr:`PolicyOutcome.earlier_threads`).
    """
    for tid in os_calls.thread_ids():
        if tid in skip:
            continue
        try:
            if outcome.cpu_affinity:
                os_calls.sched_setaffinity(tid, outcome.cpu_affinity)
            if outcome.priority:
                os_calls.sched_setscheduler(tid, SCHED_FIFO, outcome.priority)
        except OSError:
            continue


def spin_window_ns(fifo: bool) -> int:
    """How long the deadline loop polls the clock before a tick (see :data:`FIFO_SPIN_NS`)."""
    return FIFO_SPIN_NS if fifo else NORMAL_SPIN_NS


class DeferredCollector:
    """
    ``gc_policy: deferred``: no collection while the loop works, only in its slack time.

    :meth:`activate`: one full collection, then ``gc.freeze()`` (what exists now is never looked
    at again: the imports, the nodes, the path) and ``gc.disable()``. :meth:`in_slack`, called by
    the spin loop when the loop has time to spare: once ``young_limit`` tracked objects were
    allocated since the last collection, collect generation 0, every tenth time generation 1, every
    hundredth generation 2 (Python's own schedule, but only the unfrozen objects, and only when
    the slack holds the collection's cost as last measured). The cost is bounded by the number of
    young objects: about 16 us per 700 here, tens of us for generation 2 after the freeze, against
    a full collection of a rclpy process's 10^5 objects (tens of ms). When the slack never holds
    it, the young generation is still collected once it reaches ``10 * young_limit`` objects:
    memory stays bounded. :meth:`between_runs` (a deactivated driver, a finished run) collects
    everything and freezes again; :meth:`deactivate` gives the collector back to Python.
    """

    def __init__(
        self,
        young_limit: int = 700,
        gc_module: Any = gc,
        clock_ns: Callable[[], int] = time.perf_counter_ns,
    ) -> None:
        self.young_limit = young_limit
        self._gc = gc_module
        self._clock_ns = clock_ns
        self.active = False
        self.collections = [0, 0, 0]
        self.forced = 0
        self.max_ns = [0, 0, 0]
        self._cost_ns = [20_000, 40_000, 100_000]  # until measured
        self._young_collections = 0

    def activate(self) -> None:
        self._gc.collect()
        self._gc.freeze()
        self._gc.disable()
        self.active = True

    def deactivate(self) -> None:
        if self.active:
            self.active = False
            self._gc.unfreeze()
            self._gc.enable()

    def between_runs(self) -> None:
        if self.active:
            self._gc.collect()
            self._gc.freeze()

    def in_slack(self, slack_ns: Optional[int]) -> bool:
        """
        Collect if due and the slack holds it (None: "a period away", any collection fits).

        Returns whether it collected.
        """
        if not self.active:
            return False
        young = self._gc.get_count()[0]
        if young < self.young_limit:
            return False
        generation = 0
        if self._young_collections % 10 == 9:
            generation = 2 if self._young_collections % 100 == 99 else 1
        fits = slack_ns is None or slack_ns >= self._cost_ns[generation]
        forced = not fits and young >= 10 * self.young_limit
        if not fits and not forced:
            return False
        start = self._clock_ns()
        self._gc.collect(generation)
        cost = self._clock_ns() - start
        self._young_collections += 1
        self.collections[generation] += 1
        self.forced += forced
        self.max_ns[generation] = max(self.max_ns[generation], cost)
        # the estimate for the next time: the larger of the last cost and a decaying mean
        self._cost_ns[generation] = max(cost, (self._cost_ns[generation] * 7 + cost) // 8)
        return True

    def stats(self) -> dict[str, Any]:
        return {
            "gc_collections": sum(self.collections),
            "gc_forced": self.forced,
            "gc_max_us": round(max(self.max_ns) / 1e3, 1),
        }


#: The process's collector under ``gc_policy: deferred`` (the collector is process-wide, as
#: Python's is); None otherwise. Set by :func:`ccc_common.node_main.run_nodes`.
PROCESS_COLLECTOR: Optional[DeferredCollector] = None


def between_runs() -> None:
    """A run ended (a driver deactivated or finished): a full collection, if deferred."""
    if PROCESS_COLLECTOR is not None:
        PROCESS_COLLECTOR.between_runs()


#: What :func:`ccc_common.node_main.start_policy` applied in this process; None: no loop node.
PROCESS_OUTCOME: Optional[PolicyOutcome] = None


def diagnostics_values() -> dict[str, Any]:
    """The policy in force and the deferred collector's counts, for a node's /diagnostics."""
    values: dict[str, Any] = {}
    if PROCESS_OUTCOME is not None:
        values["scheduler"] = (
            f"SCHED_FIFO {PROCESS_OUTCOME.priority}" if PROCESS_OUTCOME.fifo else "SCHED_OTHER"
        )
        values["memory_locked"] = PROCESS_OUTCOME.memory_locked
    if PROCESS_COLLECTOR is not None:
        values.update(PROCESS_COLLECTOR.stats())
    return values


#: Upper edges (us) of the tick-lateness histogram bins; the last bin is everything later.
LATENESS_EDGES_US = (10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000)


class LatenessHistogram:
    """
    Counts of ticks by lateness since start, in the bins of :data:`LATENESS_EDGES_US`.

    The driver's p50/p99/max cover its last 5000 ticks; this covers the whole run, so a
    benchmark or a lab reads any window's quantiles from two reports (:func:`histogram_quantile`)
    and "ticks later than 100 us" exactly. About 0.3 us per tick.
    """

    def __init__(self) -> None:
        self._edges_ns = [edge * 1000 for edge in LATENESS_EDGES_US]
        self.counts = [0] * (len(LATENESS_EDGES_US) + 1)

    def add(self, lateness_ns: int) -> None:
        import bisect

        self.counts[bisect.bisect_left(self._edges_ns, lateness_ns)] += 1

    def to_json(self) -> str:
        import json

        keys = [str(edge) for edge in LATENESS_EDGES_US] + ["inf"]
        return json.dumps(dict(zip(keys, self.counts)), separators=(",", ":"))


def histogram_counts(text: str) -> list[int]:
    """The counts of a :meth:`LatenessHistogram.to_json` report, in bin order."""
    import json

    document = json.loads(text)
    keys = [str(edge) for edge in LATENESS_EDGES_US] + ["inf"]
    return [int(document[key]) for key in keys]


def histogram_quantile(counts: Sequence[int], quantile: float) -> float:
    """
    The upper edge (us) of the bin holding ``quantile`` of the ticks (inf: the last bin).

    A bound, not an estimate: at least ``quantile`` of the ticks were no later than it.
    """
    total = sum(counts)
    if not total:
        return float("nan")
    needed = quantile * total
    running = 0
    for edge, count in zip((*LATENESS_EDGES_US, float("inf")), counts):
        running += count
        if running >= needed:
            return float(edge)
    return float("inf")
