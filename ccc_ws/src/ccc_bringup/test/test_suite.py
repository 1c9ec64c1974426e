# SPDX-License-Identifier: Apache-2.0
"""The suite description shared by the launch file and ccc_bringup (ROS-free parts)."""

import ast
from pathlib import Path

import pytest
import yaml

from ccc_bringup.launcher import parse_set
from ccc_bringup.suite import command_line, lockstep_overrides, SUITE


def test_every_node_has_a_shipped_parameter_file_for_its_own_node_name():
    for spec in SUITE:
        document = yaml.safe_load(spec.params_path().read_text())
        assert spec.executable in document and "ros__parameters" in document[spec.executable], (
            spec.params_file
        )


def test_command_line_passes_the_parameter_file_and_typed_overrides():
    spec = next(s for s in SUITE if s.executable == "ccc_controller")
    argv = command_line(spec, {"cross_coupling": False, "kp_x": 5000.0})
    i = argv.index("--ros-args")
    params_file = argv[i + 1], argv[i + 2]
    assert params_file == ("--params-file", str(spec.params_path()))
    assert argv[-4:] == ["-p", "cross_coupling:=false", "-p", "kp_x:=5000.0"]


def test_lockstep_gives_the_driver_the_clock_and_the_others_sim_time():
    modes = {spec.executable: lockstep_overrides(spec) for spec in SUITE}
    assert modes["stage_driver"] == {"mode": "lockstep"}
    assert modes["ccc_controller"] == modes["trajectory_publisher"] == {"use_sim_time": True}


def test_parse_set_types_values_like_yaml_and_rejects_malformed_items():
    assert parse_set(
        [
            "ccc_controller:kp_x:=1.5e4",
            "ccc_controller:cross_coupling:=false",
            "trajectory_publisher:preset:=tangent_circle",
        ]
    ) == {
        "ccc_controller": {"kp_x": 1.5e4, "cross_coupling": False},
        "trajectory_publisher": {"preset": "tangent_circle"},
    }
    with pytest.raises(ValueError, match="NODE:PARAMETER:=VALUE"):
        parse_set(["kp_x=3"])


def test_the_launch_file_is_valid_python_that_reads_the_suite():
    from pathlib import Path

    source = (Path(__file__).resolve().parents[1] / "launch" / "ccc_suite.launch.py").read_text()
    compile(source, "ccc_suite.launch.py", "exec")  # launch/launch_ros are not installable here
    assert "from ccc_bringup.suite import lockstep_overrides, namespaced_params_file" in source
    assert "generate_launch_description" in source


def test_a_namespace_puts_every_node_and_its_clock_under_it_and_keys_its_parameter_file():
    from ccc_bringup.launcher import recorder_command
    from ccc_bringup.suite import namespace_arguments
    from ccc_common.config import node_parameters

    assert namespace_arguments("") == namespace_arguments("/") == []
    expected = ["-r", "__ns:=/stage2", "-r", "/clock:=/stage2/clock"]
    assert namespace_arguments("stage2") == namespace_arguments("/stage2/") == expected
    for spec in SUITE:
        argv = command_line(spec, {"use_sim_time": True}, namespace="stage2")
        assert argv[-6:] == ["-p", "use_sim_time:=true", *expected]
        # rcl matches a section `ccc_controller:` only to /ccc_controller: the file is re-keyed
        params = Path(argv[argv.index("--params-file") + 1])
        assert list(yaml.safe_load(params.read_text())) == [f"/stage2/{spec.executable}"]
        shipped = node_parameters(spec.params_path(), spec.executable)
        assert node_parameters(params, f"stage2/{spec.executable}") == shipped
        root = command_line(spec)
        assert root[root.index("--params-file") + 1] == str(spec.params_path())
        assert "-r" not in root
    recorder = recorder_command("out/bag", namespace="stage2")
    ros_args = recorder.index("--ros-args")
    assert recorder[ros_args:] == [
        "--ros-args",
        "-p",
        "output:=out/bag",
        *expected,
    ]


def test_start_suite_and_the_cli_pass_the_namespace(monkeypatch):
    from ccc_bringup import launcher

    started = []

    def fake_start_process(name, argv, env=None, echo=True):
        started.append((name, argv))
        return name

    monkeypatch.setattr(launcher, "start_process", fake_start_process)
    launcher.start_suite(lockstep=True, record="out/bag", namespace="/stage2")
    names = [f"stage2/{spec.executable}" for spec in SUITE]
    assert [name for name, _ in started] == ["stage2/bag_recorder", *names]
    remaps = ["-r", "__ns:=/stage2", "-r", "/clock:=/stage2/clock"]
    assert all(argv[-4:] == remaps for _, argv in started)
    namespaces = []
    monkeypatch.setattr(
        launcher,
        "start_suite",
        lambda *args, **kwargs: namespaces.append(kwargs["namespace"]) or [],
    )
    # a Ctrl-C already received (a non-empty list is true, as StopSignals is): stop at once
    monkeypatch.setattr(launcher, "StopSignals", lambda: ["SIGINT"])
    monkeypatch.setattr(launcher, "stop_all", lambda processes: None)
    assert launcher.main(["--namespace", "stage2"]) == 0 and namespaces == ["stage2"]


def test_the_launch_file_declares_the_namespace_and_needs_no_bag_library():
    source = (Path(__file__).resolve().parents[1] / "launch" / "ccc_suite.launch.py").read_text()
    declared = {
        call.args[0].value: {k.arg: getattr(k.value, "value", None) for k in call.keywords}
        for call in ast.walk(ast.parse(source))
        if isinstance(call, ast.Call)
        and getattr(call.func, "id", "") == "DeclareLaunchArgument"
    }
    assert declared["namespace"]["default_value"] == "" and "lockstep" in declared
    assert "namespace=namespace or None" in source
    imported = {
        name.split(".")[0]
        for node in ast.walk(ast.parse(source))
        if isinstance(node, (ast.Import, ast.ImportFrom))
        for name in ([node.module] if isinstance(node, ast.ImportFrom) else
                     [alias.name for alias in node.names])
    }
    assert "topics.CLOCK" in source and not {"ccc_tools", "rosbags"} & imported
    # record:=DIR runs the project's recorder: `ros2 bag` is not there on a pip-only machine
    assert '"ros2", "bag"' not in source and 'executable="bag_recorder"' in source
