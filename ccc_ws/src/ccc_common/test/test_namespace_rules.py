# SPDX-License-Identifier: Apache-2.0
"""The namespace rule said in one line, checked against rmw's own validation (through rclpy)."""

import pytest
from rclpy.exceptions import InvalidNamespaceException
from rclpy.validate_namespace import validate_namespace

from ccc_common.topics import MAX_NAMESPACE_LENGTH, namespace_problem, normalize_namespace

CASES = [
    "stage2", "/stage2", "/stage2/", "a_b/C9", "_x", "stage-2", "st age", "2stage", "a//b",
    "ns/../x", "a.b", "\u00e9t\u00e9", "~x", "$x", "a/2b", "a" * 300, "a" * MAX_NAMESPACE_LENGTH,
]


@pytest.mark.parametrize("namespace", CASES)
def test_what_is_refused_is_what_rmw_refuses_or_too_long_for_the_suite(namespace):
    normalized = normalize_namespace(namespace)
    try:
        validate_namespace(normalized)
        rmw_problem = None
    except InvalidNamespaceException as exc:
        rmw_problem = str(exc)
    ours = namespace_problem(namespace)
    if len(normalized) > MAX_NAMESPACE_LENGTH:
        assert ours.endswith("stay within ROS's 247")
    else:
        assert (ours is None) == (rmw_problem is None), (ours, rmw_problem)
    if ours:
        assert "\n" not in ours


def test_the_line_names_the_rule():
    assert namespace_problem("stage-2") == (
        "'-' is not allowed: a namespace is made of ASCII letters, digits and '_', in names "
        "separated by '/'"
    )
    assert "starts with a digit" in namespace_problem("2stage")
    assert "single '/'" in namespace_problem("a//b")
