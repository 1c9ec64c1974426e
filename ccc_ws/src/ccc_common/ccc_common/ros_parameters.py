# SPDX-License-Identifier: Apache-2.0
"""A node's parameter table: declared with descriptors, changed in validated atomic sets."""

from __future__ import annotations

from typing import Any, Callable, Mapping, Optional, Sequence

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.node import Node
from rclpy.parameter import Parameter

from ccc_common.parameter_table import by_name, names, ParameterSpec, ParameterTable
from ccc_common.rate_limit import TokenBucket

#: Parameter sets a node takes per second (and at once): ccc_common.rate_limit says why.
PARAMETER_SETS_PER_S = 20.0
PARAMETER_SET_BURST = 40.0

Validator = Callable[[Mapping[str, Any]], Optional[str]]
Applier = Callable[[Mapping[str, Any]], None]


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """
    Description with units, the range (``FloatingPointRange(step=0.0)``.

    Any value inside), read-only.
    """
    result = ParameterDescriptor(description=spec.full_description, read_only=spec.read_only)
    if spec.integers:  # see ParameterSpec: an empty list has no type in rclpy
        result.dynamic_typing = True
        if spec.low is not None:
            result.additional_constraints = (
                f"a list of integers, each in [{int(spec.low)}, {int(spec.high)}]"
            )
        return result
    if spec.choices:
        result.additional_constraints = "one of: " + ", ".join(spec.choices)
    if spec.low is not None and spec.high is not None:
        if isinstance(spec.default, int):
            result.integer_range = [
                IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)
            ]
        else:
            result.floating_point_range = [
                FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high), step=0.0)
            ]
    return result


class UndeclaredParameters(ParameterNotDeclaredException):
    """A set naming parameters the node does not have, said with the names (and the node)."""

    def __init__(self, node_name: str, unknown: Sequence[str]) -> None:
        Exception.__init__(
            self,
            ", ".join(f"{name!r}" + ("" if name else " (an empty name)") for name in unknown)
            + (" is not a parameter" if len(unknown) == 1 else " are not parameters")
            + f" of {node_name}; nothing changed (see: ros2 param list {node_name})",
        )


def refuse_undeclared_by_name(node: Node) -> None:
    """
    Refuse a set of an undeclared parameter naming it, an empty name included.

    rclpy's own check (``Node._check_undeclared_parameters``, Jazzy) tests ``any()`` of the
    names, so an empty name (falsy) passes and is then set as a new parameter, and it exhausts
    the generator before building its message: "Invalid access to undeclared parameter(s): []".
    The parameter services turn the exception into ``successful=False`` with its text.
    """

    def check(parameter_list: list[Parameter]) -> None:
        if not all(isinstance(parameter, Parameter) for parameter in parameter_list):
            raise TypeError(f"parameter must be instance of type {Parameter!r}")
        unknown = [p.name for p in parameter_list if p.name not in node._parameters]
        if unknown and not node._allow_undeclared_parameters:
            raise UndeclaredParameters(node.get_fully_qualified_name(), unknown)

    node._check_undeclared_parameters = check  # type: ignore[method-assign]


def declare_table(node: Node, table: ParameterTable) -> dict[str, Any]:
    """
    Declare every parameter of ``table`` (parameter file or ``-p`` override values win).

    The node also refuses sets of undeclared names by name (:func:`refuse_undeclared_by_name`).
    An integer array (dynamically typed, :class:`ParameterSpec`) is checked here: a wrong type
    is a ValueError naming it, and an empty one is ``()`` whatever rclpy made of it.
    """
    refuse_undeclared_by_name(node)
    values = {}
    for spec in table:
        value = node.declare_parameter(spec.name, spec.ros_default, descriptor(spec)).value
        if spec.integers:
            problem = spec.problem(value)
            if problem:
                raise ValueError(f"invalid {node.get_name()} parameter: {problem}")
            value = tuple(value or ())
        values[spec.name] = value
    return values


def parameter_values(node: Node, parameter_names: Sequence[str]) -> dict[str, Any]:
    return {name: node.get_parameter(name).value for name in parameter_names}


def install_validated_parameters(
    node: Node, table: ParameterTable, validate: Validator, apply: Applier
) -> None:
    """
    Validate parameter sets atomically; apply accepted sets in the post-set callback.

    A set is rejected with ``SetParametersResult(successful=False, reason=...)`` when ``validate``
    finds the merged result (current values updated by the whole request, so x and y set together
    are checked together) invalid.

    Beyond ``PARAMETER_SETS_PER_S`` (bursts of ``PARAMETER_SET_BURST``) per node a set is refused
    at once, saying so (:mod:`ccc_common.rate_limit`): handling them shares the control loop's
    executor.

    The descriptor ranges are enforced by rclpy before this runs, but with a relative tolerance
    of 1e-6 (``Node.PARAM_REL_TOL``: 1e12 + 1e6 passes a 1e12 bound), so each value is checked
    against its table entry exactly here too; ``validate`` adds what ranges cannot say (NaN,
    crossed limits, stability bounds).
    """
    watched = names(table)
    watched_set = set(watched)
    specs = by_name(table)
    # one bucket per node, shared by its tables
    limiter = node.__dict__.setdefault(
        "_ccc_parameter_sets", TokenBucket(PARAMETER_SETS_PER_S, PARAMETER_SET_BURST)
    )

    def on_set(params: list[Parameter]) -> SetParametersResult:
        relevant = [p for p in params if p.name in watched_set]
        if not relevant:
            return SetParametersResult(successful=True)
        refusal = limiter.refusal("parameter sets")
        if refusal:
            return SetParametersResult(successful=False, reason=refusal)
        merged = parameter_values(node, watched)
        for p in relevant:
            merged[p.name] = p.value
        problems = [specs[p.name].problem(p.value) for p in relevant]
        reason = "; ".join(problem for problem in problems if problem) or validate(merged)
        if reason:
            node.get_logger().warning(f"rejected parameter change: {reason}")
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def post_set(params: list[Parameter]) -> None:
        if any(p.name in watched_set for p in params):
            apply(parameter_values(node, watched))

    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(post_set)
