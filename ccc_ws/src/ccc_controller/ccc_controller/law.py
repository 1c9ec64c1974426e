# SPDX-License-Identifier: Apache-2.0
"""
Discrete PI + cross-coupling control law, eq. (15) of Jywe et al.

(2006), vectorised over gain sets.

Per axis ``i`` (x, y), with the axial error ``e = P - A`` (m) and the contour-error vector
``eps_vec`` (m, ``ccc_controller.contour``), eq. (15) with the cross-coupling compensator made a PI
on the contour error (the abstract: the cross-coupling controller "uses the PI controller to
compensate the contour error"; docs/controller.md, "Cross-coupling PI") reads

    V_i = (Kp_i + Ki_i / s) e_i + (Kd_i + Kci_i / s) eps_i          (V of amplifier input)

where ``Kd`` is the paper's *cross-coupling* gain (not a derivative gain); ``Kci = 0`` is eq. (15)
as printed. One sample ``k`` of period ``dt`` (docs/architecture.md: measure, compute, hold) is

    u_ff,k  = kpos * P_k + kvel * dP/dt_k                                   (static inverse plant,
    V) I_k     = I_{k-1} + dt * (ki * e_k + kci * eps_k)                        (backward Euler,
    one integrator) v_k     = u_ff,k + kp * e_k + I_k + kd * eps_k
    (unsaturated, V) u_k     = min(max(v_k, u_min), u_max)
    (amplifier input range) I_k    += dt / Tt * (u_k - v_k)             only for back-calculation
    anti-windup

The ``kd`` and ``kci`` terms exist only with ``cross_coupling``. The integrator holds the integral
of ``ki e + kci eps`` (V), not of ``e``, so a change of ``ki`` or ``kci`` acts on future errors
only (bumpless by construction); the other gains are made bumpless by ``set_gains`` /
``set_config`` (see there). Gains are per axis ``(2,)`` or batched ``(B, 2)`` (B gain sets
evaluated in one step, no Python loop over the batch). Units: ``kp``, ``kd``, ``kpos`` in V/m,
``ki``, ``kci`` in V/(m s), ``kvel`` in V/(m/s).

Two optional elements (``ControllerConfig``; both off by default, which runs the law above bit for
bit): a notch per axis on the feedback and the inverse-hysteresis feed-forward,

    x_k = kp e_k + kd eps_k + I_k,   v_k = u_ff,k + N[x]_k,   u_k = min(max(v_k, u_min), u_max)

with ``N`` the biquad of ``ccc_controller.notch`` (direct form II transposed) and, with
``hysteresis_feedforward``, ``u_ff,k = PI^-1[P]_k + kvel dP/dt_k`` (``ccc_controller.hysteresis``:
the inverse Prandtl-Ishlinskii model, play operators with state) instead of ``kpos P_k``. Why the
notch sits there: every feedback term (axial and cross-coupling) closes a loop through the same
flexure, so the notch takes the resonance out of all of them at once; the feed-forward is a smooth
inverse of the plant driven by the reference (no content at the resonance), and notching it would
only add the notch's phase lag to the bulk of the command; and the limits come after the notch so
that the command the DAC holds is what was limited, and the anti-windup sees ``v_k - u_k`` of the
filtered command (a notch after the limits could overshoot them, and its lag would hide the
saturation from the integrator).

One unbatched gain set runs a scalar fast path (Python floats, ``_scalar_terms`` and
``CrossCouplingController._step_scalar``) with the numpy path's operations in the numpy path's
order, so its results are bit-for-bit those of a controller built with ``batch=1``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from numbers import Real
import struct
from typing import Final, get_args, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ccc_common.amplifier import DEFAULT_COMMAND_MAX_V, DEFAULT_COMMAND_MIN_V
from ccc_controller.contour import (
    _UNIT_TANGENT_TOLERANCE,
    along_normal,
    check_unit_tangent,
    ContourError,
    ESTIMATORS,
    signed_contour_error,
)
from ccc_controller.hysteresis import (
    descending_offset,
    HYSTERESIS_INITIAL_STATES,
    inverse_parameters,
)
from ccc_controller.notch import Coefficients, IDENTITY, notch_coefficients
from ccc_controller.validation import (
    validate_feedforward,
    validate_gains,
    validate_hysteresis,
    validate_limits,
    validate_notches,
    validate_tracking_time_constant,
)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
AntiWindup = Literal["none", "conditional_integration", "back_calculation"]
#: control_toolbox's names for the anti-windup strategies.
ANTI_WINDUP_MODES: Final[tuple[str, ...]] = get_args(AntiWindup)

DEFAULT_TRACKING_TIME_CONSTANT_SAMPLES: Final[float] = 5.0
"""Default back-calculation time constant ``Tt = 5 dt``.

The discrete back-calculation removes the fraction ``dt / Tt`` of the saturation excess ``v - u``
per sample, so with a constant drive the excess decays as ``(1 - dt/Tt)^k``. ``dt/Tt = 1`` is
deadbeat (the integrator is reset in one sample, which lets one noisy sample at the limit reset
it), ``> 1`` overshoots. ``Tt = 5 dt`` unwinds with a 5-sample time constant (5 ms at 1 kHz) while
averaging the excess over several samples, and stays below the integral time ``Ti = kp / ki``
(Astrom & Hagglund: ``Tt`` below ``Ti``, else the integrator unwinds slower than it winds) for
every ``Ti`` longer than 5 samples; a shorter ``Ti`` would make the discrete PI ring by itself.
"""


def _read_only(value: ArrayLike) -> FloatArray:
    array = np.array(value, dtype=np.float64)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Gains:
    """
    Gains of eq. (15) per axis, shape ``(2,)`` or batched ``(B, 2)``.

    Stored as read-only float arrays.

    ``kp`` V/m (proportional on ``e``), ``ki`` V/(m s) (integral of ``e``), ``kd`` V/m: the paper's
    cross-coupling gain on ``eps_vec``; ``kci`` V/(m s): the cross-coupling integral gain (integral
    of ``eps_vec``), default 0 = eq. (15) as printed. Finite and >= 0 (``ValueError`` otherwise).
    """

    kp: ArrayLike
    ki: ArrayLike
    kd: ArrayLike
    kci: ArrayLike = (0.0, 0.0)

    def __post_init__(self) -> None:
        problem = validate_gains(self.kp, self.ki, self.kd, self.kci)
        if problem is not None:
            raise ValueError(problem)
        for name in ("kp", "ki", "kd", "kci"):
            object.__setattr__(self, name, _read_only(getattr(self, name)))

    @property
    def batch(self) -> int | None:
        """Number of gain sets when any gain is batched ``(B, 2)``, else None."""
        for gain in (self.kp, self.ki, self.kd, self.kci):
            if np.ndim(gain) == 2:
                return int(np.shape(gain)[0])
        return None


@dataclass(frozen=True, eq=False)
class ControllerConfig:
    """
    Everything of the law except the gains.

    Per-axis fields are stored as read-only ``(2,)`` arrays.

    ``dt`` s (> 0): sample period, fixed for a run. ``cross_coupling``: False drops the ``kd`` and
    ``kci`` terms (PI alone). ``estimator``: one of ``contour.ESTIMATORS``. ``u_min``, ``u_max`` V:
    command limits inside the amplifier input range (``ccc_common.amplifier``). ``anti_windup``:
    ``"none"``, ``"conditional_integration"`` (no integration while saturated and the integral
    would push further out) or ``"back_calculation"`` (Astrom & Hagglund, time constant
    ``tracking_time_constant`` s, default ``DEFAULT_TRACKING_TIME_CONSTANT_SAMPLES * dt``).
    ``ff_velocity_gain`` V/(m/s) and ``ff_position_gain`` V/m: ``u_ff = ff_position_gain * P +
    ff_velocity_gain * dP/dt``. ``u_initial`` V: the output at start, with the stage at rest (see
    ``CrossCouplingController.reset``).

    ``notch_frequency`` Hz (0 = off), ``notch_bandwidth`` Hz (-3 dB width), ``notch_depth``
    (linear gain at the centre, 0 = full notch), per axis: the biquad of ``ccc_controller.notch``
    on the feedback command (see ``CrossCouplingController``). ``hysteresis_feedforward``: the
    position feed-forward is the inverse Prandtl-Ishlinskii model ``PI^-1[P]`` of the forward model
    ``hysteresis_thresholds`` (V of amplifier input, per axis a sequence, ascending, first 0) and
    ``hysteresis_weights`` (m/V), instead of ``ff_position_gain * P`` (which must then be 0: both
    would feed the position forward twice); ``ff_velocity_gain`` still adds.
    ``hysteresis_initial_state``: where the inverse's play operators start, at ``reset()`` and when
    the model is switched on or changed (``ccc_controller.hysteresis``, module docstring):
    ``"descending"`` (the stack after a full 0..V..0 cycle, ``ccc_sim``'s reset state: the inverse
    runs on ``P + C``, ``C = sum_i w_i r_i`` m, its operators on their upper edges ``z'_j = P_0 +
    C + r'_j``) or ``"virgin"`` (all operators at rest at the first reference, ``z'_j = P_0``).

    ``tracking_time_constant=None`` resolves to the default at construction and the field then
    holds that number, so ``dataclasses.replace(config, dt=...)`` keeps it (and rejects it if below
    the new dt).
    """

    dt: float
    cross_coupling: bool = True
    estimator: str = "linear"
    u_min: ArrayLike = (DEFAULT_COMMAND_MIN_V, DEFAULT_COMMAND_MIN_V)
    u_max: ArrayLike = (DEFAULT_COMMAND_MAX_V, DEFAULT_COMMAND_MAX_V)
    anti_windup: AntiWindup = "back_calculation"
    tracking_time_constant: float | None = None
    ff_velocity_gain: ArrayLike = (0.0, 0.0)
    ff_position_gain: ArrayLike = (0.0, 0.0)
    u_initial: ArrayLike = (0.0, 0.0)
    notch_frequency: ArrayLike = (0.0, 0.0)
    notch_bandwidth: ArrayLike = (100.0, 100.0)
    notch_depth: ArrayLike = (0.0, 0.0)
    hysteresis_feedforward: bool = False
    hysteresis_thresholds: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    hysteresis_weights: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    hysteresis_initial_state: str = "descending"

    def __post_init__(self) -> None:
        if (
            isinstance(self.dt, bool)
            or not isinstance(self.dt, Real)
            or not math.isfinite(self.dt)
            or self.dt <= 0
        ):
            raise ValueError(f"dt must be a finite sample period > 0 s; got {self.dt!r}")
        if not isinstance(self.cross_coupling, bool):
            raise ValueError(f"cross_coupling must be a bool; got {self.cross_coupling!r}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"unknown estimator {self.estimator!r}; choose one of {ESTIMATORS}")
        if self.hysteresis_initial_state not in HYSTERESIS_INITIAL_STATES:
            raise ValueError(
                f"unknown hysteresis_initial_state {self.hysteresis_initial_state!r}; choose one "
                f"of {HYSTERESIS_INITIAL_STATES}"
            )
        if self.anti_windup not in ANTI_WINDUP_MODES:
            raise ValueError(
                f"unknown anti_windup {self.anti_windup!r}; choose one of {ANTI_WINDUP_MODES}"
            )
        if self.tracking_time_constant is None:
            object.__setattr__(
                self,
                "tracking_time_constant",
                DEFAULT_TRACKING_TIME_CONSTANT_SAMPLES * float(self.dt),
            )
        elif isinstance(self.tracking_time_constant, bool) or not isinstance(
            self.tracking_time_constant, Real
        ):
            raise ValueError(
                "tracking_time_constant must be a number in s; got "
                f"{self.tracking_time_constant!r}"
            )
        tracking_time_constant = float(self.tracking_time_constant)  # type: ignore[arg-type]
        problem = (
            validate_tracking_time_constant(tracking_time_constant, float(self.dt))
            or validate_limits(self.u_min, self.u_max)
            or validate_feedforward(self.ff_velocity_gain, self.ff_position_gain)
            or validate_notches(
                self.notch_frequency, self.notch_bandwidth, self.notch_depth, float(self.dt)
            )
            or validate_hysteresis(
                self.hysteresis_feedforward,
                self.hysteresis_thresholds,
                self.hysteresis_weights,
                self.ff_position_gain,
            )
        )
        if problem is not None:
            raise ValueError(problem)
        for name in ("hysteresis_thresholds", "hysteresis_weights"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(
                    self, name, tuple(tuple(float(item) for item in axis) for axis in value)
                )
        object.__setattr__(self, "dt", float(self.dt))
        object.__setattr__(self, "tracking_time_constant", tracking_time_constant)
        for name in (
            "u_min",
            "u_max",
            "ff_velocity_gain",
            "ff_position_gain",
            "notch_frequency",
            "notch_bandwidth",
            "notch_depth",
        ):
            object.__setattr__(self, name, _read_only(getattr(self, name)))
        u_initial = _read_only(self.u_initial)
        _check_initial_output(u_initial, (2,), self.u_min, self.u_max)  # type: ignore[arg-type]
        object.__setattr__(self, "u_initial", u_initial)

    @property
    def has_feedforward(self) -> bool:
        """True when any feed-forward gain is non-zero or the hysteresis feed-forward is on."""
        return bool(
            self.hysteresis_feedforward
            or np.any(self.ff_velocity_gain)
            or np.any(self.ff_position_gain)
        )

    @property
    def notches(self) -> tuple[Coefficients, Coefficients] | None:
        """Per axis the notch biquad (``IDENTITY`` where off), None when both are off."""
        frequency = self.notch_frequency
        if not np.any(frequency):
            return None
        bandwidth, depth = self.notch_bandwidth, self.notch_depth  # type: ignore[misc]
        return tuple(  # type: ignore[return-value]
            notch_coefficients(
                float(frequency[axis]),  # type: ignore[index]
                float(bandwidth[axis]),  # type: ignore[index]
                float(depth[axis]),  # type: ignore[index]
                self.dt,
            )
            if frequency[axis] != 0.0  # type: ignore[index]
            else IDENTITY
            for axis in (0, 1)
        )

    @property
    def inverse_hysteresis(self) -> tuple[_InverseModel, _InverseModel] | None:
        """
        Per axis ``(r', w', C)`` of the inverse PI model (floats), None unless it is on.

        ``C`` (m) is the input offset of the descending start, None for the virgin start.
        """
        if not self.hysteresis_feedforward:
            return None
        descending = self.hysteresis_initial_state == "descending"
        return tuple(  # type: ignore[return-value]
            _inverse_model(thresholds, weights, descending)
            for thresholds, weights in zip(
                self.hysteresis_thresholds, self.hysteresis_weights  # type: ignore[arg-type]
            )
        )


_InverseModel = tuple[tuple[float, ...], tuple[float, ...], float | None]


def _inverse_model(
    thresholds: tuple[float, ...], weights: tuple[float, ...], descending: bool
) -> _InverseModel:
    inverse_thresholds, inverse_weights = inverse_parameters(thresholds, weights)
    offset = descending_offset(thresholds, weights) if descending else None
    return tuple(inverse_thresholds.tolist()), tuple(inverse_weights.tolist()), offset


def _check_initial_output(
    u_initial: FloatArray, shape: tuple[int, ...], u_min: FloatArray, u_max: FloatArray
) -> None:
    if u_initial.shape not in ((2,), shape):
        raise ValueError(f"u_initial must have shape (2,) or {shape}; got {u_initial.shape}")
    if not np.isfinite(u_initial).all():
        raise ValueError("u_initial contains NaN or inf; give the output at start in V")
    if (u_initial < u_min).any() or (u_initial > u_max).any():
        raise ValueError(
            f"u_initial must lie within the command limits {u_min.tolist()}..{u_max.tolist()} V; "
            f"got {u_initial.tolist()}"
        )


@dataclass(frozen=True, eq=False)
class ControlOutput:
    """
    Result of one step; shapes ``(2,)`` (unbatched) or ``(B, 2)``; the arrays are read-only.

    ``command`` V: saturated amplifier input to hold for the next period. ``unsaturated`` V:
    ``v_k`` before the limits. ``error`` m: ``e = P - A``. ``contour``: the estimated contour error
    (m). ``saturated``: per axis, True where ``command != unsaturated``.
    """

    command: FloatArray
    unsaturated: FloatArray
    error: FloatArray
    contour: ContourError
    saturated: BoolArray


@dataclass(frozen=True, eq=False)
class ControllerState:
    """
    Diagnostic snapshot.

    ``integrator`` V (shape of the command), ``samples`` stepped since the last reset.
    """

    integrator: FloatArray
    samples: int


@dataclass(frozen=True, eq=False)
class _Sample:
    """The inputs of the last accepted step, kept to evaluate the terms again after a change."""

    reference: FloatArray
    reference_velocity: FloatArray
    tangent: FloatArray
    curvature: FloatArray
    error: FloatArray


@dataclass(frozen=True, eq=False)
class _Coefficients:
    """
    Gains and limits repeated to the full ``(B, 2)`` batch shape.

    numpy broadcasting a ``(2,)`` operand over ``(B, 2)`` runs its inner loop over the axis of
    length 2, about 10x slower than an elementwise product of two contiguous ``(B, 2)`` arrays;
    repeating the per-axis values once per change keeps ``step()`` at a few microseconds per
    operation.
    """

    kp: FloatArray
    kd: FloatArray | None
    ki_dt: FloatArray
    kci_dt: FloatArray | None
    u_min: FloatArray
    u_max: FloatArray
    ff_position_gain: FloatArray | None
    ff_velocity_gain: FloatArray | None
    # (b0, b1, b2, a1, a2), each (B, 2); None when no axis has a notch
    notch: tuple[FloatArray, ...] | None = None
    # per axis (r', w', C) of the inverse PI model; None unless the hysteresis feed-forward is on
    hysteresis: tuple[_InverseModel, _InverseModel] | None = None


def _full(value: FloatArray, shape: tuple[int, int]) -> FloatArray:
    """``value`` of shape ``(2,)`` or ``shape`` as a C-contiguous array of ``shape``."""
    if value.shape == shape:
        return value
    return np.repeat(value.reshape(1, 2), shape[0], axis=0)


def _coefficients(config: ControllerConfig, gains: Gains, shape: tuple[int, int]) -> _Coefficients:
    ki_dt = np.asarray(gains.ki) * config.dt
    # None (not zeros) when the kci term is absent, so kci = 0 runs exactly the old law at the old
    # cost.
    integrates_contour = config.cross_coupling and bool(np.any(gains.kci))
    return _Coefficients(
        kp=_full(np.asarray(gains.kp), shape),
        kd=_full(np.asarray(gains.kd), shape) if config.cross_coupling else None,
        ki_dt=_full(ki_dt, shape),
        kci_dt=_full(np.asarray(gains.kci) * config.dt, shape) if integrates_contour else None,
        u_min=_full(np.asarray(config.u_min), shape),
        u_max=_full(np.asarray(config.u_max), shape),
        ff_position_gain=_full(np.asarray(config.ff_position_gain), shape)
        if config.has_feedforward
        else None,
        ff_velocity_gain=_full(np.asarray(config.ff_velocity_gain), shape)
        if config.has_feedforward
        else None,
        notch=_notch_arrays(config.notches, shape),
        hysteresis=config.inverse_hysteresis,
    )


def _notch_arrays(
    notches: tuple[Coefficients, Coefficients] | None, shape: tuple[int, int]
) -> tuple[FloatArray, ...] | None:
    if notches is None:
        return None
    per_axis = np.array(notches, dtype=np.float64).T  # (5, 2): coefficient, axis
    return tuple(_full(row.copy(), shape) for row in per_axis)


def _law_terms(
    estimator: str,
    coefficients: _Coefficients,
    sample: _Sample,
    hysteresis: FloatArray | None = None,
) -> tuple[FloatArray, ContourError, FloatArray | None]:
    """
    Non-integral feedback ``kp e + kd eps`` (V; the kd term only with cross-coupling).

    Also returns the contour error and ``u_ff = kpos P + kvel dP/dt`` (None without
    feed-forward); with the hysteresis feed-forward ``u_ff = PI^-1[P] + kvel dP/dt``, the inverse
    model's output ``hysteresis`` (V, ``(B, 2)``) given by the caller (it has state).
    """
    error = sample.error
    tangent = sample.tangent
    signed = signed_contour_error(
        estimator, error[:, 0], error[:, 1], tangent[..., 0], tangent[..., 1], sample.curvature
    )
    contour = ContourError(vector=along_normal(signed, tangent), signed=signed)
    terms = coefficients.kp * error
    if coefficients.kd is not None:
        terms += coefficients.kd * contour.vector
    feedforward = None
    if coefficients.ff_position_gain is not None and coefficients.ff_velocity_gain is not None:
        shape = coefficients.kp.shape
        reference_velocity = _full(sample.reference_velocity, shape)  # type: ignore[arg-type]
        if hysteresis is not None:
            feedforward = hysteresis + coefficients.ff_velocity_gain * reference_velocity
        else:
            reference = _full(sample.reference, shape)  # type: ignore[arg-type]
            feedforward = (
                coefficients.ff_position_gain * reference
                + coefficients.ff_velocity_gain * reference_velocity
            )
    return terms, contour, feedforward


def _with_feedforward(feedback: FloatArray, feedforward: FloatArray | None) -> FloatArray:
    """``T = (kp e + kd eps) + u_ff`` (V): the non-integral part of ``v_k`` without a notch."""
    return feedback if feedforward is None else feedback + feedforward


_Pair = tuple[float, float]
_FLOAT64 = np.dtype(np.float64)
_ROW_SHAPE = (1, 2)
# the numpy path's acceptance bound for ||t|^2 - 1| (contour.check_unit_tangent)
_TANGENT_BOUND: Final[float] = 2.0 * _UNIT_TANGENT_TOLERANCE


@dataclass(frozen=True, eq=False)
class _ScalarCoefficients:
    """``_Coefficients`` of an unbatched controller as (x, y) Python floats; None where absent."""

    kp: _Pair
    kd: _Pair | None
    ki_dt: _Pair
    kci_dt: _Pair | None
    u_min: _Pair
    u_max: _Pair
    ff_position_gain: _Pair | None
    ff_velocity_gain: _Pair | None
    back_calculation: float | None  # dt / Tt, None unless anti_windup is back_calculation
    conditional: bool  # anti_windup == "conditional_integration"
    notch: tuple[Coefficients, Coefficients] | None = None
    hysteresis: tuple[_InverseModel, _InverseModel] | None = None


def _scalar_coefficients(
    config: ControllerConfig, coefficients: _Coefficients
) -> _ScalarCoefficients:
    """Row 0 of the ``(1, 2)`` coefficients: the very numbers the numpy path multiplies with."""

    def pair(value: FloatArray | None) -> _Pair | None:
        if value is None:
            return None
        x, y = value[0].tolist()
        return x, y

    return _ScalarCoefficients(
        kp=pair(coefficients.kp),  # type: ignore[arg-type]
        kd=pair(coefficients.kd),
        ki_dt=pair(coefficients.ki_dt),  # type: ignore[arg-type]
        kci_dt=pair(coefficients.kci_dt),
        u_min=pair(coefficients.u_min),  # type: ignore[arg-type]
        u_max=pair(coefficients.u_max),  # type: ignore[arg-type]
        ff_position_gain=pair(coefficients.ff_position_gain),
        ff_velocity_gain=pair(coefficients.ff_velocity_gain),
        # the numpy path divides the same two floats at every step
        back_calculation=config.dt / config.tracking_time_constant  # type: ignore[operator]
        if config.anti_windup == "back_calculation"
        else None,
        conditional=config.anti_windup == "conditional_integration",
        notch=None
        if coefficients.notch is None
        else tuple(  # type: ignore[arg-type]
            tuple(float(row[0, axis]) for row in coefficients.notch) for axis in (0, 1)
        ),
        hysteresis=coefficients.hysteresis,
    )


def _scalar_signed(
    estimator: str, ex: float, ey: float, tx: float, ty: float, kappa: float
) -> float:
    """
    ``contour.signed_contour_error`` on floats, operation for operation (m).

    With ``e_n = e_y t_x - e_x t_y``: linear ``eps_n = e_n`` (eqs. 13-14); circle ``eps_n = q / (1
    + sqrt(max(1 + kappa q, 0)))``, ``q = 2 e_n + kappa |e|^2`` (eq. 1); curvature ``eps_n = e_n +
    (kappa / 2) e_t^2``, ``e_t = e_x t_x + e_y t_y``.
    """
    normal = ey * tx - ex * ty
    if estimator == "linear":
        return normal
    if estimator == "circle":
        numerator = 2.0 * normal + kappa * (ex * ex + ey * ey)
        centre_distance_squared = 1.0 + kappa * numerator
        if centre_distance_squared < 0.0:  # as np.maximum(., 0.0), which keeps a NaN
            centre_distance_squared = 0.0
        return numerator / (1.0 + math.sqrt(centre_distance_squared))
    along = ex * tx + ey * ty
    return normal + (0.5 * kappa) * (along * along)


def _scalar_terms(
    estimator: str,
    coefficients: _ScalarCoefficients,
    sample: tuple[float, ...],
    hysteresis: _Pair | None = None,
) -> tuple[float, float, float, float, float, _Pair | None]:
    """
    ``_law_terms`` on floats: the feedback ``kp e + kd eps_vec`` (V), in the numpy path's order.

    Returns ``(F_x, F_y, eps_n, eps_x, eps_y, u_ff)`` with ``eps_vec = eps_n (-t_y, t_x)`` (m) and
    ``u_ff = kpos P + kvel dP/dt`` (V; None without feed-forward; ``PI^-1[P] + kvel dP/dt`` with
    the inverse model's output ``hysteresis``). ``sample`` is ``(P_x, P_y, dP_x/dt, dP_y/dt, t_x,
    t_y, kappa, e_x, e_y)``.
    """
    rx, ry, vx, vy, tx, ty, kappa, ex, ey = sample
    signed = _scalar_signed(estimator, ex, ey, tx, ty, kappa)
    vector_x = -(signed * ty)
    vector_y = signed * tx
    kp_x, kp_y = coefficients.kp
    term_x = kp_x * ex
    term_y = kp_y * ey
    if coefficients.kd is not None:
        kd_x, kd_y = coefficients.kd
        term_x += kd_x * vector_x
        term_y += kd_y * vector_y
    feedforward = None
    if coefficients.ff_position_gain is not None and coefficients.ff_velocity_gain is not None:
        kvel_x, kvel_y = coefficients.ff_velocity_gain
        if hysteresis is not None:
            feedforward = (hysteresis[0] + kvel_x * vx, hysteresis[1] + kvel_y * vy)
        else:
            kpos_x, kpos_y = coefficients.ff_position_gain
            feedforward = (kpos_x * rx + kvel_x * vx, kpos_y * ry + kvel_y * vy)
    return term_x, term_y, signed, vector_x, vector_y, feedforward


def _limited(value: float, low: float, high: float) -> float:
    """``np.minimum(np.maximum(value, low), high)``: the limit on a tie, NaN passes (V)."""
    value = low if low >= value else value
    return high if high <= value else value


def _finite_floats(
    reference: object, velocity: object, tangent: object, curvature: object, measured: object
) -> tuple[float, ...] | None:
    """
    The nine input numbers as floats, or None unless all are the common, finite case.

    That case is float64 arrays of shape (2,) (the measured position also (1, 2), a stage's
    reading) and a Python or numpy float curvature: what the offline experiment and the node pass.
    Anything else (lists, other dtypes or shapes, NaN) goes through the numpy validation, which
    raises the documented errors.
    """
    ndarray = np.ndarray
    if not (
        type(reference) is ndarray
        and type(velocity) is ndarray
        and type(tangent) is ndarray
        and type(measured) is ndarray
        and (type(curvature) is float or type(curvature) is np.float64)
        and reference.dtype is _FLOAT64  # type: ignore[attr-defined]
        and velocity.dtype is _FLOAT64  # type: ignore[attr-defined]
        and tangent.dtype is _FLOAT64  # type: ignore[attr-defined]
        and measured.dtype is _FLOAT64  # type: ignore[attr-defined]
    ):
        return None
    if measured.shape == _ROW_SHAPE:  # type: ignore[attr-defined]
        measured = measured[0]  # type: ignore[index]
    isfinite = math.isfinite
    try:  # unpacking the lists checks the shape: anything but (2,) raises here
        rx, ry = reference.tolist()  # type: ignore[attr-defined]
        vx, vy = velocity.tolist()  # type: ignore[attr-defined]
        tx, ty = tangent.tolist()  # type: ignore[attr-defined]
        mx, my = measured.tolist()  # type: ignore[attr-defined]
        kappa = float(curvature)  # type: ignore[arg-type]
        # a NaN or an infinity makes the sum non-finite; so may an overflow of finite inputs,
        # which then takes the numpy validation: the same results, only slower
        finite = isfinite(rx + ry + vx + vy + tx + ty + kappa + mx + my)
    except (TypeError, ValueError):
        return None
    return (rx, ry, vx, vy, tx, ty, kappa, mx, my) if finite else None


_PlayState = list[list[FloatArray]]
_ScalarPlayState = list[list[float]]


def _hysteresis_step(
    models: tuple[_InverseModel, _InverseModel],
    state: _PlayState | None,
    reference: FloatArray,
) -> tuple[FloatArray, _PlayState]:
    """
    ``PI^-1[y]`` (V) of the ``(B, 2)`` reference ``P`` (m) and the advanced play states.

    Per axis ``y = P`` (virgin start, ``C`` None) or ``y = P + C`` (descending start, ``C = sum_i
    w_i r_i`` m), then operator after operator: ``z'_j = max(y - r'_j, min(y + r'_j, z'_j))``
    (written as the scalar path's two comparisons), ``u = (0 + w'_0 z'_0) + w'_1 z'_1 + ...``.
    ``state`` None: every operator at rest at ``y`` (virgin, ``hysteresis.PlayOperators.settle``)
    or on its upper edge ``z'_j = y + r'_j`` (descending, ``PlayOperators.descend``). Stepping
    twice with the same ``P`` changes nothing, so this also reads the present output.
    """
    output = np.empty(reference.shape)
    advanced: _PlayState = []
    for axis, (thresholds, weights, offset) in enumerate(models):
        position = reference[:, axis] if offset is None else reference[:, axis] + offset
        if state is not None:
            plays = state[axis]
        elif offset is None:
            plays = [position] * len(thresholds)
        else:
            plays = [position + threshold for threshold in thresholds]
        total = np.zeros(reference.shape[0])
        new_plays = []
        for threshold, weight, play in zip(thresholds, weights, plays):
            high = position + threshold
            low = position - threshold
            play = np.where(play > high, high, play)
            play = np.where(play < low, low, play)
            new_plays.append(play)
            total += weight * play
        output[:, axis] = total
        advanced.append(new_plays)
    return output, advanced


def _scalar_hysteresis_step(
    models: tuple[_InverseModel, _InverseModel],
    state: _ScalarPlayState | None,
    position_x: float,
    position_y: float,
) -> tuple[_Pair, _ScalarPlayState]:
    """``_hysteresis_step`` on floats, operation for operation."""
    outputs = []
    advanced: _ScalarPlayState = []
    for axis, (thresholds, weights, offset) in enumerate(models):
        position = position_x if axis == 0 else position_y
        if offset is not None:
            position = position + offset
        if state is not None:
            plays = state[axis]
        elif offset is None:
            plays = [position] * len(thresholds)
        else:
            plays = [position + threshold for threshold in thresholds]
        total = 0.0
        new_plays = []
        for threshold, weight, play in zip(thresholds, weights, plays):
            high = position + threshold
            low = position - threshold
            play = high if play > high else play
            play = low if play < low else play
            new_plays.append(play)
            total += weight * play
        outputs.append(total)
        advanced.append(new_plays)
    return (outputs[0], outputs[1]), advanced


_new_instance = object.__new__
_set_attribute = object.__setattr__


class _OutputSlots:
    """
    Fresh read-only output arrays for the scalar path, cut from preallocated blocks.

    ``np.array`` + ``setflags`` cost ~0.5 us per array, 3 us for the six of a step, more than the
    whole law; a row view of a read-only block costs ~0.06 us. Each row is written once (one
    ``struct.pack_into``) and never again: a spent block is replaced and lives on only while
    outputs view it, so an output a caller keeps never changes. The arrays are the numpy path's:
    float64 ``(2,)`` (the contour's ``signed`` ``()``), bool ``(2,)``, C-contiguous, read-only.
    """

    ROWS: Final[int] = 256
    # per row: command, unsaturated, error, contour vector (x, y each), signed contour error
    _NUMBERS: Final = struct.Struct("<9d")

    def __init__(self) -> None:
        self._next = self.ROWS
        # ``saturated`` has four possible values: one shared read-only array each, indexed
        # x + 2 y (nothing can write to them, so sharing changes nothing a caller can see)
        self._flag_pairs = []
        for index in range(4):
            pair = np.array([bool(index & 1), bool(index & 2)])
            pair.setflags(write=False)
            self._flag_pairs.append(pair)

    def _refill(self) -> None:
        numbers = np.zeros((self.ROWS, 9), dtype="<f8")
        self._number_bytes = memoryview(numbers).cast("B")
        numbers = numbers.view()
        numbers.setflags(write=False)
        # the row views made here in one C loop each: indexing a block per step costs ~0.1 us a
        # view, a list lookup ~0.02
        self._command = list(numbers[:, 0:2])
        self._unsaturated = list(numbers[:, 2:4])
        self._error = list(numbers[:, 4:6])
        self._vector = list(numbers[:, 6:8])
        self._signed = numbers[:, 8]
        self._next = 0

    def output(
        self,
        command_x: float,
        command_y: float,
        unsaturated_x: float,
        unsaturated_y: float,
        error_x: float,
        error_y: float,
        vector_x: float,
        vector_y: float,
        signed: float,
        saturated_x: bool,
        saturated_y: bool,
    ) -> ControlOutput:
        """``ControlOutput`` of these values (V, V, m, m, m; bool)."""
        if self._next == self.ROWS:
            self._refill()
        row = self._next
        self._next = row + 1
        self._NUMBERS.pack_into(
            self._number_bytes,
            72 * row,
            command_x,
            command_y,
            unsaturated_x,
            unsaturated_y,
            error_x,
            error_y,
            vector_x,
            vector_y,
            signed,
        )
        # The generated __init__ of a frozen dataclass sets each field through
        # object.__setattr__ (~0.1 us a field, 1.4 us for these two objects); neither class has a
        # __post_init__, so filling the instance dictionary builds the same objects in a third of
        # the time.
        contour = _new_instance(ContourError)
        _set_attribute(
            contour, "__dict__", {"vector": self._vector[row], "signed": self._signed[row, ...]}
        )
        output = _new_instance(ControlOutput)
        _set_attribute(
            output,
            "__dict__",
            {
                "command": self._command[row],
                "unsaturated": self._unsaturated[row],
                "error": self._error[row],
                "contour": contour,
                "saturated": self._flag_pairs[saturated_x + 2 * saturated_y],
            },
        )
        return output


class CrossCouplingController:
    """
    Eq. (15) in discrete time, for one gain set or a batch of B of them.

    One gain set (``batch=None``) works on arrays ``(2,)``, B of them on arrays ``(B, 2)``.

    ``batch`` defaults to the gains' batch size; unbatched gains with ``batch=B`` run B copies of
    one gain set (e.g. B different plants). See the module docstring for the discretisation.

    The unbatched controller steps in Python floats (``_step_scalar``, ~4 us against ~37 us for
    numpy on ``(1, 2)`` arrays) with the same results bit for bit as ``batch=1``, which runs the
    numpy path; both return the same types, shapes and dtypes (read-only arrays).
    """

    def __init__(self, config: ControllerConfig, gains: Gains, batch: int | None = None) -> None:
        if batch is not None and (
            isinstance(batch, bool) or not isinstance(batch, int) or batch < 1
        ):
            raise ValueError(f"batch must be a positive int or None; got {batch!r}")
        self._unbatched = batch is None and gains.batch is None
        size = batch if batch is not None else gains.batch
        self._batch: int = 1 if self._unbatched else size  # type: ignore[assignment]
        self._shape: tuple[int, int] = (self._batch, 2)
        self._check_gains_batch(gains)
        self._config = config
        self._gains = gains
        self._coefficients = _coefficients(config, gains, self._shape)
        self._scalar = (
            _scalar_coefficients(config, self._coefficients) if self._unbatched else None
        )
        self._outputs = _OutputSlots()
        if self._unbatched:  # one call less per sample (~0.15 us of a 5 us step)
            self.step = self._step_scalar  # type: ignore[method-assign]
        # the integrator I_k (V): an array for a batch, two floats for the scalar path
        self._integrator: FloatArray = np.zeros(self._shape)
        self._integrator_x = self._integrator_y = 0.0
        self._last: _Sample | tuple[float, ...] | None = None
        self._awaiting_first_sample = True
        self._samples = 0
        # notch state (s1, s2) and the inverse-hysteresis play operators; None = settle at the
        # next sample (arrays for a batch, floats for the scalar path: [s1_x, s2_x, s1_y, s2_y])
        self._notch_state: tuple[FloatArray, FloatArray] | None = None
        self._notch_scalar: list[float] | None = None
        self._hysteresis_state: _PlayState | None = None
        self._hysteresis_scalar: _ScalarPlayState | None = None
        self.reset()

    @property
    def config(self) -> ControllerConfig:
        return self._config

    @property
    def gains(self) -> Gains:
        return self._gains

    @property
    def batch(self) -> int | None:
        """B for a batched controller, None for a single one."""
        return None if self._unbatched else self._batch

    @property
    def state(self) -> ControllerState:
        """The integrator ``I_k`` (V, copy) and the number of samples since the last reset."""
        if self._unbatched:
            integrator = np.array([self._integrator_x, self._integrator_y])
        else:
            integrator = self._integrator.copy()
        return ControllerState(integrator=integrator, samples=self._samples)

    def _check_gains_batch(self, gains: Gains) -> None:
        if self._unbatched and gains.batch is not None:
            raise ValueError(
                "this controller is unbatched; give (2,) gains or build a batched controller"
            )
        if gains.batch is not None and gains.batch != self._batch:
            raise ValueError(
                f"gains are batched for B = {gains.batch} but the controller runs B = "
                f"{self._batch}; "
                "give (2,) gains or (B, 2) with the controller's B"
            )

    def _unbatch(self, array: FloatArray) -> FloatArray:
        return array[0, ...] if self._unbatched else array

    def reset(self, u_initial: ArrayLike | None = None) -> None:
        """
        Forget all history.

        The next output starts from ``u_initial`` V (default ``config.u_initial``).

        Bumpless start: the stage is taken to be at rest under ``u_initial``, so the first step
        sets the integrator to ``u_initial - u_ff,0``; with a zero first error the first command is
        ``u_initial`` (feed-forward included), and the integrator then carries what the
        feed-forward does not explain. ``u_initial`` has shape ``(2,)`` or the batch's ``(B, 2)``
        and must lie within the limits.
        """
        initial = (
            self._config.u_initial
            if u_initial is None
            else np.asarray(u_initial, dtype=np.float64)
        )
        u_min, u_max = self._config.u_min, self._config.u_max
        _check_initial_output(initial, self._shape, u_min, u_max)  # type: ignore[arg-type]
        self._integrator = _full(initial, self._shape).copy()  # type: ignore[arg-type]
        self._integrator_x, self._integrator_y = self._integrator[0].tolist()
        self._last = None
        self._awaiting_first_sample = True
        self._samples = 0
        self._notch_state = self._notch_scalar = None
        self._hysteresis_state = self._hysteresis_scalar = None

    def _absorb_change(self, estimator: str, coefficients: _Coefficients) -> None:
        """
        Bumpless transfer to ``coefficients``: the next output stays what the old law would give.

        Without notches: ``I <- I + T_old - T_new``, both terms taken at the last sample. With a
        notch before or after (``v = u_ff + N[F + I]``, ``F = kp e + kd eps``): the same step of
        ``I``, and the new filter's state is set so that, for the input held at its last value
        ``x = F + I``, its next two outputs are the old filter's two predicted outputs plus
        ``u_ff,old - u_ff,new`` (the identity with no state where a notch was off). A notch
        switched off entirely hands its predicted deviation ``N[x] - x`` to the integrator. The
        inverse-hysteresis model keeps its operators while its parameters stay; a new or changed
        one starts at the last reference in ``hysteresis_initial_state`` (on the descending branch
        or at rest), its output change absorbed like any other feed-forward change.
        """
        old_models = self._coefficients.hysteresis
        new_models = coefficients.hysteresis
        if self._last is None:
            if new_models != old_models:
                self._hysteresis_state = self._hysteresis_scalar = None
            return
        if isinstance(self._last, tuple):
            self._absorb_scalar(estimator, coefficients)
            return
        last = self._last
        reference = _full(last.reference, self._shape)  # type: ignore[arg-type]
        old_hysteresis = new_hysteresis = None
        new_state = None
        if old_models is not None:
            old_hysteresis, new_state = _hysteresis_step(
                old_models, self._hysteresis_state, reference
            )
        if new_models is not None:
            if new_models == old_models:
                new_hysteresis = old_hysteresis
            else:
                new_hysteresis, new_state = _hysteresis_step(new_models, None, reference)
        else:
            new_state = None
        old_feedback, _, old_feedforward = _law_terms(
            self._config.estimator, self._coefficients, last, old_hysteresis
        )
        new_feedback, _, new_feedforward = _law_terms(
            estimator, coefficients, last, new_hysteresis
        )
        old_terms = _with_feedforward(old_feedback, old_feedforward)
        new_terms = _with_feedforward(new_feedback, new_feedforward)
        self._hysteresis_state = new_state
        old_notch, new_notch = self._coefficients.notch, coefficients.notch
        if old_notch is None and new_notch is None:
            self._integrator = self._integrator + (old_terms - new_terms)
            return
        held = old_feedback + self._integrator
        if old_notch is not None and self._notch_state is not None:
            b0, b1, b2, a1, a2 = old_notch
            s1, s2 = self._notch_state
            first = b0 * held + s1
            second = b0 * held + (b1 * held - a1 * first + s2)
        else:
            first = second = held
        integrator = self._integrator + (old_terms - new_terms)
        if new_notch is None:
            # the old filter's predicted deviation N_old[x] - x, carried on by the integrator
            self._integrator = integrator + (first - held)
            self._notch_state = None
            return
        if old_feedforward is not None:
            first = first + old_feedforward
            second = second + old_feedforward
        if new_feedforward is not None:
            first = first - new_feedforward
            second = second - new_feedforward
        b0, b1, b2, a1, a2 = new_notch
        held_new = new_feedback + integrator
        s1 = first - b0 * held_new
        s2 = second - b0 * held_new - b1 * held_new + a1 * first
        self._notch_state = (s1, s2)
        self._integrator = integrator

    def _absorb_scalar(self, estimator: str, coefficients: _Coefficients) -> None:
        """``_absorb_change`` of the scalar path on floats, operation for operation."""
        last: tuple[float, ...] = self._last  # type: ignore[assignment]
        current: _ScalarCoefficients = self._scalar  # type: ignore[assignment]
        scalar = _scalar_coefficients(self._config, coefficients)
        old_models, new_models = current.hysteresis, scalar.hysteresis
        old_hysteresis = new_hysteresis = None
        new_state = None
        if old_models is not None:
            old_hysteresis, new_state = _scalar_hysteresis_step(
                old_models, self._hysteresis_scalar, last[0], last[1]
            )
        if new_models is not None:
            if new_models == old_models:
                new_hysteresis = old_hysteresis
            else:
                new_hysteresis, new_state = _scalar_hysteresis_step(
                    new_models, None, last[0], last[1]
                )
        else:
            new_state = None
        old_x, old_y, _, _, _, old_ff = _scalar_terms(
            self._config.estimator, current, last, old_hysteresis
        )
        new_x, new_y, _, _, _, new_ff = _scalar_terms(estimator, scalar, last, new_hysteresis)
        old_terms = [old_x, old_y] if old_ff is None else [old_x + old_ff[0], old_y + old_ff[1]]
        new_terms = [new_x, new_y] if new_ff is None else [new_x + new_ff[0], new_y + new_ff[1]]
        self._hysteresis_scalar = new_state
        integrators = [self._integrator_x, self._integrator_y]
        if current.notch is None and scalar.notch is None:
            self._integrator_x = integrators[0] + (old_terms[0] - new_terms[0])
            self._integrator_y = integrators[1] + (old_terms[1] - new_terms[1])
            return
        state = self._notch_scalar
        old_feedback, new_feedback = (old_x, old_y), (new_x, new_y)
        notch_state: list[float] = []
        for axis in (0, 1):
            held = old_feedback[axis] + integrators[axis]
            if current.notch is not None and state is not None:
                b0, b1, b2, a1, a2 = current.notch[axis]
                s1, s2 = state[2 * axis], state[2 * axis + 1]
                first = b0 * held + s1
                second = b0 * held + (b1 * held - a1 * first + s2)
            else:
                first = second = held
            integrator = integrators[axis] + (old_terms[axis] - new_terms[axis])
            if scalar.notch is None:
                integrators[axis] = integrator + (first - held)
                continue
            if old_ff is not None:
                first = first + old_ff[axis]
                second = second + old_ff[axis]
            if new_ff is not None:
                first = first - new_ff[axis]
                second = second - new_ff[axis]
            b0, b1, b2, a1, a2 = scalar.notch[axis]
            held_new = new_feedback[axis] + integrator
            notch_state.append(first - b0 * held_new)
            notch_state.append(second - b0 * held_new - b1 * held_new + a1 * first)
            integrators[axis] = integrator
        self._notch_scalar = notch_state if scalar.notch is not None else None
        self._integrator_x, self._integrator_y = integrators

    def set_gains(self, gains: Gains) -> None:
        """
        Switch to ``gains`` from the next step, bumplessly.

        With ``T = kp e + kd eps (+ u_ff)`` at the last sample, the integrator absorbs ``I <- I +
        T_old - T_new``, so the next unsaturated output equals the one the old gains would have
        given for the same next error, except for ``(kp_new - kp_old) (e_{k+1} - e_k)`` and the
        same for ``kd``: the new gains act on the change of error only. ``ki`` and ``kci`` need no
        correction (the integrator holds ``sum dt (ki e + kci eps)``, so only future errors see the
        new values).
        """
        self._check_gains_batch(gains)
        coefficients = _coefficients(self._config, gains, self._shape)
        self._absorb_change(self._config.estimator, coefficients)
        self._gains = gains
        self._set_coefficients(coefficients)

    def set_config(self, config: ControllerConfig) -> None:
        """
        Switch to ``config`` from the next step, bumplessly.

        That covers cross-coupling on/off, the estimator and the feed-forward. As in ``set_gains``:
        ``I <- I + T_old - T_new`` with ``T = kp e + kd eps + u_ff`` evaluated at the last sample
        under each configuration. New limits, anti-windup mode and ``dt`` apply from the next step;
        ``config.u_initial`` only at the next ``reset()``.
        """
        coefficients = _coefficients(config, self._gains, self._shape)
        self._absorb_change(config.estimator, coefficients)
        self._config = config
        self._set_coefficients(coefficients)

    def _set_coefficients(self, coefficients: _Coefficients) -> None:
        self._coefficients = coefficients
        if self._unbatched:
            self._scalar = _scalar_coefficients(self._config, coefficients)

    def _vectors(self, name: str, value: ArrayLike) -> FloatArray:
        array = np.asarray(value, dtype=np.float64)
        if array.shape != (2,) and array.shape != self._shape:
            expected = "(2,)" if self._unbatched else f"(2,) or {self._shape}"
            raise ValueError(
                f"{name} must have shape {expected}; got {array.shape}. Sample rejected, state "
                "unchanged"
            )
        if not np.isfinite(array).all():
            raise ValueError(
                f"{name} contains NaN or inf; sample rejected, controller state unchanged"
            )
        return array

    def _scalars(self, name: str, value: ArrayLike) -> FloatArray:
        array = np.asarray(value, dtype=np.float64)
        if array.shape != () and array.shape != self._shape[:1]:
            expected = "() (a scalar)" if self._unbatched else f"() or ({self._batch},)"
            raise ValueError(
                f"{name} must have shape {expected}; got {array.shape}. Sample rejected, state "
                "unchanged"
            )
        if not np.isfinite(array).all():
            raise ValueError(
                f"{name} contains NaN or inf; sample rejected, controller state unchanged"
            )
        return array

    def step(
        self,
        reference: ArrayLike,
        reference_velocity: ArrayLike,
        tangent: ArrayLike,
        curvature: ArrayLike,
        measured: ArrayLike,
    ) -> ControlOutput:
        """
        One control sample.

        ``u_k`` from the reference ``P_k`` (m), ``dP/dt`` (m/s), the unit tangent and signed
        curvature (1/m) at ``P_k``, and the measured position ``A_k`` (m).

        Point inputs have shape ``(2,)`` or ``(B, 2)`` (a ``(2,)`` input is shared by the batch),
        the curvature ``()`` or ``(B,)``. A non-finite or mis-shaped input (or a tangent that is
        not a unit vector) raises ``ValueError`` naming it and leaves the state untouched, so the
        caller can hold the last command.
        """
        if self._unbatched:
            return self._step_scalar(reference, reference_velocity, tangent, curvature, measured)
        shape = self._shape
        sample_reference = self._vectors("reference", reference)
        sample_velocity = self._vectors("reference_velocity", reference_velocity)
        sample_tangent = self._vectors("tangent", tangent)
        sample_curvature = self._scalars("curvature", curvature)
        sample_measured = self._vectors("measured", measured)
        try:
            check_unit_tangent(sample_tangent)
        except ValueError as not_unit:
            raise ValueError(f"{not_unit}; sample rejected, controller state unchanged") from None
        error = _full(sample_reference, shape) - _full(sample_measured, shape)
        error.setflags(write=False)
        sample = _Sample(
            reference=sample_reference.copy(),
            reference_velocity=sample_velocity.copy(),
            tangent=sample_tangent.copy(),
            curvature=sample_curvature.copy(),
            error=error,
        )
        config = self._config
        coefficients = self._coefficients
        hysteresis = None
        if coefficients.hysteresis is not None:
            hysteresis, self._hysteresis_state = _hysteresis_step(
                coefficients.hysteresis,
                self._hysteresis_state,
                _full(sample.reference, shape),  # type: ignore[arg-type]
            )
        feedback, contour, feedforward = _law_terms(
            config.estimator, coefficients, sample, hysteresis
        )
        notch = coefficients.notch
        terms = feedback if notch is not None else _with_feedforward(feedback, feedforward)

        integrator_before = self._integrator
        if self._awaiting_first_sample and feedforward is not None:
            integrator_before = integrator_before - feedforward
        increment = coefficients.ki_dt * sample.error
        if coefficients.kci_dt is not None:
            increment += coefficients.kci_dt * contour.vector
        integrator = integrator_before + increment
        if notch is None:
            unsaturated = terms + integrator
        else:
            b0, b1, b2, a1, a2 = notch
            held = terms + integrator
            if self._notch_state is None:  # at rest under the first input
                s1 = (1.0 - b0) * held
                s2 = (b2 - a2) * held
            else:
                s1, s2 = self._notch_state
            filtered = b0 * held + s1
            unsaturated = filtered if feedforward is None else filtered + feedforward
        command = np.minimum(np.maximum(unsaturated, coefficients.u_min), coefficients.u_max)
        # > 0 above u_max, < 0 below u_min, exactly 0 inside the limits.
        excess = unsaturated - command

        if config.anti_windup == "conditional_integration":
            winding = (increment * excess) > 0.0
            if winding.any():
                integrator = np.where(winding, integrator_before, integrator)
                if notch is None:
                    unsaturated = terms + integrator
                else:
                    held = terms + integrator
                    filtered = b0 * held + s1
                    unsaturated = filtered if feedforward is None else filtered + feedforward
                command = np.minimum(
                    np.maximum(unsaturated, coefficients.u_min), coefficients.u_max
                )
                excess = unsaturated - command
        elif config.anti_windup == "back_calculation":
            fraction = config.dt / config.tracking_time_constant  # type: ignore[operator]
            integrator -= fraction * excess

        if notch is not None:
            self._notch_state = (b1 * held - a1 * filtered + s2, b2 * held - a2 * filtered)
        self._integrator = integrator
        self._last = sample
        self._awaiting_first_sample = False
        self._samples += 1
        saturated = excess != 0.0
        for result in (command, unsaturated, contour.vector, contour.signed, saturated):
            result.setflags(write=False)
        return ControlOutput(
            command=self._unbatch(command),
            unsaturated=self._unbatch(unsaturated),
            error=self._unbatch(error),
            contour=ContourError(
                vector=self._unbatch(contour.vector), signed=self._unbatch(contour.signed)
            ),
            saturated=self._unbatch(saturated),
        )

    def _checked_floats(
        self,
        reference: ArrayLike,
        reference_velocity: ArrayLike,
        tangent: ArrayLike,
        curvature: ArrayLike,
        measured: ArrayLike,
    ) -> tuple[float, ...]:
        """The numpy path's validation (same checks, order and messages), then the nine floats."""
        rx, ry = self._vectors("reference", reference).reshape(2).tolist()
        vx, vy = self._vectors("reference_velocity", reference_velocity).reshape(2).tolist()
        tx, ty = self._vectors("tangent", tangent).reshape(2).tolist()
        (kappa,) = self._scalars("curvature", curvature).reshape(1).tolist()
        mx, my = self._vectors("measured", measured).reshape(2).tolist()
        return rx, ry, vx, vy, tx, ty, kappa, mx, my

    def _step_scalar(
        self,
        reference: ArrayLike,
        reference_velocity: ArrayLike,
        tangent: ArrayLike,
        curvature: ArrayLike,
        measured: ArrayLike,
    ) -> ControlOutput:
        """
        ``step`` of the unbatched controller in Python floats.

        Eq. (15) discretised as in the module docstring, per axis i (V, m, s):

            e_k   = P_k - A_k                                                  (m)
            T_k   = (kp e_k + kd eps_k) + (kpos P_k + kvel dP/dt_k)            (V)
            I     = I_{k-1} [- u_ff,0 at the first sample] + (ki dt e_k + kci dt eps_k)
            v_k   = T_k + I,    u_k = min(max(v_k, u_min), u_max)              (V)
            I_k   = I - (dt / Tt) (v_k - u_k)                 back-calculation
            I_k   = I_{k-1}  where (ki dt e_k + kci dt eps_k) (v_k - u_k) > 0,
                    then v_k and u_k again                    conditional integration

        Every sum in the numpy path's order (left to right as written): IEEE-754 rounds each
        ``+ - * / sqrt`` identically in numpy and in Python, so the outputs equal the numpy
        path's (``batch=1``) bit for bit.
        """
        values = _finite_floats(reference, reference_velocity, tangent, curvature, measured)
        if values is None:
            values = self._checked_floats(
                reference, reference_velocity, tangent, curvature, measured
            )
        return self._step_values(*values)

    def step_floats(
        self,
        rx: float,
        ry: float,
        vx: float,
        vy: float,
        tx: float,
        ty: float,
        kappa: float,
        mx: float,
        my: float,
    ) -> ControlOutput:
        """
        ``step`` of the unbatched controller from nine Python floats: a node's hot path.

        ``step(np.array([rx, ry]), np.array([vx, vy]), np.array([tx, ty]), kappa,
        np.array([mx, my]))`` without building the arrays, with its results bit for bit; a
        non-finite input takes ``step``'s validation and raises its error.
        """
        if not self._unbatched:
            raise TypeError("step_floats is for the unbatched controller (batch=None)")
        if not math.isfinite(rx + ry + vx + vy + tx + ty + kappa + mx + my):
            return self._step_scalar(
                np.array([rx, ry]), np.array([vx, vy]), np.array([tx, ty]), kappa,
                np.array([mx, my]),
            )
        return self._step_values(rx, ry, vx, vy, tx, ty, kappa, mx, my)

    def _step_values(
        self,
        rx: float,
        ry: float,
        vx: float,
        vy: float,
        tx: float,
        ty: float,
        kappa: float,
        mx: float,
        my: float,
    ) -> ControlOutput:
        """``_step_scalar`` from its nine validated floats (the eq. (15) step above)."""
        norm_squared = tx * tx + ty * ty
        if not max(norm_squared - 1.0, 1.0 - norm_squared) <= _TANGENT_BOUND:
            try:
                check_unit_tangent(np.array([tx, ty]))
            except ValueError as not_unit:
                raise ValueError(
                    f"{not_unit}; sample rejected, controller state unchanged"
                ) from None
        ex = rx - mx
        ey = ry - my
        sample = (rx, ry, vx, vy, tx, ty, kappa, ex, ey)
        config = self._config
        coefficients: _ScalarCoefficients = self._scalar  # type: ignore[assignment]
        hysteresis = None
        if coefficients.hysteresis is not None:
            hysteresis, self._hysteresis_scalar = _scalar_hysteresis_step(
                coefficients.hysteresis, self._hysteresis_scalar, rx, ry
            )
        term_x, term_y, signed, vector_x, vector_y, feedforward = _scalar_terms(
            config.estimator, coefficients, sample, hysteresis
        )
        notch = coefficients.notch
        if notch is not None:
            return self._step_notched(
                sample, coefficients, term_x, term_y, signed, vector_x, vector_y, feedforward
            )
        if feedforward is not None:
            term_x = term_x + feedforward[0]
            term_y = term_y + feedforward[1]

        before_x = self._integrator_x
        before_y = self._integrator_y
        if self._awaiting_first_sample and feedforward is not None:
            before_x = before_x - feedforward[0]
            before_y = before_y - feedforward[1]
        ki_dt_x, ki_dt_y = coefficients.ki_dt
        increment_x = ki_dt_x * ex
        increment_y = ki_dt_y * ey
        if coefficients.kci_dt is not None:
            kci_dt_x, kci_dt_y = coefficients.kci_dt
            increment_x += kci_dt_x * vector_x
            increment_y += kci_dt_y * vector_y
        integrator_x = before_x + increment_x
        integrator_y = before_y + increment_y
        u_min_x, u_min_y = coefficients.u_min
        u_max_x, u_max_y = coefficients.u_max
        unsaturated_x = term_x + integrator_x
        unsaturated_y = term_y + integrator_y
        # _limited(), written out for the common path
        command_x = u_min_x if u_min_x >= unsaturated_x else unsaturated_x
        command_x = u_max_x if u_max_x <= command_x else command_x
        command_y = u_min_y if u_min_y >= unsaturated_y else unsaturated_y
        command_y = u_max_y if u_max_y <= command_y else command_y
        # > 0 above u_max, < 0 below u_min, exactly 0 inside the limits.
        excess_x = unsaturated_x - command_x
        excess_y = unsaturated_y - command_y

        if coefficients.conditional:
            if increment_x * excess_x > 0.0:
                integrator_x = before_x
                unsaturated_x = term_x + integrator_x
                command_x = _limited(unsaturated_x, u_min_x, u_max_x)
                excess_x = unsaturated_x - command_x
            if increment_y * excess_y > 0.0:
                integrator_y = before_y
                unsaturated_y = term_y + integrator_y
                command_y = _limited(unsaturated_y, u_min_y, u_max_y)
                excess_y = unsaturated_y - command_y
        elif coefficients.back_calculation is not None:
            integrator_x -= coefficients.back_calculation * excess_x
            integrator_y -= coefficients.back_calculation * excess_y

        self._integrator_x = integrator_x
        self._integrator_y = integrator_y
        self._last = sample
        self._awaiting_first_sample = False
        self._samples += 1
        return self._outputs.output(
            command_x,
            command_y,
            unsaturated_x,
            unsaturated_y,
            ex,
            ey,
            vector_x,
            vector_y,
            signed,
            excess_x != 0.0,
            excess_y != 0.0,
        )

    def _step_notched(
        self,
        sample: tuple[float, ...],
        coefficients: _ScalarCoefficients,
        feedback_x: float,
        feedback_y: float,
        signed: float,
        vector_x: float,
        vector_y: float,
        feedforward: _Pair | None,
    ) -> ControlOutput:
        """
        Finish ``_step_scalar`` with notches, per axis (V).

            x_k = F_k + I,   y_k = b0 x_k + s1,   v_k = y_k + u_ff,k,   u_k = sat(v_k)
            s1 <- b1 x_k - a1 y_k + s2,   s2 <- b2 x_k - a2 y_k

        with the anti-windup of ``_step_scalar`` on ``v_k - u_k``; the numpy path's operations.
        """
        ex, ey = sample[7], sample[8]
        integrators = (self._integrator_x, self._integrator_y)
        feedbacks = (feedback_x, feedback_y)
        increments = (
            coefficients.ki_dt[0] * ex,
            coefficients.ki_dt[1] * ey,
        )
        if coefficients.kci_dt is not None:
            increments = (
                increments[0] + coefficients.kci_dt[0] * vector_x,
                increments[1] + coefficients.kci_dt[1] * vector_y,
            )
        state = self._notch_scalar
        notch: tuple[Coefficients, Coefficients] = coefficients.notch  # type: ignore[assignment]
        results = []
        new_state: list[float] = []
        for axis in (0, 1):
            before = integrators[axis]
            if self._awaiting_first_sample and feedforward is not None:
                before = before - feedforward[axis]
            increment = increments[axis]
            integrator = before + increment
            b0, b1, b2, a1, a2 = notch[axis]
            held = feedbacks[axis] + integrator
            if state is None:
                s1 = (1.0 - b0) * held
                s2 = (b2 - a2) * held
            else:
                s1, s2 = state[2 * axis], state[2 * axis + 1]
            filtered = b0 * held + s1
            unsaturated = filtered if feedforward is None else filtered + feedforward[axis]
            low, high = coefficients.u_min[axis], coefficients.u_max[axis]
            command = _limited(unsaturated, low, high)
            excess = unsaturated - command
            if coefficients.conditional:
                if increment * excess > 0.0:
                    integrator = before
                    held = feedbacks[axis] + integrator
                    filtered = b0 * held + s1
                    unsaturated = (
                        filtered if feedforward is None else filtered + feedforward[axis]
                    )
                    command = _limited(unsaturated, low, high)
                    excess = unsaturated - command
            elif coefficients.back_calculation is not None:
                integrator -= coefficients.back_calculation * excess
            new_state.append(b1 * held - a1 * filtered + s2)
            new_state.append(b2 * held - a2 * filtered)
            results.append((integrator, unsaturated, command, excess))
        (integrator_x, unsaturated_x, command_x, excess_x) = results[0]
        (integrator_y, unsaturated_y, command_y, excess_y) = results[1]
        self._notch_scalar = new_state
        self._integrator_x = integrator_x
        self._integrator_y = integrator_y
        self._last = sample
        self._awaiting_first_sample = False
        self._samples += 1
        return self._outputs.output(
            command_x,
            command_y,
            unsaturated_x,
            unsaturated_y,
            ex,
            ey,
            vector_x,
            vector_y,
            signed,
            excess_x != 0.0,
            excess_y != 0.0,
        )
