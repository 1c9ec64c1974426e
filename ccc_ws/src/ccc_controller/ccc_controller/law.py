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
from ccc_controller.validation import (
    validate_feedforward,
    validate_gains,
    validate_limits,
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
        )
        if problem is not None:
            raise ValueError(problem)
        object.__setattr__(self, "dt", float(self.dt))
        object.__setattr__(self, "tracking_time_constant", tracking_time_constant)
        for name in ("u_min", "u_max", "ff_velocity_gain", "ff_position_gain"):
            object.__setattr__(self, name, _read_only(getattr(self, name)))
        u_initial = _read_only(self.u_initial)
        _check_initial_output(u_initial, (2,), self.u_min, self.u_max)  # type: ignore[arg-type]
        object.__setattr__(self, "u_initial", u_initial)

    @property
    def has_feedforward(self) -> bool:
        """True when any feed-forward gain is non-zero."""
        return bool(np.any(self.ff_velocity_gain) or np.any(self.ff_position_gain))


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
    )


def _law_terms(
    estimator: str, coefficients: _Coefficients, sample: _Sample
) -> tuple[FloatArray, ContourError, FloatArray | None]:
    """
    Non-integral part of ``v_k``.

    ``kp e + kd eps + u_ff`` (V; the kd term only with cross-coupling).

    Also returns the contour error and ``u_ff = kpos P + kvel dP/dt`` (None when both feed-forward
    gains are 0).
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
        reference = _full(sample.reference, shape)  # type: ignore[arg-type]
        reference_velocity = _full(sample.reference_velocity, shape)  # type: ignore[arg-type]
        feedforward = (
            coefficients.ff_position_gain * reference
            + coefficients.ff_velocity_gain * reference_velocity
        )
        terms += feedforward
    return terms, contour, feedforward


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
    estimator: str, coefficients: _ScalarCoefficients, sample: tuple[float, ...]
) -> tuple[float, float, float, float, float, _Pair | None]:
    """
    ``_law_terms`` on floats: ``T = kp e + kd eps_vec + u_ff`` (V), in the numpy path's order.

    Returns ``(T_x, T_y, eps_n, eps_x, eps_y, u_ff)`` with ``eps_vec = eps_n (-t_y, t_x)`` (m) and
    ``u_ff = kpos P + kvel dP/dt`` (V; None without feed-forward). ``sample`` is ``(P_x, P_y,
    dP_x/dt, dP_y/dt, t_x, t_y, kappa, e_x, e_y)``.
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
        kpos_x, kpos_y = coefficients.ff_position_gain
        kvel_x, kvel_y = coefficients.ff_velocity_gain
        feedforward = (kpos_x * rx + kvel_x * vx, kpos_y * ry + kvel_y * vy)
        term_x += feedforward[0]
        term_y += feedforward[1]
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
        finite = (
            isfinite(rx)
            and isfinite(ry)
            and isfinite(vx)
            and isfinite(vy)
            and isfinite(tx)
            and isfinite(ty)
            and isfinite(kappa)
            and isfinite(mx)
            and isfinite(my)
        )
    except (TypeError, ValueError):
        return None
    return (rx, ry, vx, vy, tx, ty, kappa, mx, my) if finite else None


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
    _FLAGS: Final = struct.Struct("<2?")

    def __init__(self) -> None:
        self._next = self.ROWS

    def _refill(self) -> None:
        numbers = np.zeros((self.ROWS, 9), dtype="<f8")
        flags = np.zeros((self.ROWS, 2), dtype=np.bool_)
        self._number_bytes = memoryview(numbers).cast("B")
        self._flag_bytes = memoryview(flags).cast("B")
        numbers = numbers.view()
        flags = flags.view()
        numbers.setflags(write=False)
        flags.setflags(write=False)
        self._command = numbers[:, 0:2]
        self._unsaturated = numbers[:, 2:4]
        self._error = numbers[:, 4:6]
        self._vector = numbers[:, 6:8]
        self._signed = numbers[:, 8]
        self._saturated = flags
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
        self._FLAGS.pack_into(self._flag_bytes, 2 * row, saturated_x, saturated_y)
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
                "saturated": self._saturated[row],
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
        # the integrator I_k (V): an array for a batch, two floats for the scalar path
        self._integrator: FloatArray = np.zeros(self._shape)
        self._integrator_x = self._integrator_y = 0.0
        self._last: _Sample | tuple[float, ...] | None = None
        self._awaiting_first_sample = True
        self._samples = 0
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

    def _absorb_change(self, estimator: str, coefficients: _Coefficients) -> None:
        """Bumpless transfer: ``I <- I + T_old - T_new``, both terms taken at the last sample."""
        if self._last is None:
            return
        if isinstance(self._last, tuple):
            current: _ScalarCoefficients = self._scalar  # type: ignore[assignment]
            old_x, old_y, *_ = _scalar_terms(self._config.estimator, current, self._last)
            new_x, new_y, *_ = _scalar_terms(
                estimator, _scalar_coefficients(self._config, coefficients), self._last
            )
            self._integrator_x = self._integrator_x + (old_x - new_x)
            self._integrator_y = self._integrator_y + (old_y - new_y)
            return
        old_terms, _, _ = _law_terms(self._config.estimator, self._coefficients, self._last)
        new_terms, _, _ = _law_terms(estimator, coefficients, self._last)
        self._integrator = self._integrator + (old_terms - new_terms)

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
        terms, contour, feedforward = _law_terms(config.estimator, coefficients, sample)

        integrator_before = self._integrator
        if self._awaiting_first_sample and feedforward is not None:
            integrator_before = integrator_before - feedforward
        increment = coefficients.ki_dt * sample.error
        if coefficients.kci_dt is not None:
            increment += coefficients.kci_dt * contour.vector
        integrator = integrator_before + increment
        unsaturated = terms + integrator
        command = np.minimum(np.maximum(unsaturated, coefficients.u_min), coefficients.u_max)
        # > 0 above u_max, < 0 below u_min, exactly 0 inside the limits.
        excess = unsaturated - command

        if config.anti_windup == "conditional_integration":
            winding = (increment * excess) > 0.0
            if winding.any():
                integrator = np.where(winding, integrator_before, integrator)
                unsaturated = terms + integrator
                command = np.minimum(
                    np.maximum(unsaturated, coefficients.u_min), coefficients.u_max
                )
                excess = unsaturated - command
        elif config.anti_windup == "back_calculation":
            fraction = config.dt / config.tracking_time_constant  # type: ignore[operator]
            integrator -= fraction * excess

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
        rx, ry, vx, vy, tx, ty, kappa, mx, my = values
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
        term_x, term_y, signed, vector_x, vector_y, feedforward = _scalar_terms(
            config.estimator, coefficients, sample
        )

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
