# SPDX-License-Identifier: Apache-2.0
"""Parameter validation used by the ROS node to accept or reject changes."""

from __future__ import annotations

import numpy as np
import pytest

from ccc_common.amplifier import (
    AMPLIFIER_GAIN_V_PER_V,
    AMPLIFIER_INPUT_MAX_V,
    AMPLIFIER_INPUT_MIN_V,
)
from ccc_common.parameter_table import by_name, defaults
from ccc_controller.law import ControllerConfig, Gains
from ccc_controller.parameters import (
    config_and_gains_from_parameters,
    GAIN_LIMIT,
    LAW_PARAMETERS,
    parameters_from_config_and_gains,
    TABLE,
    validate_controller_parameters,
)
from ccc_controller.validation import validate_gains, validate_limits

DT = 1e-3


def _parameters(**changes: object) -> dict[str, object]:
    parameters: dict[str, object] = {
        "kp_x": 8.0e4,
        "kp_y": 9.0e4,
        "ki_x": 8.0e6,
        "ki_y": 9.0e6,
        "kd_x": 1.5e5,
        "kd_y": 1.6e5,
        "kci_x": 4.0e6,
        "kci_y": 4.5e6,
        "cross_coupling": True,
        "estimator": "circle",
        "anti_windup": "conditional_integration",
        "tracking_time_constant": 4e-3,
        "u_min_x": 0.0,
        "u_min_y": 0.5,
        "u_max_x": 10.0,
        "u_max_y": 9.0,
        "ff_velocity_gain_x": 100.0,
        "ff_velocity_gain_y": 110.0,
        "ff_position_gain_x": 1.6e5,
        "ff_position_gain_y": 1.7e5,
    }
    parameters.update(changes)
    return parameters


def test_the_amplifier_range_is_minus_2_to_10_v_in_minus_200_to_1000_v_out() -> None:
    assert (AMPLIFIER_INPUT_MIN_V, AMPLIFIER_INPUT_MAX_V) == (-2.0, 10.0)
    assert AMPLIFIER_INPUT_MIN_V * AMPLIFIER_GAIN_V_PER_V == -200.0
    assert AMPLIFIER_INPUT_MAX_V * AMPLIFIER_GAIN_V_PER_V == 1000.0


def test_good_gains_pass_and_bad_ones_say_which_and_why() -> None:
    assert validate_gains((1e5, 1e5), (1e7, 1e7), (0.0, 2e5)) is None
    assert validate_gains(np.ones((8, 2)), (1.0, 1.0), np.zeros((8, 2))) is None
    assert "kp contains NaN or inf" in validate_gains((np.nan, 1.0), (1.0, 1.0), (1.0, 1.0))
    assert "ki contains NaN or inf" in validate_gains((1.0, 1.0), (1.0, np.inf), (1.0, 1.0))
    assert "kd must be >= 0" in validate_gains((1.0, 1.0), (1.0, 1.0), (-1.0, 1.0))
    assert "kp must be numeric" in validate_gains(("1", "2"), (1.0, 1.0), (1.0, 1.0))
    assert "shape (2,) or (B, 2)" in validate_gains((1.0, 1.0, 1.0), (1.0, 1.0), (1.0, 1.0))
    assert "different batch sizes [2, 3]" in validate_gains(
        np.ones((2, 2)), np.ones((3, 2)), (1.0, 1.0)
    )
    # kci (cross-coupling integral, V/(m s)) is checked like the others; omitted it is 0 (eq. 15 as
    # printed)
    assert validate_gains((1e5, 1e5), (1e7, 1e7), (0.0, 2e5), (4e6, 4e6)) is None
    assert validate_gains(np.ones((4, 2)), (1.0, 1.0), (1.0, 1.0), np.zeros((4, 2))) is None
    assert "kci must be >= 0 (V/(m s))" in validate_gains(
        (1.0, 1.0), (1.0, 1.0), (1.0, 1.0), (0.0, -4e6)
    )
    assert "kci contains NaN or inf" in validate_gains(
        (1.0, 1.0), (1.0, 1.0), (1.0, 1.0), (np.nan, 0.0)
    )
    assert "different batch sizes [2, 5]" in validate_gains(
        np.ones((2, 2)), (1.0, 1.0), (1.0, 1.0), np.ones((5, 2))
    )


def test_limits_must_be_ordered_finite_and_inside_the_amplifier_input() -> None:
    assert validate_limits((0.0, 0.0), (10.0, 10.0)) is None
    assert validate_limits((-2.0, -2.0), (10.0, 10.0)) is None
    assert "u_min must be < u_max" in validate_limits((5.0, 0.0), (4.0, 10.0))
    assert "leave the amplifier input range" in validate_limits((-2.5, 0.0), (10.0, 10.0))
    assert "leave the amplifier input range" in validate_limits((0.0, 0.0), (10.0, 10.01))
    assert "u_max contains NaN or inf" in validate_limits((0.0, 0.0), (np.nan, 10.0))


def test_a_complete_parameter_set_is_accepted_and_ints_count_as_floats() -> None:
    assert validate_controller_parameters(_parameters()) is None
    assert (
        validate_controller_parameters(_parameters(kp_x=80000, u_max_x=10, ki_y=0), dt=DT) is None
    )
    # names outside the controller's (the node's own parameters) are ignored
    assert (
        validate_controller_parameters({**_parameters(), "use_sim_time": True, "rate_hz": 1000})
        is None
    )


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"kp_x": "80000"}, "kp_x must be a number (int or float); got str"),
        ({"ki_y": True}, "ki_y must be a number"),
        ({"kd_x": None}, "kd_x must be a number"),
        ({"kp_y": float("nan")}, "kp contains NaN or inf"),
        ({"ki_x": -1.0}, "ki must be >= 0"),
        ({"kci_y": -1.0}, "kci must be >= 0"),
        ({"kci_x": float("inf")}, "kci contains NaN or inf"),
        ({"kci_x": "4e6"}, "kci_x must be a number"),
        ({"kci_y": False}, "kci_y must be a number"),
        ({"cross_coupling": "true"}, "cross_coupling must be a bool"),
        ({"cross_coupling": 1}, "cross_coupling must be a bool"),
        ({"estimator": "spline"}, "estimator must be one of ['linear', 'circle', 'curvature']"),
        ({"anti_windup": 0}, "anti_windup must be one of"),
        ({"tracking_time_constant": 0.0}, "tracking_time_constant must be a finite time > 0 s"),
        ({"tracking_time_constant": float("inf")}, "tracking_time_constant must be a finite time"),
        ({"u_min_y": 9.5}, "u_min must be < u_max"),
        ({"u_max_x": 11.0}, "leave the amplifier input range"),
        ({"ff_position_gain_y": -1.0}, "ff_position_gain must be >= 0"),
        ({"ff_velocity_gain_x": float("nan")}, "ff_velocity_gain contains NaN or inf"),
    ],
)
def test_bad_parameters_are_rejected_with_the_reason(
    changes: dict[str, object], reason: str
) -> None:
    problem = validate_controller_parameters(_parameters(**changes))
    assert problem is not None and reason in problem


def test_missing_parameters_are_named() -> None:
    parameters = _parameters()
    del parameters["kd_y"], parameters["anti_windup"]
    assert (
        "missing controller parameters ['kd_y', 'anti_windup']"
        in validate_controller_parameters(parameters)
    )
    # kci is required like every other name (the node and the parameter table always provide it)
    parameters = _parameters()
    del parameters["kci_x"]
    assert "missing controller parameters ['kci_x']" in validate_controller_parameters(parameters)


def test_the_tracking_time_constant_is_checked_against_dt_when_given() -> None:
    assert validate_controller_parameters(_parameters(tracking_time_constant=0.5e-3)) is None
    assert "shorter than the sample period" in validate_controller_parameters(
        _parameters(tracking_time_constant=0.5e-3), dt=DT
    )


def test_parameters_build_the_config_and_gains_and_round_trip() -> None:
    config, gains = config_and_gains_from_parameters(_parameters(), DT)
    assert isinstance(config, ControllerConfig) and isinstance(gains, Gains)
    assert (
        config.dt == DT
        and config.estimator == "circle"
        and config.anti_windup == "conditional_integration"
    )
    np.testing.assert_array_equal(gains.kd, [1.5e5, 1.6e5])
    np.testing.assert_array_equal(gains.kci, [4.0e6, 4.5e6])
    np.testing.assert_array_equal(config.u_min, [0.0, 0.5])
    np.testing.assert_array_equal(config.ff_position_gain, [1.6e5, 1.7e5])
    # u_initial: 0 V (amplifier off) moved into the limits
    np.testing.assert_array_equal(config.u_initial, [0.0, 0.5])
    flat = parameters_from_config_and_gains(config, gains)
    assert list(flat) == list(LAW_PARAMETERS)
    assert flat == _parameters()


def test_defaults_flatten_to_valid_parameters() -> None:
    config = ControllerConfig(dt=DT)
    flat = parameters_from_config_and_gains(
        config, Gains(kp=(1e5, 1e5), ki=(1e7, 1e7), kd=(0.0, 0.0))
    )
    assert validate_controller_parameters(flat, dt=DT) is None
    assert flat["tracking_time_constant"] == 5 * DT and flat["anti_windup"] == "back_calculation"
    assert (flat["u_min_x"], flat["u_max_y"], flat["estimator"], flat["cross_coupling"]) == (
        0.0,
        10.0,
        "linear",
        True,
    )
    assert (flat["kci_x"], flat["kci_y"]) == (0.0, 0.0)


def test_the_node_parameter_table_declares_every_controller_parameter() -> None:
    assert set(LAW_PARAMETERS) <= set(by_name(TABLE))
    assert validate_controller_parameters(defaults(TABLE), dt=DT) is None
    kci = {
        spec.name: (spec.default, spec.low, spec.high)
        for spec in TABLE
        if spec.name.startswith("kci")
    }
    assert kci == {"kci_x": (5.0e6, 0.0, GAIN_LIMIT), "kci_y": (5.0e6, 0.0, GAIN_LIMIT)}


def test_building_from_rejected_parameters_raises_the_reason() -> None:
    with pytest.raises(ValueError, match="kp_x must be a number"):
        config_and_gains_from_parameters(_parameters(kp_x="fast"), DT)
    with pytest.raises(ValueError, match="batched"):
        parameters_from_config_and_gains(
            ControllerConfig(dt=DT), Gains(kp=np.ones((2, 2)), ki=(0.0, 0.0), kd=(0.0, 0.0))
        )
