"""Small rclpy helpers shared by the ccc nodes: parameter declaration with descriptors, validated
parameter sets, the QoS profiles of docs/interfaces.md, and the Jazzy ``main`` pattern.

This is the only ROS-facing module of ccc_paths besides the trajectory publisher; the maths lives
in the ROS-free cores.
"""
from __future__ import annotations

import sys
from typing import Any, Callable, Mapping, Optional, Sequence

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Published once, received by late joiners (RViz, recorders, a controller started later).
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     history=HistoryPolicy.KEEP_LAST)
#: The reference trajectory: every chunk must arrive, including at a controller that joins late.
REFERENCE = QoSProfile(depth=256, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                       history=HistoryPolicy.KEEP_LAST)
#: Sample streams a recorder must not lose, and lockstep traffic where one loss stalls the run. The
#: depth (1 s at 1 kHz) lets a subscriber that falls behind for a moment (a recorder flushing a
#: chunk, a busy core) catch up instead of losing samples.
STREAM = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                    history=HistoryPolicy.KEEP_LAST)
#: Real-time consumers that only want the newest sample.
LATEST = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE,
                    history=HistoryPolicy.KEEP_LAST)

Validator = Callable[[Mapping[str, Any]], Optional[str]]
Applier = Callable[[Mapping[str, Any]], None]


def declare(node: Node, name: str, default: Any, description: str, *,
            low: Optional[float] = None, high: Optional[float] = None,
            read_only: bool = False, choices: Sequence[str] = ()) -> Any:
    """Declare one parameter with a descriptor (description with units, range, read-only) and return its value."""
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if choices:
        descriptor.additional_constraints = "one of: " + ", ".join(choices)
    if low is not None and high is not None:
        if isinstance(default, bool) or not isinstance(default, (int, float)):
            raise TypeError(f"range given for non-numeric parameter {name}")
        if isinstance(default, int):
            descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
        else:
            descriptor.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    return node.declare_parameter(name, default, descriptor).value


def parameter_values(node: Node, names: Sequence[str]) -> dict[str, Any]:
    return {name: node.get_parameter(name).value for name in names}


def install_validated_parameters(node: Node, names: Sequence[str], validate: Validator, apply: Applier) -> None:
    """Reject a parameter set with ``SetParametersResult(successful=False, reason=...)`` when ``validate``
    finds the merged result (current values updated by the whole request, so x and y set together are
    checked together) invalid; apply accepted sets in the post-set callback.

    The descriptor ranges are enforced by rclpy before this runs; ``validate`` adds what ranges cannot
    say (NaN, wrong types, crossed limits, unknown choices).
    """
    watched = set(names)

    def on_set(params: list[Parameter]) -> SetParametersResult:
        relevant = [p for p in params if p.name in watched]
        if not relevant:
            return SetParametersResult(successful=True)
        merged = parameter_values(node, names)
        for p in relevant:
            merged[p.name] = p.value
        reason = validate(merged)
        if reason:
            node.get_logger().warning(f"rejected parameter change: {reason}")
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def post_set(params: list[Parameter]) -> None:
        if any(p.name in watched for p in params):
            apply(parameter_values(node, names))

    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(post_set)


def run(node_factory: Callable[[], Node], args: Optional[list[str]] = None,
        spin: Optional[Callable[[Node], None]] = None, name: str = "node") -> int:
    """The Jazzy main pattern: init, spin until Ctrl-C or external shutdown, always clean up.

    Returns the process exit code: 1 when the node cannot start because of its parameters (the
    reason in one line on stderr, no traceback), else 0.
    """
    rclpy.init(args=args)
    node: Optional[Node] = None
    try:
        try:
            node = node_factory()
        except (ValueError, ParameterException) as error:
            print(f"{name}: {error}", file=sys.stderr)
            return 1
        (spin or rclpy.spin)(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise
        # Ctrl-C/SIGTERM invalidated the context while a callback ran: a clean stop, not an error.
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def spin_events(node: Node) -> None:
    """Spin with rclpy's EventsExecutor (measured ~2x the default executor's message rate here).

    ``EventsExecutor.spin()`` without a timeout hangs in the PyPI wheels (100 % CPU, no callbacks),
    so spin in bounded slices instead.
    """
    from rclpy.experimental import EventsExecutor

    executor = EventsExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.remove_node(node)
        executor.shutdown()
