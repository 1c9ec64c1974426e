"""Accept or reject controller parameters before they reach the control law.

Every ``validate_*`` function returns ``None`` when the values are acceptable, otherwise a one-line
reason saying what is wrong and what to do; the ROS node hands that reason back to
``ros2 param set`` and keeps the old values. ``ccc_controller.law`` raises ``ValueError`` with the
same reasons when its dataclasses are built from bad values.

Units (SI, docs/architecture.md): ``kp``, ``kd`` and ``ff_position_gain`` in V/m, ``ki`` and ``kci`` in V/(m s),
``ff_velocity_gain`` in V/(m/s), limits in V of amplifier *input*, time constants in s.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from numbers import Real
from typing import TYPE_CHECKING, Final

import numpy as np
from numpy.typing import ArrayLike

from ccc_controller.contour import ESTIMATORS

if TYPE_CHECKING:
    from ccc_controller.law import ControllerConfig, Gains

AMPLIFIER_GAIN_V_PER_V: Final[float] = 100.0
"""SVR 1000-3 voltage gain: amplifier output (piezo) volts per volt of control input."""

AMPLIFIER_INPUT_MIN_V: Final[float] = -2.0
AMPLIFIER_INPUT_MAX_V: Final[float] = 10.0
"""Hard range of the amplifier's control input (V): -2..+10 V in, i.e. -200..+1000 V on the piezo at
100 V/V. The piezo stacks (PSt 1000) take -200 V at most in reverse, so no command limit may leave
this range; the default operating limits are the unipolar 0..10 V."""

ANTI_WINDUP_MODES: Final[tuple[str, ...]] = ("none", "conditional", "back_calculation")

GAIN_PARAMETERS: Final[tuple[str, ...]] = ("kp_x", "kp_y", "ki_x", "ki_y", "kd_x", "kd_y", "kci_x", "kci_y")
LIMIT_PARAMETERS: Final[tuple[str, ...]] = ("u_min_x", "u_min_y", "u_max_x", "u_max_y")
FEEDFORWARD_PARAMETERS: Final[tuple[str, ...]] = (
    "ff_velocity_gain_x",
    "ff_velocity_gain_y",
    "ff_position_gain_x",
    "ff_position_gain_y",
)
CONTROLLER_PARAMETERS: Final[tuple[str, ...]] = (
    *GAIN_PARAMETERS,
    "cross_coupling",
    "estimator",
    "anti_windup",
    "tracking_time_constant",
    *LIMIT_PARAMETERS,
    *FEEDFORWARD_PARAMETERS,
)
"""The node's flat parameter names, in the order they are declared and published."""


def _per_axis_problem(name: str, unit: str, value: ArrayLike, *, allow_batch: bool, non_negative: bool) -> str | None:
    try:
        array = np.asarray(value)
    except (TypeError, ValueError):
        return f"{name} must be numeric ({unit}) with shape (2,) or (B, 2); got {value!r}"
    if array.dtype.kind not in "iuf":
        return f"{name} must be numeric ({unit}); got {array.dtype} values {value!r}"
    shapes = "(2,) or (B, 2)" if allow_batch else "(2,)"
    if not (array.shape == (2,) or (allow_batch and array.ndim == 2 and array.shape[1] == 2 and array.shape[0] > 0)):
        return f"{name} must have shape {shapes} (x, y per axis); got shape {array.shape}"
    if not np.isfinite(array).all():
        return f"{name} contains NaN or inf; give finite values in {unit}"
    if non_negative and (array < 0).any():
        return (
            f"{name} must be >= 0 ({unit}): the stage moves +x for +V, so a negative gain is a sign "
            f"error; got {array.tolist()}"
        )
    return None


def validate_gains(kp: ArrayLike, ki: ArrayLike, kd: ArrayLike, kci: ArrayLike = (0.0, 0.0)) -> str | None:
    """Check the PI + cross-coupling gains of eq. (15): finite, >= 0, shape (2,) or (B, 2), batch sizes equal.

    ``kp`` in V/m, ``ki`` in V/(m s), ``kd`` (the cross-coupling gain) in V/m, ``kci`` (the
    cross-coupling integral gain, 0 = eq. (15) as printed) in V/(m s).
    """
    gains = (("kp", "V/m", kp), ("ki", "V/(m s)", ki), ("kd", "V/m", kd), ("kci", "V/(m s)", kci))
    for name, unit, value in gains:
        problem = _per_axis_problem(name, unit, value, allow_batch=True, non_negative=True)
        if problem is not None:
            return problem
    batch_sizes = {np.shape(value)[0] for _, _, value in gains if np.ndim(value) == 2}
    if len(batch_sizes) > 1:
        return (
            f"kp, ki, kd and kci are batched with different batch sizes {sorted(batch_sizes)}; "
            "give (B, 2) with one B"
        )
    return None


def validate_limits(u_min: ArrayLike, u_max: ArrayLike) -> str | None:
    """Check the command limits (V of amplifier input, shape (2,)).

    Finite, ``u_min < u_max`` per axis, and inside the amplifier's hard input range
    ``[AMPLIFIER_INPUT_MIN_V, AMPLIFIER_INPUT_MAX_V]`` = [-2, 10] V.
    """
    for name, value in (("u_min", u_min), ("u_max", u_max)):
        problem = _per_axis_problem(name, "V", value, allow_batch=False, non_negative=False)
        if problem is not None:
            return problem
    lower = np.asarray(u_min, dtype=np.float64)
    upper = np.asarray(u_max, dtype=np.float64)
    if not (lower < upper).all():
        return f"u_min must be < u_max on each axis; got u_min = {lower.tolist()} V, u_max = {upper.tolist()} V"
    if (lower < AMPLIFIER_INPUT_MIN_V).any() or (upper > AMPLIFIER_INPUT_MAX_V).any():
        return (
            f"command limits {lower.tolist()}..{upper.tolist()} V leave the amplifier input range "
            f"{AMPLIFIER_INPUT_MIN_V}..{AMPLIFIER_INPUT_MAX_V} V ({AMPLIFIER_INPUT_MIN_V * AMPLIFIER_GAIN_V_PER_V:.0f}.."
            f"{AMPLIFIER_INPUT_MAX_V * AMPLIFIER_GAIN_V_PER_V:.0f} V on the piezo); narrow them"
        )
    return None


def validate_feedforward(velocity_gain: ArrayLike, position_gain: ArrayLike) -> str | None:
    """Check the static inverse-plant feed-forward gains: shape (2,), finite, >= 0.

    ``velocity_gain`` in V/(m/s), ``position_gain`` in V/m (``u_ff = position_gain P + velocity_gain dP/dt``).
    """
    for name, unit, value in (
        ("ff_velocity_gain", "V/(m/s)", velocity_gain),
        ("ff_position_gain", "V/m", position_gain),
    ):
        problem = _per_axis_problem(name, unit, value, allow_batch=False, non_negative=True)
        if problem is not None:
            return problem
    return None


def validate_tracking_time_constant(tracking_time_constant: float, dt: float | None = None) -> str | None:
    """Check the back-calculation time constant ``Tt`` (s): finite and ``>= dt``.

    The discrete back-calculation removes the fraction ``dt / Tt`` of the saturation excess per
    sample; ``dt / Tt > 1`` over-corrects (the integrator overshoots the limit and rings).
    """
    if not math.isfinite(tracking_time_constant) or tracking_time_constant <= 0.0:
        return f"tracking_time_constant must be a finite time > 0 s; got {tracking_time_constant!r}"
    if dt is not None and tracking_time_constant < dt:
        return (
            f"tracking_time_constant = {tracking_time_constant!r} s is shorter than the sample period "
            f"dt = {dt!r} s; the back-calculation would over-correct, use >= dt (default 5 dt)"
        )
    return None


def _type_problem(params: Mapping[str, object]) -> str | None:
    missing = [name for name in CONTROLLER_PARAMETERS if name not in params]
    if missing:
        return f"missing controller parameters {missing}; declare all of {list(CONTROLLER_PARAMETERS)}"
    for name in CONTROLLER_PARAMETERS:
        value = params[name]
        if name == "cross_coupling":
            if not isinstance(value, bool):
                return f"cross_coupling must be a bool (true/false); got {type(value).__name__} {value!r}"
        elif name in ("estimator", "anti_windup"):
            choices = ESTIMATORS if name == "estimator" else ANTI_WINDUP_MODES
            if not isinstance(value, str) or value not in choices:
                return f"{name} must be one of {list(choices)}; got {value!r}"
        elif isinstance(value, bool) or not isinstance(value, Real):
            return f"{name} must be a number (int or float); got {type(value).__name__} {value!r}"
    return None


def _axis_pair(params: Mapping[str, object], stem: str) -> tuple[float, float]:
    return float(params[f"{stem}_x"]), float(params[f"{stem}_y"])  # type: ignore[arg-type]


def validate_controller_parameters(params: Mapping[str, object], dt: float | None = None) -> str | None:
    """Check the node's flat parameters (names in ``CONTROLLER_PARAMETERS``); return the reason or None.

    All controller names must be present (names outside ``CONTROLLER_PARAMETERS``, such as the node's
    own parameters, are ignored). Types: numbers for gains, limits, feed-forward and
    ``tracking_time_constant`` (an int is accepted for a float, a bool or a string is not), a bool for
    ``cross_coupling``, a string from ``ESTIMATORS`` / ``ANTI_WINDUP_MODES`` for ``estimator`` / ``anti_windup``.
    With ``dt`` (s) the tracking time constant is also checked against the sample period.
    """
    problem = _type_problem(params)
    if problem is not None:
        return problem
    problem = validate_gains(
        _axis_pair(params, "kp"), _axis_pair(params, "ki"), _axis_pair(params, "kd"), _axis_pair(params, "kci")
    )
    if problem is not None:
        return problem
    problem = validate_limits(_axis_pair(params, "u_min"), _axis_pair(params, "u_max"))
    if problem is not None:
        return problem
    problem = validate_feedforward(_axis_pair(params, "ff_velocity_gain"), _axis_pair(params, "ff_position_gain"))
    if problem is not None:
        return problem
    return validate_tracking_time_constant(float(params["tracking_time_constant"]), dt)  # type: ignore[arg-type]


def config_and_gains_from_parameters(params: Mapping[str, object], dt: float) -> tuple[ControllerConfig, Gains]:
    """Build the law's ``(ControllerConfig, Gains)`` from the node's flat parameters at sample period ``dt`` (s).

    Raises ``ValueError`` with the reason of ``validate_controller_parameters`` when they are rejected.
    ``u_initial`` is 0 V (amplifier off, the stage at rest) moved into ``[u_min, u_max]``.
    """
    # law imports this module's checks at import time, so the reverse import waits until a call.
    from ccc_controller.law import ControllerConfig, Gains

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
    """The node's flat parameters (``CONTROLLER_PARAMETERS``) of an unbatched ``config`` and ``gains``.

    Inverse of ``config_and_gains_from_parameters`` (for declaring defaults and publishing the
    configuration as JSON).
    """
    if gains.batch is not None:
        raise ValueError("flat node parameters hold one gain set; pass unbatched (2,) gains")
    per_axis = {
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
    for stem, values in per_axis.items():
        flat[f"{stem}_x"] = float(values[0])
        flat[f"{stem}_y"] = float(values[1])
    return {name: flat[name] for name in CONTROLLER_PARAMETERS}
