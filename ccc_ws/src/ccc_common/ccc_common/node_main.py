# SPDX-License-Identifier: Apache-2.0
"""The Jazzy ``main`` pattern every ccc node uses, and the executor it spins with."""

from __future__ import annotations

import sys
from typing import Callable, Optional

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


def run(
    node_factory: Callable[[], Node],
    args: Optional[list[str]] = None,
    spin: Optional[Callable[[Node], None]] = None,
    name: str = "node",
) -> int:
    """
    Init, spin until Ctrl-C or external shutdown, always clean up.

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
        (spin or spin_events)(node)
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
    """
    Spin with rclpy's EventsExecutor (measured ~2x the default executor's message rate here).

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
