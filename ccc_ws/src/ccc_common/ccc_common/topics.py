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
