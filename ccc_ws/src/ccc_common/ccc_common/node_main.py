# SPDX-License-Identifier: Apache-2.0
"""The Jazzy ``main`` pattern every ccc node uses, and the executor it spins with."""

from __future__ import annotations

import contextlib
import ctypes
import faulthandler
import gc
import re
import signal
import sys
import threading
import time
from typing import Any, Callable, Iterator, Optional, Protocol, Sequence

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from ccc_common import exit_watchdog, realtime
from ccc_common.intra_process import IntraProcessBus
from ccc_common.ros_arguments import node_overrides

RCLError = rclpy_implementation.RCLError


def run(
    node_factory: Callable[[], Node],
    args: Optional[list[str]] = None,
    name: str = "node",
    realtime_loop: bool = False,
) -> int:
    """
    Init, spin one node until Ctrl-C or external shutdown, always clean up.

    ``realtime_loop``: the node runs the loop and declares :data:`ccc_common.realtime
    .REALTIME_TABLE`; its policy is read from its arguments and applied before rclpy starts.
    Returns the process exit code: 1 when the node cannot start because of its parameters (the
    reason in one line on stderr, no traceback), else 0.
    """
    policy_from = (sys.argv if args is None else args, name) if realtime_loop else None
    return run_nodes(lambda: ([node_factory()], None), args, name=name, policy_from=policy_from)


def run_nodes(
    create: Callable[[], tuple[Sequence[Node], Optional[IntraProcessBus]]],
    args: Optional[Sequence[str]] = None,
    name: str = "node",
    policy_from: Optional[tuple[Sequence[str], str]] = None,
) -> int:
    """
    :func:`run` for the nodes of one process (``ccc_container``), destroyed in reverse order.

    ``policy_from``: (the arguments, the node name) whose real-time parameters hold for the
    process (:func:`start_policy`), applied before rclpy creates a thread.

    SIGINT and SIGTERM only ask the spin loop to stop: with rclpy's handlers (or Python's
    KeyboardInterrupt) the signal lands inside whatever callback runs, which the EventsExecutor
    then reports as ``[FATAL] Exception in 'timers' callback``, and the nodes are destroyed on an
    invalid context (no safe-value ramp, no log). Here the loop ends between callbacks, the nodes
    are destroyed while the context is still valid (the driver ramps to its safe value, the
    recorder closes its bag), then rclpy shuts down.
    """
    problem = bad_parameter_override(sys.argv if args is None else args)
    if problem:  # rcl would log its own line and raise RCLError with a traceback
        print(f"{name}: {problem}", file=sys.stderr)
        return 1
    try:
        outcome = start_policy(*policy_from) if policy_from else None
    except ValueError as error:
        print(f"{name}: {error}", file=sys.stderr)
        return 1
    try:
        rclpy.init(
            args=None if args is None else list(args),
            signal_handler_options=SignalHandlerOptions.NO,
        )
    except RCLError as error:  # e.g. -p name:=value where value is not valid YAML
        print(f"{name}: {_command_line_problem(error)}", file=sys.stderr)
        return 1
    stop = threading.Event()
    starting = [True]

    def on_signal(*_: Any) -> None:
        stop.set()
        if starting[0]:
            # still building the nodes (reading a program, planning a path): nothing to stop
            # cleanly yet, so the signal ends the start-up wherever it is, a blocking open too
            raise KeyboardInterrupt

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    nodes: Sequence[Node] = ()
    bus: Optional[IntraProcessBus] = None
    code = 0
    try:
        try:
            nodes, bus = create()
        except (ValueError, ParameterException) as error:
            print(f"{name}: {error}", file=sys.stderr)
            code = 1
        finally:
            starting[0] = False
        if code == 0:
            fifo = bool(outcome and outcome.fifo)
            if outcome is not None and nodes:
                outcome = report_policy(nodes, outcome, policy_from[1])  # type: ignore[index]
                fifo = outcome.fifo
            spin_nodes(
                nodes,
                bus,
                until=stop.is_set,
                spin_window_ns=realtime.spin_window_ns(fifo),
                collector=realtime.PROCESS_COLLECTOR,
            )
    except KeyboardInterrupt:
        if not nodes:
            print(f"{name}: stopped while starting", file=sys.stderr)
    except ExternalShutdownException:
        pass
    finally:
        for node in reversed(nodes):
            release = getattr(node, "release_resources", None)
            if release is not None:
                release()  # the stage safe and released, the bag closed: unbounded, it matters
        with bounded_teardown(name, code):
            for node in reversed(nodes):
                node.destroy_node()
            rclpy.try_shutdown()
            nodes, bus = (), None
            gc.collect()  # the last node's handle, and so the DDS participant, goes here
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if realtime.PROCESS_COLLECTOR is not None:
            realtime.PROCESS_COLLECTOR.deactivate()
            realtime.PROCESS_COLLECTOR = None
    return code


#: How long destroying the nodes and the DDS participant may take once the devices are released.
TEARDOWN_LIMIT_S = 3.0


@contextlib.contextmanager
def bounded_teardown(
    name: str, code: int = 0, limit_s: float = TEARDOWN_LIMIT_S
) -> Iterator[None]:
    """
    Leave with ``code`` and one line if destroying the nodes hangs longer than ``limit_s``.

    Fast DDS 2.14 can deadlock deleting a participant while a discovery callback runs (caught
    here once in about 800 Ctrl-C of a lockstep launch: the controller stuck in
    ``DomainParticipant::set_listener`` under ``rcl_node_fini``, with the GIL held). Then no
    Python code runs, not even a signal handler, and the process would wait for SIGKILL. The
    devices are released before this (:func:`run_nodes`), so what is left is only the DDS
    teardown: the watchdog (:mod:`ccc_common.exit_watchdog`, no GIL needed) says so and exits
    with the run's own code, after faulthandler has put the Python stacks on stderr. Where the
    watchdog is unavailable, faulthandler alone ends the process (exit 1).
    """
    message = (
        f"[{name}] the DDS teardown did not end within {limit_s:g} s after the devices were "
        "released (a Fast DDS deadlock on exit; docs/reliability.md): leaving without it"
    )
    watchdog = exit_watchdog.arm(limit_s, message, code)
    faulthandler.dump_traceback_later(limit_s, exit=watchdog is None)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()
        if watchdog is not None:
            watchdog.disarm()


def _override_problem(rule: str) -> str:
    return (
        f"cannot parse the parameter override '-p {rule}': its value is not a YAML scalar or "
        "list (a trailing ':' makes it a mapping); give a complete value, e.g. "
        "-p daq_grpc_address:=127.0.0.1:50051, or quote it: -p 'name:=\"value\"'"
    )


def bad_parameter_override(argv: Sequence[str]) -> Optional[str]:
    """
    One line for the first ``-p name:=value`` of ``--ros-args`` whose value rcl cannot parse.

    rcl reads the value as YAML and takes scalars and lists only; anything else (a mapping such
    as ``127.0.0.1:``, broken YAML) makes rclpy.init log a line of its own and raise.
    """
    import yaml

    inside = False
    for index, arg in enumerate(argv):
        if arg == "--ros-args":
            inside = True
        elif arg == "--":
            inside = False
        elif inside and arg in ("-p", "--param") and index + 1 < len(argv):
            rule = argv[index + 1]
            _, separator, value = rule.partition(":=")
            if not separator:
                continue  # rcl says what is wrong with a rule without :=
            try:
                parsed = yaml.safe_load(value)
            except yaml.YAMLError:
                return _override_problem(rule)
            if isinstance(parsed, dict):
                return _override_problem(rule)
    return None


def _command_line_problem(error: BaseException) -> str:
    """One line for an RCLError of rclpy.init."""
    text = str(error)
    rule = re.search(r"Couldn't parse parameter override rule: '-p ([^']*)'", text)
    if rule:
        return _override_problem(rule.group(1))
    first = next((line.strip() for line in text.splitlines() if line.strip()), text)
    return f"cannot start ROS 2 with these arguments: {first}"


def start_policy(argv: Sequence[str], node_name: str) -> realtime.PolicyOutcome:
    """
    Read ``node_name``'s real-time parameters from ``argv`` and apply them to this thread.

    Before rclpy starts: every thread created later (the executor's, Fast DDS's) inherits the
    priority and the affinity. The deferred collector is created here and activated once the
    nodes exist (:func:`spin_nodes`). ValueError: a parameter the table refuses.
    """
    values = node_overrides(argv, node_name)
    policy = realtime.policy_from_parameters(values)
    outcome = realtime.apply_policy(policy, lockstep=realtime.is_lockstep(values))
    realtime.PROCESS_OUTCOME = outcome
    if policy.gc_policy == "deferred":
        realtime.PROCESS_COLLECTOR = realtime.DeferredCollector()
    return outcome


def report_policy(
    nodes: Sequence[Node], outcome: realtime.PolicyOutcome, owner: str
) -> realtime.PolicyOutcome:
    """
    Log the policy in force, each refusal and the threads; check it against the declared values.

    A loop node whose declared policy differs from the one read before start-up (a source the
    early reading did not see) is said in one line; if the process had none, the declared one is
    applied now to every running thread (:func:`ccc_common.realtime.apply_to_threads`).
    """
    from ccc_common.ros_parameters import parameter_values

    logger = nodes[-1].get_logger()
    for node in nodes:
        if not node.has_parameter("realtime_priority"):
            continue
        declared = realtime.policy_from_parameters(
            parameter_values(node, realtime.REALTIME_PARAMETERS)
        )
        if declared == outcome.asked:
            continue
        if outcome.asked.off and node.get_name() == owner:
            lockstep = realtime.is_lockstep(
                {"use_sim_time": node.get_parameter("use_sim_time").value,
                 "mode": node.get_parameter("mode").value if node.has_parameter("mode") else ""}
            )
            earlier = outcome.earlier_threads
            outcome = realtime.apply_policy(declared, lockstep=lockstep)
            realtime.apply_to_threads(outcome, skip=earlier)
            outcome.earlier_threads = earlier
            realtime.PROCESS_OUTCOME = outcome
            if declared.gc_policy == "deferred" and realtime.PROCESS_COLLECTOR is None:
                realtime.PROCESS_COLLECTOR = realtime.DeferredCollector()
            logger.warning(
                f"{node.get_name()}: its real-time parameters were not on the command line, so "
                "they were applied after start-up, to the threads then running"
            )
        else:
            logger.warning(
                f"{node.get_name()}: real-time parameters ({declared.describe()}) differ from "
                f"the process's ({outcome.asked.describe()}, {owner}'s): one process, one "
                "policy; set the same on both"
            )
    if not outcome.asked.off:
        logger.info(outcome.summary())
        for problem in outcome.problems:
            logger.warning(problem)
        logger.info(realtime.threads_line(realtime.thread_report(), outcome.earlier_threads))
    return outcome


def spin_events(node: Node) -> None:
    """Spin one node (the ``ros2 run`` case): :func:`spin_nodes` with no bus."""
    spin_nodes([node])


class DeadlineNode(Protocol):
    """A node with work due at absolute times (the stage driver's sample clock)."""

    def next_deadline_ns(self) -> Optional[int]:
        """``time.monotonic_ns()`` at which :meth:`on_deadline` is due; None: nothing due."""

    def on_deadline(self, now_ns: int) -> None:
        """Do the work due at the deadline (called at or just after it, ``now_ns`` monotonic)."""


#: Wake this much before a deadline: the executor's wait and ``time.sleep`` overshoot by about
#: 50 us here even with a 1 ns timer slack (docs/performance.md).
EARLY_WAKE_NS = 60_000


def reduce_timer_slack() -> None:
    """
    Ask Linux for 1 ns timer slack (default 50 us): halves the wake-up overshoot, measured.

    ``prctl(PR_SET_TIMERSLACK)``; a no-op where there is no prctl.
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(29, 1, 0, 0, 0)  # PR_SET_TIMERSLACK = 29
    except (OSError, AttributeError):
        pass


def _nothing() -> None:
    pass


def spin_ready(executor: Any) -> None:
    """
    Run every event already queued, not just one (rclcpp's ``spin_some``).

    The EventsExecutor runs one event per ``spin_once``, so a loop that keeps the intra-process
    bus busy (lockstep) and took one DDS event per pass would let them pile up (/clock to the
    nodes' time sources, timers, parameter requests). A task posted now runs after every event
    queued before it, so spinning until it is done takes exactly those: ~13 us when there are
    none, against ~90 us for an idle ``spin_once(timeout_sec=0)`` (measured here).
    """
    executor.spin_until_future_complete(executor.create_task(_nothing), timeout_sec=1.0)


def _serve_deadlines(timed: Sequence[Any], spin_window_ns: int = EARLY_WAKE_NS) -> Optional[int]:
    """
    Run the deadline work that is due (one tick per node); return the earliest next deadline.

    Within ``spin_window_ns`` of a deadline the clock is polled (the executor's wait overshoots);
    never longer, so a SCHED_FIFO loop spins at most that long per tick.
    """
    earliest: Optional[int] = None
    for node in timed:
        deadline = node.next_deadline_ns()
        if deadline is None:
            continue
        if deadline - time.monotonic_ns() <= spin_window_ns:
            while time.monotonic_ns() < deadline:
                pass
            node.on_deadline(time.monotonic_ns())
            deadline = node.next_deadline_ns()
        if deadline is not None and (earliest is None or deadline < earliest):
            earliest = deadline
    return earliest


LATCHED_SWEEP_PERIOD_S = 0.25


def latched_subscriptions(nodes: Sequence[Node]) -> list[Any]:
    """The transient-local subscriptions of ``nodes`` (paths, references, configuration)."""
    from rclpy.qos import DurabilityPolicy

    return [
        subscription
        for node in nodes
        for subscription in node.subscriptions
        if subscription.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    ]


def take_unread(subscriptions: Sequence[Any]) -> int:
    """
    Take and handle every message waiting in ``subscriptions`` that the executor was not told of.

    rclpy's EventsExecutor learns of a message only from the rmw's new-message callback. With
    rmw_fastrtps a transient-local burst that arrives while the callback is being installed
    (a latched path matched as its subscriber is added to the executor) can leave messages in the
    reader with no event for them: measured in 2 of 3 composed demo runs under load, 6 of 10
    reference chunks and the path description unread after 75 s, and a lockstep run waiting for
    them forever. Latched topics are published once, so nothing else would ever wake the
    executor for them. Returns the number of messages handled.
    """
    handled = 0
    for subscription in subscriptions:
        while True:
            with subscription.handle:
                taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
            if not taken:
                break
            message_only = subscription._callback_type == subscription.CallbackType.MessageOnly
            subscription.callback(taken[0] if message_only else taken)
            handled += 1
    return handled


def spin_nodes(
    nodes: Sequence[Node],
    bus: Optional[IntraProcessBus] = None,
    until: Optional[Callable[[], bool]] = None,
    spin_window_ns: int = EARLY_WAKE_NS,
    collector: Optional[realtime.DeferredCollector] = None,
) -> None:
    """
    Spin nodes of one process with one EventsExecutor, the intra-process bus and deadlines.

    Until the context shuts down or ``until()`` (checked every pass) is true.

    Each pass: run due deadline work (:class:`DeadlineNode`), run queued intra-process deliveries
    for a bounded slice, then let the executor take one DDS event, waiting at most until the next
    deadline (or, in a composed lockstep loop, every ready event: :func:`spin_ready`).
    ``EventsExecutor.spin()`` without a timeout hangs in the PyPI wheels (100 % CPU, no callbacks),
    so it spins in bounded slices. ``spin_window_ns``: how long before a deadline the clock is
    polled instead of waited on (:func:`ccc_common.realtime.spin_window_ns`). Under
    ``gc_policy: deferred`` the ``collector`` is activated here and runs in the time before a
    deadline that is left after the wait's margin (or between events where nothing is timed).
    """
    from rclpy.experimental import EventsExecutor

    executor = EventsExecutor(context=nodes[0].context if nodes else None)
    for node in nodes:
        executor.add_node(node)
    timed = [node for node in nodes if hasattr(node, "next_deadline_ns")]
    if timed:
        reduce_timer_slack()
    latched = latched_subscriptions(nodes)
    next_sweep = time.monotonic() + LATCHED_SWEEP_PERIOD_S
    if collector is not None and not collector.active:
        collector.activate()
    try:
        context = nodes[0].context if nodes else None
        while (context.ok() if context else rclpy.ok()) and not (until and until()):
            if latched and time.monotonic() > next_sweep:
                next_sweep = time.monotonic() + LATCHED_SWEEP_PERIOD_S
                take_unread(latched)
            next_deadline = _serve_deadlines(timed, spin_window_ns)
            drained = bus is not None and bus.pending()
            if drained:
                bus.drain()  # type: ignore[union-attr]
            if drained and next_deadline is None:
                spin_ready(executor)  # a composed lockstep loop: every DDS event that is ready
                if collector is not None:
                    collector.in_slack(None)
                continue
            if bus is not None and bus.pending():
                timeout_s = 0.0  # the drain's time slice ran out: come back at once
            elif next_deadline is None:
                timeout_s = 0.1
            else:
                timeout_s = max(0.0, (next_deadline - time.monotonic_ns() - spin_window_ns) / 1e9)
            if collector is not None and timeout_s > 0.0:
                if collector.in_slack(None if next_deadline is None else round(timeout_s * 1e9)):
                    continue  # the wait is shorter now: compute it again
            # one event per call while deadlines run: a slow callback (taking a 1000-sample
            # reference chunk costs ~37 ms of message conversion) delays one tick, not every
            # queued callback at once
            executor.spin_once(timeout_sec=timeout_s)
    finally:
        for node in nodes:
            executor.remove_node(node)
        executor.shutdown()
