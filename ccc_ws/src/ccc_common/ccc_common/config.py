# SPDX-License-Identifier: Apache-2.0
"""
Finding and reading the shipped ``config/*.yaml`` files: the one config locator (ROS-free).

The same files serve ``--ros-args --params-file`` and the ROS-free tools (offline experiment,
tuning), so there is one copy of every setting. One search order everywhere: beside the imported
package (a source checkout, or what ``--symlink-install`` links to: the files that belong to the
code that runs), then ``<prefix>/share/<package>/config`` for every prefix on
``AMENT_PREFIX_PATH``, then ``sys.prefix`` (a plain pip install).
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path
import sys
from typing import Any

import yaml


def config_candidates(package: str, name: str) -> list[Path]:
    """Where ``config/<name>`` of ``package`` may be, in search order."""
    candidates = []
    spec = importlib.util.find_spec(package)
    if spec is not None and spec.origin is not None:
        candidates.append(Path(spec.origin).resolve().parents[1] / "config" / name)
    prefixes = [
        prefix for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if prefix
    ]
    prefixes.append(sys.prefix)
    candidates += [Path(prefix) / "share" / package / "config" / name for prefix in prefixes]
    return candidates


def config_file(package: str, name: str) -> Path:
    """Path of ``config/<name>`` of ``package``; FileNotFoundError says where it looked."""
    candidates = config_candidates(package, name)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(
        f"config/{name} of package {package} not found; looked in: "
        + ", ".join(str(c) for c in candidates)
    )


def node_parameters(path: Path | str, node_name: str) -> dict[str, Any]:
    """The ``ros__parameters`` of ``node_name`` (or of ``/**``) in a ROS 2 parameter file."""
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"cannot read parameter file {path}: {exc}") from exc
    if not isinstance(document, dict):
        raise ValueError(
            f"{path}: expected a mapping '<node name>: ros__parameters: ...', got "
            f"{type(document).__name__}"
        )
    merged: dict[str, Any] = {}
    for key in ("/**", node_name, "/" + node_name):
        section = document.get(key)
        if section is None:
            continue
        params = section.get("ros__parameters") if isinstance(section, dict) else None
        if not isinstance(params, dict):
            raise ValueError(f"{path}: section '{key}' has no 'ros__parameters' mapping")
        merged.update(params)
    if not merged:
        raise ValueError(
            f"{path}: no parameters for node '{node_name}' (sections found: "
            f"{', '.join(map(str, document))})"
        )
    return merged
