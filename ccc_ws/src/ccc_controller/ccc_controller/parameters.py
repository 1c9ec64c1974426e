# SPDX-License-Identifier: Apache-2.0
"""
The controller node's parameter table and its mapping onto the law (ROS-free).

:data:`TABLE` is the one declaration of every ``ccc_controller`` parameter: the node declares it,
``config/controller.yaml`` is checked against it, the offline tools complete parameter files from
it and docs/interfaces.md's table is generated from it. The defaults are the tuned gains
(docs/results.md; ``python -m ccc_tools.tuning``): axial integral action at 1/6 of its stability
limit (ki*g = 30 1/s with g = 6e-6 m/V) and the cross-coupling PI on the contour error (kd*g =
0.01, kci*g = 30 1/s).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ccc_common.amplifier import (
    AMPLIFIER_INPUT_MAX_V,
    AMPLIFIER_INPUT_MIN_V,
    DEFAULT_COMMAND_MAX_V,
    DEFAULT_COMMAND_MIN_V,
)
from ccc_common.parameter_table import by_name, ParameterSpec, ParameterTable, per_axis
from ccc_common.parameter_table import with_defaults as table_with_defaults
from ccc_controller.contour import ESTIMATORS
from ccc_controller.law import ANTI_WINDUP_MODES, ControllerConfig, Gains
from ccc_controller.validation import (
    validate_feedforward,
    validate_gains,
    validate_limits,
    validate_tracking_time_constant,
)

NODE_NAME = "ccc_controller"
GAIN_LIMIT = 1e12  # descriptor range only; validate_controller_parameters checks the physics
RATE_RANGE_HZ = (100.0, 50000.0)
_GAIN = {"low": 0.0, "high": GAIN_LIMIT}
_COMMAND = {"unit": "V", "low": AMPLIFIER_INPUT_MIN_V, "high": AMPLIFIER_INPUT_MAX_V}

TABLE: ParameterTable = (
    *per_axis("kp", 0.0, "proportional gain on the axial error e", unit="V/m", **_GAIN),
    *per_axis("ki", 5.0e6, "integral gain on the axial error e", unit="V/(m s)", **_GAIN),
    *per_axis(
        "kd",
        1666.67,
        "cross-coupling gain on the contour-error component eps (the paper's Kd, "
        "not a derivative gain)",
        unit="V/m",
        **_GAIN,
    ),
    *per_axis(
        "kci",
        5.0e6,
        "cross-coupling integral gain on eps; 0 = the paper's eq. (15)",
        unit="V/(m s)",
        **_GAIN,
    ),
    ParameterSpec("cross_coupling", True, "true: PI + cross-coupling (eq. 15); false: PI alone"),
    ParameterSpec(
        "estimator",
        "linear",
        "contour-error estimator: linear (eqs. 13-14), circle (eq. 1), curvature (2nd order)",
        choices=ESTIMATORS,
    ),
    ParameterSpec(
        "anti_windup", "back_calculation", "integrator anti-windup", choices=ANTI_WINDUP_MODES
    ),
    ParameterSpec(
        "tracking_time_constant",
        0.005,
        "back-calculation anti-windup time constant Tt",
        unit="s",
        low=1e-6,
        high=100.0,
    ),
    *per_axis("u_min", DEFAULT_COMMAND_MIN_V, "lowest amplifier input command", **_COMMAND),
    *per_axis("u_max", DEFAULT_COMMAND_MAX_V, "highest amplifier input command", **_COMMAND),
    *per_axis("ff_velocity_gain", 0.0, "velocity feed-forward", unit="V/(m/s)", **_GAIN),
    *per_axis(
        "ff_position_gain",
        0.0,
        "static feed-forward of the reference position",
        unit="V/m",
        **_GAIN,
    ),
    ParameterSpec(
        "control_rate",
        1000.0,
        "sample rate of stage/position; sets the law's dt; must equal stage_driver's control_rate",
        unit="Hz",
        low=RATE_RANGE_HZ[0],
        high=RATE_RANGE_HZ[1],
        read_only=True,
    ),
    ParameterSpec("frame_id", "stage", "frame of the published error vectors", read_only=True),
    ParameterSpec(
        "position_limit",
        1e-3,
        "a measurement beyond +/- this (either axis) is impossible for the stage: refused and "
        "counted like a non-finite one, the last command held",
        unit="m",
        low=1e-9,
        high=1.0,
        read_only=True,
    ),
    ParameterSpec(
        "max_reference_jump",
        2e-6,
        "a new path (new start time) must start within this distance of the measured position; "
        "one that starts farther away (a restarted trajectory publisher) is refused, with a "
        "warning",
        unit="m",
        low=0.0,
        high=1.0,
        read_only=True,
    ),
    ParameterSpec(
        "divergence_error",
        20e-6,
        "divergence watchdog: the command saturated for saturation_time while the axial or "
        "contour error exceeds this is a fault (commands stop, the driver ramps to safe)",
        unit="m",
        low=1e-9,
        high=1.0,
        read_only=True,
    ),
    ParameterSpec(
        "saturation_time",
        0.05,
        "divergence watchdog: how long the command may stay saturated with a large error",
        unit="s",
        low=1e-3,
        high=60.0,
        read_only=True,
    ),
    ParameterSpec(
        "measurement_timeout",
        0.5,
        "no stage/position sample for this long (wall time) after the first: /diagnostics "
        "ERROR (real time) or WARN (lockstep), the stage driver is gone or stalled",
        unit="s",
        low=0.01,
        high=60.0,
        read_only=True,
    ),
)

#: The parameters that make up the law (``ros2 param set`` changes them at run time).
LAW_TABLE: ParameterTable = tuple(spec for spec in TABLE if not spec.read_only)
LAW_PARAMETERS: tuple[str, ...] = tuple(spec.name for spec in LAW_TABLE)


def with_defaults(values: Mapping[str, Any]) -> dict[str, Any]:
    """
    Complete a ``ccc_controller`` parameter-file section with the table's defaults (problems.

    ValueError).
    """
    return table_with_defaults(TABLE, values, NODE_NAME)


def _axis_pair(params: Mapping[str, object], stem: str) -> tuple[float, float]:
    return float(params[f"{stem}_x"]), float(params[f"{stem}_y"])  # type: ignore[arg-type]


def validate_controller_parameters(
    params: Mapping[str, object], dt: float | None = None
) -> str | None:
    """
    Check the node's law parameters (``LAW_PARAMETERS``); return the reason or None.

    Every law parameter must be present (other names, such as read-only ones, are ignored); types
    and choices come from :data:`TABLE` (an int is accepted for a float, a bool or a string is
    not); then the physics: gains >= 0 and finite, limits ordered and inside the amplifier input
    range, feed-forward, and with ``dt`` (s) the tracking time constant against the sample period.
    """
    missing = [name for name in LAW_PARAMETERS if name not in params]
    if missing:
        return f"missing controller parameters {missing}; declare all of {list(LAW_PARAMETERS)}"
    specs = by_name(LAW_TABLE)
    for name in LAW_PARAMETERS:
        value = params[name]
        problem = _type_problem(specs[name], value)
        if problem:
            return problem
    problem = validate_gains(
        _axis_pair(params, "kp"),
        _axis_pair(params, "ki"),
        _axis_pair(params, "kd"),
        _axis_pair(params, "kci"),
    )
    if problem is not None:
        return problem
    problem = validate_limits(_axis_pair(params, "u_min"), _axis_pair(params, "u_max"))
    if problem is not None:
        return problem
    problem = validate_feedforward(
        _axis_pair(params, "ff_velocity_gain"), _axis_pair(params, "ff_position_gain")
    )
    if problem is not None:
        return problem
    tracking_time_constant = float(params["tracking_time_constant"])  # type: ignore[arg-type]
    return validate_tracking_time_constant(tracking_time_constant, dt)


def _type_problem(spec: ParameterSpec, value: object) -> str | None:
    """Type and choice only; the physics checks give the better reason for a bad number."""
    if isinstance(spec.default, bool):
        if not isinstance(value, bool):
            return f"{spec.name} must be a bool (true/false); got {type(value).__name__} {value!r}"
    elif spec.choices:
        if not isinstance(value, str) or value not in spec.choices:
            return f"{spec.name} must be one of {list(spec.choices)}; got {value!r}"
    elif isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"{spec.name} must be a number (int or float); got {type(value).__name__} {value!r}"
    return None


def config_and_gains_from_parameters(
    params: Mapping[str, object], dt: float
) -> tuple[ControllerConfig, Gains]:
    """
    Build the law's ``(ControllerConfig, Gains)`` from the node's flat parameters.

    ``dt`` is the sample period (s). Raises ``ValueError`` with the reason of
    ``validate_controller_parameters`` when they are rejected. ``u_initial`` is 0 V (amplifier
    off, the stage at rest) moved into ``[u_min, u_max]``.
    """
    problem = validate_controller_parameters(params, dt)
    if problem is not None:
        raise ValueError(problem)
    u_min = _axis_pair(params, "u_min")
    u_max = _axis_pair(params, "u_max")
    config = ControllerConfig(
        dt=dt,
        cross_coupling=bool(params["cross_coupling"]),
        estimator=str(params["estimator"]),
        u_min=u_min,
        u_max=u_max,
        anti_windup=str(params["anti_windup"]),  # type: ignore[arg-type]
        tracking_time_constant=float(params["tracking_time_constant"]),  # type: ignore[arg-type]
        ff_velocity_gain=_axis_pair(params, "ff_velocity_gain"),
        ff_position_gain=_axis_pair(params, "ff_position_gain"),
        u_initial=tuple(np.clip(0.0, u_min, u_max).tolist()),
    )
    gains = Gains(
        kp=_axis_pair(params, "kp"),
        ki=_axis_pair(params, "ki"),
        kd=_axis_pair(params, "kd"),
        kci=_axis_pair(params, "kci"),
    )
    return config, gains


def parameters_from_config_and_gains(config: ControllerConfig, gains: Gains) -> dict[str, object]:
    """
    The node's law parameters (``LAW_PARAMETERS``) of an unbatched ``config`` and ``gains``.

    Inverse of ``config_and_gains_from_parameters``.
    """
    if gains.batch is not None:
        raise ValueError("flat node parameters hold one gain set; pass unbatched (2,) gains")
    per_axis_values = {
        "kp": gains.kp,
        "ki": gains.ki,
        "kd": gains.kd,
        "kci": gains.kci,
        "u_min": config.u_min,
        "u_max": config.u_max,
        "ff_velocity_gain": config.ff_velocity_gain,
        "ff_position_gain": config.ff_position_gain,
    }
    flat: dict[str, object] = {
        "cross_coupling": config.cross_coupling,
        "estimator": config.estimator,
        "anti_windup": config.anti_windup,
        "tracking_time_constant": config.tracking_time_constant,
    }
    for stem, values in per_axis_values.items():
        flat[f"{stem}_x"] = float(values[0])
        flat[f"{stem}_y"] = float(values[1])
    return {name: flat[name] for name in LAW_PARAMETERS}
