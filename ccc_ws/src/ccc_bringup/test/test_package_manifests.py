# SPDX-License-Identifier: Apache-2.0
"""
Every package.xml declares what its code imports, as rosdep would resolve it; no cycles.

Plain pytest, no ROS: each package's Python files (package code, launch/, setup.py, test/) are
parsed with :mod:`ast`, every import (module level and inside functions) is mapped to a rosdep
key and checked against the package.xml: exec_depend/depend for the code and launch files,
buildtool_depend/build_depend/depend for setup.py, and test_depend in addition for test/. Then the
package graph (every dependency category, as colcon orders by all of them) must be acyclic, and the
module-level imports between ccc modules must have no cycle.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path
import re
import sys
from typing import Optional
import xml.etree.ElementTree as ET

import pytest

SRC = Path(__file__).resolve().parents[2]
PACKAGES = sorted(p.name for p in SRC.glob("ccc_*") if (p / "package.xml").is_file())

#: Imported top-level module -> rosdep key (ROS packages are their own key).
ROS_PACKAGES = frozenset(
    {
        "rclpy",
        "rcl_interfaces",
        "std_msgs",
        "std_srvs",
        "geometry_msgs",
        "nav_msgs",
        "trajectory_msgs",
        "diagnostic_msgs",
        "rosgraph_msgs",
        "lifecycle_msgs",
        "builtin_interfaces",
        "launch",
        "launch_ros",
        "ament_flake8",
        "ament_pep257",
    }
)
PYTHON_KEYS = {
    "numpy": "python3-numpy",
    "yaml": "python3-yaml",
    "scipy": "python3-scipy",
    "matplotlib": "python3-matplotlib",
    "pytest": "python3-pytest",
    "setuptools": "python3-setuptools",
    "grpc": "python3-grpcio",
}
#: pip-only dependencies without a rosdep key: ``rosbags`` (stated in the README's pip line) and
#: the zstd module it needs (``backports.zstd`` before Python 3.14, ``compression.zstd`` from
#: 3.14 on).
#: They cannot be named in a package.xml; only ccc_tools (bag I/O, recorder, report) and
#: ccc_bringup (which runs and checks recorded bags) may use them.
PIP_ONLY = {
    "rosbags": {"ccc_tools", "ccc_bringup"},
    "backports": {"ccc_tools"},
    "compression": {"ccc_tools"},
    # NI's Python API (PyPI, MIT): the nidaqmx backend and its fake device server only
    "nidaqmx": {"ccc_stage_driver"},
    # python-control (PyPI `control`, BSD-3-Clause): margins and frequency responses of the design
    "control": {"ccc_commission"},
}

#: Test files that import a package their package.xml cannot name: a test_depend on it would close
#: a cycle (colcon orders by test dependencies too and refuses cycles). They are integration tests
#: that belong in ccc_bringup/test; until they move, they are listed here, and the list is checked
#: to be still needed (remove an entry when its import goes).
MISPLACED_TEST_IMPORTS: dict[tuple[str, str], set[str]] = {}

_MESSAGE_TYPE = re.compile(r"^([a-z][a-z0-9_]*)/(msg|srv|action)/[A-Z][A-Za-z0-9]*$")

CODE_TAGS = ("depend", "exec_depend")
BUILD_TAGS = ("depend", "build_depend", "buildtool_depend")
TEST_TAGS = CODE_TAGS + ("test_depend",)
ALL_TAGS = (
    "depend",
    "exec_depend",
    "build_depend",
    "buildtool_depend",
    "build_export_depend",
    "test_depend",
)


def manifest(package: str) -> dict[str, set[str]]:
    """Dependency tag -> the keys of that tag in the package's package.xml (plus ``name``)."""
    root = ET.parse(SRC / package / "package.xml").getroot()
    assert root.get("format") == "3", f"{package}/package.xml: use package format 3"
    tags: dict[str, set[str]] = {tag: set() for tag in ALL_TAGS}
    for element in root:
        if element.tag in tags:
            assert element.text, f"{package}/package.xml: empty <{element.tag}>"
            tags[element.tag].add(element.text.strip())
    tags["name"] = {(root.findtext("name") or "").strip()}
    return tags


def declared(package: str, categories: tuple[str, ...]) -> set[str]:
    tags = manifest(package)
    return set().union(*(tags[tag] for tag in categories))


def python_files(package: str) -> Iterator[tuple[Path, tuple[str, ...]]]:
    """(file, the dependency tags that cover it) for every Python file of the package."""
    root = SRC / package
    for path in sorted(root.rglob("*.py")):
        relative = path.relative_to(root)
        if relative.parts[0] in ("build", "install", "log") or "__pycache__" in relative.parts:
            continue
        if relative.parts[0] == "test":
            yield path, TEST_TAGS
        elif relative == Path("setup.py"):
            yield path, BUILD_TAGS
        else:  # the package's modules and launch/
            yield path, CODE_TAGS


def imported_modules(
    tree: ast.AST, module: Optional[str] = None, message_types: bool = False
) -> Iterator[tuple[str, int]]:
    """
    List (absolute module name, line) of every import in ``tree``.

    With ``message_types`` also the packages of message types named in strings (``pkg/msg/Type``,
    imported by name at run time).
    """
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                yield node.module or "", node.lineno
            elif module:  # relative: resolve against the importing module's package
                base = module.split(".")[: -node.level] if node.level else []
                yield ".".join(base + ([node.module] if node.module else [])), node.lineno
        elif message_types and isinstance(node, ast.Constant) and isinstance(node.value, str):
            match = _MESSAGE_TYPE.match(node.value)
            if match:
                yield match.group(1), node.lineno


def rosdep_key(top: str) -> Optional[str]:
    """Map an imported top-level module to its rosdep key; None for the standard library."""
    if top in sys.stdlib_module_names or top == "__future__":
        return None
    if top.startswith("ccc_") or top in ROS_PACKAGES:
        return top
    if top in PYTHON_KEYS:
        return PYTHON_KEYS[top]
    if top in PIP_ONLY:
        return "pip:" + top
    return "unknown:" + top


def module_name(package: str, path: Path) -> Optional[str]:
    """``ccc_tools/ccc_tools/bagio.py`` -> ``ccc_tools.bagio``; None outside the Python package."""
    relative = path.relative_to(SRC / package)
    if relative.parts[0] != package:
        return None
    parts = list(relative.with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def undeclared_imports(package: str) -> list[str]:
    """One line per import the package.xml does not cover: file, line, module, missing key."""
    problems = []
    for path, tags in python_files(package):
        allowed = declared(package, tags) | {package}
        relative = str(path.relative_to(SRC / package))
        excused = MISPLACED_TEST_IMPORTS.get((package, relative), set())
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for name, line in imported_modules(tree, module_name(package, path), tags == CODE_TAGS):
            key = rosdep_key(name.split(".")[0])
            if key is None or key in allowed or key in excused:
                continue
            where = f"{package}/{relative}:{line}: import {name}"
            if key.startswith("pip:"):
                if package not in PIP_ONLY[key[4:]]:
                    problems.append(
                        f"{where}: pip-only '{key[4:]}' (no rosdep key) is for "
                        f"{', '.join(sorted(PIP_ONLY[key[4:]]))} alone"
                    )
            elif key.startswith("unknown:"):
                problems.append(
                    f"{where}: no rosdep key known for '{key[8:]}'; add it to this test"
                )
            else:
                problems.append(f"{where}: add <{tags[-1]}>{key}</{tags[-1]}> to package.xml")
    return problems


@pytest.mark.parametrize("package", PACKAGES)
def test_package_xml_names_the_package_and_not_itself(package: str) -> None:
    tags = manifest(package)
    assert tags["name"] == {package}
    assert package not in declared(package, ALL_TAGS), f"{package}/package.xml depends on itself"
    build_type = ET.parse(SRC / package / "package.xml").getroot().findtext("export/build_type")
    assert build_type == "ament_python"


@pytest.mark.parametrize("package", PACKAGES)
def test_every_import_is_declared_in_package_xml(package: str) -> None:
    problems = undeclared_imports(package)
    assert not problems, "undeclared dependencies:\n" + "\n".join(problems)


def test_the_misplaced_test_imports_are_still_there() -> None:
    """An exception of MISPLACED_TEST_IMPORTS whose import went away must be removed."""
    for (package, relative), modules in MISPLACED_TEST_IMPORTS.items():
        tree = ast.parse((SRC / package / relative).read_text(encoding="utf-8"))
        tops = {name.split(".")[0] for name, _ in imported_modules(tree)}
        assert modules <= tops, f"{package}/{relative} no longer imports {modules - tops}: drop it"
        for module in modules:  # and a test_depend would indeed close a cycle
            assert package in reachable(module, ALL_TAGS), (package, module)


def package_graph(categories: tuple[str, ...]) -> dict[str, set[str]]:
    return {package: declared(package, categories) & set(PACKAGES) for package in PACKAGES}


def reachable(start: str, categories: tuple[str, ...]) -> set[str]:
    graph = package_graph(categories)
    seen: set[str] = set()
    stack = [start]
    while stack:
        for nxt in graph[stack.pop()]:
            if nxt not in seen:
                seen.add(nxt)
                stack.append(nxt)
    return seen


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Find the strongly connected components with a cycle (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in graph.get(node, ()):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                item = stack.pop()
                on_stack.discard(item)
                component.append(item)
                if item == node:
                    break
            if len(component) > 1 or node in graph.get(node, ()):
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def test_cycles_finds_a_cycle_and_a_self_loop() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"a"}, "b": set()}) == [["a"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


@pytest.mark.parametrize("categories", [CODE_TAGS, ALL_TAGS], ids=["exec", "all"])
def test_the_package_graph_is_acyclic(categories: tuple[str, ...]) -> None:
    found = cycles(package_graph(categories))
    assert not found, f"package dependency cycles ({', '.join(categories)}): {found}"


def test_the_dependency_direction() -> None:
    """
    Check the intended direction of the package dependencies.

    ccc_common <- ccc_paths <- ccc_controller; ccc_common <- ccc_sim <- ccc_stage_driver;
    ccc_tools on paths, controller and sim; ccc_bringup on everything.
    """
    expected_exec = {
        "ccc_common": set(),
        "ccc_paths": {"ccc_common"},
        "ccc_controller": {"ccc_common", "ccc_paths"},
        "ccc_sim": {"ccc_common"},
        "ccc_stage_driver": {"ccc_common", "ccc_sim"},
        "ccc_tools": {"ccc_common", "ccc_paths", "ccc_controller", "ccc_sim"},
        "ccc_commission": {"ccc_common", "ccc_paths", "ccc_controller", "ccc_sim"},
    }
    for package, expected in expected_exec.items():
        assert reachable(package, CODE_TAGS) == expected, package
    # commissioning sits beside the bring-up: it talks to a running driver through its topics
    assert reachable("ccc_bringup", CODE_TAGS) == set(PACKAGES) - {"ccc_bringup"}
    # the driver-only install: no path, controller, tool or bring-up code, no plotting
    driver = reachable("ccc_stage_driver", CODE_TAGS) | {"ccc_stage_driver"}
    keys = set().union(*(declared(p, CODE_TAGS) for p in driver))
    assert not keys & {"python3-matplotlib", "python3-scipy", "launch", "launch_ros"}, keys


def module_graph() -> dict[str, set[str]]:
    """Map each ccc module to the ccc modules it imports at module level (not in functions)."""
    files: dict[str, Path] = {}
    for package in PACKAGES:
        for path, _ in python_files(package):
            name = module_name(package, path)
            if name:
                files[name] = path
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        targets: set[str] = set()
        for statement in _module_level(tree.body):
            if isinstance(statement, ast.Import):
                targets |= {alias.name for alias in statement.names}
            elif isinstance(statement, ast.ImportFrom):
                ((base, _),) = imported_modules(
                    ast.Module(body=[statement], type_ignores=[]), name
                )
                targets.add(base)
                targets |= {f"{base}.{alias.name}" for alias in statement.names}
        graph[name] = {target for target in targets if target in files and target != name}
    return graph


def _module_level(body: list[ast.stmt]) -> Iterator[ast.stmt]:
    """Yield the statements run on import: into if/try/with/class blocks, not functions."""
    for statement in body:
        yield statement
        if isinstance(statement, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for field in ("body", "orelse", "finalbody"):
            yield from _module_level(getattr(statement, field, []) or [])
        for handler in getattr(statement, "handlers", []) or []:
            yield from _module_level(handler.body)


def test_the_module_graph_is_found() -> None:
    graph = module_graph()
    assert "ccc_common.parameter_table" in graph["ccc_stage_driver.parameters"]
    # imported by name when the backend is chosen, at run time
    assert "ccc_stage_driver.sim_backend" not in graph["ccc_stage_driver.backend"]
    assert len(graph) >= 40


def test_no_import_cycles_between_ccc_modules() -> None:
    found = cycles(module_graph())
    assert not found, f"module-level import cycles: {found}"


def test_an_undeclared_import_is_reported_with_file_and_key(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    package = tmp_path / "ccc_fake"
    (package / "ccc_fake").mkdir(parents=True)
    (package / "test").mkdir()
    (package / "package.xml").write_text(
        "<package format='3'><name>ccc_fake</name><exec_depend>rclpy</exec_depend>"
        "<test_depend>python3-pytest</test_depend></package>"
    )
    (package / "ccc_fake" / "node.py").write_text(
        "import os\nimport rclpy\n\n\ndef main():\n"
        '    import yaml\n    return "nav_msgs/msg/Path"\n'
    )
    (package / "test" / "test_node.py").write_text("import pytest\nimport numpy\n")
    monkeypatch.setattr(sys.modules[__name__], "SRC", tmp_path)
    assert undeclared_imports("ccc_fake") == [
        f"ccc_fake/{where}: import {module}: add <{tag}>{key}</{tag}> to package.xml"
        for where, module, tag, key in [
            ("ccc_fake/node.py:6", "yaml", "exec_depend", "python3-yaml"),
            ("ccc_fake/node.py:7", "nav_msgs", "exec_depend", "nav_msgs"),
            ("test/test_node.py:2", "numpy", "test_depend", "python3-numpy"),
        ]
    ]
