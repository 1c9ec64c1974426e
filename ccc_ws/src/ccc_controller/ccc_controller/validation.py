# SPDX-License-Identifier: Apache-2.0
"""
Accept or reject controller parameters before they reach the control law.

Every ``validate_*`` function returns ``None`` when the values are acceptable, otherwise a one-line
reason saying what is wrong and what to do; the ROS node hands that reason back to ``ros2 param
set`` and keeps the old values. ``ccc_controller.law`` raises ``ValueError`` with the same reasons
when its dataclasses are built from bad values. This module imports neither the law nor the node's
parameter table (``ccc_controller.parameters`` checks flat node parameters with these).

Units (SI, docs/architecture.md): ``kp``, ``kd`` and ``ff_position_gain`` in V/m, ``ki`` and
``kci`` in V/(m s), ``ff_velocity_gain`` in V/(m/s), limits in V of amplifier *input*, time
constants in s.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from ccc_common.amplifier import (
    AMPLIFIER_GAIN_V_PER_V,
    AMPLIFIER_INPUT_MAX_V,
    AMPLIFIER_INPUT_MIN_V,
)
from ccc_controller.hysteresis import pi_model_problem
from ccc_controller.notch import notch_problem


def _per_axis_problem(
    name: str, unit: str, value: ArrayLike, *, allow_batch: bool, non_negative: bool
) -> str | None:
    try:
        array = np.asarray(value)
    except (TypeError, ValueError):
        return f"{name} must be numeric ({unit}) with shape (2,) or (B, 2); got {value!r}"
    if array.dtype.kind not in "iuf":
        return f"{name} must be numeric ({unit}); got {array.dtype} values {value!r}"
    shapes = "(2,) or (B, 2)" if allow_batch else "(2,)"
    if not (
        array.shape == (2,)
        or (allow_batch and array.ndim == 2 and array.shape[1] == 2 and array.shape[0] > 0)
    ):
        return f"{name} must have shape {shapes} (x, y per axis); got shape {array.shape}"
    if not np.isfinite(array).all():
        return f"{name} contains NaN or inf; give finite values in {unit}"
    if non_negative and (array < 0).any():
        return (
            f"{name} must be >= 0 ({unit}): the stage moves +x for +V, so a negative gain is a "
            "sign "
            f"error; got {array.tolist()}"
        )
    return None


def validate_gains(
    kp: ArrayLike, ki: ArrayLike, kd: ArrayLike, kci: ArrayLike = (0.0, 0.0)
) -> str | None:
    """
    Check the PI + cross-coupling gains of eq. (15).

    Finite, >= 0, shape (2,) or (B, 2), batch sizes equal.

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
    """
    Check the command limits (V of amplifier input, shape (2,)).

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
        return (
            f"u_min must be < u_max on each axis; got u_min = {lower.tolist()} V, "
            f"u_max = {upper.tolist()} V"
        )
    if (lower < AMPLIFIER_INPUT_MIN_V).any() or (upper > AMPLIFIER_INPUT_MAX_V).any():
        return (
            f"command limits {lower.tolist()}..{upper.tolist()} V leave the amplifier input range "
            f"{AMPLIFIER_INPUT_MIN_V}..{AMPLIFIER_INPUT_MAX_V} V "
            f"({AMPLIFIER_INPUT_MIN_V * AMPLIFIER_GAIN_V_PER_V:.0f}.."
            f"{AMPLIFIER_INPUT_MAX_V * AMPLIFIER_GAIN_V_PER_V:.0f} V on the piezo); narrow them"
        )
    return None


def validate_feedforward(velocity_gain: ArrayLike, position_gain: ArrayLike) -> str | None:
    """
    Check the static inverse-plant feed-forward gains: shape (2,), finite, >= 0.

    ``velocity_gain`` in V/(m/s), ``position_gain`` in V/m (``u_ff = position_gain P +
    velocity_gain dP/dt``).
    """
    for name, unit, value in (
        ("ff_velocity_gain", "V/(m/s)", velocity_gain),
        ("ff_position_gain", "V/m", position_gain),
    ):
        problem = _per_axis_problem(name, unit, value, allow_batch=False, non_negative=True)
        if problem is not None:
            return problem
    return None


def validate_tracking_time_constant(
    tracking_time_constant: float, dt: float | None = None
) -> str | None:
    """
    Check the back-calculation time constant ``Tt`` (s): finite and ``>= dt``.

    The discrete back-calculation removes the fraction ``dt / Tt`` of the saturation excess per
    sample; ``dt / Tt > 1`` over-corrects (the integrator overshoots the limit and rings).
    """
    if not math.isfinite(tracking_time_constant) or tracking_time_constant <= 0.0:
        return (
            f"tracking_time_constant must be a finite time > 0 s; got {tracking_time_constant!r}"
        )
    if dt is not None and tracking_time_constant < dt:
        return (
            f"tracking_time_constant = {tracking_time_constant!r} s is shorter than the sample "
            "period "
            f"dt = {dt!r} s; the back-calculation would over-correct, use >= dt (default 5 dt)"
        )
    return None


def validate_notches(
    frequency: ArrayLike, bandwidth: ArrayLike, depth: ArrayLike, dt: float
) -> str | None:
    """
    Check the command notches per axis: frequency Hz (0 = off), -3 dB bandwidth Hz, depth.

    Shape (2,), finite; for an axis whose frequency is not 0,

    """
    for name, unit, value in (
        ("notch_frequency", "Hz", frequency),
        ("notch_bandwidth", "Hz", bandwidth),
        ("notch_depth", "(linear gain)", depth),
    ):
        problem = _per_axis_problem(name, unit, value, allow_batch=False, non_negative=True)
        if problem is not None:
            return problem
    for axis, label in enumerate("xy"):
        centre = float(np.asarray(frequency)[axis])
        if centre == 0.0:
            continue
        problem = notch_problem(
            centre,
            float(np.asarray(bandwidth)[axis]),
            float(np.asarray(depth)[axis]),
            dt,
            name=f"notch_{label}",
        )
        if problem is not None:
            return problem
    return None


def validate_hysteresis(
    enabled: bool,
    thresholds: object,
    weights: object,
    position_gain: ArrayLike = (0.0, 0.0),
) -> str | None:
    """
    Check the inverse-hysteresis feed-forward: the forward PI model per axis, and no double feed.

    ``thresholds`` (V of amplifier input) and ``weights`` (m/V): per axis (x, y) a sequence each,
    checked by ``ccc_controller.hysteresis.pi_model_problem`` whenever given. With ``enabled`` they
    must be given and ``position_gain`` (V/m) must be 0: the inverse model replaces
    ``ff_position_gain * P``.
    """
    if not isinstance(enabled, bool):
        return f"hysteresis_feedforward must be a bool; got {enabled!r}"
    if (thresholds is None) != (weights is None):
        return "give hysteresis_thresholds and hysteresis_weights together"
    if thresholds is not None:
        try:
            pairs = list(zip(thresholds, weights, strict=True))  # type: ignore[call-overload]
        except (TypeError, ValueError):
            pairs = []
        if len(pairs) != 2:
            return (
                "hysteresis_thresholds and hysteresis_weights must hold one sequence per axis "
                "(x, y)"
            )
        for label, (axis_thresholds, axis_weights) in zip("xy", pairs):
            problem = pi_model_problem(axis_thresholds, axis_weights, name="hysteresis")
            if problem is not None:
                return problem.replace("_thresholds", f"_thresholds_{label}").replace(
                    "_weights", f"_weights_{label}"
                )
    if not enabled:
        return None
    if thresholds is None:
        return "hysteresis_feedforward needs hysteresis_thresholds and hysteresis_weights"
    if np.any(np.asarray(position_gain, dtype=np.float64) != 0.0):
        return (
            "hysteresis_feedforward replaces ff_position_gain * P (both on would feed the "
            f"position forward twice): set ff_position_gain_x/y to 0 (now "
            f"{np.asarray(position_gain).tolist()} V/m) or hysteresis_feedforward to false"
        )
    return None
