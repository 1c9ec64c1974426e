# SPDX-License-Identifier: Apache-2.0
"""
A driver-only install runs: stage_driver with the ROS wheels, numpy and pyyaml alone.

The driver runs in a subprocess whose import system refuses what a driver-only install lacks
(matplotlib, scipy, rosbags and the path, controller, tool and bring-up packages) and whose
``sys.path`` holds only the sources of ccc_common, ccc_sim and ccc_stage_driver; it must publish
stage/position and stop cleanly on SIGINT. The launch file, without recording, must not reach
rosbags or ccc_tools through its imports.
"""

from __future__ import annotations

import ast
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest

SRC = Path(__file__).resolve().parents[2]
LAUNCH_DIR = SRC / "ccc_bringup" / "launch"
DRIVER_PACKAGES = ("ccc_common", "ccc_sim", "ccc_stage_driver")
FORBIDDEN = (
    "matplotlib",
    "scipy",
    "rosbags",
    "ccc_tools",
    "ccc_controller",
    "ccc_paths",
    "ccc_bringup",
)

#: Runs the driver's main with a meta-path finder that refuses FORBIDDEN; on exit it prints the
#: forbidden names something tried to import (a try/except ImportError fallback is fine, but
#: reported) and whether any of them is loaded.
BOOTSTRAP = """
import atexit, importlib.abc, sys
FORBIDDEN = frozenset(sys.argv[1].split(","))
tried = set()
class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in FORBIDDEN:
            tried.add(name)
            raise ImportError(f"{name} is not part of a driver-only install")
        return None
sys.meta_path.insert(0, Refuse())
loaded = lambda: sorted(n for n in sys.modules if n.split(".")[0] in FORBIDDEN)
atexit.register(lambda: print(f"FORBIDDEN tried={sorted(tried)} loaded={loaded()}",
                              file=sys.stderr, flush=True))
from ccc_stage_driver.driver_node import main
sys.exit(main(["stage_driver", *sys.argv[2:]]))
"""


def _driver_env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(61 + os.getpid() % 30)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    # only the driver's packages (and no installed ccc packages) on the path
    kept = [
        p
        for p in env.get("PYTHONPATH", "").split(os.pathsep)
        if p and not any(Path(p, name).is_dir() for name in FORBIDDEN)
    ]
    env["PYTHONPATH"] = os.pathsep.join([str(SRC / name) for name in DRIVER_PACKAGES] + kept)
    return env


@pytest.mark.ros
def test_the_driver_runs_without_tools_plotting_or_bags() -> None:
    pytest.importorskip("rclpy")
    from geometry_msgs.msg import PointStamped

    from ccc_bringup.testing import GraphClient
    from ccc_common.qos import STREAM

    env = _driver_env()
    process = subprocess.Popen(
        [
            sys.executable,
            "-c",
            BOOTSTRAP,
            ",".join(FORBIDDEN),
            "--ros-args",
            "-p",
            "duration:=30.0",
        ],
        env=env,
        cwd=str(SRC),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    client = GraphClient(env, name="driver_only_probe")
    try:
        positions = client.collect(PointStamped, "/stage/position", STREAM)
        deadline = time.monotonic() + 20.0
        while not positions and time.monotonic() < deadline and process.poll() is None:
            time.sleep(0.05)
        assert positions, "no stage/position from the driver-only process"
        first = len(positions)
        time.sleep(2.0)
        received = len(positions) - first
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=10.0)
    finally:
        client.close()
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 0, stderr
    assert received > 1000, f"{received} samples in 2 s at a 1 kHz control rate"
    assert abs(positions[-1].point.x) < 1e-6 and positions[-1].header.frame_id == "stage"
    report = [line for line in stderr.splitlines() if line.startswith("FORBIDDEN ")]
    assert report == ["FORBIDDEN tried=[] loaded=[]"], stderr


def _module_path(module: str) -> Path | None:
    """Find the source file of a ccc module (``ccc_bringup.suite`` -> .../ccc_bringup/suite.py)."""
    top = module.split(".")[0]
    base = SRC / top / Path(*module.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _imports(path: Path) -> set[str]:
    """
    List every module ``path`` imports (at module level and in functions).

    ``from a import b`` counts as ``a`` and ``a.b``.
    """
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module)
            found |= {f"{node.module}.{alias.name}" for alias in node.names}
    return found


def launch_import_closure(launch_file: Path) -> set[str]:
    """Collect the modules a launch file reaches through its imports and those of ccc modules."""
    seen: set[str] = set()
    todo = [launch_file]
    done: set[Path] = set()
    while todo:
        path = todo.pop()
        done.add(path)
        for module in _imports(path):
            parts = module.split(".")
            for depth in range(1, len(parts) + 1):  # importing a.b.c runs a and a.b too
                name = ".".join(parts[:depth])
                seen.add(name)
                source = _module_path(name) if name.startswith("ccc_") else None
                if source and source not in done:
                    todo.append(source)
    return seen


def test_the_closure_follows_ccc_modules() -> None:
    parameters = SRC / "ccc_stage_driver" / "ccc_stage_driver" / "parameters.py"
    closure = launch_import_closure(parameters)
    assert {"ccc_stage_driver.safety", "ccc_common.amplifier", "numpy"} <= closure
    assert "ccc_tools" not in closure


@pytest.mark.parametrize("launch_file", sorted(LAUNCH_DIR.glob("*.py")), ids=lambda p: p.name)
def test_launching_needs_no_rosbags_or_tools(launch_file: Path) -> None:
    closure = launch_import_closure(launch_file)
    assert "launch" in closure and "ccc_bringup.suite" in closure
    bad = sorted(
        name
        for name in closure
        if name.split(".")[0] in ("rosbags", "ccc_tools", "matplotlib", "scipy")
    )
    assert not bad, f"{launch_file.name} imports {bad}: a launch without recording needs none"
