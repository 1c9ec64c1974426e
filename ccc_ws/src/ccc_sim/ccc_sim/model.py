# SPDX-License-Identifier: Apache-2.0
"""
ROS-free simulated piezo XY stage (the plant of the paper's experiment, section 4).

Signal chain per axis x, y, one control period ``dt`` with the command held (architecture.md,
timing):

    u (V) -> DAC (quantised, saturating) -> amplifier input clamp -> amplifier (gain, first-order
    bandwidth, slew-rate limit, output clamp) -> piezo stack (Prandtl-Ishlinskii hysteresis, creep)
    -> cross-axis coupling -> flexure (2nd order) -> capacitive sensor (gain, range, noise) -> ADC

All quantities are SI (V, m, s, Hz). Batched arrays are ``(B, 2)`` with ``[..., 0] = x``; the
per-operator and per-lag states are ``(N, B, 2)`` and ``(K, B, 2)`` (operator axis first, so each
operator is one contiguous ``(B, 2)`` block and the batch vectorises without strided access).

``docs/stage_model.md`` derives every equation and documents every parameter.
"""

from __future__ import annotations

from collections.abc import Mapping
import dataclasses
import functools
import math
import os
import pathlib
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from ccc_common.amplifier import AMPLIFIER_INPUT_MAX_V, AMPLIFIER_INPUT_MIN_V
from ccc_common.config import config_file

FloatArray = npt.NDArray[np.float64]


def default_stage_yaml() -> pathlib.Path:
    """Path of the shipped ``config/stage.yaml`` (via :func:`ccc_common.config.config_file`)."""
    return config_file("ccc_sim", "stage.yaml")


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------

#: The amplifier's input range is a fact of ccc_common.amplifier; a stage file may override it
#: (another amplifier).
_AMPLIFIER_INPUT_DEFAULTS = {
    "amplifier_input_min_v": AMPLIFIER_INPUT_MIN_V,
    "amplifier_input_max_v": AMPLIFIER_INPUT_MAX_V,
}

_INT_FIELDS = frozenset({"dac_bits", "adc_bits", "hysteresis_operators"})


@dataclasses.dataclass(frozen=True)
class StageParams:
    """
    Every physical parameter of the simulated stage (SI units; values in ``config/stage.yaml``).

    Names end in their unit (``_v``, ``_hz``, ``_m``, ``_s``, ``_v_per_s``, ``_v_per_m``);
    ``noise_rms`` is metres (1 sigma); the gain, fractions, couplings and the damping ratio are
    dimensionless. Construction validates every field (also through ``dataclasses.replace``); a bad
    value raises ``ValueError`` naming the field, the value and the admissible range.
    """

    dac_bits: int
    dac_min_v: float
    dac_max_v: float
    amplifier_input_min_v: float
    amplifier_input_max_v: float
    amplifier_gain: float
    amplifier_bandwidth_hz: float
    amplifier_slew_rate_v_per_s: float
    amplifier_output_min_v: float
    amplifier_output_max_v: float
    stroke_m: float
    stroke_voltage_v: float
    hysteresis_width_fraction: float
    hysteresis_operators: int
    creep_per_decade: float
    creep_tau_min_s: float
    creep_tau_max_s: float
    coupling_x_to_y: float
    coupling_y_to_x: float
    resonance_hz: float
    damping_ratio: float
    sensor_gain_v_per_m: float
    sensor_min_m: float
    sensor_max_m: float
    noise_rms: float
    adc_bits: int
    adc_min_v: float
    adc_max_v: float
    internal_rate_hz: float

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.name in _INT_FIELDS:
                if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                    raise ValueError(f"{field.name} must be an integer, got {value!r}")
                object.__setattr__(self, field.name, int(value))
            else:
                if isinstance(value, bool) or not isinstance(
                    value, (int, float, np.integer, np.floating)
                ):
                    raise ValueError(f"{field.name} must be a number, got {value!r}")
                if not math.isfinite(value):
                    raise ValueError(f"{field.name} must be finite, got {value!r}")
                object.__setattr__(self, field.name, float(value))
        self._check_ranges()

    def _check_ranges(self) -> None:
        def require(ok: bool, message: str) -> None:
            if not ok:
                raise ValueError(message)

        for name in ("dac_bits", "adc_bits"):
            bits = getattr(self, name)
            require(2 <= bits <= 32, f"{name} must be in 2..32, got {bits}")
        for low, high in (
            ("dac_min_v", "dac_max_v"),
            ("amplifier_input_min_v", "amplifier_input_max_v"),
            ("amplifier_output_min_v", "amplifier_output_max_v"),
            ("sensor_min_m", "sensor_max_m"),
            ("adc_min_v", "adc_max_v"),
        ):
            require(
                getattr(self, low) < getattr(self, high),
                f"{low} ({getattr(self, low)}) must be below {high} ({getattr(self, high)})",
            )
        for name in (
            "amplifier_gain",
            "amplifier_bandwidth_hz",
            "amplifier_slew_rate_v_per_s",
            "stroke_m",
            "stroke_voltage_v",
            "creep_tau_min_s",
            "resonance_hz",
            "sensor_gain_v_per_m",
            "internal_rate_hz",
        ):
            require(getattr(self, name) > 0.0, f"{name} must be > 0, got {getattr(self, name)}")
        require(self.noise_rms >= 0.0, f"noise_rms must be >= 0 m, got {self.noise_rms}")
        require(
            0.0 < self.damping_ratio < 1.0,
            "damping_ratio must be in (0, 1) (a lightly damped flexure), got "
            f"{self.damping_ratio}",
        )
        require(
            0.0 <= self.creep_per_decade < 0.2,
            "creep_per_decade must be in [0, 0.2) (fraction of the step per decade), got "
            f"{self.creep_per_decade}",
        )
        require(
            self.creep_tau_max_s >= self.creep_tau_min_s,
            f"creep_tau_max_s ({self.creep_tau_max_s}) must be >= creep_tau_min_s "
            f"({self.creep_tau_min_s})",
        )
        decades = math.log10(self.creep_tau_max_s / self.creep_tau_min_s)
        require(
            abs(decades - round(decades)) < 1e-9,
            "creep_tau_max_s / creep_tau_min_s must be a power of ten (one creep lag per decade), "
            f"got {self.creep_tau_max_s / self.creep_tau_min_s}",
        )
        for name in ("coupling_x_to_y", "coupling_y_to_x"):
            require(
                abs(getattr(self, name)) < 0.5,
                f"{name} must be in (-0.5, 0.5), got {getattr(self, name)}",
            )
        require(
            0 <= self.hysteresis_operators <= 64,
            f"hysteresis_operators must be in 0..64, got {self.hysteresis_operators}",
        )
        require(
            0.0 <= self.hysteresis_width_fraction < 1.0,
            f"hysteresis_width_fraction must be in [0, 1), got {self.hysteresis_width_fraction}",
        )
        max_fraction = _max_hysteresis_width_fraction(self.hysteresis_operators)
        require(
            self.hysteresis_width_fraction <= max_fraction,
            f"hysteresis_width_fraction {self.hysteresis_width_fraction} needs a negative "
            "reversible "
            f"gain with {self.hysteresis_operators} play operators; use at most "
            f"{max_fraction:.4g} "
            "(or more operators)",
        )
        gain = self.amplifier_gain
        target_min = max(
            gain * self.dac_min_v, gain * self.amplifier_input_min_v, self.amplifier_output_min_v
        )
        target_max = min(
            gain * self.dac_max_v, gain * self.amplifier_input_max_v, self.amplifier_output_max_v
        )
        require(
            target_min < target_max,
            "the DAC range, the amplifier input range (times the gain) and the amplifier output "
            "range "
            f"do not overlap (common range {target_min} .. {target_max} V)",
        )

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> StageParams:
        """Build from a mapping with exactly the field names as keys (as in ``stage.yaml``)."""
        if not isinstance(values, Mapping):
            raise ValueError(
                f"stage parameters must be a mapping of name -> value, got {type(values).__name__}"
            )
        names = [field.name for field in dataclasses.fields(cls)]
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise ValueError(f"unknown stage parameter(s) {unknown}; valid names: {names}")
        values = {**_AMPLIFIER_INPUT_DEFAULTS, **values}
        missing = [name for name in names if name not in values]
        if missing:
            raise ValueError(
                f"missing stage parameter(s) {missing}; start from StageParams.default().to_dict()"
            )
        for name, value in values.items():
            if isinstance(value, str):
                raise ValueError(
                    f"{name} must be a number, got the string {value!r} (YAML 1.1 reads 1e5 and "
                    "1e-6 as "
                    "text: write 1.0e+5, 1.0e-6)"
                )
        return cls(**{name: values[name] for name in names})

    @classmethod
    def from_yaml(cls, path: str | os.PathLike[str]) -> StageParams:
        """Load a ``stage.yaml`` (a flat mapping of field name -> value)."""
        with open(path, encoding="utf-8") as stream:
            values = yaml.safe_load(stream)
        try:
            return cls.from_dict(values)
        except ValueError as error:
            raise ValueError(f"{path}: {error}") from None

    @classmethod
    def default(cls) -> StageParams:
        """The shipped parameters (``default_stage_yaml()``)."""
        return cls.from_yaml(default_stage_yaml())

    def to_dict(self) -> dict[str, int | float]:
        """Plain mapping ``from_dict`` accepts (ints for bit and operator counts, else floats)."""
        return dataclasses.asdict(self)

    def to_yaml(self, path: str | os.PathLike[str]) -> None:
        """Write a flat YAML file ``from_yaml`` reads back to an equal object."""
        with open(path, "w", encoding="utf-8") as stream:
            yaml.safe_dump(self.to_dict(), stream, sort_keys=False)


def _max_hysteresis_width_fraction(operators: int) -> float:
    """
    Largest loop width (fraction of stroke) the operator set reaches with reversible gain w0 >= 0.

    With w0 = 0 the stroke is all play operators: width/stroke = sum(min(2r, V-2r)) / sum(V-2r).
    """
    if operators == 0:
        return 0.0
    doubled = 2.0 * np.arange(1, operators + 1) / (2.0 * (operators + 1))  # 2 r_j / V
    return float(np.minimum(doubled, 1.0 - doubled).sum() / (1.0 - doubled).sum())


# --------------------------------------------------------------------------------------------
# Derived constants
# --------------------------------------------------------------------------------------------


def dac_lsb_v(params: StageParams) -> float:
    """
    DAC step.

    ``(dac_max_v - dac_min_v) / 2**dac_bits`` (V); 0.305 mV for 16 bit over +/-10 V.
    """
    return (params.dac_max_v - params.dac_min_v) / 2.0**params.dac_bits


def measurement_lsb_m(params: StageParams) -> float:
    """
    Position step of one ADC count: ``(adc_max_v - adc_min_v) / 2**adc_bits / sensor_gain`` (m).

    16 bit over +/-10 V at 0.2 V/um: 0.305 mV / 0.2 V/um = 1.53 nm.
    """
    return (
        (params.adc_max_v - params.adc_min_v) / 2.0**params.adc_bits / params.sensor_gain_v_per_m
    )


def nominal_gain_m_per_volt(params: StageParams) -> float:
    """
    Static gain from amplifier input to displacement before creep, hysteresis ignored (m/V).

    ``g = amplifier_gain * stroke_m / stroke_voltage_v`` = 100 * 60 um / 1000 V = 6e-6 m/V.
    """
    return params.amplifier_gain * params.stroke_m / params.stroke_voltage_v


def coupling_matrix(params: StageParams) -> FloatArray:
    """
    ``K`` with ``position = free_stroke @ K`` for row vectors (x, y).

    ``y += coupling_x_to_y * x_stroke``, ``x += coupling_y_to_x * y_stroke``:
    ``K = [[1, c_xy], [c_yx, 1]]``.
    """
    return np.array([[1.0, params.coupling_x_to_y], [params.coupling_y_to_x, 1.0]])


def input_for_position(params: StageParams, position: npt.ArrayLike) -> FloatArray:
    """
    Static inverse of the nominal linear stage (no hysteresis, no creep): amplifier input (V).

    ``u = position @ K^-1 / g`` with ``K`` from ``coupling_matrix`` and ``g`` from
    ``nominal_gain_m_per_volt``. ``position`` has shape ``(..., 2)`` (m); the result is not clipped
    to the DAC / amplifier input range.
    """
    target = np.asarray(position, dtype=np.float64)
    if target.ndim == 0 or target.shape[-1] != 2:
        raise ValueError(f"position must have shape (..., 2), got {target.shape}")
    if not np.all(np.isfinite(target)):
        raise ValueError("position contains non-finite values")
    return target @ np.linalg.inv(coupling_matrix(params)) / nominal_gain_m_per_volt(params)


@dataclasses.dataclass(frozen=True, eq=False)  # holds arrays: identity, not element-wise, equality
class HysteresisOperators:
    """
    Prandtl-Ishlinskii operator set calibrated to the configured major loop.

    Output (before creep), eq. (H1) of docs/stage_model.md:
        d_h = w0 * v + s * sum_j (z_j - r_j),   z_j = play_{r_j}(v)
    thresholds ``r_j = j * V / (2 (N + 1))``, j = 1..N, ``V = stroke_voltage_v``; calibrated so
    the 0..V..0 loop from the reset state spans ``stroke_m`` and is
    ``hysteresis_width_fraction * stroke_m`` wide at V/2:
        w0 V + s sum(V - 2 r_j) = stroke,    s sum(min(2 r_j, V - 2 r_j)) = fraction * stroke.
    """

    thresholds_v: FloatArray
    play_weight_m_per_v: float
    reversible_gain_m_per_v: float

    @property
    def total_gain_m_per_v(self) -> float:
        """``W = w0 + N s`` (m/V): the slope multiplying v in the offset form (H2)."""
        return self.reversible_gain_m_per_v + self.thresholds_v.size * self.play_weight_m_per_v


@functools.lru_cache(maxsize=64)
def hysteresis_operators(params: StageParams) -> HysteresisOperators:
    """Calibrate the play-operator thresholds and weights (see ``HysteresisOperators``)."""
    count = params.hysteresis_operators
    span_v = params.stroke_voltage_v
    thresholds = np.arange(1, count + 1) * span_v / (2.0 * (count + 1))
    width_sum = float(np.minimum(2.0 * thresholds, span_v - 2.0 * thresholds).sum())
    play_weight = params.hysteresis_width_fraction * params.stroke_m / width_sum if count else 0.0
    reversible = (
        params.stroke_m - play_weight * float((span_v - 2.0 * thresholds).sum())
    ) / span_v
    thresholds.setflags(write=False)
    return HysteresisOperators(thresholds, play_weight, reversible)


def creep_time_constants_s(params: StageParams) -> FloatArray:
    """
    Decade-spaced creep lag time constants ``tau_k = creep_tau_min_s * 10**k``.

    They go up to ``creep_tau_max_s``.
    """
    decades = round(math.log10(params.creep_tau_max_s / params.creep_tau_min_s))
    return params.creep_tau_min_s * 10.0 ** np.arange(decades + 1)


# --------------------------------------------------------------------------------------------
# State
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)  # holds arrays: identity, not element-wise, equality
class StageState:
    """
    Complete plant state of a batch of B stages (arrays are owned, never shared between states).

    - ``amplifier_voltage`` (B, 2) V: stack voltage.
    - ``play`` (N, B, 2) V: play operators in offset form ``p_j = z_j - v - r_j``, in
      ``[-2 r_j, 0]``.
      The reset state ``p = 0`` is the stack after a full 0..V..0 V cycle, back at 0 V.
    - ``creep`` (K, B, 2) m: creep lag outputs ``c_k``.
    - ``flexure_position`` (B, 2) m, ``flexure_velocity`` (B, 2) m/s: per-axis flexure coordinate
      driven by its own stack, before the cross-axis coupling (both axes share one linear flexure
      model, so coupling the outputs equals coupling the inputs: true position = ``q @ K``).
    """

    amplifier_voltage: FloatArray
    play: FloatArray
    creep: FloatArray
    flexure_position: FloatArray
    flexure_velocity: FloatArray

    @classmethod
    def initial(cls, params: StageParams, batch: int = 1) -> StageState:
        """Reset state: 0 V, stack at rest on its major loop, flexure at rest at 0 m."""
        _check_batch(batch)
        operators = params.hysteresis_operators
        lags = creep_time_constants_s(params).size
        return cls(
            amplifier_voltage=np.zeros((batch, 2)),
            play=np.zeros((operators, batch, 2)),
            creep=np.zeros((lags, batch, 2)),
            flexure_position=np.zeros((batch, 2)),
            flexure_velocity=np.zeros((batch, 2)),
        )

    @property
    def batch(self) -> int:
        """Number of stages B."""
        return int(self.amplifier_voltage.shape[0])


def _check_batch(batch: int) -> None:
    if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ValueError(f"batch must be an integer >= 1, got {batch!r}")


def stage_true_position(state: StageState, params: StageParams) -> FloatArray:
    """
    Noise-free displacement (B, 2) m.

    ``A = q @ K`` (flexure coordinates times the coupling matrix).
    """
    return _couple(state.flexure_position, params)


def _couple(flexure_position: FloatArray, params: StageParams) -> FloatArray:
    """
    ``q @ K`` element by element (exactly rounded, so identical for any batch size).

    ``A_x = q_x + c_yx q_y``, ``A_y = q_y + c_xy q_x``.
    """
    position = np.empty_like(flexure_position)
    np.multiply(flexure_position[:, 1], params.coupling_y_to_x, out=position[:, 0])
    position[:, 0] += flexure_position[:, 0]
    np.multiply(flexure_position[:, 0], params.coupling_x_to_y, out=position[:, 1])
    position[:, 1] += flexure_position[:, 1]
    return position


# --------------------------------------------------------------------------------------------
# Discretisation (computed once per (params, dt), cached)
# --------------------------------------------------------------------------------------------


def _expm(matrix: FloatArray) -> FloatArray:
    """
    Matrix exponential ``exp(M)`` of a small dense matrix: scaling and squaring of a Taylor series.

    ``exp(M) = (sum_k (M / 2^s)^k / k!)^(2^s)`` with ``s`` chosen so ``||M / 2^s||_1 <= 1/2``; 18
    terms leave a truncation error below 1e-22 relative, far below float64 rounding.
    """
    norm = float(np.abs(matrix).sum(axis=0).max())
    squarings = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    scaled = matrix / 2.0**squarings
    result = np.eye(matrix.shape[0])
    term = np.eye(matrix.shape[0])
    for order in range(1, 19):
        term = term @ scaled / order
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


@dataclasses.dataclass(frozen=True, eq=False)  # holds arrays: identity, not element-wise, equality
class FlexureDiscretisation:
    """
    Exact sub-step solution of the flexure for the three input shapes the amplifier produces.

    Flexure (per axis), input the free stroke ``s(t)`` (m):
        x'' = w^2 (s - x) - 2 zeta w x'                                            (F1)
    Over a sub-step h from ``q0 = [x, x']``:
        q(h) = phi q0 + g_hold s0                 for s held constant (exact ZOH)
        q(h) = ... + g_exp * (1 - exp(-t/tau))    for an amplifier exponential approach
        q(h) = ... + g_ramp * t / h               for a slew-limited ramp
    All from one matrix exponential of the augmented system (docs/stage_model.md, eq. F2).
    """

    phi: FloatArray
    g_hold: FloatArray
    g_exp: FloatArray
    g_ramp: FloatArray


def flexure_discretisation(params: StageParams, substep_s: float) -> FlexureDiscretisation:
    """
    Exact discretisation of (F1) over ``substep_s`` via ``_expm`` of the augmented system.

    Internally the state is scaled to ``[x, x'/w]`` so the exponentiated matrix is O(w h), then
    rescaled. Augmented states: c (constant input), e = exp(-t/tau) (amplifier approach,
    tau = 1/(2 pi f_bw)), r = t/h (ramp, driven by a constant k); input s = c + e + r.
    """
    omega = 2.0 * math.pi * params.resonance_hz
    zeta = params.damping_ratio
    tau = 1.0 / (2.0 * math.pi * params.amplifier_bandwidth_hz)
    h = substep_s
    augmented = np.zeros((6, 6))
    # rows: x, y = x'/w, c, e, r, k
    augmented[0, 1] = omega
    augmented[1, 0] = -omega
    augmented[1, 1] = -2.0 * zeta * omega
    augmented[1, 2:5] = omega
    augmented[3, 3] = -1.0 / tau
    augmented[4, 5] = 1.0 / h
    transition = _expm(augmented * h)
    unscale = np.array([1.0, omega])
    phi = transition[:2, :2] * unscale[:, None] / unscale[None, :]
    g_hold = transition[:2, 2] * unscale
    g_decay = transition[:2, 3] * unscale  # response to exp(-t/tau)
    g_ramp = transition[:2, 5] * unscale
    return FlexureDiscretisation(phi=phi, g_hold=g_hold, g_exp=g_hold - g_decay, g_ramp=g_ramp)


@dataclasses.dataclass(frozen=True, eq=False)  # holds arrays: identity, not element-wise, equality
class _Discretisation:
    """
    Per-(params, dt) constants of the update, all derived once.

    The numpy kernel and the scalar kernel read the same numbers (the scalar one as Python floats
    taken from these fields), so both evaluate every equation with identical operands.
    """

    substeps: int
    dac_inv_lsb: float
    dac_code_offset: float
    target_per_code: float
    target_offset: float
    target_min: float
    target_max: float
    amp_fraction: float  # 1 - exp(-h / tau)
    slew_step_v: float  # S * h
    play_floor: FloatArray  # (N, 1): -2 r_j
    hysteresis_gain: float  # W = w0 + N s (m/V), the slope on v in the offset form (H2)
    play_weight: float  # s (m/V)
    flexure_phi: FloatArray  # (2, 2): Phi of (F2)
    flexure_hold: FloatArray  # (2,): g_hold, response to the held input d0 + C
    flexure_exp: FloatArray  # (2,): g_shape of the exponential approach, per metre of d1 - d0
    flexure_ramp: FloatArray  # (2,): g_shape of the slew ramp, per metre of d1 - d0
    creep_decay: FloatArray  # (K,): a_k = exp(-dt / tau_k)
    creep_gain: FloatArray  # (K,): gamma (1 - a_k) / 2, on d_start + d_end


def substeps_for(params: StageParams, dt: float) -> int:
    """Sub-steps per control period: ``ceil(internal_rate_hz * dt)`` (at least 1)."""
    return max(1, math.ceil(params.internal_rate_hz * dt - 1e-9))


def _check_dt(dt: float) -> float:
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.integer, np.floating)):
        raise ValueError(f"dt must be a number of seconds, got {dt!r}")
    if not math.isfinite(dt) or dt <= 0.0:
        raise ValueError(f"dt must be a finite positive duration in seconds, got {dt!r}")
    return float(dt)


@functools.lru_cache(maxsize=64)
def _discretise(params: StageParams, dt: float) -> _Discretisation:
    """
    Constants of one control period ``dt`` split into n sub-steps ``h = dt / n``.

    (A0) ``T = clip(G u_min + G q code, T_min, T_max)``, ``code = rint(u / q - u_min / q)``, with
    ``T_min = max(G u_min, G u_in_min, v_out_min)``, ``T_max = min(G (u_min + (2^bits - 1) q), G
    u_in_max, v_out_max)``: DAC saturation, input clamp and output clamp are monotone, so one clip.
    (A1) ``1 - exp(-h/tau)``; (A2) ``S h``. (F2) ``g_shape`` for the exponential and the ramp
    shape: exponential ``s = d0 + C + (d1 - d0) (1 - e^{-t/tau}) / (1 - e^{-h/tau})``, ramp ``s =
    d0 + C + (d1 - d0) t / h``. (C1) ``a_k = exp(-dt / tau_k)``, gain ``gamma (1 - a_k) / 2`` on
    ``d_start + d_end``.
    """
    substeps = substeps_for(params, dt)
    h = dt / substeps
    tau = 1.0 / (2.0 * math.pi * params.amplifier_bandwidth_hz)
    amp_decay = math.exp(-h / tau)
    amp_fraction = 1.0 - amp_decay

    lsb = dac_lsb_v(params)
    gain = params.amplifier_gain
    target_min = max(
        gain * params.dac_min_v, gain * params.amplifier_input_min_v, params.amplifier_output_min_v
    )
    target_max = min(
        gain * (params.dac_min_v + (2.0**params.dac_bits - 1.0) * lsb),
        gain * params.amplifier_input_max_v,
        params.amplifier_output_max_v,
    )

    hysteresis = hysteresis_operators(params)
    flexure = flexure_discretisation(params, h)
    taus = creep_time_constants_s(params)
    creep_decay = np.exp(-dt / taus)
    creep_gain = params.creep_per_decade * (1.0 - creep_decay) / 2.0

    return _Discretisation(
        substeps=substeps,
        dac_inv_lsb=1.0 / lsb,
        dac_code_offset=-params.dac_min_v / lsb,
        target_per_code=gain * lsb,
        target_offset=gain * params.dac_min_v,
        target_min=target_min,
        target_max=target_max,
        amp_fraction=amp_fraction,
        slew_step_v=params.amplifier_slew_rate_v_per_s * h,
        play_floor=(-2.0 * hysteresis.thresholds_v)[:, None],
        hysteresis_gain=hysteresis.total_gain_m_per_v,
        play_weight=hysteresis.play_weight_m_per_v,
        flexure_phi=flexure.phi,
        flexure_hold=flexure.g_hold,
        flexure_exp=flexure.g_exp / amp_fraction,
        flexure_ramp=flexure.g_ramp,
        creep_decay=creep_decay,
        creep_gain=creep_gain,
    )


@functools.lru_cache(maxsize=64)
def _sensor_constants(params: StageParams) -> tuple[float, ...]:
    """
    The numbers of (S1)-(S3), once, for ``_sense`` and the scalar kernel alike.

    ``(sensor_min_m, sensor_max_m, k_s / lsb, adc_min / lsb, 2^bits - 1, lsb, adc_min, 1 / k_s)``
    with ``lsb`` the ADC step in V.
    """
    lsb_v = (params.adc_max_v - params.adc_min_v) / 2.0**params.adc_bits
    return (
        params.sensor_min_m,
        params.sensor_max_m,
        params.sensor_gain_v_per_m / lsb_v,
        params.adc_min_v / lsb_v,
        2.0**params.adc_bits - 1.0,
        lsb_v,
        params.adc_min_v,
        1.0 / params.sensor_gain_v_per_m,
    )


# --------------------------------------------------------------------------------------------
# The update kernels: numpy over a batch, and Python floats for one stage (bit-identical)
# --------------------------------------------------------------------------------------------

_X, _XDOT, _D_A, _D_B, _CREEP, _V = range(6)  # rows of the main buffer; play operators follow _V
# elements between buffer rows: power-of-two row strides thrash the cache (B=2048: 1.8x slower)
_ROW_GAP = 8


def _padded_rows(count: int, size: int) -> FloatArray:
    """(count, size) zeros whose rows are ``size + _ROW_GAP`` elements apart."""
    return np.zeros((count, size + _ROW_GAP))[:, :size]


def _checked_state(state: StageState, params: StageParams, batch: int, lags: int) -> None:
    """Raise ``ValueError`` unless every array of ``state`` has this batch's shape, finite."""
    expected = (batch, 2)
    for name, array, shape in (
        ("amplifier_voltage", state.amplifier_voltage, expected),
        ("play", state.play, (params.hysteresis_operators, *expected)),
        ("creep", state.creep, (lags, *expected)),
        ("flexure_position", state.flexure_position, expected),
        ("flexure_velocity", state.flexure_velocity, expected),
    ):
        if np.shape(array) != shape:
            raise ValueError(
                f"state.{name} has shape {np.shape(array)}, expected {shape} for these params"
            )
        if not np.isfinite(array).all():
            raise ValueError(f"state.{name} contains non-finite values")


def _checked_command(u: npt.ArrayLike, batch: int) -> FloatArray:
    """Validate the amplifier input: (B, 2) or (2,) (same for every stage), finite, volts."""
    command = np.asarray(u, dtype=np.float64)
    if command.shape == (2,):
        command = np.broadcast_to(command, (batch, 2))
    if command.shape != (batch, 2):
        raise ValueError(f"u must have shape ({batch}, 2) or (2,), got {command.shape}")
    if not np.isfinite(command).all():
        raise ValueError("u contains non-finite values (NaN/inf); the stage state was not changed")
    return command


class _StageKernel:
    """
    Preallocated buffers for one batch and the in-place control-period update (numpy).

    Main buffer rows (each a (B, 2) block): x, x', d_a, d_b, C, v, p_1..p_N. d_a / d_b hold the
    hysteresis output d (H1) at the start and the end of a sub-step, alternating, so d is computed
    once per sub-step; every period starts with the current d in d_a. C = sum_k c_k; the creep lags
    c_k are the rows of ``creep``.

    Every operation is elementwise (ufuncs; no BLAS product, no summing reduction), a fixed
    sequence of IEEE operations per stage, and ``_ScalarKernel`` performs the same sequence on
    Python floats. So a row of a batch is bit-identical to a single run with the same input
    whatever the batch size, and the scalar fast path of ``PiezoStage`` (B = 1) is bit-identical
    to this kernel: IEEE-754 rounds every ``+ - *`` the same way wherever it runs, whereas a matrix
    product's summation order and its fused multiply-adds are the BLAS kernel's choice, which
    Python cannot reproduce. The price: the sums of ``d`` and of the flexure update take ~20 more
    passes over the batch per sub-step than the two BLAS products did (B = 4096: ~1.6x the time
    per period). Rows are ``_ROW_GAP`` apart.
    """

    def __init__(self, params: StageParams, dt: float, batch: int) -> None:
        _check_batch(batch)
        self.params = params
        self.dt = _check_dt(dt)
        self.batch = int(batch)
        self.disc = disc = _discretise(params, self.dt)
        self.operators = params.hysteresis_operators
        self.lags = creep_time_constants_s(params).size
        size = 2 * self.batch
        self.rows = _padded_rows(6 + self.operators, size)
        self.creep = _padded_rows(self.lags, size)
        # every work array is a row of one block, so no two of them share their alignment
        work = _padded_rows(14, size)
        self.target, self.error, self.step_v, self.magnitude = work[0], work[1], work[2], work[3]
        self.play_sum, self.base, self.delta, self.d_start = work[4], work[5], work[6], work[7]
        self.partial, self.term, self.ramp = work[8:10], work[10:12], work[12:14]
        self.creep_term = _padded_rows(self.lags, size)
        self.ramp_mask = np.empty(size, dtype=bool)
        # (2, 1) and (K, 1) columns: one ufunc updates both flexure coordinates / all creep lags
        # (a stride-0 operand over the long axis, not a broadcast over the short one)
        self.phi_x = np.ascontiguousarray(disc.flexure_phi[:, :1])
        self.phi_v = np.ascontiguousarray(disc.flexure_phi[:, 1:])
        self.g_hold = disc.flexure_hold[:, None]
        self.g_exp = disc.flexure_exp[:, None]
        self.g_ramp = disc.flexure_ramp[:, None]
        self.creep_decay = disc.creep_decay[:, None]
        self.creep_gain = disc.creep_gain[:, None]

    def load(self, state: StageState) -> None:
        """Copy ``state`` into the buffers (validated) and derive C and d from it."""
        _checked_state(state, self.params, self.batch, self.lags)
        self.rows[:] = 0.0
        self.stages(_X)[:] = state.flexure_position
        self.stages(_XDOT)[:] = state.flexure_velocity
        self.stages(_V)[:] = state.amplifier_voltage
        self.stages(slice(_V + 1, None))[:] = state.play
        self.creep[:] = state.creep.reshape(self.lags, -1)
        self.creep_total()
        self.hysteresis(self.rows[_D_A])

    def snapshot(self) -> StageState:
        """The current state as a new ``StageState`` (copies)."""
        return StageState(
            amplifier_voltage=self.stages(_V).copy(),
            play=self.stages(slice(_V + 1, None)).copy(),
            creep=self.creep.reshape(self.lags, self.batch, 2).copy(),
            flexure_position=self.stages(_X).copy(),
            flexure_velocity=self.stages(_XDOT).copy(),
        )

    def stages(self, row: int | slice) -> FloatArray:
        """(B, 2) view of one main-buffer row (or (n, B, 2) of a slice of rows)."""
        return self.rows[row].reshape(*np.shape(self.rows[row])[:-1], self.batch, 2)

    def command(self, u: npt.ArrayLike) -> FloatArray:
        """Validate the amplifier input: (B, 2) or (2,) (same for every stage), finite, volts."""
        return _checked_command(u, self.batch)

    def hysteresis(self, out: FloatArray) -> None:
        """
        (H1) in the offset form (H2): ``d = W v + s ((p_1 + p_2) + ... + p_N)`` (m) into ``out``.

        The operators are summed one after the other in operator order, as in ``_ScalarKernel``.
        """
        disc = self.disc
        rows = self.rows
        np.multiply(rows[_V], disc.hysteresis_gain, out=out)
        if self.operators:
            total = self.play_sum
            if self.operators == 1:
                np.copyto(total, rows[_V + 1])
            else:
                np.add(rows[_V + 1], rows[_V + 2], out=total)
            for row in range(_V + 3, _V + 1 + self.operators):
                total += rows[row]
            total *= disc.play_weight
            out += total

    def creep_total(self) -> None:
        """``C = (c_1 + c_2) + ... + c_K`` (m) into its row, lag after lag."""
        total = self.rows[_CREEP]
        np.copyto(total, self.creep[0])
        for lag in range(1, self.lags):
            total += self.creep[lag]

    def advance(self, command: FloatArray) -> None:
        """
        Advance one control period with the amplifier input held (docs/stage_model.md, section 3).

        Per sub-step h (amplifier target T held by the DAC, e = T - v), every stage and axis:
            dv = clip((1 - exp(-h/tau)) e, -S h, S h)                          (A1, A2)
            v += dv;  p_j = clip(p_j - dv, -2 r_j, 0)                           (H2)
            d1 = W v + s sum_j p_j                                              (H1)
            [x, x'] = (Phi [x, x'] + g_hold (d0 + C)) + g_shape (d1 - d0)        (F2)
        with g_shape = g_ramp where the sub-step slews, else g_exp; and once per period the creep
        lags (exact for their mean input):
            c_k = a_k c_k + (1 - a_k) gamma (d_start + d_end) / 2,  a_k = exp(-dt / tau_k)   (C1)
            C = sum_k c_k
        Units: V (v, T, e), m (d, C, c_k, x), m/s (x'). Each sum is evaluated left to right in the
        order written (Phi [x, x'] as ``Phi_0 x + Phi_1 x'``), the order ``_ScalarKernel`` uses.
        """
        disc = self.disc
        rows = self.rows
        # DAC (quantise, saturate) -> amplifier input clamp -> gain -> output clamp, merged (A0)
        target = self.target
        np.multiply(command.reshape(-1), disc.dac_inv_lsb, out=target)
        target += disc.dac_code_offset
        np.rint(target, out=target)
        target *= disc.target_per_code
        target += disc.target_offset
        np.clip(target, disc.target_min, disc.target_max, out=target)

        voltage = rows[_V]
        first_play = _V + 1
        play = rows[first_play:]
        error = self.error
        step_v = self.step_v
        partial = self.partial
        term = self.term
        flexure = rows[:2]
        np.subtract(target, voltage, out=error)
        # |e| only shrinks during the period, so the first sub-step decides whether any row slews;
        # the clip is the identity for the rows that do not
        slewing = bool(
            np.abs(error, out=self.magnitude).max(initial=0.0) * disc.amp_fraction
            > disc.slew_step_v
        )
        np.copyto(self.d_start, rows[_D_A])
        new, old = _D_B, _D_A
        for substep in range(disc.substeps):
            if substep:
                np.subtract(target, voltage, out=error)
            np.multiply(error, disc.amp_fraction, out=step_v)
            if slewing:
                np.greater(
                    np.abs(step_v, out=self.magnitude), disc.slew_step_v, out=self.ramp_mask
                )
                np.clip(step_v, -disc.slew_step_v, disc.slew_step_v, out=step_v)
            voltage += step_v
            play -= step_v
            np.clip(play, disc.play_floor, 0.0, out=play)
            self.hysteresis(rows[new])
            np.add(rows[old], rows[_CREEP], out=self.base)
            np.subtract(rows[new], rows[old], out=self.delta)
            np.multiply(self.phi_x, rows[_X], out=partial)
            np.multiply(self.phi_v, rows[_XDOT], out=term)
            partial += term
            np.multiply(self.g_hold, self.base, out=term)
            partial += term
            np.multiply(self.g_exp, self.delta, out=term)
            if slewing:
                np.multiply(self.g_ramp, self.delta, out=self.ramp)
                self.ramp += partial
            np.add(partial, term, out=flexure)
            if slewing:
                np.copyto(flexure, self.ramp, where=self.ramp_mask)
            new, old = old, new
        if old != _D_A:  # odd sub-step count: the final d is in d_b
            rows[_D_A] = rows[old]
        d_sum = self.d_start
        d_sum += rows[_D_A]
        self.creep *= self.creep_decay
        np.multiply(self.creep_gain, d_sum, out=self.creep_term)
        self.creep += self.creep_term
        self.creep_total()

    def true_position(self) -> FloatArray:
        """(K) applied to the flexure coordinates, (B, 2) m."""
        return _couple(self.stages(_X), self.params)

    def amplifier_voltage(self) -> FloatArray:
        """Stack voltages (B, 2) V (a copy)."""
        return self.stages(_V).copy()


# |x| < 2**51 plus 1.5 * 2**52 lands in [2**52, 2**53), where floats are the integers: the sum
# is x rounded to the nearest integer, ties to even (the hardware's default mode)
_RINT_SHIFT = 6755399441055744.0  # 1.5 * 2**52
_RINT_SHIFT_LIMIT = 2251799813685248.0  # 2**51
_RINT_EXACT = 4503599627370496.0  # 2**52: every float at least this large is an integer


def _rint(value: float) -> float:
    """
    ``numpy.rint`` of one float: nearest integer, ties to even, a zero keeps its sign.

    As numpy: ``rint(-0.3) = -0.0``, ``rint(2.5) = 2.0``.

    ``(x + 1.5 2^52) - 1.5 2^52`` is the hardware's round-to-nearest-even for ``|x| < 2^51`` and
    costs two additions, against ~100 ns for ``float(round(x))``.
    """
    if -_RINT_SHIFT_LIMIT < value < _RINT_SHIFT_LIMIT:
        rounded = (value + _RINT_SHIFT) - _RINT_SHIFT
        return rounded if rounded != 0.0 else math.copysign(0.0, value)
    if -_RINT_EXACT < value < _RINT_EXACT:
        return float(round(value))
    return value  # integral already, or inf / NaN


class _ScalarKernel:
    """
    One stage (B = 1) in Python floats: ``_StageKernel``'s equations, operands and order.

    numpy spends ~1 us per ufunc call on arrays of two elements and a period makes ~150 calls
    (~110 us per sample of one stage); here every equation of ``_StageKernel.advance`` is written
    out per axis with the same operation sequence (a + b + c as (a + b) + c, the same constants
    from ``_discretise``), which IEEE-754 rounds identically (~10 us per sample). The clips follow
    numpy's semantics where ties and zeros could tell them apart: ``np.clip`` with scalar bounds
    keeps a value equal to a bound (and its sign of zero), with the per-operator floor array it
    returns the bound.

    State per axis (suffix _x, _y): v, the plays p_j, the creep lags c_k, the flexure coordinate
    q and its rate w (x, x' of ``_StageKernel``), d and C; flexure coefficients are named by
    row and column over (q, w).
    """

    batch = 1

    def __init__(self, params: StageParams, dt: float) -> None:
        self.params = params
        self.dt = _check_dt(dt)
        self.disc = disc = _discretise(params, self.dt)
        self.operators = params.hysteresis_operators
        self.lags = creep_time_constants_s(params).size
        self._floors = tuple(disc.play_floor[:, 0].tolist())
        (self._phi_qq, self._phi_qw), (self._phi_wq, self._phi_ww) = disc.flexure_phi.tolist()
        self._hold_q, self._hold_w = disc.flexure_hold.tolist()
        self._exp_q, self._exp_w = disc.flexure_exp.tolist()
        self._ramp_q, self._ramp_w = disc.flexure_ramp.tolist()
        self._creep_coefficients = tuple(
            zip(disc.creep_decay.tolist(), disc.creep_gain.tolist(), strict=True)
        )
        self._sensor = _sensor_constants(params)
        self.load(StageState.initial(params))

    def load(self, state: StageState) -> None:
        """Take ``state`` (validated, B = 1) and derive C and d from it."""
        _checked_state(state, self.params, 1, self.lags)
        ((self._v_x, self._v_y),) = state.amplifier_voltage.tolist()
        self._play_x = state.play[:, 0, 0].tolist()
        self._play_y = state.play[:, 0, 1].tolist()
        self._creep_x = state.creep[:, 0, 0].tolist()
        self._creep_y = state.creep[:, 0, 1].tolist()
        ((self._q_x, self._q_y),) = state.flexure_position.tolist()
        ((self._w_x, self._w_y),) = state.flexure_velocity.tolist()
        self._total_x = _sum_in_order(self._creep_x)
        self._total_y = _sum_in_order(self._creep_y)
        self._d_x = self._hysteresis(self._v_x, self._play_x)
        self._d_y = self._hysteresis(self._v_y, self._play_y)

    def snapshot(self) -> StageState:
        """The current state as a new ``StageState`` of B = 1."""
        return StageState(
            amplifier_voltage=np.array([[self._v_x, self._v_y]]),
            play=np.array([self._play_x, self._play_y]).T.reshape(self.operators, 1, 2).copy(),
            creep=np.array([self._creep_x, self._creep_y]).T.reshape(self.lags, 1, 2).copy(),
            flexure_position=np.array([[self._q_x, self._q_y]]),
            flexure_velocity=np.array([[self._w_x, self._w_y]]),
        )

    def _hysteresis(self, voltage: float, play: list[float]) -> float:
        """(H1): ``W v + s ((p_1 + p_2) + ... + p_N)`` (m), as ``_StageKernel.hysteresis``."""
        disc = self.disc
        if not play:
            return disc.hysteresis_gain * voltage
        return disc.hysteresis_gain * voltage + disc.play_weight * _sum_in_order(play)

    def command(self, u: npt.ArrayLike) -> tuple[float, float]:
        """``_checked_command`` for B = 1, returning (u_x, u_y) V; float64 arrays skip numpy."""
        if type(u) is np.ndarray and u.dtype is _FLOAT64 and u.shape in _COMMAND_SHAPES:
            u_x, u_y = (u if u.ndim == 1 else u[0]).tolist()
            if u_x - u_x == 0.0 and u_y - u_y == 0.0:  # both finite (inf - inf is NaN)
                return u_x, u_y
        u_x, u_y = _checked_command(u, 1).reshape(2).tolist()
        return u_x, u_y

    def advance(self, command: tuple[float, float]) -> None:
        """
        ``_StageKernel.advance`` for one stage, operation for operation (see there).

        (A0) ``T = clip(rint(u / q - u_min / q) G q + G u_min, T_min, T_max)`` (V); per sub-step
        (A1, A2), (H2), (H1), (F2); once per period (C1).
        """
        disc = self.disc
        floors = self._floors
        amp_fraction = disc.amp_fraction
        slew = disc.slew_step_v
        hysteresis_gain = disc.hysteresis_gain
        play_weight = disc.play_weight
        phi_qq, phi_qw, phi_wq, phi_ww = self._phi_qq, self._phi_qw, self._phi_wq, self._phi_ww
        hold_q, hold_w = self._hold_q, self._hold_w
        exp_q, exp_w = self._exp_q, self._exp_w
        ramp_q, ramp_w = self._ramp_q, self._ramp_w
        play_x, play_y = self._play_x, self._play_y
        operators = range(self.operators)

        targets = []
        for u in command:
            target = _rint(u * disc.dac_inv_lsb + disc.dac_code_offset)
            target = target * disc.target_per_code + disc.target_offset
            if target < disc.target_min:
                target = disc.target_min
            elif target > disc.target_max:
                target = disc.target_max
            targets.append(target)
        target_x, target_y = targets

        v_x, v_y = self._v_x, self._v_y
        q_x, q_y = self._q_x, self._q_y
        w_x, w_y = self._w_x, self._w_y
        d_x, d_y = self._d_x, self._d_y
        total_x, total_y = self._total_x, self._total_y
        start_x, start_y = d_x, d_y
        error_x = target_x - v_x
        error_y = target_y - v_y
        slewing = max(abs(error_x), abs(error_y)) * amp_fraction > slew
        ramping_x = ramping_y = False
        for substep in range(disc.substeps):
            if substep:
                error_x = target_x - v_x
                error_y = target_y - v_y
            step_x = error_x * amp_fraction
            step_y = error_y * amp_fraction
            if slewing:
                ramping_x = abs(step_x) > slew
                ramping_y = abs(step_y) > slew
                if step_x < -slew:
                    step_x = -slew
                elif step_x > slew:
                    step_x = slew
                if step_y < -slew:
                    step_y = -slew
                elif step_y > slew:
                    step_y = slew
            v_x += step_x
            v_y += step_y
            sum_x = sum_y = 0.0
            for j in operators:
                floor = floors[j]
                p_x = play_x[j] - step_x
                if p_x <= floor:
                    p_x = floor
                elif p_x >= 0.0:
                    p_x = 0.0
                play_x[j] = p_x
                p_y = play_y[j] - step_y
                if p_y <= floor:
                    p_y = floor
                elif p_y >= 0.0:
                    p_y = 0.0
                play_y[j] = p_y
                if j:
                    sum_x += p_x
                    sum_y += p_y
                else:
                    sum_x = p_x
                    sum_y = p_y
            if floors:
                new_x = hysteresis_gain * v_x + play_weight * sum_x
                new_y = hysteresis_gain * v_y + play_weight * sum_y
            else:
                new_x = hysteresis_gain * v_x
                new_y = hysteresis_gain * v_y
            base = d_x + total_x
            delta = new_x - d_x
            part_q = (phi_qq * q_x + phi_qw * w_x) + hold_q * base
            part_w = (phi_wq * q_x + phi_ww * w_x) + hold_w * base
            if ramping_x:
                q_x = part_q + ramp_q * delta
                w_x = part_w + ramp_w * delta
            else:
                q_x = part_q + exp_q * delta
                w_x = part_w + exp_w * delta
            base = d_y + total_y
            delta = new_y - d_y
            part_q = (phi_qq * q_y + phi_qw * w_y) + hold_q * base
            part_w = (phi_wq * q_y + phi_ww * w_y) + hold_w * base
            if ramping_y:
                q_y = part_q + ramp_q * delta
                w_y = part_w + ramp_w * delta
            else:
                q_y = part_q + exp_q * delta
                w_y = part_w + exp_w * delta
            d_x, d_y = new_x, new_y

        creep_x, creep_y = self._creep_x, self._creep_y
        sum_x = start_x + d_x
        sum_y = start_y + d_y
        for k, (decay, gain) in enumerate(self._creep_coefficients):
            c_x = creep_x[k] * decay + gain * sum_x
            c_y = creep_y[k] * decay + gain * sum_y
            creep_x[k] = c_x
            creep_y[k] = c_y
            if k:
                total_x += c_x
                total_y += c_y
            else:
                total_x = c_x
                total_y = c_y
        self._v_x, self._v_y = v_x, v_y
        self._q_x, self._q_y = q_x, q_y
        self._w_x, self._w_y = w_x, w_y
        self._d_x, self._d_y = d_x, d_y
        self._total_x, self._total_y = total_x, total_y

    def _position(self) -> tuple[float, float]:
        """``_couple``: ``A_x = c_yx q_y + q_x``, ``A_y = c_xy q_x + q_y`` (m)."""
        params = self.params
        return (
            self._q_y * params.coupling_y_to_x + self._q_x,
            self._q_x * params.coupling_x_to_y + self._q_y,
        )

    def true_position(self) -> FloatArray:
        """Noise-free displacement (1, 2) m."""
        return np.array([self._position()])

    def amplifier_voltage(self) -> FloatArray:
        """Stack voltages (1, 2) V."""
        return np.array([[self._v_x, self._v_y]])

    def measure(self, noise_x: float, noise_y: float) -> FloatArray:
        """
        ``_sense(true position + noise)`` (m, (1, 2)), operation for operation.

            y = clip(A + n, sensor_min, sensor_max) * k_s                    (S1, V)
            code = clip(rint((y - adc_min) / lsb), 0, 2^bits - 1)            (S2)
            measured = (adc_min + code * lsb) / k_s                          (S3, m)
        """
        low, high, scale, offset, top, lsb_v, adc_min, inverse_gain = self._sensor
        readings = []
        for noise, position in zip((noise_x, noise_y), self._position()):
            reading = noise + position
            if reading < low:
                reading = low
            elif reading > high:
                reading = high
            code = _rint(reading * scale - offset)
            if code < 0.0:
                code = 0.0
            elif code > top:
                code = top
            readings.append((code * lsb_v + adc_min) * inverse_gain)
        return np.array([readings])


_FLOAT64 = np.dtype(np.float64)
_COMMAND_SHAPES = ((2,), (1, 2))


def _sum_in_order(values: list[float]) -> float:
    """``(v_1 + v_2) + ... + v_n`` left to right (the builtin ``sum`` compensates since 3.12)."""
    total = values[0]
    for value in values[1:]:
        total += value
    return total


# --------------------------------------------------------------------------------------------
# Public pure API (python-control style) and the stateful wrapper
# --------------------------------------------------------------------------------------------


def stage_update(
    state: StageState, u: npt.ArrayLike, params: StageParams, dt: float
) -> StageState:
    """
    Next state after one control period ``dt`` (s) with amplifier input ``u`` (B, 2) V held.

    Pure: ``state`` is not modified. See ``_StageKernel.advance`` for the equations (this is the
    numpy kernel at every B; ``PiezoStage`` at B = 1 gives the same numbers bit for bit). Raises
    ``ValueError`` for a non-finite ``u``, a bad shape or a non-positive ``dt``.
    """
    kernel = _StageKernel(params, dt, state.batch)
    command = kernel.command(u)
    kernel.load(state)
    kernel.advance(command)
    return kernel.snapshot()


def stage_output(state: StageState, noise: npt.ArrayLike, params: StageParams) -> FloatArray:
    """
    Measured position (B, 2) m: capacitive sensor + ADC.

        y = clip(A + n, sensor_min, sensor_max) * k_s                    (S1, V)
        code = clip(rint((y - adc_min) / lsb), 0, 2^bits - 1)            (S2)
        measured = (adc_min + code * lsb) / k_s                          (S3, m)
    ``A`` = ``stage_true_position``; ``noise`` n (B, 2) m is added before the range clip.
    """
    noise_m = np.asarray(noise, dtype=np.float64)
    if noise_m.shape != (state.batch, 2):
        raise ValueError(f"noise must have shape ({state.batch}, 2), got {noise_m.shape}")
    if not np.isfinite(noise_m).all():
        raise ValueError("noise contains non-finite values")
    return _sense(stage_true_position(state, params) + noise_m, params)


def _sense(position: FloatArray, params: StageParams) -> FloatArray:
    """(S1)-(S3) in place on ``position`` (true position + noise, m); returns it."""
    low, high, scale, offset, top, lsb_v, adc_min, inverse_gain = _sensor_constants(params)
    np.clip(position, low, high, out=position)
    position *= scale
    position -= offset
    np.rint(position, out=position)
    np.clip(position, 0.0, top, out=position)
    position *= lsb_v
    position += adc_min
    position *= inverse_gain
    return position


#: Noise samples the scalar path draws from the generator at once. Generator.standard_normal
#: yields the same stream in blocks as one (1, 2) draw at a time (ziggurat, one 64-bit word per
#: attempt, nothing cached between calls; test_model_scalar.py checks it); a draw costs ~0.5 us
#: per call against ~10 ns per value in a block.
_NOISE_BLOCK_SAMPLES = 512


class PiezoStage:
    """
    Stateful batch of B simulated stages advanced at a fixed control rate.

    Per sample (architecture.md): ``y = stage.measure()``, ``u = controller(...)``,
    ``stage.step(u)``. Noise: ``numpy.random.Generator(PCG64(seed)).standard_normal((B, 2)) *
    noise_rms``, one draw per ``measure()`` call, so a run is reproducible bit for bit and a batch
    of 1 gives the stream of a single run. ``seed=None`` draws fresh entropy once; ``reset()``
    restarts that same stream.

    B = 1 runs a scalar fast path (``_ScalarKernel``: Python floats, ~4x faster than numpy on
    arrays of two) that gives the numpy kernel's numbers bit for bit, noise included (it takes
    the same normals from the same generator, a block at a time). ``fast_path=False`` runs the
    numpy kernel at B = 1 too (for tests and benchmarks).
    """

    def __init__(
        self,
        params: StageParams,
        control_rate_hz: float,
        batch: int = 1,
        seed: int | None = 0,
        *,
        fast_path: bool = True,
    ) -> None:
        if (
            isinstance(control_rate_hz, bool)
            or not isinstance(control_rate_hz, (int, float, np.integer, np.floating))
            or not math.isfinite(control_rate_hz)
            or control_rate_hz <= 0.0
        ):
            raise ValueError(
                f"control_rate_hz must be a finite positive number, got {control_rate_hz!r}"
            )
        if seed is not None and (
            isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0
        ):
            raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
        if not isinstance(fast_path, bool):
            raise ValueError(f"fast_path must be a bool, got {fast_path!r}")
        _check_batch(batch)
        self.params = params
        self.control_rate_hz = float(control_rate_hz)
        dt = 1.0 / self.control_rate_hz
        self._scalar: _ScalarKernel | None = (
            _ScalarKernel(params, dt) if batch == 1 and fast_path else None
        )
        self._kernel: _StageKernel | _ScalarKernel = (
            self._scalar if self._scalar is not None else _StageKernel(params, dt, batch)
        )
        self._seed = np.random.SeedSequence(seed)
        self.reset()

    @property
    def batch(self) -> int:
        """Number of stages B."""
        return self._kernel.batch

    @property
    def dt(self) -> float:
        """Control period (s)."""
        return self._kernel.dt

    @property
    def substeps(self) -> int:
        """Internal sub-steps per control period."""
        return self._kernel.disc.substeps

    @property
    def time(self) -> float:
        """Time since reset (s): steps / control_rate_hz."""
        return self._steps / self.control_rate_hz

    @property
    def true_position(self) -> FloatArray:
        """Noise-free displacement (B, 2) m."""
        return self._kernel.true_position()

    @property
    def amplifier_voltage(self) -> FloatArray:
        """Stack voltages (B, 2) V."""
        return self._kernel.amplifier_voltage()

    @property
    def state(self) -> StageState:
        """Snapshot (copy) of the plant state."""
        return self._kernel.snapshot()

    def reset(self) -> None:
        """Back to ``StageState.initial``, time 0 and the start of the noise stream."""
        self._kernel.load(StageState.initial(self.params, self.batch))
        self._steps = 0
        self._rng = np.random.Generator(np.random.PCG64(self._seed))
        self._noise: list[float] = []
        self._noise_next = 0

    def measure(self) -> FloatArray:
        """
        Sensor reading (B, 2) m at the current time (``stage_output`` with fresh noise).

        Time does not advance.
        """
        if self._scalar is not None:
            index = self._noise_next
            if index == len(self._noise):
                block = self._rng.standard_normal(2 * _NOISE_BLOCK_SAMPLES)
                block *= self.params.noise_rms
                self._noise = block.tolist()
                index = 0
            self._noise_next = index + 2
            return self._scalar.measure(self._noise[index], self._noise[index + 1])
        noise = self._rng.standard_normal((self.batch, 2))
        noise *= self.params.noise_rms
        noise += self._kernel.true_position()
        return _sense(noise, self.params)

    def step(self, u: npt.ArrayLike) -> None:
        """
        Advance one control period with amplifier input ``u`` ((B, 2) or (2,) V) held.

        A non-finite or mis-shaped ``u`` raises ``ValueError`` and leaves the state unchanged.
        """
        kernel = self._kernel
        kernel.advance(kernel.command(u))  # type: ignore[arg-type]
        self._steps += 1
