# SPDX-License-Identifier: Apache-2.0
"""
``ccc_container``: ccc nodes in one process, the rclpy counterpart of a component container.

Each node stays a separate node with its own name, parameters, parameter services and topics
(``ros2 param set /ccc_controller kp_x ...`` works unchanged); they share one EventsExecutor, one
DDS participant and an :class:`ccc_common.intra_process.IntraProcessBus`, so a sample handed from
the driver to the controller costs a Python call instead of a DDS delivery
(docs/performance.md has the numbers). The nodes, parameter files and overrides are those of
``ccc_bringup`` (:data:`ccc_bringup.suite.SUITE`); each node gets only its own ``--ros-args``.

    ccc_container                                  # the whole suite, real time, 1 kHz
    ccc_container --lockstep --record out/bag      # plus the recorder, in the same process
    ccc_container --nodes ccc_controller,trajectory_publisher   # the driver runs elsewhere
    ccc_container --no-intra-process               # every delivery through DDS (to compare)
    ccc_container --set stage_driver:realtime_priority:=80   # the process at SCHED_FIFO 80

One process has one real-time policy (:mod:`ccc_common.realtime`): the stage driver's parameters,
or the controller's where no driver is composed, applied before any node starts.

``ros2 launch ccc_bringup ccc_suite.launch.py composition:=true`` runs it on a full install.
"""

from __future__ import annotations

import importlib
import sys
import time
from typing import Any, Mapping, Optional, Sequence

from rclpy.context import Context
from rclpy.node import Node

from ccc_bringup.launcher import recorder_arguments, suite_argument_parser, suite_options
from ccc_bringup.suite import lockstep_overrides, NodeSpec, ros_arguments, SUITE
from ccc_common.intra_process import IntraProcessBus
from ccc_common.node_main import run_nodes, spin_nodes


#: How long the other nodes of a container spin before the stage driver starts sampling.
SETTLE_S = 0.5


def node_class(module: str, name: str) -> Any:
    return getattr(importlib.import_module(module), name)


def compose(
    specs: Sequence[NodeSpec] = SUITE,
    lockstep: bool = False,
    overrides: Optional[Mapping[str, Mapping[str, Any]]] = None,
    record: Optional[str] = None,
    namespace: str = "",
    intra_process: bool = True,
    context: Optional[Context] = None,
) -> tuple[list[Node], Optional[IntraProcessBus]]:
    """
    Create the nodes in this process (the recorder first, the driver last, as ``ccc_bringup``).

    ``use_global_arguments=False``: the container's own ``--ros-args`` (``ros2 launch`` adds a
    ``__node`` remap) must not rename or re-parameterise its nodes.
    """
    bus = IntraProcessBus() if intra_process else None
    nodes: list[Node] = []
    options: dict[str, Any] = {"use_global_arguments": False, "context": context}
    try:
        if record:
            recorder = node_class("ccc_tools.bag_recorder", "BagRecorder")
            arguments = recorder_arguments(record, namespace=namespace)
            nodes.append(recorder(intra_process=bus, cli_args=arguments, **options))
        for spec in specs:
            arguments = node_arguments(spec, lockstep, overrides, namespace)
            cls = node_class(spec.module, spec.node_class)
            if spec.executable == "stage_driver" and nodes:
                # let the others take the latched path first: the controller's conversion of
                # the reference chunks (~0.25 s) would otherwise delay the driver's first ticks
                settle = time.monotonic() + SETTLE_S
                spin_nodes(nodes, bus, until=lambda: time.monotonic() > settle)
            nodes.append(cls(intra_process=bus, cli_args=arguments, **options))
    except BaseException:
        for node in reversed(nodes):
            node.destroy_node()
        raise
    return nodes, bus


def node_arguments(
    spec: NodeSpec,
    lockstep: bool,
    overrides: Optional[Mapping[str, Mapping[str, Any]]],
    namespace: str,
) -> list[str]:
    """The ``--ros-args`` one composed node gets (its parameter file, the overrides)."""
    node_overrides = dict(lockstep_overrides(spec)) if lockstep else {}
    node_overrides.update((overrides or {}).get(spec.executable, {}))
    return ros_arguments(spec, node_overrides, namespace)


#: Whose real-time parameters hold for the process, in this order.
POLICY_OWNERS = ("stage_driver", "ccc_controller")


def policy_source(
    specs: Sequence[NodeSpec],
    lockstep: bool,
    overrides: Optional[Mapping[str, Mapping[str, Any]]],
    namespace: str,
) -> Optional[tuple[list[str], str]]:
    """(arguments, node name) of the node whose real-time policy the process takes, if any."""
    composed = {spec.executable: spec for spec in specs}
    for owner in POLICY_OWNERS:
        if owner in composed:
            return node_arguments(composed[owner], lockstep, overrides, namespace), owner
    return None


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = suite_argument_parser("ccc_container", __doc__.split("\n\n")[0])
    parser.add_argument(
        "--no-intra-process",
        action="store_true",
        help="deliver every message through DDS, as between processes",
    )
    arguments = list(sys.argv[1:] if argv is None else argv)
    ros_args = arguments[arguments.index("--ros-args"):] if "--ros-args" in arguments else []
    args = parser.parse_args(arguments[: len(arguments) - len(ros_args)])
    overrides, specs = suite_options(parser, args)

    def create() -> tuple[list[Node], Optional[IntraProcessBus]]:
        return compose(
            specs,
            args.lockstep,
            overrides,
            args.record,
            args.namespace,
            not args.no_intra_process,
        )

    policy_from = policy_source(specs, args.lockstep, overrides, args.namespace)
    return run_nodes(create, ros_args, name="ccc_container", policy_from=policy_from)


if __name__ == "__main__":
    sys.exit(main())
