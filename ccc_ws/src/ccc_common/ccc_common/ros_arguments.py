# SPDX-License-Identifier: Apache-2.0
"""
A node's parameter overrides read from its ``--ros-args`` before rclpy starts (ROS-free).

The real-time policy (:mod:`ccc_common.realtime`) must be in force before the first rclpy node
exists: creating it creates the DDS participant and its threads, and a thread inherits the
scheduling policy, priority and CPU affinity of the thread that starts it. rclpy hands the
parameter overrides over only once a node exists, so this reads them the way rcl does:

- the ``--ros-args`` sections of the command line (up to ``--`` or the next ``--ros-args``);
- ``--params-file FILE``: the sections whose node name matches the node's fully qualified name
  (``/**`` and ``*``/``**`` wildcards, a name without a leading ``/`` counted from the root, nested
  namespace keys), their ``ros__parameters`` flattened with ``.``;
- ``-p``/``--param NAME:=VALUE``, the value typed as YAML (as rcl types it);
- in the order given, later ones winning; the node's name and namespace from ``__node:=`` and
  ``__ns:=`` remaps.

The node still declares the same parameters from rclpy's own reading, and the caller compares
the two (:func:`ccc_common.node_main.run_nodes`), so a source this does not see is noticed.
"""

from __future__ import annotations

from pathlib import Path
import re
from typing import Any, Iterator, Mapping, Optional, Sequence

import yaml

_SECTION_END = "--"
_ROS_ARGS = "--ros-args"
_PARAM_FLAGS = ("-p", "--param")
_REMAP_FLAGS = ("-r", "--remap")
_PARAMS_FILE = "--params-file"
#: flags of a ros-args section that take one value (skipped with it)
_OTHER_FLAGS_WITH_VALUE = ("-e", "--enclave", "--log-level", "--log-config-file",
                           "--log-file-name")


def ros_tokens(argv: Sequence[str]) -> list[str]:
    """The tokens inside the ``--ros-args`` sections of ``argv``, in order."""
    tokens: list[str] = []
    inside = False
    for token in argv:
        if token == _ROS_ARGS:
            inside = True
        elif token == _SECTION_END and inside:
            inside = False
        elif inside:
            tokens.append(token)
    return tokens


def _pairs(tokens: Sequence[str]) -> Iterator[tuple[str, str]]:
    index = 0
    while index < len(tokens):
        flag = tokens[index]
        if flag in (*_PARAM_FLAGS, *_REMAP_FLAGS, _PARAMS_FILE, *_OTHER_FLAGS_WITH_VALUE):
            if index + 1 < len(tokens):
                yield flag, tokens[index + 1]
            index += 2
        else:
            index += 1


def node_identity(argv: Sequence[str], node_name: str, namespace: str = "") -> str:
    """The node's fully qualified name after the ``__node`` and ``__ns`` remaps in ``argv``."""
    name, ns = node_name, namespace
    for flag, rule in _pairs(ros_tokens(argv)):
        if flag not in _REMAP_FLAGS or ":=" not in rule:
            continue
        target, value = rule.split(":=", 1)
        owner, _, key = target.rpartition(":")
        if owner and owner != node_name:
            continue  # a remap for another node of the process
        if key == "__node":
            name = value
        elif key == "__ns":
            ns = value
    ns = "/" + ns.strip("/") if ns.strip("/") else ""
    return f"{ns}/{name}"


def _pattern(key: str) -> re.Pattern[str]:
    """Node-name wildcards as rcl reads them: ``*`` one token, ``**`` any number of them."""
    name = key if key.startswith("/") else "/" + key
    parts = []
    for token in name.strip("/").split("/"):
        if token == "**":
            parts.append("(?:/[^/]+)*")
        elif token == "*":
            parts.append("/[^/]+")
        else:
            parts.append("/" + re.escape(token))
    return re.compile("".join(parts) + r"\Z")


def _sections(document: Any, prefix: str = "") -> Iterator[tuple[str, Mapping[str, Any]]]:
    """(node name, ros__parameters) of a parameter file, nested namespace keys joined."""
    if not isinstance(document, Mapping):
        return
    for key, value in document.items():
        if not isinstance(value, Mapping):
            continue
        name = f"{prefix}/{str(key).strip('/')}" if prefix else str(key)
        if "ros__parameters" in value and isinstance(value["ros__parameters"], Mapping):
            yield name, value["ros__parameters"]
        else:
            yield from _sections(value, name)


def _flatten(parameters: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in parameters.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(_flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


class _ParameterFileLoader(yaml.SafeLoader):
    """
    yaml's safe loader plus ``!!python/tuple``, read as a list.

    launch_ros writes each node's parameters to a temporary file with ``yaml.dump``, which tags
    every list a tuple; rcl's parser reads it as the plain sequence, and so does this.
    """


_ParameterFileLoader.add_constructor(
    "tag:yaml.org,2002:python/tuple",
    lambda loader, node: loader.construct_sequence(node, deep=True),
)


def file_overrides(path: str | Path, fully_qualified_name: str) -> dict[str, Any]:
    """The parameters a ROS 2 parameter file gives the node, sections applied in file order."""
    path = Path(path)
    try:
        document = yaml.load(path.read_text(), Loader=_ParameterFileLoader)
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"cannot read parameter file {path}: {exc}") from exc
    values: dict[str, Any] = {}
    for name, parameters in _sections(document):
        if _pattern(name).match(fully_qualified_name):
            values.update(_flatten(parameters))
    return values


def node_overrides(
    argv: Optional[Sequence[str]], node_name: str, namespace: str = ""
) -> dict[str, Any]:
    """
    Every parameter value ``argv`` gives the node ``node_name``, as rcl would hand it over.

    ValueError names a parameter file that cannot be read.
    """
    argv = list(argv or ())
    fqn = node_identity(argv, node_name, namespace)
    values: dict[str, Any] = {}
    for flag, value in _pairs(ros_tokens(argv)):
        if flag == _PARAMS_FILE:
            values.update(file_overrides(value, fqn))
        elif flag in _PARAM_FLAGS and ":=" in value:
            name, text = value.split(":=", 1)
            try:
                values[name] = yaml.safe_load(text) if text else ""
            except yaml.YAMLError:
                values[name] = text
    return values
