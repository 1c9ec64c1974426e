# SPDX-License-Identifier: Apache-2.0
"""Live tuning of the controller through its parameter services (what `ros2 param` calls)."""

from __future__ import annotations


import pytest
from rcl_interfaces.msg import ParameterType

from ccc_bringup.suite import SUITE
from ccc_bringup.testing import GraphClient, private_ros_env, start_suite, stop_all

pytestmark = pytest.mark.ros
CONTROLLER = [spec for spec in SUITE if spec.executable == "ccc_controller"]


@pytest.fixture(scope="module")
def controller():
    env = private_ros_env()
    client = GraphClient(env)
    processes = start_suite(env=env, echo=False, specs=CONTROLLER)
    yield client
    stop_all(processes)
    client.close()


def test_get_returns_the_shipped_parameter_file_values(controller):
    import yaml

    shipped = yaml.safe_load(CONTROLLER[0].params_path().read_text())["ccc_controller"][
        "ros__parameters"
    ]
    values = controller.get_parameters(
        "ccc_controller", ["kp_x", "ki_y", "kd_x", "cross_coupling", "estimator"]
    )
    for name, value in values.items():
        assert value == shipped[name], name


def test_describe_gives_units_ranges_and_read_only(controller):
    kp, rate = controller.describe_parameters("ccc_controller", ["kp_x", "control_rate"])
    assert "V/m" in kp.description and kp.type == ParameterType.PARAMETER_DOUBLE
    assert kp.floating_point_range[0].from_value == 0.0 and not kp.read_only
    assert rate.read_only and "Hz" in rate.description


def test_set_then_get(controller):
    results = controller.set_parameters("ccc_controller", {"kp_x": 1.5e4})
    assert results[0].successful
    assert controller.get_parameters("ccc_controller", ["kp_x"])["kp_x"] == 1.5e4


def test_atomic_set_of_both_axes(controller):
    result = controller.set_parameters_atomically("ccc_controller", {"ki_x": 3.0e6, "ki_y": 3.5e6})
    assert result.successful
    assert controller.get_parameters("ccc_controller", ["ki_x", "ki_y"]) == {
        "ki_x": 3.0e6,
        "ki_y": 3.5e6,
    }


@pytest.mark.parametrize(
    "values",
    [
        {"kp_x": float("nan")},
        {"kd_y": float("inf")},
        {"ki_x": -1.0},  # negative gain
        {"kp_x": "fast"},  # wrong type
        {"u_min_x": 6.0, "u_max_x": 5.0},  # limits crossed (atomic: checked together)
        {"estimator": "magic"},
        {"tracking_time_constant": 0.0005},  # below dt = 1 ms: back-calculation would over-correct
        {"control_rate": 2000.0},  # read-only
    ],
)
def test_invalid_sets_are_rejected_with_a_reason_and_change_nothing(controller, values):
    names = list(values)
    before = controller.get_parameters("ccc_controller", names)
    result = controller.set_parameters_atomically("ccc_controller", values)
    assert not result.successful
    assert result.reason, "a rejected set must say why"
    assert controller.get_parameters("ccc_controller", names) == before
    assert controller.get_parameters("ccc_controller", ["kp_x"])["kp_x"] is not None, (
        "the node must survive"
    )


def test_a_rejected_atomic_set_leaves_the_valid_half_unapplied(controller):
    before = controller.get_parameters("ccc_controller", ["kp_y"])
    result = controller.set_parameters_atomically("ccc_controller", {"kp_y": 2.0e4, "kp_x": -5.0})
    assert not result.successful
    assert controller.get_parameters("ccc_controller", ["kp_y"]) == before
