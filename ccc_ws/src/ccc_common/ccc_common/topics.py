# SPDX-License-Identifier: Apache-2.0
"""
Every topic name of the suite, in one table (ROS-free).

Names are relative, so a whole suite runs under a namespace (``--ros-args -r __ns:=/stage2`` on
each node, ``namespace:=stage2`` in the launch file, ``--namespace stage2`` in the pip-only
bring-up) beside another one in the same ROS domain. ``/clock`` is absolute because rclpy's time
source subscribes to it; a namespaced lockstep suite remaps it (:func:`clock_remap`).
``/diagnostics`` is absolute, the aggregator's topic; each status names its node's fully qualified
name, so suites stay apart there.
"""

from __future__ import annotations

from typing import Optional

POSITION = "stage/position"
TRUE_POSITION = "stage/true_position"
COMMAND = "stage/command"
GUARD_STATE = "stage/guard_state"
PATH = "ccc/path"
PATH_DESCRIPTION = "ccc/path_description"
REFERENCE = "ccc/reference"
SETPOINT = "ccc/setpoint"
TRACKING_ERROR = "ccc/tracking_error"
CONTOUR_ERROR = "ccc/contour_error"
CONTROLLER_CONFIG = "ccc/controller_config"
DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"

#: What a run's bag holds (the recorder's default and the README's ``ros2 bag record`` list).
RECORDED = (
    PATH,
    PATH_DESCRIPTION,
    REFERENCE,
    SETPOINT,
    POSITION,
    TRUE_POSITION,
    COMMAND,
    TRACKING_ERROR,
    CONTOUR_ERROR,
    CONTROLLER_CONFIG,
    DIAGNOSTICS,
    CLOCK,
)


def normalize_namespace(namespace: str) -> str:
    """
    ``stage2``, ``/stage2`` or ``/stage2/`` -> ``/stage2``.

    Empty -> ``""`` (the root namespace).
    """
    stripped = namespace.strip().strip("/")
    return "/" + stripped if stripped else ""


#: The longest namespace a suite takes: ROS names are at most 247 characters (rmw's 255U - 8U),
#: and the longest name the suite makes under it has 47:
#: /trajectory_publisher/set_parameters_atomically.
MAX_NAMESPACE_LENGTH = 200


def namespace_problem(namespace: str) -> Optional[str]:
    """
    Why ``namespace`` (as given: ``stage2``, ``/stage2``) cannot be a suite's namespace, else None.

    rmw's rules (``rmw_validate_namespace``), said as a rule in one line: tokens of ASCII letters,
    digits and ``_``, not starting with a digit, separated by single ``/``; plus the length that
    leaves room for the suite's own names under it.
    """
    ns = normalize_namespace(namespace)
    if not ns:
        return None
    tokens = ns[1:].split("/")
    bad = next((c for c in ns if not (c.isascii() and (c.isalnum() or c in "_/"))), None)
    if bad is not None:
        return (f"{bad!r} is not allowed: a namespace is made of ASCII letters, digits and '_', "
                "in names separated by '/'")
    if any(not token for token in tokens):
        return "'//' is not allowed: names in a namespace are separated by a single '/'"
    starts = next((token for token in tokens if token[0].isdigit()), None)
    if starts is not None:
        return (f"the name {starts!r} starts with a digit: each name in a namespace starts with "
                "a letter or '_'")
    if len(ns) > MAX_NAMESPACE_LENGTH:
        return (f"{len(ns)} characters is too long: at most {MAX_NAMESPACE_LENGTH}, so that the "
                "suite's topic and service names under it stay within ROS's 247")
    return None


def resolve(name: str, namespace: str = "") -> str:
    """The absolute name a relative topic name has in ``namespace`` (as rcl expands it)."""
    if name.startswith("/"):
        return name
    return f"{normalize_namespace(namespace)}/{name}"


def clock_remap(namespace: str) -> list[str]:
    """
    ``--ros-args`` remap of ``/clock`` into the namespace.

    That is a lockstep suite's private simulated time.
    """
    ns = normalize_namespace(namespace)
    return ["-r", f"{CLOCK}:={ns}{CLOCK}"] if ns else []
