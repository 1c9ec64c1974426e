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
