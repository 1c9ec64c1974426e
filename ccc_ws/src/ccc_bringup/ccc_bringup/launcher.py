# SPDX-License-Identifier: Apache-2.0
"""
``ccc_bringup``: start the ccc suite as separate processes on a machine without ``ros2 launch``.

It starts the same nodes with the same parameter files as ``ccc_suite.launch.py`` (both read
:data:`ccc_bringup.suite.SUITE`), prefixes their output with the node name, and stops them all with
SIGINT (then SIGTERM, SIGKILL) on Ctrl-C or when one of them exits.

    ccc_bringup                       # real time, 1 kHz, the shipped parameter files
    ccc_bringup --lockstep            # the driver owns /clock
    ccc_bringup --set ccc_controller:cross_coupling:=false --record out/bag
    ccc_bringup --lockstep --namespace stage2   # a second suite beside the first, one ROS domain
    ccc_bringup --compose             # all nodes in one process (ccc_container)
"""

from __future__ import annotations

import argparse
from collections import deque
from dataclasses import dataclass, field
import os
import signal
import subprocess
import sys
import threading
import time
from typing import Any, Mapping, Optional, Sequence

from ccc_bringup.suite import (
    command_line,
    find_executable,
    lockstep_overrides,
    namespace_arguments,
    NodeSpec,
    ros_value,
    SUITE,
)
from ccc_common import topics
from ccc_common.stop_signals import StopSignals


OUTPUT_LINES_KEPT = 500


@dataclass
class NodeProcess:
    name: str
    popen: subprocess.Popen
    #: the process's last output lines (kept whether or not they are echoed)
    output: deque = field(default_factory=lambda: deque(maxlen=OUTPUT_LINES_KEPT))

    def stop(self, timeout: float = 5.0) -> int:
        """SIGINT (a clean shutdown: the recorder closes its bag), then SIGTERM, then SIGKILL."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.popen.poll() is not None:
                break
            self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                continue
        return self.popen.wait()


def start_process(
    name: str, argv: Sequence[str], env: Optional[Mapping[str, str]] = None, echo: bool = True
) -> NodeProcess:
    """
    Start one node process.

    It imports the packages this process imports (its PYTHONPATH is our sys.path), so the ``python
    -m`` fallback of a source checkout finds them too.
    """
    child_env = dict(os.environ if env is None else env)
    child_env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
    popen = subprocess.Popen(
        list(argv),
        env=child_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        bufsize=1,
        start_new_session=True,
    )
    process = NodeProcess(name, popen)
    threading.Thread(target=_forward, args=(process, echo), daemon=True).start()
    return process


def _forward(process: NodeProcess, echo: bool) -> None:
    assert process.popen.stdout is not None
    for line in process.popen.stdout:
        process.output.append(line)
        if echo:
            sys.stdout.write(f"[{process.name}] {line}")
            sys.stdout.flush()


def recorder_command(output: str, topics: Sequence[str] = (), namespace: str = "") -> list[str]:
    """
    Return the bag recorder's command line, in ``namespace`` like the suite it records.

    Its relative topic names resolve there, and ``/clock`` is remapped as the nodes' is.
    """
    executable = find_executable("ccc_tools", "bag_recorder")
    argv = [executable] if executable else [sys.executable, "-m", "ccc_tools.bag_recorder"]
    return argv + recorder_arguments(output, topics, namespace)


def recorder_arguments(output: str, topics: Sequence[str] = (), namespace: str = "") -> list[str]:
    """The recorder's ``--ros-args``."""
    argv = ["--ros-args", "-p", f"output:={output}"]
    if topics:
        argv += ["-p", "topics:=[" + ",".join(topics) + "]"]
    return argv + namespace_arguments(namespace)


def start_suite(
    lockstep: bool = False,
    overrides: Optional[Mapping[str, Mapping[str, Any]]] = None,
    record: Optional[str] = None,
    env: Optional[Mapping[str, str]] = None,
    echo: bool = True,
    specs: Sequence[NodeSpec] = SUITE,
    namespace: str = "",
) -> list[NodeProcess]:
    """
    Start the recorder (if asked) first and the driver last, so nothing sampled is missed.

    ``namespace`` (``stage2`` or ``/stage2``) puts every process of the suite under it, so several
    suites share one ROS domain; the output prefix then names the namespace too.
    """
    prefix = namespace.strip().strip("/")
    label = (lambda name: f"{prefix}/{name}") if prefix else (lambda name: name)
    processes = []
    if record:
        processes.append(
            start_process(
                label("bag_recorder"), recorder_command(record, namespace=namespace), env, echo
            )
        )
    for spec in specs:
        node_overrides = dict(lockstep_overrides(spec)) if lockstep else {}
        node_overrides.update((overrides or {}).get(spec.executable, {}))
        processes.append(
            start_process(
                label(spec.executable), command_line(spec, node_overrides, namespace), env, echo
            )
        )
    return processes


def stop_all(processes: Sequence[NodeProcess]) -> None:
    """
    Stop in reverse start order.

    The driver first (the stage stops being commanded), the recorder last.
    """
    for process in reversed(processes):
        process.stop()


def typed_value(text: str) -> Any:
    """
    A command-line value typed as ``ros2 param set`` types it.

    Bool, integer, double, else string.
    """
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def parse_set(values: Sequence[str]) -> dict[str, dict[str, Any]]:
    """``node:name:=value`` -> {node: {name: value}}."""
    result: dict[str, dict[str, Any]] = {}
    for item in values:
        node, sep, rest = item.partition(":")
        name, sep2, value = rest.partition(":=")
        if not (sep and sep2 and node and name):
            raise ValueError(
                f"--set {item!r}: expected NODE:PARAMETER:=VALUE, e.g. ccc_controller:kp_x:=1.0e5"
            )
        result.setdefault(node, {})[name] = typed_value(value)
    return result


def suite_argument_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """The options ``ccc_bringup`` and ``ccc_container`` share."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument(
        "--lockstep", action="store_true", help="the driver owns /clock; the others use sim time"
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NODE:PARAM:=VALUE",
        help="override one parameter of one node (repeatable)",
    )
    parser.add_argument(
        "--record", metavar="BAG", help="also record the ccc topics into this bag folder"
    )
    parser.add_argument(
        "--namespace",
        default="",
        metavar="NS",
        help="run the suite under this namespace (e.g. stage2: "
        "/stage2/stage/position, /stage2/ccc_controller), beside another "
        "suite in the same ROS domain",
    )
    parser.add_argument(
        "--nodes",
        default=",".join(spec.executable for spec in SUITE),
        metavar="LIST",
        help="comma-separated nodes of the suite to start (default: all of them)",
    )
    return parser


def suite_options(
    parser: argparse.ArgumentParser, args: argparse.Namespace
) -> tuple[dict[str, dict[str, Any]], list[NodeSpec]]:
    """Check ``--set``, ``--nodes``, ``--namespace``: the overrides per node and the node specs."""
    problem = topics.namespace_problem(args.namespace)
    if problem:
        # one line, before any node starts (rcl would refuse it in every node, with tracebacks)
        parser.exit(2, f"{parser.prog}: --namespace {args.namespace!r}: {problem}\n")
    try:
        overrides = parse_set(args.set)
    except ValueError as exc:
        parser.error(str(exc))
    known = {spec.executable for spec in SUITE}
    chosen = [name.strip() for name in args.nodes.split(",") if name.strip()]
    for what, given in (("--set", set(overrides)), ("--nodes", set(chosen))):
        unknown = given - known
        if unknown:
            parser.error(
                f"{what} names unknown node(s) {', '.join(sorted(unknown))}; nodes: "
                f"{', '.join(sorted(known))}"
            )
    for node, params in overrides.items():
        print(f"override {node}: " + ", ".join(f"{k}:={ros_value(v)}" for k, v in params.items()))
    return overrides, [spec for spec in SUITE if spec.executable in chosen]


def container_command(argv: Sequence[str]) -> list[str]:
    """``ccc_container`` (installed, or ``python -m`` in a source checkout) with ``argv``."""
    executable = find_executable("ccc_bringup", "ccc_container")
    command = [executable] if executable else [sys.executable, "-m", "ccc_bringup.container"]
    return command + list(argv)


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = suite_argument_parser("ccc_bringup", __doc__.split("\n\n")[0])
    parser.add_argument(
        "--compose",
        action="store_true",
        help="run the nodes in one process (ccc_container: one executor, intra-process "
        "delivery) instead of one process each",
    )
    args = parser.parse_args(argv)
    overrides, specs = suite_options(parser, args)
    if args.compose:
        forwarded = [a for a in (argv if argv is not None else sys.argv[1:]) if a != "--compose"]
        processes = [start_process("ccc_container", container_command(forwarded), os.environ)]
    else:
        processes = start_suite(
            args.lockstep,
            overrides,
            args.record,
            os.environ,
            specs=specs,
            namespace=args.namespace,
        )
    stop = StopSignals()
    exit_code = 0
    while not stop:
        ended = [p for p in processes if p.popen.poll() is not None]
        if ended:
            exit_code = ended[0].popen.returncode or 1
            print(
                f"ccc_bringup: {ended[0].name} exited with code {ended[0].popen.returncode}; "
                "stopping the others",
                file=sys.stderr,
            )
            break
        time.sleep(0.2)
    stop_all(processes)
    return exit_code


if __name__ == "__main__":
    sys.exit(main())
