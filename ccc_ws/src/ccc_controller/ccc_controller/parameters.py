# SPDX-License-Identifier: Apache-2.0
"""
The controller node's parameter table and its mapping onto the law (ROS-free).

:data:`TABLE` is the one declaration of every ``ccc_controller`` parameter: the node declares it,
``config/controller.yaml`` is checked against it, the offline tools complete parameter files from
it and docs/interfaces.md's table is generated from it. The defaults are the tuned gains
(docs/results.md; ``python -m ccc_tools.tuning``): axial integral action at 1/6 of its stability
limit (ki*g = 30 1/s with g = 6e-6 m/V) and the cross-coupling PI on the contour error (kd*g =
0.01, kci*g = 30 1/s).

Every parameter set is also checked for the linear stability of both axial loops on the
configured plant (``plant_*``, read-only: ``ccc_controller.stability``), so a set that would make
a loop unstable is refused with the gain, its value and its bound. The gains' descriptor ranges
end at the *stability bound of that gain alone* (the others 0) on the default plant
(:data:`DEFAULT_PLANT`) with its resonance notched out, i.e. the bound set by the static gain, the
delays and the sample rate (the notch can raise a gain at most that far); the node recomputes
them for the configured plant and rate (:func:`table_for_plant`).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
import dataclasses
import functools
import math
from typing import Any

import numpy as np

from ccc_common.amplifier import (
    AMPLIFIER_INPUT_MAX_V,
    AMPLIFIER_INPUT_MIN_V,
    DEFAULT_COMMAND_MAX_V,
    DEFAULT_COMMAND_MIN_V,
)
from ccc_common.parameter_table import (
    by_name,
    ParameterSpec,
    ParameterTable,
    per_axis,
    same_type,
)
from ccc_common.parameter_table import with_defaults as table_with_defaults
from ccc_common.realtime import REALTIME_TABLE
from ccc_controller.contour import ESTIMATORS
from ccc_controller.hysteresis import HYSTERESIS_INITIAL_STATES
from ccc_controller.law import ANTI_WINDUP_MODES, ControllerConfig, Gains
from ccc_controller.notch import notch_coefficients
from ccc_controller.stability import (
    AxisGains,
    closed_loop_spectral_radius,
    GAIN_NAMES,
    GAIN_UNITS,
    Plant,
    stability_bound,
    STABLE_RADIUS,
)
from ccc_controller.validation import (
    validate_feedforward,
    validate_gains,
    validate_hysteresis,
    validate_limits,
    validate_notches,
    validate_tracking_time_constant,
)

NODE_NAME = "ccc_controller"
GAIN_LIMIT = 1e12  # feed-forward descriptor range only; validate_controller_parameters checks them
RATE_RANGE_HZ = (100.0, 50000.0)
DEFAULT_RATE_HZ = 1000.0
#: the shipped stage (ccc_sim/config/stage.yaml; ccc_sim.model.nominal_gain_m_per_volt = 100 *
#: 60 um / 1000 V), per axis
DEFAULT_PLANT = Plant(gain=6.0e-6, resonance_hz=400.0, damping=0.03, delay=0.0)
#: the shipped stage's Prandtl-Ishlinskii model in amplifier-input volts
#: (ccc_sim.model.hysteresis_operators of stage.yaml, thresholds and weights x 100 V/V):
#: reversible slope 4.8e-6 m/V (80 % of the nominal 6e-6 m/V) and 5 play operators
DEFAULT_HYSTERESIS_THRESHOLDS = (0.0, 0.833333, 1.666667, 2.5, 3.333333, 4.166667)
DEFAULT_HYSTERESIS_WEIGHTS = (4.8e-6, 4.8e-7, 4.8e-7, 4.8e-7, 4.8e-7, 4.8e-7)
_COMMAND = {"unit": "V", "low": AMPLIFIER_INPUT_MIN_V, "high": AMPLIFIER_INPUT_MAX_V}
_BOUND_NOTE = (
    "; range: stability bound of this gain alone for the configured stage with its resonance "
    "notched out (each set is checked against the full linear loop on plant_*)"
)


def _round_down(value: float) -> float:
    """``value`` rounded down to two significant digits."""
    if not math.isfinite(value) or value <= 0.0:
        return value
    scale = 10.0 ** (math.floor(math.log10(value)) - 1)
    return math.floor(value / scale * (1.0 + 1e-12)) * scale


def gain_range_ends(plant: Plant, dt: float) -> dict[str, float]:
    """
    Descriptor ``to_value`` per gain stem: its single-gain bound (others 0), rounded down.

    The larger of the bound on ``plant`` and on the same plant without its resonance (``plant``'s
    gain and delay, a rigid stage: what a perfect notch leaves), so the range never refuses a
    gain some notch setting makes stable; kd and kci share kp's and ki's (they add, stability).
    """
    rigid = Plant(plant.gain, 0.45 / dt * 100.0, 0.7, plant.delay)
    ends = {}
    for name in ("kp", "ki"):
        bound = max(
            stability_bound(name, AxisGains(), plant, dt, relative=1e-6),
            stability_bound(name, AxisGains(), rigid, dt, relative=1e-6),
        )
        ends[name] = _round_down(bound)
    ends["kd"], ends["kci"] = ends["kp"], ends["ki"]
    return ends


_ENDS = gain_range_ends(DEFAULT_PLANT, 1.0 / DEFAULT_RATE_HZ)


def _gain(stem: str) -> dict[str, float]:
    return {"low": 0.0, "high": _ENDS[stem]}


TABLE: ParameterTable = (
    *per_axis(
        "kp",
        0.0,
        "proportional gain on the axial error e" + _BOUND_NOTE,
        unit="V/m",
        **_gain("kp"),
    ),
    *per_axis(
        "ki",
        5.0e6,
        "integral gain on the axial error e" + _BOUND_NOTE,
        unit="V/(m s)",
        **_gain("ki"),
    ),
    *per_axis(
        "kd",
        1666.67,
        "cross-coupling gain on the contour-error component eps (the paper's Kd, "
        "not a derivative gain)" + _BOUND_NOTE,
        unit="V/m",
        **_gain("kd"),
    ),
    *per_axis(
        "kci",
        5.0e6,
        "cross-coupling integral gain on eps; 0 = the paper's eq. (15)" + _BOUND_NOTE,
        unit="V/(m s)",
        **_gain("kci"),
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
    *per_axis(
        "ff_velocity_gain",
        0.0,
        "velocity feed-forward",
        unit="V/(m/s)",
        low=0.0,
        high=GAIN_LIMIT,
    ),
    *per_axis(
        "ff_position_gain",
        0.0,
        "static feed-forward of the reference position (0 while hysteresis_feedforward is on)",
        unit="V/m",
        low=0.0,
        high=GAIN_LIMIT,
    ),
    *per_axis(
        "notch_frequency",
        0.0,
        "centre of the notch on the feedback command (after the PI and cross-coupling terms, "
        "before the feed-forward and the limits); 0 = off; below control_rate / 2",
        unit="Hz",
        low=0.0,
        high=RATE_RANGE_HZ[1] / 2.0,
    ),
    *per_axis(
        "notch_bandwidth",
        100.0,
        "-3 dB width of the notch (of a full notch; for depth d the width at |H|^2 = (1 + d^2)/2)",
        unit="Hz",
        low=0.0,
        high=RATE_RANGE_HZ[1] / 2.0,
    ),
    *per_axis(
        "notch_depth",
        0.0,
        "linear gain of the notch at its centre, 0 <= depth < 1 (0 = full notch, 0.1 = -20 dB)",
        low=0.0,
        high=1.0,
    ),
    ParameterSpec(
        "hysteresis_feedforward",
        False,
        "true: the position feed-forward is the inverse Prandtl-Ishlinskii model PI^-1[P] of "
        "hysteresis_thresholds/weights (closed form), replacing ff_position_gain * P (which must "
        "be 0); ff_velocity_gain still adds",
    ),
    *per_axis(
        "hysteresis_thresholds",
        DEFAULT_HYSTERESIS_THRESHOLDS,
        "play-operator half-widths r_i of the forward PI model y = sum w_i F_ri[u], ascending, "
        "first 0 (the reversible part); default: the shipped stage",
        unit="V of amplifier input",
    ),
    *per_axis(
        "hysteresis_weights",
        DEFAULT_HYSTERESIS_WEIGHTS,
        "weights w_i of the forward PI model, one per threshold, w_0 > 0 and every partial sum "
        "> 0; default: the shipped stage",
        unit="m/V",
    ),
    *per_axis(
        "plant_gain",
        DEFAULT_PLANT.gain,
        "static gain amplifier input -> position of the stage, for the stability check",
        unit="m/V",
        low=1e-9,
        high=1e-3,
        read_only=True,
    ),
    *per_axis(
        "plant_resonance",
        DEFAULT_PLANT.resonance_hz,
        "first flexure resonance of the stage, for the stability check",
        unit="Hz",
        low=1.0,
        high=1e6,
        read_only=True,
    ),
    *per_axis(
        "plant_damping",
        DEFAULT_PLANT.damping,
        "damping ratio of that resonance, for the stability check",
        low=1e-4,
        high=10.0,
        read_only=True,
    ),
    ParameterSpec(
        "plant_delay",
        DEFAULT_PLANT.delay,
        "input-to-measurement delay of the stage besides the loop's one sample, for the "
        "stability check",
        unit="s",
        low=0.0,
        high=0.1,
        read_only=True,
    ),
    ParameterSpec(
        "hysteresis_initial_state",
        "descending",
        "where the inverse hysteresis model's play operators start (at reset and when the "
        "feed-forward is switched on): descending = after a full 0..V..0 cycle (ccc_sim's "
        "power-on state, a stack that was driven over its range: position offset "
        "-sum w_i r_i at 0 V), virgin = all at rest at the first reference",
        choices=HYSTERESIS_INITIAL_STATES,
        read_only=True,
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
    *REALTIME_TABLE,
)

#: The parameters that make up the law (``ros2 param set`` changes them at run time).
LAW_TABLE: ParameterTable = tuple(spec for spec in TABLE if not spec.read_only)
LAW_PARAMETERS: tuple[str, ...] = tuple(spec.name for spec in LAW_TABLE)


def with_defaults(values: Mapping[str, Any]) -> dict[str, Any]:
    """
    Complete a ``ccc_controller`` parameter-file section with the table's defaults.

    Problems are a ValueError. The gains' ranges are those the node declares for the file's own
    ``plant_*`` and ``control_rate`` (:func:`table_for_plant`), as the node would check them.
    """
    table = TABLE
    if any(name.startswith("plant_") or name == "control_rate" for name in values):
        try:
            plants = plants_from_parameters(values)
            rate = float(values.get("control_rate", _SPECS["control_rate"].default))
            if not any(plant.problem() for plant in plants) and math.isfinite(rate) and rate > 0:
                table = table_for_plant(plants, 1.0 / rate)
        except (TypeError, ValueError):
            pass  # the table's own checks below name the bad value
    return table_with_defaults(table, values, NODE_NAME)


def _axis_pair(params: Mapping[str, object], stem: str) -> tuple[float, float]:
    return float(params[f"{stem}_x"]), float(params[f"{stem}_y"])  # type: ignore[arg-type]


def _axis_arrays(
    params: Mapping[str, object], stem: str
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    return tuple(  # type: ignore[return-value]
        tuple(float(item) for item in params[f"{stem}_{axis}"])  # type: ignore[attr-defined]
        for axis in "xy"
    )


_SPECS = by_name(TABLE)


def _value(params: Mapping[str, object], name: str) -> Any:
    """``params[name]``, else the table's default (read-only values a caller may not pass)."""
    return params[name] if name in params else _SPECS[name].default


def plants_from_parameters(params: Mapping[str, object]) -> tuple[Plant, Plant]:
    """The configured plant per axis from ``plant_*`` (the table's defaults where absent)."""
    delay = float(_value(params, "plant_delay"))
    return tuple(  # type: ignore[return-value]
        Plant(
            gain=float(_value(params, f"plant_gain_{axis}")),
            resonance_hz=float(_value(params, f"plant_resonance_{axis}")),
            damping=float(_value(params, f"plant_damping_{axis}")),
            delay=delay,
        )
        for axis in "xy"
    )


@functools.lru_cache(maxsize=32)
def table_for_plant(plants: tuple[Plant, Plant], dt: float) -> ParameterTable:
    """
    :data:`TABLE` with the gains' range ends recomputed for ``plants`` at ``dt`` s.

    The node declares this once the read-only ``plant_*`` and ``control_rate`` are known, so
    ``ros2 param describe`` shows the bounds of the configured stage (:func:`gain_range_ends`).
    """
    if plants == (DEFAULT_PLANT, DEFAULT_PLANT) and dt == 1.0 / DEFAULT_RATE_HZ:
        return TABLE
    ends = [gain_range_ends(plant, dt) for plant in plants]
    table = []
    for spec in TABLE:
        stem, _, axis = spec.name.rpartition("_")
        if stem in GAIN_NAMES and axis in ("x", "y"):
            spec = dataclasses.replace(spec, high=ends["xy".index(axis)][stem])
        table.append(spec)
    return tuple(table)


def _stage_text(plant: Plant) -> str:
    delay = f", delay {plant.delay:g} s" if plant.delay else ""
    return (
        f"({plant.resonance_hz:g} Hz, zeta {plant.damping:g}, {plant.gain:g} m/V{delay})"
    )


def stability_problem(
    params: Mapping[str, object], dt: float, changed: Collection[str] = ()
) -> str | None:
    """
    Why the law parameters make an axial loop unstable on the configured plant, or None.

    Per axis ``ccc_controller.stability.closed_loop_spectral_radius`` of the linear loop (gains
    at their worst case, the axis's notch). An unstable axis names a gain whose reduction alone
    restores stability (with the other gains as set), its value and that bound: among the
    ``changed`` names if any qualifies, the one closest to its bound (the smallest change that
    helps). ``params`` holds the law parameters (already type-checked); ``plant_*`` default to
    :data:`TABLE`'s.
    """
    cross_coupling = bool(params["cross_coupling"])
    for index, (axis, plant) in enumerate(zip("xy", plants_from_parameters(params))):
        gains = AxisGains(
            *(float(params[f"{name}_{axis}"]) for name in GAIN_NAMES)  # type: ignore[arg-type]
        )
        frequency = float(params[f"notch_frequency_{axis}"])  # type: ignore[arg-type]
        notch = (
            notch_coefficients(
                frequency,
                float(params[f"notch_bandwidth_{axis}"]),  # type: ignore[arg-type]
                float(params[f"notch_depth_{axis}"]),  # type: ignore[arg-type]
                dt,
            )
            if frequency != 0.0
            else None
        )
        arguments = (plant, dt) + ((notch,) if notch is not None else ())
        radius = closed_loop_spectral_radius(
            gains, *arguments, cross_coupling=cross_coupling  # type: ignore[arg-type]
        )
        if radius < STABLE_RADIUS:
            continue
        worst: tuple[bool, float, str, float, float] | None = None
        for name in GAIN_NAMES:
            value = getattr(gains, name)
            if value == 0.0 or (not cross_coupling and name in ("kd", "kci")):
                continue
            # the set is unstable, so the gain's own value brackets its bound
            bound = stability_bound(
                name,
                gains,
                *arguments,
                cross_coupling=cross_coupling,
                relative=2e-3,
                unstable_at=value,
            )
            if bound <= 0.0:  # unstable even with this gain at 0: not the one to name
                continue
            candidate = (f"{name}_{axis}" not in changed, value / bound, name, value, bound)
            if worst is None or candidate[:2] < worst[:2]:
                worst = candidate
        notch_text = (
            f" with the {frequency:g} Hz notch" if notch is not None else ""
        )
        if worst is None:
            return (
                f"the {axis} loop is unstable on the configured stage {_stage_text(plant)}"
                f"{notch_text} (spectral radius {radius:.4f}) and no single gain set to 0 makes "
                "it stable; lower several gains or change the notch"
            )
        _, _, name, value, bound = worst
        return (
            f"{name}_{axis} = {value:.3g} {GAIN_UNITS[name]} makes the {axis} loop unstable on "
            f"the configured stage {_stage_text(plant)}{notch_text}: stable up to {bound:.3g} "
            "with the other gains as set (linear loop, ccc_controller.stability)"
        )
    return None


def validate_controller_parameters(
    params: Mapping[str, object], dt: float | None = None, changed: Collection[str] = ()
) -> str | None:
    """
    Check the node's law parameters (``LAW_PARAMETERS``); return the reason or None.

    Every law parameter must be present (other names, such as read-only ones, are ignored except
    ``plant_*``, ``control_rate`` and ``hysteresis_initial_state``, which default to the table's);
    types and choices come from
    :data:`TABLE` (an int is accepted for a float, a bool or a string is not); then the physics:
    gains >= 0 and finite, limits ordered and inside the amplifier input range, feed-forward,
    notches below the Nyquist frequency, the inverse-hysteresis model (and not together with
    ``ff_position_gain``), with ``dt`` (s) the tracking time constant against the sample period,
    and last the stability of both axial loops on the configured plant (``stability_problem``;
    ``dt`` defaults to ``1 / control_rate``; ``changed``: the names a request changes, which an
    instability reason names first).
    """
    missing = [name for name in LAW_PARAMETERS if name not in params]
    if missing:
        return f"missing controller parameters {missing}; declare all of {list(LAW_PARAMETERS)}"
    if "hysteresis_initial_state" in params:
        problem = _type_problem(
            _SPECS["hysteresis_initial_state"], params["hysteresis_initial_state"]
        )
        if problem:
            return problem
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
    period = dt if dt is not None else 1.0 / float(_value(params, "control_rate"))
    problem = validate_notches(
        _axis_pair(params, "notch_frequency"),
        _axis_pair(params, "notch_bandwidth"),
        _axis_pair(params, "notch_depth"),
        period,
    ) or validate_hysteresis(
        bool(params["hysteresis_feedforward"]),
        _axis_arrays(params, "hysteresis_thresholds"),
        _axis_arrays(params, "hysteresis_weights"),
        _axis_pair(params, "ff_position_gain"),
    )
    if problem is not None:
        return problem
    tracking_time_constant = float(params["tracking_time_constant"])  # type: ignore[arg-type]
    problem = validate_tracking_time_constant(tracking_time_constant, dt)
    if problem is not None:
        return problem
    return stability_problem(params, period, changed)


def _type_problem(spec: ParameterSpec, value: object) -> str | None:
    """Type and choice only; the physics checks give the better reason for a bad number."""
    if isinstance(spec.default, bool):
        if not isinstance(value, bool):
            return f"{spec.name} must be a bool (true/false); got {type(value).__name__} {value!r}"
    elif spec.choices:
        if not isinstance(value, str) or value not in spec.choices:
            return f"{spec.name} must be one of {list(spec.choices)}; got {value!r}"
    elif isinstance(spec.default, tuple):
        if not same_type(spec.default, value):
            return (
                f"{spec.name} must be a list of numbers ({spec.unit}); got "
                f"{type(value).__name__} {value!r}"
            )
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
        notch_frequency=_axis_pair(params, "notch_frequency"),
        notch_bandwidth=_axis_pair(params, "notch_bandwidth"),
        notch_depth=_axis_pair(params, "notch_depth"),
        hysteresis_feedforward=bool(params["hysteresis_feedforward"]),
        hysteresis_thresholds=_axis_arrays(params, "hysteresis_thresholds"),
        hysteresis_weights=_axis_arrays(params, "hysteresis_weights"),
        hysteresis_initial_state=str(_value(params, "hysteresis_initial_state")),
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

    Inverse of ``config_and_gains_from_parameters`` (a config without a hysteresis model gets
    the table's default model).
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
        "notch_frequency": config.notch_frequency,
        "notch_bandwidth": config.notch_bandwidth,
        "notch_depth": config.notch_depth,
    }
    flat: dict[str, object] = {
        "cross_coupling": config.cross_coupling,
        "estimator": config.estimator,
        "anti_windup": config.anti_windup,
        "tracking_time_constant": config.tracking_time_constant,
        "hysteresis_feedforward": config.hysteresis_feedforward,
    }
    for stem, values in per_axis_values.items():
        flat[f"{stem}_x"] = float(values[0])  # type: ignore[index]
        flat[f"{stem}_y"] = float(values[1])  # type: ignore[index]
    models = {
        "hysteresis_thresholds": config.hysteresis_thresholds,
        "hysteresis_weights": config.hysteresis_weights,
    }
    for stem, model in models.items():
        for index, axis in enumerate("xy"):
            flat[f"{stem}_{axis}"] = (
                tuple(model[index]) if model is not None else _SPECS[f"{stem}_{axis}"].default
            )
    return {name: flat[name] for name in LAW_PARAMETERS}
