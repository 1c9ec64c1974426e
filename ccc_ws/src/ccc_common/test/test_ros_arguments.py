# SPDX-License-Identifier: Apache-2.0
"""A node's parameter overrides read from its --ros-args before rclpy starts."""

from __future__ import annotations

from pathlib import Path

import pytest

from ccc_common.ros_arguments import node_identity, node_overrides, ros_tokens


def test_only_the_ros_args_sections_count() -> None:
    argv = ["prog", "-p", "x:=1", "--ros-args", "-p", "a:=1", "--", "--other", "--ros-args",
            "-p", "b:=2"]
    assert ros_tokens(argv) == ["-p", "a:=1", "-p", "b:=2"]
    assert node_overrides(argv, "n") == {"a": 1, "b": 2}


def test_values_are_typed_as_yaml_and_later_ones_win(tmp_path: Path) -> None:
    params = tmp_path / "p.yaml"
    params.write_text("stage_driver:\n  ros__parameters:\n    realtime_priority: 10\n"
                      "    cpu_affinity: [0]\n")
    argv = ["--ros-args", "--params-file", str(params), "-p", "realtime_priority:=80",
            "--param", "lock_memory:=true", "-p", "gc_policy:=deferred", "-p", "rate:=1e3"]
    assert node_overrides(argv, "stage_driver") == {
        "realtime_priority": 80, "cpu_affinity": [0], "lock_memory": True,
        "gc_policy": "deferred", "rate": "1e3",  # YAML 1.1 reads 1e3 as a string, as rcl does
    }
    assert node_overrides(argv[:3] + ["-p", "realtime_priority:=5"] + argv[3:5],
                          "stage_driver")["realtime_priority"] == 80


def test_a_file_section_applies_only_to_its_node(tmp_path: Path) -> None:
    params = tmp_path / "p.yaml"
    params.write_text(
        "/**:\n  ros__parameters:\n    gc_policy: deferred\n"
        "ccc_controller:\n  ros__parameters:\n    realtime_priority: 70\n"
        "/stage_driver:\n  ros__parameters:\n    realtime_priority: 80\n"
        "stage2:\n  stage_driver:\n    ros__parameters:\n      realtime_priority: 81\n"
        "/**/stage_driver:\n  ros__parameters:\n    lock_memory: true\n"
        "/*/ccc_controller:\n  ros__parameters:\n    cpu_affinity: [1]\n"
    )
    argv = ["--ros-args", "--params-file", str(params)]
    assert node_overrides(argv, "stage_driver") == {
        "gc_policy": "deferred", "realtime_priority": 80, "lock_memory": True}
    assert node_overrides(argv, "ccc_controller") == {
        "gc_policy": "deferred", "realtime_priority": 70}
    renamed = argv + ["-r", "__ns:=/stage2"]
    assert node_overrides(renamed, "stage_driver") == {
        "gc_policy": "deferred", "realtime_priority": 81, "lock_memory": True}
    assert node_overrides(renamed, "ccc_controller") == {
        "gc_policy": "deferred", "cpu_affinity": [1]}


def test_node_and_namespace_remaps_move_the_name() -> None:
    assert node_identity([], "stage_driver") == "/stage_driver"
    assert node_identity(["--ros-args", "-r", "__node:=driver_b", "-r", "__ns:=/lab/"],
                         "stage_driver") == "/lab/driver_b"
    assert node_identity(["--ros-args", "-r", "other:__node:=x", "--remap",
                          "stage_driver:__ns:=ns"], "stage_driver") == "/ns/stage_driver"


def test_nested_parameters_are_flattened_with_dots(tmp_path: Path) -> None:
    params = tmp_path / "p.yaml"
    params.write_text("n:\n  ros__parameters:\n    qos:\n      depth: 3\n")
    assert node_overrides(["--ros-args", "--params-file", str(params)], "n") == {"qos.depth": 3}


def test_an_unreadable_parameter_file_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="cannot read parameter file .*missing.yaml"):
        node_overrides(["--ros-args", "--params-file", str(tmp_path / "missing.yaml")], "n")


def test_the_same_values_as_rclpy_reads(tmp_path: Path) -> None:
    """What a real rclpy node declares from the same arguments (the early reading's check)."""
    rclpy = pytest.importorskip("rclpy")
    from rclpy.node import Node

    params = tmp_path / "p.yaml"
    params.write_text("/**:\n  ros__parameters:\n    a: 3\n"
                      "/ns/n:\n  ros__parameters:\n    b: [1, 2]\n    c: hello\n")
    argv = ["--ros-args", "--params-file", str(params), "-p", "a:=4", "-r", "__ns:=/ns",
            "-p", "d:=true"]
    context = rclpy.Context()
    rclpy.init(args=argv, context=context)
    try:
        node = Node("n", context=context, automatically_declare_parameters_from_overrides=True)
        declared = {name: node.get_parameter(name).value for name in ("a", "b", "c", "d")}
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert node_overrides(argv, "n") == {name: value if not isinstance(value, list) else value
                                         for name, value in declared.items()}


def test_a_launch_written_parameter_file_reads_its_tuples_as_lists(tmp_path: Path) -> None:
    """launch_ros dumps each node's parameters with yaml.dump: every list is a python/tuple."""
    import yaml

    path = tmp_path / "launch_params"
    path.write_text(yaml.dump({"/**": {"ros__parameters": {
        "daq_ai_channels": ("ai0", "ai1"), "cpu_affinity": (1,), "realtime_priority": 80,
    }}}))
    assert "!!python/tuple" in path.read_text()
    values = node_overrides(["--ros-args", "--params-file", str(path)], "stage_driver")
    assert values["daq_ai_channels"] == ["ai0", "ai1"]
    assert values["cpu_affinity"] == [1]
    assert values["realtime_priority"] == 80
