"""Finding and reading the shipped ``config/*.yaml`` parameter files (ROS-free).

The same files serve ``--ros-args --params-file`` and the ROS-free tools (offline experiment,
tuning), so there is one copy of every setting. They are found in the ament share directory of an
installed workspace (``<prefix>/share/<package>/config``) or, in a source checkout, beside the package.
"""
from __future__ import annotations

import importlib.util
import os
from pathlib import Path
from typing import Any

import yaml


def config_file(package: str, name: str) -> Path:
    """Path of ``config/<name>`` of ``package``; FileNotFoundError says where it looked."""
    candidates = [Path(prefix) / "share" / package / "config" / name
                  for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if prefix]
    spec = importlib.util.find_spec(package)
    if spec is not None and spec.origin is not None:
        candidates.append(Path(spec.origin).resolve().parents[1] / "config" / name)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"config/{name} of package {package} not found; looked in: "
                            + ", ".join(str(c) for c in candidates))


def node_parameters(path: Path | str, node_name: str) -> dict[str, Any]:
    """The ``ros__parameters`` of ``node_name`` (or of ``/**``) in a ROS 2 parameter file."""
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"cannot read parameter file {path}: {exc}") from exc
    if not isinstance(document, dict):
        raise ValueError(f"{path}: expected a mapping '<node name>: ros__parameters: ...', got {type(document).__name__}")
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
        raise ValueError(f"{path}: no parameters for node '{node_name}' (sections found: {', '.join(map(str, document))})")
    return merged
