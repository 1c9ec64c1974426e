"""The ccc node suite as data: which nodes, from which package, with which parameter file.

Both the launch file (``ros2 launch ccc_sim ccc_suite.launch.py`` on a full install) and the pip-only
bring-up (``ccc_bringup``) start exactly these processes with these files, so the configuration
exists once. ROS-free.
"""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Optional

from ccc_common.config import config_file


@dataclass(frozen=True)
class NodeSpec:
    package: str
    executable: str
    module: str  # python -m fallback in a source checkout
    params_file: str  # config/<file> of the package
    overrides: Mapping[str, Any] = field(default_factory=dict)

    def params_path(self) -> Path:
        return config_file(self.package, self.params_file)


SUITE = (
    NodeSpec("ccc_paths", "trajectory_publisher", "ccc_paths.trajectory_publisher", "trajectory_publisher.yaml"),
    NodeSpec("ccc_controller", "ccc_controller", "ccc_controller.controller_node", "controller.yaml"),
    NodeSpec("ccc_stage_driver", "stage_driver", "ccc_stage_driver.driver_node", "stage_driver.yaml"),
)


def lockstep_overrides(spec: NodeSpec) -> dict[str, Any]:
    """Lockstep: the driver owns /clock, everyone else follows it."""
    return {"mode": "lockstep"} if spec.package == "ccc_stage_driver" else {"use_sim_time": True}


def ros_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def command_line(spec: NodeSpec, overrides: Optional[Mapping[str, Any]] = None) -> list[str]:
    """The installed executable (``<prefix>/lib/<package>/<exe>``, where ``ros2 run`` looks) or, in a
    source checkout, ``python -m <module>``; then ``--ros-args --params-file ... -p name:=value``."""
    executable = find_executable(spec.package, spec.executable)
    argv = [executable] if executable else [sys.executable, "-m", spec.module]
    argv += ["--ros-args", "--params-file", str(spec.params_path())]
    for name, value in {**spec.overrides, **(overrides or {})}.items():
        argv += ["-p", f"{name}:={ros_value(value)}"]
    return argv


def find_executable(package: str, executable: str) -> Optional[str]:
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        candidate = Path(prefix) / "lib" / package / executable
        if prefix and candidate.is_file() and os.access(candidate, os.X_OK):
            return str(candidate)
    return None
