# SPDX-License-Identifier: Apache-2.0
"""
The ccc node suite as data: which nodes, from which package, with which parameter file.

Both the launch file (``ros2 launch ccc_sim ccc_suite.launch.py`` on a full install) and the
pip-only bring-up (``ccc_bringup``) start exactly these processes with these files, so the
configuration exists once. ROS-free.

A second suite runs beside the first in one ROS domain under a namespace: every node gets
``-r __ns:=/stage2`` (topic and service names are relative, :mod:`ccc_common.topics`) and
``-r /clock:=/stage2/clock``, so each suite keeps its own simulated time and its recorder never
records the other suite's clock.
"""

from __future__ import annotations

import atexit
from dataclasses import dataclass, field
import os
from pathlib import Path
import shutil
import sys
import tempfile
from typing import Any, Mapping, Optional

import yaml

from ccc_common import topics
from ccc_common.config import config_file


@dataclass(frozen=True)
class NodeSpec:
    package: str
    executable: str
    module: str  # python -m fallback in a source checkout
    params_file: str  # config/<file> of the package
    node_class: str  # the Node subclass in ``module``, for composition (ccc_container)
    overrides: Mapping[str, Any] = field(default_factory=dict)

    def params_path(self) -> Path:
        return config_file(self.package, self.params_file)


SUITE = (
    NodeSpec(
        "ccc_paths",
        "trajectory_publisher",
        "ccc_paths.trajectory_publisher",
        "trajectory_publisher.yaml",
        "TrajectoryPublisher",
    ),
    NodeSpec(
        "ccc_controller",
        "ccc_controller",
        "ccc_controller.controller_node",
        "controller.yaml",
        "ControllerNode",
    ),
    NodeSpec(
        "ccc_stage_driver",
        "stage_driver",
        "ccc_stage_driver.driver_node",
        "stage_driver.yaml",
        "StageDriver",
    ),
)


def lockstep_overrides(spec: NodeSpec) -> dict[str, Any]:
    """Lockstep: the driver owns /clock, everyone else follows it."""
    return {"mode": "lockstep"} if spec.package == "ccc_stage_driver" else {"use_sim_time": True}


def ros_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def namespace_arguments(namespace: str) -> list[str]:
    """
    Return the ``--ros-args`` that put a node into ``namespace`` (none for "" or "/").

    ``__ns`` moves the relative names; ``/clock`` is absolute (rclpy's time source subscribes to
    it), so without its remap two lockstep suites would each follow both drivers' clocks.
    """
    ns = topics.normalize_namespace(namespace)
    return ["-r", f"__ns:={ns}", *topics.clock_remap(ns)] if ns else []


_NAMESPACED_PARAMS: list[Path] = []


def namespaced_params_file(spec: NodeSpec, namespace: str) -> Path:
    """
    Return the node's parameter file, its section keyed by the node's full name under a namespace.

    rcl matches a section ``ccc_controller:`` only to ``/ccc_controller``, so under ``/stage2``
    the shipped file alone would be ignored: a copy keyed ``/stage2/ccc_controller`` is written
    (to a temporary folder removed at exit) and returned instead.
    """
    ns = topics.normalize_namespace(namespace)
    source = spec.params_path()
    if not ns:
        return source
    document = yaml.safe_load(source.read_text()) or {}
    own = (spec.executable, "/" + spec.executable)
    rekeyed = {
        (f"{ns}/{spec.executable}" if key in own else key): value
        for key, value in document.items()
    }
    if not _NAMESPACED_PARAMS:
        folder = Path(tempfile.mkdtemp(prefix="ccc_params_"))
        atexit.register(shutil.rmtree, folder, True)
        _NAMESPACED_PARAMS.append(folder)
    target = _NAMESPACED_PARAMS[0] / f"{ns.strip('/').replace('/', '_')}__{spec.params_file}"
    header = f"# {source} for {ns}/{spec.executable}\n"
    target.write_text(header + yaml.safe_dump(rekeyed, sort_keys=False))
    return target


def command_line(
    spec: NodeSpec, overrides: Optional[Mapping[str, Any]] = None, namespace: str = ""
) -> list[str]:
    """
    Give the command line that starts one node of the suite.

    The installed executable (``<prefix>/lib/<package>/<exe>``, where ``ros2 run`` looks) or, in a
    source checkout, ``python -m <module>``; then ``--ros-args --params-file ... -p name:=value``
    and, under a namespace, :func:`namespace_arguments`.
    """
    executable = find_executable(spec.package, spec.executable)
    argv = [executable] if executable else [sys.executable, "-m", spec.module]
    return argv + ros_arguments(spec, overrides, namespace)


def ros_arguments(
    spec: NodeSpec, overrides: Optional[Mapping[str, Any]] = None, namespace: str = ""
) -> list[str]:
    """``--ros-args --params-file ... -p name:=value`` and the namespace's remaps for one node."""
    argv = ["--ros-args", "--params-file", str(namespaced_params_file(spec, namespace))]
    for name, value in {**spec.overrides, **(overrides or {})}.items():
        argv += ["-p", f"{name}:={ros_value(value)}"]
    return argv + namespace_arguments(namespace)


def find_executable(package: str, executable: str) -> Optional[str]:
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        candidate = Path(prefix) / "lib" / package / executable
        if prefix and candidate.is_file() and os.access(candidate, os.X_OK):
            return str(candidate)
    return None
