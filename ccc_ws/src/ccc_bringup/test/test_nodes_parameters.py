# SPDX-License-Identifier: Apache-2.0
"""Live tuning of the controller through its parameter services (what `ros2 param` calls)."""

from __future__ import annotations

import re

import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParametersAtomically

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


def _set_arrays(client: GraphClient, values: dict) -> object:
    """Set double-array parameters atomically (``GraphClient`` sends scalars only)."""
    request = SetParametersAtomically.Request(
        parameters=[
            ParameterMsg(
                name=name,
                value=ParameterValue(
                    type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=value
                ),
            )
            for name, value in values.items()
        ]
    )
    service = "/ccc_controller/set_parameters_atomically"
    return client.call_idempotent(SetParametersAtomically, service, request).result


def _get_array(client: GraphClient, name: str) -> list:
    request = GetParameters.Request(names=[name])
    response = client.call_idempotent(GetParameters, "/ccc_controller/get_parameters", request)
    return list(response.values[0].double_array_value)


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
    # the range ends at kp's bound alone on the configured (shipped) stage, resonance notched out:
    # kp g < 1 with g = 6e-6 m/V, rounded down to 1.6e5 V/m
    assert kp.floating_point_range[0].to_value == 1.6e5 and "stability bound" in kp.description
    assert rate.read_only and "Hz" in rate.description
    gain, thresholds = controller.describe_parameters(
        "ccc_controller", ["plant_gain_x", "hysteresis_thresholds_x"]
    )
    assert gain.read_only and "m/V" in gain.description
    assert thresholds.type == ParameterType.PARAMETER_DOUBLE_ARRAY


def test_set_then_get(controller):
    results = controller.set_parameters("ccc_controller", {"kp_x": 1.5e3})
    assert results[0].successful
    assert controller.get_parameters("ccc_controller", ["kp_x"])["kp_x"] == 1.5e3


def test_an_unstable_gain_is_refused_with_its_bound_and_a_notch_admits_it(controller):
    fast = {"ki_x": 7.5e7, "kci_x": 0.0, "kd_x": 0.0, "kp_x": 0.0}  # ki g = 450 1/s
    result = controller.set_parameters_atomically("ccc_controller", fast)
    assert not result.successful
    assert result.reason.startswith("ki_x = 7.5e+07 V/(m s) makes the x loop unstable")
    assert "(400 Hz, zeta 0.03, 6e-06 m/V)" in result.reason
    notched = {**fast, "notch_frequency_x": 400.0, "notch_bandwidth_x": 100.0}
    assert controller.set_parameters_atomically("ccc_controller", notched).successful
    back = {"ki_x": 5e6, "kci_x": 5e6, "kd_x": 1666.67, "notch_frequency_x": 0.0}
    assert controller.set_parameters_atomically("ccc_controller", back).successful


def test_hysteresis_feedforward_and_its_model_are_live_parameters(controller):
    refused = controller.set_parameters_atomically(
        "ccc_controller", {"hysteresis_feedforward": True, "ff_position_gain_x": 1.0e5}
    )
    assert not refused.successful and "twice" in refused.reason
    model = {
        "hysteresis_thresholds_y": [0.0, 1.0, 2.0],
        "hysteresis_weights_y": [5e-6, 5e-7, 5e-7],
    }
    assert _set_arrays(controller, model).successful
    assert _get_array(controller, "hysteresis_thresholds_y") == [0.0, 1.0, 2.0]
    assert controller.set_parameters_atomically(
        "ccc_controller", {"hysteresis_feedforward": True}
    ).successful
    bad = _set_arrays(controller, {"hysteresis_weights_y": [5e-6, -6e-6, 5e-7]})
    assert not bad.successful and "partial sum" in bad.reason
    short = _set_arrays(controller, {"hysteresis_weights_y": [5e-6]})
    assert not short.successful and "equal length" in short.reason
    assert controller.set_parameters_atomically(
        "ccc_controller", {"hysteresis_feedforward": False}
    ).successful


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
        {"plant_gain_x": 1e-6},  # read-only
        {"notch_frequency_y": 700.0},  # above the 500 Hz Nyquist frequency
        {"kd_y": 3.0e4},  # unstable on the configured stage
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


def test_a_learning_gain_that_would_diverge_is_refused_with_its_bound(controller):
    diverging = {"ilc_enabled": True, "ilc_gain": 1.9}
    result = controller.set_parameters_atomically("ccc_controller", diverging)
    assert not result.successful
    # the shipped loop (or the gains earlier tests left): contraction lost near 80 Hz on the stage
    # 20 % stiffer with a 10 % lower resonance; ilc_gain <= 1.66 on the shipped gains
    match = re.search(
        r"ilc_gain 1\.9 / ilc_contour_gain 0 would diverge at (\d+\.\d) Hz on the stage with "
        r"gain x1\.2, resonance x0\.9 .* \(ilc_gain <= (\d\.\d+),",
        result.reason,
    )
    assert match, result.reason
    assert 70.0 < float(match.group(1)) < 90.0 and 1.5 < float(match.group(2)) < 1.8
    assert controller.get_parameters("ccc_controller", ["ilc_enabled"]) == {"ilc_enabled": False}
    converging = {"ilc_enabled": True, "ilc_gain": 1.5, "ilc_q_cutoff": 120.0}
    assert controller.set_parameters_atomically("ccc_controller", converging).successful
    # Q open over the uncertain resonance: no gain of this size contracts
    result = controller.set_parameters_atomically("ccc_controller", {"ilc_q_cutoff": 450.0})
    assert not result.successful and "ilc_q_cutoff" in result.reason
    assert controller.set_parameters_atomically(
        "ccc_controller", {"ilc_enabled": False, "ilc_gain": 0.5, "ilc_q_cutoff": 150.0}
    ).successful
