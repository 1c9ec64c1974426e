# SPDX-License-Identifier: Apache-2.0
"""
Controller design from a stage model (true or identified), with stated stability margins.

The design model per axis (SI: V of amplifier input, m, s, Hz), the linear part of ``ccc_sim``:

    G(s) = g * w0^2 / (s^2 + 2 zeta w0 s + w0^2) * 1 / (tau_a s + 1) * exp(-s T_d)

with ``g = ccc_sim.model.nominal_gain_m_per_volt`` (m/V), ``w0 = 2 pi resonance_hz``, ``zeta =
damping_ratio``, ``tau_a = 1 / (2 pi amplifier_bandwidth_hz)`` and ``T_d`` an extra
input-to-measurement delay (s, a third-order Pade approximant). It is sampled with a zero-order
hold at the control rate (``G(z)``, python-control's ``sample_system``): ``u_k`` computed from
``y_k`` is held over ``[t_k, t_k+1)`` and first seen in ``y_k+1`` (the one sample of the loop,
docs/architecture.md); each entry of ``delay_samples`` adds ``z^-n`` on top (1 = the driver's
``realtime`` mode, which writes the command one tick later), and the margins must hold for every
entry.

The loop along the path normal is the worst case of the law (``ccc_controller.law``): with the
linear estimator ``eps = (I - t t^T) e``, so along ``t`` the controller is the axial PI alone and
along ``n`` it is the axial PI plus the cross-coupling PI:

    C_t(z) = kp + ki dt z / (z - 1),    C_n(z) = (kp + kd) + (ki + kci) dt z / (z - 1)   (V/m)
    L(z)   = C(z) N(z) s_h G(z)

``N(z)`` is the notch on the command and ``s_h`` the small-signal gain of the hysteresis relative
to ``g``: the piezo's slope is ``w0_PI`` just after a reversal and ``W = w0_PI + N s`` with every
play operator sliding (``ccc_sim.model.HysteresisOperators``; 0.8 and 1.2 on the shipped stack),
so every margin is taken over both ends and 1. The quantisation of the 16-bit DAC (0.305 mV, 1.83
nm of travel) and ADC (1.53 nm) does not enter the linear margins; ``Design.notes`` states them
and their amplification by the resonance.
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import functools
import math
import os
from typing import Any

import control
import numpy as np
import yaml

from ccc_controller.notch import notch_coefficients
from ccc_sim.model import (
    dac_lsb_v,
    hysteresis_operators,
    measurement_lsb_m,
    nominal_gain_m_per_volt,
    StageParams,
)

#: PI zero times ``Ti = kp / ki`` (s) the axial search tries; 0 is integral-only.
INTEGRAL_TIMES_S: tuple[float, ...] = (0.0, 1e-3, 4e-3)


@dataclasses.dataclass(frozen=True)
class PlantModel:
    """
    The linear design model of one axis (see the module docstring), SI units.

    ``gain_m_per_v`` g; ``gain_scales``: small-signal gains relative to g (hysteresis slopes);
    ``delay_s`` T_d; ``delay_samples`` the extra whole-sample delays the margins must survive.
    """

    gain_m_per_v: float
    resonance_hz: float
    damping: float
    amplifier_bandwidth_hz: float
    delay_s: float
    rate_hz: float
    delay_samples: tuple[int, ...] = (0,)
    gain_scales: tuple[float, ...] = (1.0,)

    @property
    def dt(self) -> float:
        """Sample period (s)."""
        return 1.0 / self.rate_hz

    def continuous(self) -> control.TransferFunction:
        """``G(s)`` (m/V), the delay as a third-order Pade approximant."""
        w0 = 2.0 * math.pi * self.resonance_hz
        tau = 1.0 / (2.0 * math.pi * self.amplifier_bandwidth_hz)
        plant = control.tf([self.gain_m_per_v * w0 * w0], [1.0, 2.0 * self.damping * w0, w0 * w0])
        plant = plant * control.tf([1.0], [tau, 1.0])
        if self.delay_s > 0.0:
            plant = plant * control.tf(*control.pade(self.delay_s, 3))
        return plant

    def discrete(self, extra_samples: int = 0) -> control.TransferFunction:
        """``G(z) z^-extra_samples`` (zero-order hold at ``rate_hz``)."""
        plant = control.sample_system(self.continuous(), self.dt, "zoh")
        if extra_samples:
            plant = plant * control.tf([1.0], [1.0] + [0.0] * extra_samples, self.dt)
        return plant

    def peak_frequency_hz(self) -> float:
        """Where ``|G(e^jwT)|`` peaks in ``(0, rate/2)`` (Hz): the resonance or its alias."""
        plant = self.discrete()
        nyquist = 0.5 * self.rate_hz
        grid = np.linspace(0.02 * nyquist, 0.998 * nyquist, 20000)
        magnitude = np.abs(plant(np.exp(2j * np.pi * grid * self.dt)))
        return float(grid[int(np.argmax(magnitude))])


def plant_model(
    stage: StageParams,
    rate_hz: float = 1000.0,
    delay_s: float = 0.0,
    delay_samples: Sequence[int] = (0, 1),
) -> PlantModel:
    """The design model of ``stage`` at ``rate_hz`` (Hz); ``delay_s`` (s) beyond the ZOH."""
    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0.0):
        raise ValueError(f"rate_hz must be a positive number of Hz, got {rate_hz!r}")
    if not (math.isfinite(delay_s) and 0.0 <= delay_s < 0.1):
        raise ValueError(
            f"delay_s must be in [0, 0.1) s (input-to-measurement delay), got {delay_s}"
        )
    samples = tuple(int(n) for n in delay_samples)
    if not samples or min(samples) < 0:
        raise ValueError(f"delay_samples must be whole samples >= 0, got {delay_samples!r}")
    nominal = nominal_gain_m_per_volt(stage)
    operators = hysteresis_operators(stage)
    per_stack_volt = stage.stroke_m / stage.stroke_voltage_v
    scales = sorted(
        {1.0, operators.reversible_gain_m_per_v / per_stack_volt,
         operators.total_gain_m_per_v / per_stack_volt}
    )
    return PlantModel(
        gain_m_per_v=nominal,
        resonance_hz=stage.resonance_hz,
        damping=stage.damping_ratio,
        amplifier_bandwidth_hz=stage.amplifier_bandwidth_hz,
        delay_s=float(delay_s),
        rate_hz=float(rate_hz),
        delay_samples=samples,
        gain_scales=tuple(scales),
    )


@dataclasses.dataclass(frozen=True)
class Notch:
    """Notch on the command: centre (Hz, 0 = off), -3 dB width (Hz), linear depth at the centre."""

    frequency_hz: float
    bandwidth_hz: float
    depth: float

    def transfer_function(self, dt: float) -> control.TransferFunction:
        """``N(z)`` (1 when off)."""
        if self.frequency_hz <= 0.0:
            return control.tf([1.0], [1.0], dt)
        b0, b1, b2, a1, a2 = notch_coefficients(
            self.frequency_hz, self.bandwidth_hz, self.depth, dt
        )
        return control.tf([b0, b1, b2], [1.0, a1, a2], dt)


@dataclasses.dataclass(frozen=True)
class Margins:
    """Worst margins over gain scales and delays: gain (dB), phase (deg), crossover (Hz)."""

    gain_margin_db: float
    phase_margin_deg: float
    crossover_hz: float
    stable: bool


def pi_controller(kp: float, ki: float, dt: float) -> control.TransferFunction:
    """``C(z) = kp + ki dt z / (z - 1)`` (V/m), the law's backward-Euler PI."""
    return control.tf([kp + ki * dt, -kp], [1.0, -1.0], dt)


def _frequency_grid(rate_hz: float) -> np.ndarray:
    """Log-spaced analysis frequencies (Hz) from 0.01 Hz to just below Nyquist, plus Nyquist."""
    nyquist = 0.5 * rate_hz
    return np.append(np.geomspace(1e-2, nyquist * (1.0 - 1e-6), 12000), nyquist)


def frequency_margins(
    response: np.ndarray, frequencies_hz: np.ndarray
) -> tuple[float, float, float]:
    """
    Gain margin (dB), phase margin (deg) and lowest crossover (Hz) of a loop's response.

    ``response`` is ``L(e^{j 2 pi f dt})`` on ``frequencies_hz`` (ascending, starting well below
    the crossover). Gain margin: the smallest ``-20 log10 |L|`` where the unwrapped phase crosses
    an odd multiple of -180 deg (linear interpolation; at Nyquist ``L`` is real, so a negative
    ``L`` there is a crossing too); phase margin: the smallest ``180 + phase`` (wrapped to
    [-180, 180)) where ``|L|`` crosses 1. ``inf`` where there is no crossing.
    """
    magnitude = np.abs(response)
    phase = np.degrees(np.unwrap(np.angle(response)))
    gains = []
    shifted = (phase + 180.0) / 360.0  # integer at every -180 deg (mod 360) crossing
    index = np.nonzero(np.floor(shifted[:-1]) != np.floor(shifted[1:]))[0]
    for i in index:
        level = max(np.floor(shifted[i]), np.floor(shifted[i + 1]))
        fraction = (level - shifted[i]) / (shifted[i + 1] - shifted[i])
        log_gain = np.log10(magnitude[i]) + fraction * (
            np.log10(magnitude[i + 1]) - np.log10(magnitude[i])
        )
        gains.append(-20.0 * float(log_gain))
    if response[-1].real < 0.0:
        gains.append(-20.0 * float(np.log10(magnitude[-1])))
    phases = []
    log_magnitude = np.log10(np.maximum(magnitude, 1e-300))
    index = np.nonzero(np.sign(log_magnitude[:-1]) != np.sign(log_magnitude[1:]))[0]
    for i in index:
        fraction = -log_magnitude[i] / (log_magnitude[i + 1] - log_magnitude[i])
        at = phase[i] + fraction * (phase[i + 1] - phase[i])
        phases.append((float(at) + 180.0 + 180.0) % 360.0 - 180.0)
    crossover = (
        float(frequencies_hz[index[0]]) if index.size else math.nan
    )
    return (min(gains, default=math.inf), min(phases, default=math.inf), crossover)


@functools.lru_cache(maxsize=32)
def _plant_on_grid(model: PlantModel, extra: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(num, den, G(e^{j w dt}) on _frequency_grid)`` of ``G(z) z^-extra``, computed once."""
    plant = model.discrete(extra)
    num, den = (np.asarray(c[0][0], dtype=float) for c in control.tfdata(plant))
    z = np.exp(2j * np.pi * _frequency_grid(model.rate_hz) * model.dt)
    return num, den, np.polyval(num, z) / np.polyval(den, z)


def loop_margins(model: PlantModel, notch: Notch, kp: float, ki: float) -> Margins:
    """
    Margins of ``L(z) = C(z) N(z) s_h G(z) z^-n`` (module docstring), the worst over ``s_h`` and n.

    ``C N`` and ``G`` (python-control's ``sample_system``) are evaluated on a dense grid and the
    margins read off it (``frequency_margins``): python-control's own ``margin`` /
    ``stability_margins`` misreport crossings on these loops (a notch almost cancelling a Q = 17
    resonance leaves near-cancelled pole-zero pairs). ``crossover_hz`` is the lowest unit-gain
    crossing at the nominal gain and the first listed delay; ``stable``: every closed-loop pole
    (roots of ``den + s_h num``) inside the unit circle, for every case.
    """
    dt = model.dt
    controller = pi_controller(kp, ki, dt) * notch.transfer_function(dt)
    c_num, c_den = (np.asarray(c[0][0], dtype=float) for c in control.tfdata(controller))
    frequencies = _frequency_grid(model.rate_hz)
    z = np.exp(2j * np.pi * frequencies * dt)
    c_response = np.polyval(c_num, z) / np.polyval(c_den, z)
    gain_margin, phase_margin, crossover, stable = math.inf, math.inf, math.nan, True
    for extra in model.delay_samples:
        p_num, p_den, p_response = _plant_on_grid(model, extra)
        num = np.polymul(c_num, p_num)
        den = np.polymul(c_den, p_den)
        width = max(num.size, den.size)
        num = np.pad(num, (width - num.size, 0))
        den = np.pad(den, (width - den.size, 0))
        unit = c_response * p_response
        for scale in model.gain_scales:
            gm, pm, wc = frequency_margins(scale * unit, frequencies)
            gain_margin = min(gain_margin, gm)
            phase_margin = min(phase_margin, pm)
            if extra == model.delay_samples[0] and scale == 1.0:
                crossover = wc
            stable = stable and bool(np.all(np.abs(np.roots(den + scale * num)) < 1.0))
    return Margins(gain_margin, phase_margin, crossover, stable)


def aliased_frequency_hz(frequency_hz: float, rate_hz: float) -> float:
    """Where a tone of ``frequency_hz`` appears when sampled at ``rate_hz``: ``|f - n f_s|`` Hz."""
    return abs(frequency_hz - rate_hz * round(frequency_hz / rate_hz))


def design_notch(model: PlantModel, bandwidth_fraction: float = 0.25, depth: float = 0.0) -> Notch:
    """
    Notch at the resonance as the sampled loop sees it (its alias when above Nyquist).

    Width ``bandwidth_fraction`` of the centre (0.25: 100 Hz at 400 Hz), so a 3 % error of the
    identified resonance still leaves the peak attenuated by more than 15 dB; kept inside
    ``(0, Nyquist)``.
    """
    if not 0.0 < bandwidth_fraction < 1.0:
        raise ValueError(f"bandwidth_fraction must be in (0, 1), got {bandwidth_fraction}")
    nyquist = 0.5 * model.rate_hz
    centre = aliased_frequency_hz(model.resonance_hz, model.rate_hz)
    if not 0.02 * nyquist < centre < 0.98 * nyquist:
        raise ValueError(
            f"the resonance {model.resonance_hz:g} Hz appears at {centre:g} Hz at "
            f"{model.rate_hz:g} Hz sampling, too close to 0 or Nyquist for a notch; change the "
            "control rate or design with notch=False"
        )
    width = min(bandwidth_fraction * centre, 0.5 * (nyquist - centre) + 0.25 * centre)
    return Notch(frequency_hz=centre, bandwidth_hz=width, depth=depth)


def _meets(margins: Margins, gain_margin_db: float, phase_margin_deg: float) -> bool:
    return (
        margins.stable
        and margins.gain_margin_db >= gain_margin_db
        and margins.phase_margin_deg >= phase_margin_deg
    )


def max_integral_gain(
    model: PlantModel,
    notch: Notch,
    integral_time_s: float,
    gain_margin_db: float,
    phase_margin_deg: float,
) -> float:
    """Largest ``ki`` (V/(m s)) with ``kp = ki * integral_time_s`` meeting both margins."""
    g = model.gain_m_per_v

    def ok(kig: float) -> bool:
        ki = kig / g
        return _meets(
            loop_margins(model, notch, ki * integral_time_s, ki), gain_margin_db, phase_margin_deg
        )

    low, high = 0.0, 10.0
    while ok(high):
        low, high = high, 2.0 * high
        if high > 1e6:
            break
    for _ in range(30):
        middle = 0.5 * (low + high)
        if ok(middle):
            low = middle
        else:
            high = middle
        if high - low < 2e-3 * high:
            break
    return low / g


@dataclasses.dataclass(frozen=True)
class Design:
    """
    A complete controller design (SI units) and the margins it was designed to.

    ``kp, ki`` axial PI; ``kd, kci`` cross-coupling PI (the normal-direction loop has ``kp + kd``
    and ``ki + kci``); ``ff_position_gain`` = 1/g (V/m); ``ff_velocity_gain`` (V/(m/s));
    ``hysteresis_thresholds_v`` / ``hysteresis_weights_m_per_v``: the stage's forward
    Prandtl-Ishlinskii model in amplifier-input volts; ``axial`` / ``normal`` the margins of the
    two loops; ``notes`` plain-text statements for the parameter file.
    """

    rate_hz: float
    model: PlantModel
    notch: Notch
    kp: float
    ki: float
    kd: float
    kci: float
    ff_position_gain: float
    ff_velocity_gain: float
    hysteresis_feedforward: bool
    hysteresis_thresholds_v: tuple[float, ...]
    hysteresis_weights_m_per_v: tuple[float, ...]
    gain_margin_db: float
    phase_margin_deg: float
    axial: Margins
    normal: Margins
    notes: tuple[str, ...]

    def parameters(self) -> dict[str, Any]:
        """
        The ``ccc_controller`` parameters of this design (shared11.md names, per axis).

        With ``hysteresis_feedforward`` the inverse PI model is the position feed-forward and
        ``ff_position_gain`` is written 0 (the controller refuses both at once); without it
        ``ff_position_gain = 1 / g``.
        """
        position_gain = 0.0 if self.hysteresis_feedforward else float(self.ff_position_gain)
        thresholds = [float(v) for v in self.hysteresis_thresholds_v]
        weights = [float(v) for v in self.hysteresis_weights_m_per_v]
        values: dict[str, Any] = {
            "control_rate": float(self.rate_hz),
            "cross_coupling": True,
            "hysteresis_feedforward": bool(self.hysteresis_feedforward),
            "plant_delay": float(self.model.delay_s),
        }
        for axis in "xy":
            values.update(
                {
                    f"kp_{axis}": float(self.kp),
                    f"ki_{axis}": float(self.ki),
                    f"kd_{axis}": float(self.kd),
                    f"kci_{axis}": float(self.kci),
                    f"ff_position_gain_{axis}": position_gain,
                    f"ff_velocity_gain_{axis}": float(self.ff_velocity_gain),
                    f"notch_frequency_{axis}": float(self.notch.frequency_hz),
                    f"notch_bandwidth_{axis}": float(self.notch.bandwidth_hz),
                    f"notch_depth_{axis}": float(self.notch.depth),
                    f"hysteresis_thresholds_{axis}": thresholds,
                    f"hysteresis_weights_{axis}": weights,
                    f"plant_gain_{axis}": float(self.model.gain_m_per_v),
                    f"plant_resonance_{axis}": float(self.model.resonance_hz),
                    f"plant_damping_{axis}": float(self.model.damping),
                }
            )
        return values


def hysteresis_model(stage: StageParams) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """
    The stage's Prandtl-Ishlinskii model in amplifier-input units: (thresholds V, weights m/V).

    ``ccc_sim`` works in stack volts ``v = a u`` (``a = amplifier_gain``): ``d = w0 v + s sum_j
    (z_j - r_j)``. In amplifier-input volts ``u`` the same model is ``y = sum_i w_i F_{r_i}[u]``
    with ``r_0 = 0`` (``F_0[u] = u``), ``w_0 = a w0`` and, for j >= 1, ``r_j / a`` and ``a s``;
    the constant ``-s sum r_j`` is the integrator's. The stage starts with every play operator at
    its reset state ``z_j = r_j`` (after a full 0..V..0 cycle), which an inverse must start from.
    """
    operators = hysteresis_operators(stage)
    gain = stage.amplifier_gain
    thresholds = (0.0, *(float(r) / gain for r in operators.thresholds_v))
    weights = (
        operators.reversible_gain_m_per_v * gain,
        *([operators.play_weight_m_per_v * gain] * operators.thresholds_v.size),
    )
    return thresholds, weights


def design(
    stage: StageParams,
    rate_hz: float = 1000.0,
    *,
    delay_s: float = 0.0,
    delay_samples: Sequence[int] = (0, 1),
    gain_margin_db: float = 6.0,
    phase_margin_deg: float = 45.0,
    crossover_hz: float | None = None,
    axial_share: float = 0.5,
    notch: bool = True,
    notch_bandwidth_fraction: float = 0.25,
    velocity_feedforward: bool = True,
    hysteresis_feedforward: bool = True,
) -> Design:
    """
    Design the controller for ``stage`` at ``rate_hz`` (Hz).

    1. The notch at the sampled plant's peak (``design_notch``).
    2. The normal-direction loop (axial PI + cross-coupling PI): for each PI zero time ``Ti`` in
       ``INTEGRAL_TIMES_S`` the largest integral gain meeting ``gain_margin_db`` (dB) and
       ``phase_margin_deg`` (deg) over every gain scale and delay, the largest of those; with
       ``crossover_hz`` the integral-only gain that puts the nominal crossover there instead
       (``ValueError`` if that misses a margin).
    3. The axial loop gets ``axial_share`` of those gains (0.5: 6 dB more gain margin along the
       path, the paper's "same axial gains" comparison), the cross-coupling PI the rest:
       ``kd = (1 - share) K_P``, ``kci = (1 - share) K_I``.
    4. Feed-forward: ``ff_position_gain = 1 / g``; ``ff_velocity_gain = T_lag / g`` with the
       low-frequency lag ``T_lag = dt / 2 (ZOH) + tau_a + 2 zeta / w0 + T_d`` (s), so ``u_ff(t) =
       P(t + T_lag) / g`` to first order; the inverse-hysteresis model (``hysteresis_model``).
    """
    if not 0.0 < axial_share <= 1.0:
        raise ValueError(f"axial_share must be in (0, 1], got {axial_share}")
    if gain_margin_db < 0.0 or not 0.0 <= phase_margin_deg < 90.0:
        raise ValueError(
            f"margins must be >= 0 dB and in [0, 90) deg, got {gain_margin_db}, {phase_margin_deg}"
        )
    model = plant_model(stage, rate_hz, delay_s, delay_samples)
    g = model.gain_m_per_v
    chosen = design_notch(model, notch_bandwidth_fraction) if notch else Notch(0.0, 0.0, 0.0)
    if crossover_hz is not None:
        ki_total = 2.0 * math.pi * crossover_hz / g
        for _ in range(20):  # the sampled loop's crossover is a little off ki g / w
            achieved = loop_margins(model, chosen, 0.0, ki_total).crossover_hz
            ki_total *= crossover_hz / achieved
        kp_total = 0.0
        normal = loop_margins(model, chosen, kp_total, ki_total)
        if not _meets(normal, gain_margin_db, phase_margin_deg):
            raise ValueError(
                f"a {crossover_hz} Hz crossover misses the margins (gain "
                f"{normal.gain_margin_db:.1f} dB, phase {normal.phase_margin_deg:.1f} deg); "
                "choose a lower one or None"
            )
    else:
        candidates = []
        for integral_time in INTEGRAL_TIMES_S:
            ki = max_integral_gain(model, chosen, integral_time, gain_margin_db, phase_margin_deg)
            candidates.append((ki, -integral_time))
        ki_total, minus_time = max(candidates)
        kp_total = ki_total * -minus_time
        normal = loop_margins(model, chosen, kp_total, ki_total)
    axial = loop_margins(model, chosen, axial_share * kp_total, axial_share * ki_total)
    dt = model.dt
    lag = 0.5 * dt + 1.0 / (2.0 * math.pi * stage.amplifier_bandwidth_hz)
    lag += 2.0 * stage.damping_ratio / (2.0 * math.pi * stage.resonance_hz) + model.delay_s
    thresholds, weights = hysteresis_model(stage)
    dac_m = dac_lsb_v(stage) * g
    noise_gain = math.sqrt(math.pi * stage.resonance_hz * dt / (2.0 * stage.damping_ratio))
    notes = (
        f"plant g = {g:.4g} m/V, resonance {stage.resonance_hz:g} Hz, damping "
        f"{stage.damping_ratio:g}, amplifier {stage.amplifier_bandwidth_hz:g} Hz, delay "
        f"{model.delay_s:g} s, ZOH at {rate_hz:g} Hz",
        f"margins over hysteresis gain scales {[round(s, 3) for s in model.gain_scales]} and "
        f"extra delays {list(model.delay_samples)} samples:",
        f"  normal loop (PI + cross-coupling): gain {normal.gain_margin_db:.1f} dB, phase "
        f"{normal.phase_margin_deg:.1f} deg, crossover {normal.crossover_hz:.1f} Hz",
        f"  axial loop (PI alone): gain {axial.gain_margin_db:.1f} dB, phase "
        f"{axial.phase_margin_deg:.1f} deg, crossover {axial.crossover_hz:.1f} Hz",
        f"  required: gain >= {gain_margin_db:g} dB, phase >= {phase_margin_deg:g} deg",
        f"quantisation: DAC step {dac_lsb_v(stage) * 1e3:.3f} mV = {dac_m * 1e9:.2f} nm of "
        "travel, "
        f"ADC step {measurement_lsb_m(stage) * 1e9:.2f} nm; white DAC noise through the "
        f"resonance: x{noise_gain:.1f} in RMS ({dac_m / math.sqrt(12) * noise_gain * 1e9:.2f} nm)",
    )
    return Design(
        rate_hz=float(rate_hz),
        model=model,
        notch=chosen,
        kp=axial_share * kp_total,
        ki=axial_share * ki_total,
        kd=(1.0 - axial_share) * kp_total,
        kci=(1.0 - axial_share) * ki_total,
        ff_position_gain=1.0 / g,
        ff_velocity_gain=lag / g if velocity_feedforward else 0.0,
        hysteresis_feedforward=bool(hysteresis_feedforward),
        hysteresis_thresholds_v=thresholds,
        hysteresis_weights_m_per_v=weights,
        gain_margin_db=float(gain_margin_db),
        phase_margin_deg=float(phase_margin_deg),
        axial=axial,
        normal=normal,
        notes=notes,
    )


class _NoAliasDumper(yaml.SafeDumper):
    """Writes a repeated list twice: rcl's parameter-file parser knows no YAML anchors."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def write_params_yaml(
    design_: Design, path: str | os.PathLike[str], names: Sequence[str] | None = None
) -> None:
    """
    Write ``design_`` as a ``ccc_controller: ros__parameters:`` file (``--params-file``).

    The header comments state the model and the margins. ``names``: write only these parameters
    (e.g. the names ``ccc_controller.parameters.TABLE`` declares), None = all of the design.
    """
    values = design_.parameters()
    if names is not None:
        values = {name: value for name, value in values.items() if name in set(names)}
    header = [
        "# SPDX-License-Identifier: Apache-2.0",
        "# ccc_controller parameters designed by ccc_commission.design (SI: V/m, V/(m s), Hz, s).",
        *(f"# {note}" for note in design_.notes),
    ]
    body = yaml.dump(
        {"ccc_controller": {"ros__parameters": values}},
        Dumper=_NoAliasDumper,
        sort_keys=False,
        default_flow_style=None,
    )
    with open(path, "w", encoding="utf-8") as stream:
        stream.write("\n".join(header) + "\n" + body)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m ccc_commission.design --stage STAGE.yaml --out controller.yaml``."""
    import argparse
    import sys

    parser = argparse.ArgumentParser(
        prog="ccc_design",
        description="Controller parameters with stated margins from a stage model.",
    )
    parser.add_argument("--stage", help="stage-model YAML (default: ccc_sim's shipped stage)")
    parser.add_argument("--rate", type=float, default=1000.0, help="control rate (Hz)")
    parser.add_argument("--delay", type=float, default=0.0, help="extra plant delay (s)")
    parser.add_argument("--gain-margin", type=float, default=6.0, help="dB, default 6")
    parser.add_argument("--phase-margin", type=float, default=45.0, help="deg, default 45")
    parser.add_argument("--no-notch", action="store_true", help="design without the notch")
    parser.add_argument(
        "--live-only", action="store_true",
        help="write only the parameters that can change at run time (for ros2 param load)",
    )
    parser.add_argument("--out", required=True, help="controller parameter file to write")
    args = parser.parse_args(argv)
    try:
        stage = StageParams.from_yaml(args.stage) if args.stage else StageParams.default()
        result = design(
            stage,
            args.rate,
            delay_s=args.delay,
            gain_margin_db=args.gain_margin,
            phase_margin_deg=args.phase_margin,
            notch=not args.no_notch,
        )
        names = None
        if args.live_only:
            from ccc_controller.parameters import LAW_PARAMETERS

            names = LAW_PARAMETERS
        write_params_yaml(result, args.out, names)
    except (ValueError, OSError) as error:
        print(f"ccc_design: {error}", file=sys.stderr)
        return 2
    print("\n".join(result.notes))
    print(f"written: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
