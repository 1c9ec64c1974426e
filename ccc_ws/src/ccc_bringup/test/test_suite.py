"""The suite description shared by the launch file and ccc_bringup (ROS-free parts)."""
import pytest
import yaml

from ccc_bringup.launcher import parse_set
from ccc_bringup.suite import SUITE, command_line, lockstep_overrides


def test_every_node_has_a_shipped_parameter_file_for_its_own_node_name():
    for spec in SUITE:
        document = yaml.safe_load(spec.params_path().read_text())
        assert spec.executable in document and "ros__parameters" in document[spec.executable], spec.params_file


def test_command_line_passes_the_parameter_file_and_typed_overrides():
    spec = next(s for s in SUITE if s.executable == "ccc_controller")
    argv = command_line(spec, {"cross_coupling": False, "kp_x": 5000.0})
    i = argv.index("--ros-args")
    assert argv[i + 1:i + 3] == ["--params-file", str(spec.params_path())]
    assert argv[-4:] == ["-p", "cross_coupling:=false", "-p", "kp_x:=5000.0"]


def test_lockstep_gives_the_driver_the_clock_and_the_others_sim_time():
    modes = {spec.executable: lockstep_overrides(spec) for spec in SUITE}
    assert modes["stage_driver"] == {"mode": "lockstep"}
    assert modes["ccc_controller"] == modes["trajectory_publisher"] == {"use_sim_time": True}


def test_parse_set_types_values_like_yaml_and_rejects_malformed_items():
    assert parse_set(["ccc_controller:kp_x:=1.5e4", "ccc_controller:cross_coupling:=false",
                      "trajectory_publisher:preset:=tangent_circle"]) == {
        "ccc_controller": {"kp_x": 1.5e4, "cross_coupling": False},
        "trajectory_publisher": {"preset": "tangent_circle"}}
    with pytest.raises(ValueError, match="NODE:PARAMETER:=VALUE"):
        parse_set(["kp_x=3"])


def test_the_launch_file_is_valid_python_that_reads_the_suite():
    from pathlib import Path

    source = (Path(__file__).resolve().parents[1] / "launch" / "ccc_suite.launch.py").read_text()
    compile(source, "ccc_suite.launch.py", "exec")  # launch/launch_ros are not installable here
    assert "from ccc_bringup.suite import SUITE" in source and "generate_launch_description" in source
