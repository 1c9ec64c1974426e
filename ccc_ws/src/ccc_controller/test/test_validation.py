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
    # a stable set on the default plant ((kp + kd) g <= 0.02, (ki + kci) g <= 81 1/s); the new
    # elements (notch, hysteresis feed-forward) at their defaults, off
    parameters: dict[str, object] = {
        name: value for name, value in defaults(TABLE).items() if name in LAW_PARAMETERS
    }
    parameters.update({
        "kp_x": 2.0e3,
        "kp_y": 1.0e3,
        "ki_x": 8.0e6,
        "ki_y": 9.0e6,
        "kd_x": 1.5e3,
        "kd_y": 1.6e3,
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
    })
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
        validate_controller_parameters(_parameters(kp_x=2000, u_max_x=10, ki_y=0), dt=DT) is None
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
    np.testing.assert_array_equal(gains.kd, [1.5e3, 1.6e3])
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
        config, Gains(kp=(1e3, 1e3), ki=(1e7, 1e7), kd=(0.0, 0.0))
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
    # the range ends at the bound of kci alone on the default stage with its resonance notched out
    # (rigid: ki g dt < 2, 2 / (6e-6 m/V * 1 ms) = 3.33e8, rounded down to two digits)
    assert kci == {"kci_x": (5.0e6, 0.0, 3.3e8), "kci_y": (5.0e6, 0.0, 3.3e8)}
    ff = by_name(TABLE)["ff_velocity_gain_x"]
    assert (ff.low, ff.high) == (0.0, GAIN_LIMIT)


def test_building_from_rejected_parameters_raises_the_reason() -> None:
    with pytest.raises(ValueError, match="kp_x must be a number"):
        config_and_gains_from_parameters(_parameters(kp_x="fast"), DT)
    with pytest.raises(ValueError, match="batched"):
        parameters_from_config_and_gains(
            ControllerConfig(dt=DT), Gains(kp=np.ones((2, 2)), ki=(0.0, 0.0), kd=(0.0, 0.0))
        )


def test_an_unstable_gain_set_is_refused_naming_the_gain_its_value_and_its_bound() -> None:
    reason = validate_controller_parameters(_parameters(ki_x=4e7), dt=DT)
    assert reason is not None and reason.startswith("ki_x = 4e+07 V/(m s) makes the x loop")
    assert "configured stage (400 Hz, zeta 0.03, 6e-06 m/V)" in reason
    bound = float(reason.split("stable up to ")[1].split()[0])
    # ki_x at its bound with the set's kp_x, kd_x, kci_x: (bound + kci_x) g ~ 110 1/s
    assert 1.0e7 < bound < 2.0e7
    assert validate_controller_parameters(_parameters(ki_x=0.99 * bound), dt=DT) is None
    reason = validate_controller_parameters(_parameters(kd_y=2e4), dt=DT)
    assert reason is not None and reason.startswith("kd_y = 2e+04 V/m makes the y loop")
    # PI alone: the cross-coupling gains do not count
    assert validate_controller_parameters(
        _parameters(kd_y=2e4, kci_x=4e7, cross_coupling=False), dt=DT
    ) is None


def test_the_notch_raises_the_bound_and_the_plant_parameters_set_it() -> None:
    # ki g = 450 1/s (issue #11): unstable as is, stable with a 400 Hz notch on that axis
    fast = {"ki_x": 7.5e7, "kci_x": 0.0, "kp_x": 0.0, "kd_x": 0.0}
    assert "ki_x = 7.5e+07" in validate_controller_parameters(_parameters(**fast), dt=DT)
    notched = _parameters(**fast, notch_frequency_x=400.0, notch_bandwidth_x=100.0)
    assert validate_controller_parameters(notched, dt=DT) is None
    # the same notch on a stage whose resonance is elsewhere does not help
    moved = {**notched, "plant_resonance_x": 300.0}
    assert "with the 400 Hz notch" in validate_controller_parameters(moved, dt=DT)
    # a less sensitive stage (gain -20 %) takes 25 % more integral gain
    assert "ki_x" in validate_controller_parameters(_parameters(ki_x=1.7e7), dt=DT)
    assert validate_controller_parameters(
        _parameters(ki_x=1.7e7, plant_gain_x=4.8e-6), dt=DT
    ) is None


@pytest.mark.parametrize(
    "changes, words",
    [
        ({"notch_frequency_x": 600.0}, "below the Nyquist frequency"),
        ({"notch_frequency_y": 400.0, "notch_depth_y": 1.0}, "notch_y depth"),
        ({"notch_frequency_x": 400.0, "notch_bandwidth_x": 0.0}, "-3 dB"),
        (
            {"hysteresis_feedforward": True},
            "hysteresis_feedforward replaces ff_position_gain * P",
        ),
        (
            {"hysteresis_thresholds_x": (0.5, 1.0, 2.0, 3.0, 4.0, 5.0)},
            "hysteresis_thresholds_x must start at 0 V",
        ),
        ({"hysteresis_weights_y": (1e-6,)}, "equal length"),
        ({"hysteresis_weights_x": ["a"] * 6}, "hysteresis_weights_x must be a list of numbers"),
    ],
)
def test_bad_notches_and_hysteresis_models_are_refused(changes, words) -> None:
    reason = validate_controller_parameters(_parameters(**changes), dt=DT)
    assert reason is not None and words in reason, reason


def test_the_hysteresis_feedforward_builds_the_inverse_model() -> None:
    config, _ = config_and_gains_from_parameters(
        _parameters(hysteresis_feedforward=True, ff_position_gain_x=0, ff_position_gain_y=0), DT
    )
    (thresholds, weights, offset), _ = config.inverse_hysteresis
    # sum of the inverse weights = 1 / (sum of the forward ones) = 1 / 7.2e-6 m/V
    assert abs(sum(weights) - 1.0 / 7.2e-6) < 1e-6 / 7.2e-6
    assert thresholds[0] == 0.0 and len(thresholds) == 6
    # the default start is the descending branch: C = sum w_i r_i = 4.8e-7 m/V * 12.5 V = 6 um
    assert config.hysteresis_initial_state == "descending"
    assert abs(offset - 6.0e-6) < 1e-12
    virgin, _ = config_and_gains_from_parameters(
        _parameters(
            hysteresis_feedforward=True,
            ff_position_gain_x=0,
            ff_position_gain_y=0,
            hysteresis_initial_state="virgin",
        ),
        DT,
    )
    assert virgin.inverse_hysteresis[0][2] is None
    reason = validate_controller_parameters(
        _parameters(hysteresis_initial_state="ascending"), dt=DT
    )
    assert reason is not None and "hysteresis_initial_state must be one of" in reason, reason


def test_double_array_parameters_load_from_files_and_check_their_type() -> None:
    import array

    from ccc_common.parameter_table import file_problems, same_type
    from ccc_controller.parameters import NODE_NAME, with_defaults

    values = with_defaults({"hysteresis_weights_y": [5e-6, 5e-7, 1]})  # YAML int for a double
    assert values["hysteresis_weights_y"] == (5e-6, 5e-7, 1.0)
    spec = by_name(TABLE)["hysteresis_thresholds_x"]
    assert spec.type_name == "double array" and spec.ros_default[0] == 0.0
    assert same_type(spec.default, array.array("d", [0.0, 1.0]))  # as rclpy hands it over
    assert not same_type(spec.default, ["0.0", "1.0"]) and not same_type(spec.default, [True])
    problems = file_problems(TABLE, {"hysteresis_thresholds_x": [0.0, float("nan")]}, NODE_NAME)
    assert problems and "every element must be finite" in problems[0]
    # a file for another stage is range-checked against that stage's bounds, as the node does
    assert with_defaults({"plant_gain_x": 1e-9, "kp_x": 8e7})["kp_x"] == 8e7
    with pytest.raises(ValueError, match="kp_x=80000000.0: outside"):
        with_defaults({"kp_x": 8e7})
