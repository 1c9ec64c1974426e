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
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from numbers import Real
from typing import Final, get_args, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ccc_common.amplifier import DEFAULT_COMMAND_MAX_V, DEFAULT_COMMAND_MIN_V
from ccc_controller.contour import (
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


class CrossCouplingController:
    """
    Eq. (15) in discrete time, for one gain set or a batch of B of them.

    One gain set (``batch=None``) works on arrays ``(2,)``, B of them on arrays ``(B, 2)``.

    ``batch`` defaults to the gains' batch size; unbatched gains with ``batch=B`` run B copies of
    one gain set (e.g. B different plants). See the module docstring for the discretisation.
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
        self._integrator: FloatArray = np.zeros(self._shape)
        self._last: _Sample | None = None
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
        return ControllerState(
            integrator=self._unbatch(self._integrator.copy()), samples=self._samples
        )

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
        self._last = None
        self._awaiting_first_sample = True
        self._samples = 0

    def _absorb_change(self, estimator: str, coefficients: _Coefficients) -> None:
        """Bumpless transfer: ``I <- I + T_old - T_new``, both terms taken at the last sample."""
        if self._last is None:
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
        self._coefficients = coefficients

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
        self._coefficients = coefficients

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
