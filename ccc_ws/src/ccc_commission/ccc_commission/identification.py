# SPDX-License-Identifier: Apache-2.0
"""
Identification of a piezo XY stage from one recorded experiment (``excitation.Plan``), ROS-free.

Input: the plan's commands ``u`` (n, 2) V and the measured positions ``y`` (n, 2) m, where
``y[k]`` is sample k and ``u[k]`` the command answering it (held over the next period). Steps:

1. FRF (``estimate_frf``): for each excited axis j, the periodic steady state of its multisine
   (transient periods dropped, a slow creep drift removed), the DFT of every period, averaged:
       H_ij(f_l) = mean_p Y_i,p(f_l) / U_j(f_l)            (m/V; i output, j input)
   coherence ``|mean_p Y|^2 / mean_p |Y|^2`` (1 without noise), noise std of H from the spread.
2. Coupling (``coupling_from_frf``): ``c_xy = Re mean H_yx / H_xx`` (y moved per x motion) and
   ``c_yx`` over the lines below a third of the resonance; ``q = y K^-1`` undoes it
   (``K = [[1, c_xy], [c_yx, 1]]``, row vectors as in ``ccc_sim.model.coupling_matrix``).
3. Quasi-static hysteresis and creep (``fit_quasi_static``), per axis on the step and the slow
   cycle, in ccc_sim's structure (Prandtl-Ishlinskii, thresholds r_j = j V / (2 (N + 1)) of the
   template, equal play weights, decade creep lags, docs/stage_model.md H1, H2, C1):
       q = off + C_gamma[W u + s sum_j p_j],  C_gamma[x] = x + gamma sum_k lag_k[x]
   with u the commands interpolated at ``k - d`` (``_input_seen``: d = 1/2 for the ZOH's hold plus
   the lag, 2 zeta / w and whole samples of delay from step 4: the slow motion follows the held
   staircase's midpoints, not the held value; with d = 1 creep came out 3.5 % low),
   linear least squares in (off, W, s) for each gamma, gamma by a bounded scalar search. Then
   ``w0 = W - N s``, stroke ``w0 V + s sum (V - 2 r_j)``, loop width fraction
   ``s sum min(2 r_j, V - 2 r_j) / stroke`` and the static (nominal) gain ``stroke / V`` (m/V).
   ``fit_prandtl_ishlinskii``: the general PI model ``q = off + C_gamma[sum_i w_i F_{r_i}[u]]``
   for given thresholds, weights by non-negative least squares (the controller's feed-forward).
4. Dynamics (``fit_axis``): the FRF of each direct term against the exact ZOH discretisation of
       G(s) = K C_gamma(s) w^2 / (s^2 + 2 zeta w s + w^2) / (1 + s tau),   times z^-m
   (small-signal static gain K m/V, resonance w = 2 pi f_n, damping zeta, the amplifier's lag tau,
   m whole samples of transport delay besides the ZOH's own sample: 0 in lockstep, 1 in real
   time), least squares on the relative complex error. Every local minimum of a grid over f_n is
   refined: a resonance above the Nyquist limit appears aliased (at fs - f_n), its images have the
   same discrete poles, and only the ZOH numerator of the exact model tells them apart (a fit with
   a fractional delay instead of the lag could not: 1400 Hz fitted 400 Hz data to 0.5 %).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Sequence

import numpy as np
import numpy.typing as npt
import scipy.linalg
import scipy.optimize
import scipy.signal

from ccc_commission.excitation import Plan
from ccc_sim.model import (
    creep_time_constants_s,
    measurement_lsb_m,
    PiezoStage,
    StageParams,
)

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]


def run_offline(plan: Plan, params: StageParams, seed: int = 0) -> FloatArray:
    """
    Run ``plan`` on ``ccc_sim.model`` as the driver does in lockstep; the positions (n, 2) m.

    Per sample: ``y[k] = stage.measure()``, then ``stage.step(plan.commands[k])``.
    """
    stage = PiezoStage(params, plan.config.sample_rate_hz, seed=seed)
    positions = np.empty_like(plan.commands)
    for k, command in enumerate(plan.commands):
        positions[k] = stage.measure()[0]
        stage.step(command)
    return positions


def _check_record(plan: Plan, positions: npt.ArrayLike) -> FloatArray:
    y = np.asarray(positions, dtype=np.float64)
    if y.shape != plan.commands.shape:
        raise ValueError(
            f"positions must have the plan's shape {plan.commands.shape} (one sample per "
            f"command), got {y.shape}: was the run cut short?"
        )
    if not np.isfinite(y).all():
        raise ValueError("positions contain non-finite values")
    return y


# --------------------------------------------------------------------------------------------
# 1. Frequency response
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class FrequencyResponse:
    """``response[l, i, j]``: output i per input j at ``frequencies_hz[l]`` (m/V)."""

    frequencies_hz: FloatArray
    response: ComplexArray
    coherence: FloatArray
    std: FloatArray
    noise_rms_m: FloatArray  # (2,) per-sample noise of each output (m), from the period spread


def _remove_drift(periods: FloatArray, dt: float) -> FloatArray:
    """
    Subtract a slow drift (creep) ``d(t) = sum_j c_j t^j``, j = 1..3, from periods (P, N).

    Model y[p, n] = s[n] + d(t[p, n]); eliminating s (the period mean) leaves
    y - mean_p y = sum_j c_j (t^j - mean_p t^j): linear least squares in c (identified from the
    steps between periods and the in-period curvature); then y - d(t).
    """
    count, size = periods.shape
    t = (np.arange(count * size) * dt).reshape(count, size)
    t = t / t.max()
    columns = [t**j - (t**j).mean(axis=0) for j in (1, 2, 3)]
    design = np.stack([c.ravel() for c in columns], axis=1)
    target = (periods - periods.mean(axis=0)).ravel()
    coefficients, *_ = np.linalg.lstsq(design, target, rcond=None)
    # subtract the whole drift, not only its centred columns: their in-period part (a sawtooth)
    # is periodic and would stay in the estimate
    return periods - sum(c * t**j for c, j in zip(coefficients, (1, 2, 3)))


def estimate_frf(plan: Plan, positions: npt.ArrayLike) -> FrequencyResponse:
    """The 2x2 FRF, coherence and noise from the multisine segments (module docstring, step 1)."""
    y = _check_record(plan, positions)
    config = plan.config
    size = plan.multisine.samples.size
    lines = plan.multisine.lines
    response = np.full((lines.size, 2, 2), np.nan, dtype=complex)
    coherence = np.full((lines.size, 2, 2), np.nan)
    std = np.full((lines.size, 2, 2), np.nan)
    noise = np.zeros(2)
    noise_count = 0
    for axis in config.axes:
        segment = plan.segment("multisine", axis)
        start = segment.start + config.transient_periods * size
        u_period = plan.commands[start:start + size, axis]
        spectrum_u = np.fft.rfft(u_period - u_period.mean())[lines]
        for output in range(2):
            block = y[start:start + config.periods * size, output].reshape(config.periods, size)
            block = _remove_drift(block, config.dt)
            spectra = np.fft.rfft(block, axis=1)[:, lines]
            mean = spectra.mean(axis=0)
            response[:, output, axis] = mean / spectrum_u
            power = (np.abs(spectra) ** 2).mean(axis=0)
            coherence[:, output, axis] = np.abs(mean) ** 2 / power
            spread = spectra.std(axis=0, ddof=1) / math.sqrt(config.periods)
            std[:, output, axis] = spread / np.abs(spectrum_u)
            residual = block - block.mean(axis=0)
            noise[output] += float((residual**2).sum()) * config.periods / (config.periods - 1)
        noise_count += config.periods * size
    return FrequencyResponse(
        frequencies_hz=lines / config.period_s,
        response=response,
        coherence=coherence,
        std=std,
        noise_rms_m=np.sqrt(noise / max(noise_count, 1)),
    )


# --------------------------------------------------------------------------------------------
# 2. Coupling
# --------------------------------------------------------------------------------------------


def coupling_from_frf(frf: FrequencyResponse, below_hz: float) -> tuple[float, float]:
    """``(c_xy, c_yx)``: mean real ratio of the cross to the direct term below ``below_hz``."""
    mask = frf.frequencies_hz < below_hz
    if not mask.any():
        mask = np.ones_like(frf.frequencies_hz, dtype=bool)
    h = frf.response[mask]
    c_xy = float(np.nanmean((h[:, 1, 0] / h[:, 0, 0]).real))
    c_yx = float(np.nanmean((h[:, 0, 1] / h[:, 1, 1]).real))
    return (0.0 if math.isnan(c_xy) else c_xy, 0.0 if math.isnan(c_yx) else c_yx)


def decouple(positions: FloatArray, coupling: tuple[float, float]) -> FloatArray:
    """Flexure coordinates ``q = y K^-1`` with ``K = [[1, c_xy], [c_yx, 1]]`` (m)."""
    matrix = np.array([[1.0, coupling[0]], [coupling[1], 1.0]])
    return positions @ np.linalg.inv(matrix)


# --------------------------------------------------------------------------------------------
# 3. Hysteresis and creep
# --------------------------------------------------------------------------------------------


def play_operator(u: FloatArray, threshold: float, initial: float | None = None) -> FloatArray:
    """
    Play operator F_r[u]: ``z_k = clip(z_{k-1}, u_k - r, u_k + r)`` (V).

    ``initial`` z_0 before ``u[0]``; default ``u[0] + r`` (at rest after a descent: ccc_sim's reset
    state, docs/stage_model.md H2).
    """
    z = float(u[0] + threshold if initial is None else initial)
    out = np.empty_like(u)
    for k, value in enumerate(u.tolist()):
        low, high = value - threshold, value + threshold
        z = low if z < low else high if z > high else z
        out[k] = z
    return out


def creep_lags(x: FloatArray, taus_s: FloatArray, dt: float) -> FloatArray:
    """
    ``L[x] = sum_k lag_k[x]``, unit-gain first-order lags, as ccc_sim updates them (C1).

        c_k[n] = a_k c_k[n-1] + (1 - a_k) (x[n-1] + x[n]) / 2,   a_k = exp(-dt / tau_k)
    """
    total = np.zeros_like(x)
    for tau in np.asarray(taus_s, dtype=float):
        a = math.exp(-dt / tau)
        total += scipy.signal.lfilter([(1.0 - a) / 2.0, (1.0 - a) / 2.0], [1.0, -a], x)
    return total


#: Delay (samples) from a command to the quasi-static motion it causes at the samples, lockstep:
#: the command u[k] is held over [t_k, t_k+1) and the slow motion follows the held staircase's
#: midpoints, so sample k sees the smooth input at t_k - T/2 - T/2 (half the hold, and the half
#: sample between the command and its hold's middle): the input at fractional index k - 1/2.
#: The amplifier's lag and the flexure's 2 zeta / w (~0.08 T on the shipped stage) come on top;
#: in real time one more sample.
ZOH_DELAY_SAMPLES = 0.5


def _input_seen(commands: FloatArray, delay_samples: float = ZOH_DELAY_SAMPLES) -> FloatArray:
    """
    The smooth input behind each sample: ``commands`` linearly interpolated at ``k - delay``.

    0 V before the first command (the stage at rest). ``delay = 1`` gives ``u[k-1]`` (the held
    value), ``0.5`` the held staircase's mean lag (``ZOH_DELAY_SAMPLES``).
    """
    index = np.arange(commands.size) - delay_samples
    return np.interp(index, np.arange(commands.size), commands, left=0.0)


@dataclasses.dataclass(frozen=True)
class QuasiStaticFit:
    """One axis in ccc_sim's structure (module docstring, step 3). Gains m/V of amplifier input."""

    creep_per_decade: float
    total_gain_m_per_v: float  # W
    play_weight_m_per_v: float  # s
    offset_m: float
    stroke_m: float  # over the template's stroke_voltage_v, before creep
    span_v: float  # V of amplifier input the stroke refers to
    width_fraction: float
    static_gain_m_per_v: float
    reversible_gain_m_per_v: float
    rms_error_m: float
    input_delay_samples: float = ZOH_DELAY_SAMPLES


def sim_thresholds_v(template: StageParams) -> FloatArray:
    """The template's play thresholds in V of amplifier input: ``j V / (2 (N + 1)) / gain``."""
    count = template.hysteresis_operators
    span = template.stroke_voltage_v / template.amplifier_gain
    return np.arange(1, count + 1) * span / (2.0 * (count + 1))


def _offset_play_sum(u: FloatArray, thresholds: FloatArray) -> FloatArray:
    """``sum_j p_j`` with ``p_j = F_{r_j}[u] - u - r_j`` in ``[-2 r_j, 0]``, reset p = 0 (H2)."""
    total = np.zeros_like(u)
    for r in thresholds:
        total += play_operator(u, float(r), initial=float(u[0] + r)) - u - r
    return total


def _fit_mask(plan: Plan, q: FloatArray, axis: int) -> npt.NDArray[np.bool_]:
    mask = np.zeros(q.shape[0], dtype=bool)
    for kind, on in (("step", -1), ("cycle", axis)):
        segment = plan.segment(kind, on)
        mask[segment.start:segment.stop] = True
    # the sensor clips at its range ends (0 m at 0 V): keep clear of them
    return mask & (q > 0.02 * np.abs(q[mask]).max())


def fit_quasi_static(
    plan: Plan, q: FloatArray, axis: int, template: StageParams,
    input_delay_samples: float = ZOH_DELAY_SAMPLES,
) -> QuasiStaticFit:
    """Creep, hysteresis and static gain of one axis from the step and its cycle (step 3)."""
    u = _input_seen(plan.commands[:, axis], input_delay_samples)
    thresholds = sim_thresholds_v(template)
    play_sum = _offset_play_sum(u, thresholds)
    taus = creep_time_constants_s(template)
    dt = plan.config.dt
    lag_u, lag_p = creep_lags(u, taus, dt), creep_lags(play_sum, taus, dt)
    mask = _fit_mask(plan, q[:, axis], axis)
    target = q[mask, axis]

    def solve(gamma: float) -> tuple[FloatArray, float]:
        design = np.stack(
            [np.ones(mask.sum()), (u + gamma * lag_u)[mask], (play_sum + gamma * lag_p)[mask]],
            axis=1,
        )
        coefficients, *_ = np.linalg.lstsq(design, target, rcond=None)
        residual = design @ coefficients - target
        return coefficients, float(np.sqrt(np.mean(residual**2)))

    best = scipy.optimize.minimize_scalar(
        lambda g: solve(g)[1], bounds=(0.0, 0.19), method="bounded", options={"xatol": 1e-5}
    )
    gamma = float(best.x)
    (offset, total, weight), rms = solve(gamma)
    span = template.stroke_voltage_v / template.amplifier_gain
    reversible = total - thresholds.size * weight
    stroke = reversible * span + weight * float((span - 2.0 * thresholds).sum())
    width = weight * float(np.minimum(2.0 * thresholds, span - 2.0 * thresholds).sum())
    return QuasiStaticFit(
        creep_per_decade=gamma,
        total_gain_m_per_v=float(total),
        play_weight_m_per_v=float(weight),
        offset_m=float(offset),
        stroke_m=float(stroke),
        span_v=float(span),
        width_fraction=float(width / stroke),
        static_gain_m_per_v=float(stroke / span),
        reversible_gain_m_per_v=float(reversible),
        rms_error_m=rms,
        input_delay_samples=input_delay_samples,
    )


def quasi_static_prediction(
    plan: Plan, axis: int, fit: QuasiStaticFit, template: StageParams
) -> FloatArray:
    """The fitted ``off + C_gamma[W u + s sum_j p_j]`` over the whole plan (m, flexure coord.)."""
    u = _input_seen(plan.commands[:, axis], fit.input_delay_samples)
    stroke = fit.total_gain_m_per_v * u + fit.play_weight_m_per_v * _offset_play_sum(
        u, sim_thresholds_v(template)
    )
    lags = creep_lags(stroke, creep_time_constants_s(template), plan.config.dt)
    return fit.offset_m + stroke + fit.creep_per_decade * lags


@dataclasses.dataclass(frozen=True, eq=False)
class PrandtlIshlinskii:
    """``y = offset + sum_i weights[i] F_{thresholds[i]}[u]`` (V in, m out; before creep)."""

    thresholds_v: FloatArray
    weights_m_per_v: FloatArray
    offset_m: float
    rms_error_m: float
    input_delay_samples: float = ZOH_DELAY_SAMPLES

    def evaluate(self, u: FloatArray) -> FloatArray:
        """The model's output for the input sequence ``u`` (V), from rest after a descent."""
        return self.offset_m + sum(
            w * play_operator(u, float(r)) for r, w in zip(self.thresholds_v, self.weights_m_per_v)
        )


def pi_prediction(
    plan: Plan, axis: int, model: PrandtlIshlinskii, creep_per_decade: float,
    template: StageParams,
) -> FloatArray:
    """``off + C_gamma[sum_i w_i F_{r_i}[u]]`` over the whole plan (m, flexure coordinate)."""
    u = _input_seen(plan.commands[:, axis], model.input_delay_samples)
    stroke = model.evaluate(u) - model.offset_m
    lags = creep_lags(stroke, creep_time_constants_s(template), plan.config.dt)
    return model.offset_m + stroke + creep_per_decade * lags


def fit_prandtl_ishlinskii(
    plan: Plan,
    q: FloatArray,
    axis: int,
    thresholds_v: Sequence[float],
    creep_per_decade: float,
    template: StageParams,
    input_delay_samples: float = ZOH_DELAY_SAMPLES,
) -> PrandtlIshlinskii:
    """
    PI weights for ``thresholds_v`` (ascending, first 0) by ``scipy.optimize.nnls`` (step 3).

    Columns ``C_gamma[F_r[u]]`` over the step and the cycle of ``axis``; a threshold whose
    operator never moves there (its column is constant: it cannot be told from the offset) gets
    weight 0.
    """
    thresholds = np.asarray(thresholds_v, dtype=float)
    if thresholds.ndim != 1 or thresholds.size == 0 or thresholds[0] != 0.0 or (
        np.diff(thresholds) <= 0.0
    ).any():
        raise ValueError(
            f"thresholds_v must be ascending and start at 0 V, got {thresholds.tolist()}"
        )
    u = _input_seen(plan.commands[:, axis], input_delay_samples)
    taus = creep_time_constants_s(template)
    mask = _fit_mask(plan, q[:, axis], axis)
    columns, used = [], []
    for index, r in enumerate(thresholds):
        play = play_operator(u, float(r))
        column = (play + creep_per_decade * creep_lags(play, taus, plan.config.dt))[mask]
        if np.ptp(column) > 1e-3 * np.ptp(u[mask]):
            columns.append(column)
            used.append(index)
    scale = float(np.abs(q[mask, axis]).max())
    ones = np.full(mask.sum(), 1.0)
    design = np.stack(columns + [ones * scale * 1e-6, -ones * scale * 1e-6], axis=1)
    solution, norm = scipy.optimize.nnls(design, q[mask, axis], maxiter=2000)
    weights = np.zeros(thresholds.size)
    weights[used] = solution[: len(used)]
    offset = (solution[-2] - solution[-1]) * scale * 1e-6
    return PrandtlIshlinskii(
        thresholds_v=thresholds,
        weights_m_per_v=weights,
        offset_m=float(offset),
        rms_error_m=float(norm / math.sqrt(mask.sum())),
        input_delay_samples=input_delay_samples,
    )


def loop_width_fraction(u: FloatArray, y: FloatArray, grid: int = 200) -> float:
    """
    Widest vertical opening of one triangle's loop over its output span.

        max_u (y_down(u) - y_up(u)) / (max y - min y)
    ``u`` rises first, then falls (one ``loop`` segment); the branches are interpolated on a
    common grid inside their overlap.
    """
    top = int(np.argmax(u))
    up_u, up_y = u[: top + 1], y[: top + 1]
    down_u, down_y = u[top:][::-1], y[top:][::-1]
    low, high = max(up_u.min(), down_u.min()), min(up_u.max(), down_u.max())
    levels = np.linspace(low, high, grid)
    width = np.interp(levels, down_u, down_y) - np.interp(levels, up_u, up_y)
    return float(np.abs(width).max() / np.ptp(y))


# --------------------------------------------------------------------------------------------
# 4. Dynamics: the ZOH model and its fit
# --------------------------------------------------------------------------------------------


def zoh_response(
    frequencies_hz: FloatArray,
    sample_rate_hz: float,
    resonance_hz: float,
    damping: float,
    lag_s: float,
    delay_samples: int = 0,
) -> ComplexArray:
    """
    Unit-gain FRF of the ZOH-sampled flexure behind a first-order lag (y[k] vs u[k]).

    ``G(s) = w^2 / (s^2 + 2 zeta w s + w^2) / (1 + s tau)`` (the amplifier's lag, tau = ``lag_s``)
    in the scaled state ``x = [q, q' / w, a]`` (so the exponent is O(w T), as in ccc_sim):
        x' = A x + B u,  A = [[0, w, 0], [-w, -2 zeta w, w], [0, 0, -1/tau]],  B = [0, 0, 1/tau]
        Phi = e^{AT},  Gamma = int_0^T e^{As} B ds   (exact ZOH)
        H(z) = [1 0 0] (zI - Phi)^-1 Gamma z^-m,     z = exp(j 2 pi f T)
    ``m = delay_samples``: whole samples of transport delay besides the ZOH's own one.
    """
    period = 1.0 / sample_rate_hz
    omega = 2.0 * math.pi * resonance_hz
    a = np.array([
        [0.0, omega, 0.0],
        [-omega, -2.0 * damping * omega, omega],
        [0.0, 0.0, -1.0 / lag_s],
    ])
    b = np.array([0.0, 0.0, 1.0 / lag_s])
    # A = V diag(lambda) V^-1 (distinct eigenvalues: a damped pair and the lag), so
    # Phi = V diag(e^{lambda T}) V^-1, Gamma = V diag((e^{lambda T} - 1) / lambda) V^-1 B and
    # c (zI - Phi)^-1 Gamma = sum_i r_i / (z - e^{lambda_i T}),
    #     r_i = (c V)_i (V^-1 B)_i (e^{lambda_i T} - 1) / lambda_i
    eigenvalues, vectors = np.linalg.eig(a)
    poles = np.exp(eigenvalues * period)
    residues = vectors[0, :] * np.linalg.solve(vectors, b.astype(complex)) * (
        (poles - 1.0) / eigenvalues
    )
    z = np.exp(2j * np.pi * np.asarray(frequencies_hz) * period)
    response = (residues[None, :] / (z[:, None] - poles[None, :])).sum(axis=1)
    return response * z ** (-int(delay_samples))


def creep_response(frequencies_hz: FloatArray, creep_per_decade: float,
                   taus_s: FloatArray) -> ComplexArray:
    """``C_gamma(j w) = 1 + gamma sum_k 1 / (1 + j w tau_k)`` (creep on the stroke, C1)."""
    s = 2j * np.pi * np.asarray(frequencies_hz)[:, None]
    return 1.0 + creep_per_decade * (1.0 / (1.0 + s * np.asarray(taus_s)[None, :])).sum(axis=1)


@dataclasses.dataclass(frozen=True)
class AxisFit:
    """Fitted dynamics of one direct FRF term (module docstring, step 4)."""

    gain_m_per_v: float  # small-signal static gain K (reversible slope, before creep)
    resonance_hz: float
    damping: float
    delay_s: float  # low-frequency delay besides the ZOH's sample: lag + whole samples (s)
    lag_s: float  # first-order lag (the amplifier) of the model
    delay_samples: int  # whole samples of transport delay of the model
    relative_error: float  # rms of |model / measured - 1| over the fitted lines


def fit_axis(
    frequencies_hz: FloatArray,
    measured: ComplexArray,
    sample_rate_hz: float,
    creep: ComplexArray,
    resonance_range_hz: tuple[float, float] = (50.0, 1500.0),
    delay_samples: Sequence[int] = (0, 1),
) -> AxisFit:
    """
    Least-squares fit of K, f_n, zeta, lag (and whole samples of delay) to one FRF.

    Model ``K C_gamma(j w) zoh_response(f, f_n, zeta, lag, m)``; residual the relative complex
    error ``model / measured - 1`` per line, K (real) in closed form. Start: every local minimum
    of a grid over f_n (log-spaced over ``resonance_range_hz``), zeta and m, refined by
    ``scipy.optimize.least_squares`` on (log f_n, log zeta, log lag); the lowest cost wins.
    """
    ok = np.isfinite(measured)
    f, h, c = frequencies_hz[ok], measured[ok], creep[ok]
    if f.size < 4:
        raise ValueError("fewer than 4 usable FRF lines: was the multisine segment recorded?")

    def model_and_gain(theta: FloatArray, m: int) -> tuple[ComplexArray, float]:
        shape = c * zoh_response(f, sample_rate_hz, math.exp(theta[0]), math.exp(theta[1]),
                                 math.exp(theta[2]), m)
        ratio = shape / h
        gain = float(ratio.real.sum() / (np.abs(ratio) ** 2).sum())
        return ratio * gain, gain

    def residual(theta: FloatArray, m: int) -> FloatArray:
        ratio, _ = model_and_gain(theta, m)
        error = ratio - 1.0
        return np.concatenate([error.real, error.imag])

    grid = np.geomspace(*resonance_range_hz, 120)
    lower = [math.log(resonance_range_hz[0] / 2), math.log(1e-4), math.log(2e-6)]
    upper = [math.log(resonance_range_hz[1] * 2), math.log(0.9), math.log(5e-3)]
    candidates = []  # (grid cost, start, m) at each local minimum over f_n
    for m in delay_samples:
        starts, costs = [], []
        for fn in grid:
            trials = [np.array([math.log(fn), math.log(zeta), math.log(5e-5)])
                      for zeta in (0.005, 0.01, 0.02, 0.05, 0.12)]
            trial_costs = [float(np.sum(residual(theta, m) ** 2)) for theta in trials]
            starts.append(trials[int(np.argmin(trial_costs))])
            costs.append(min(trial_costs))
        # an aliased resonance (above the Nyquist limit) and its images below and above it put
        # a peak at the same line: refine the local minima of the grid, not only the best
        curve = np.array(costs)
        candidates += [
            (curve[i], starts[i], m) for i in range(grid.size)
            if curve[i] <= curve[max(i - 1, 0)] and curve[i] <= curve[min(i + 1, grid.size - 1)]
        ]
    solution, best_m = None, 0
    for _, start, m in sorted(candidates, key=lambda c: c[0])[:3]:
        candidate = scipy.optimize.least_squares(
            residual, start, args=(m,), bounds=(lower, upper), max_nfev=200,
        )
        if solution is None or candidate.cost < solution.cost:
            solution, best_m = candidate, m
    assert solution is not None
    ratio, gain = model_and_gain(solution.x, best_m)
    lag = math.exp(solution.x[2])
    return AxisFit(
        gain_m_per_v=gain,
        resonance_hz=math.exp(solution.x[0]),
        damping=math.exp(solution.x[1]),
        delay_s=lag + best_m / sample_rate_hz,
        lag_s=lag,
        delay_samples=best_m,
        relative_error=float(np.sqrt(np.mean(np.abs(ratio - 1.0) ** 2))),
    )


# --------------------------------------------------------------------------------------------
# Everything, and the identified stage model
# --------------------------------------------------------------------------------------------


def axis_model_response(
    fit: AxisFit, frequencies_hz: FloatArray, sample_rate_hz: float, creep: ComplexArray
) -> ComplexArray:
    """The fitted direct term ``K C_gamma zoh_response(...)`` at ``frequencies_hz`` (m/V)."""
    return fit.gain_m_per_v * creep * zoh_response(
        frequencies_hz, sample_rate_hz, fit.resonance_hz, fit.damping, fit.lag_s,
        fit.delay_samples,
    )


@dataclasses.dataclass(frozen=True, eq=False)
class Identification:
    """All results of ``identify`` (per axis tuples are (x, y))."""

    plan: Plan
    positions: FloatArray
    frf: FrequencyResponse
    coupling: tuple[float, float]  # (c_xy, c_yx)
    axes: tuple[AxisFit, AxisFit]
    quasi_static: tuple[QuasiStaticFit, QuasiStaticFit]
    prandtl_ishlinskii: tuple[PrandtlIshlinskii, PrandtlIshlinskii]
    loop_width: tuple[float, float]  # measured, last triangle of each axis
    noise_rms_m: float
    template: StageParams

    @property
    def plant_delay_s(self) -> float:
        """Mean fitted delay beyond the ZOH's sample (lag + whole samples, s): ``plant_delay``."""
        return float(np.mean([fit.delay_s for fit in self.axes]))

    def stage_params(self) -> StageParams:
        """
        The identified stage in ccc_sim's format (both axes averaged: the format shares them).

        From the template (the data sheet: amplifier gain, stack voltage, sensor, converters):
        ``stroke_m = g V_stroke / G_amp`` from the static gain g, the loop width fraction, creep,
        coupling, resonance, damping, noise; the fitted lag as the amplifier bandwidth
        ``1 / (2 pi tau)`` (ccc_sim has no transport delay: whole samples stay in
        ``plant_delay_s``).
        """
        t = self.template
        mean = lambda values: float(np.mean(list(values)))  # noqa: E731
        gain = mean(fit.static_gain_m_per_v for fit in self.quasi_static)
        lsb = measurement_lsb_m(t)
        noise = math.sqrt(max(self.noise_rms_m**2 - lsb**2 / 12.0, 0.0))
        values: dict[str, Any] = dict(t.to_dict())
        values.update(
            stroke_m=gain * t.stroke_voltage_v / t.amplifier_gain,
            hysteresis_width_fraction=min(
                max(mean(fit.width_fraction for fit in self.quasi_static), 0.0), 0.59
            ),
            creep_per_decade=min(
                max(mean(fit.creep_per_decade for fit in self.quasi_static), 0.0), 0.19
            ),
            coupling_x_to_y=self.coupling[0],
            coupling_y_to_x=self.coupling[1],
            resonance_hz=mean(fit.resonance_hz for fit in self.axes),
            damping_ratio=mean(fit.damping for fit in self.axes),
            noise_rms=noise,
        )
        # the fitted lag is the amplifier's (ccc_sim has no transport delay: a whole-sample
        # delay, as in real time, stays in plant_delay_s for the design)
        lag = float(np.mean([fit.lag_s for fit in self.axes]))
        values["amplifier_bandwidth_hz"] = 1.0 / (2.0 * math.pi * lag)
        return StageParams.from_dict(values)

    def summary_dict(self) -> dict[str, Any]:
        """Plain numbers for the sidecar YAML and the report (SI units)."""
        axes = {}
        for index, name in enumerate("xy"):
            fit, qs = self.axes[index], self.quasi_static[index]
            pi = self.prandtl_ishlinskii[index]
            axes[name] = {
                "static_gain_m_per_v": qs.static_gain_m_per_v,
                "small_signal_gain_m_per_v": fit.gain_m_per_v,
                "resonance_hz": fit.resonance_hz,
                "damping_ratio": fit.damping,
                "delay_s": fit.delay_s,
                "frf_relative_error": fit.relative_error,
                "creep_per_decade": qs.creep_per_decade,
                "hysteresis_width_fraction": qs.width_fraction,
                "measured_loop_width_fraction": self.loop_width[index],
                "quasi_static_rms_error_m": qs.rms_error_m,
                "hysteresis_thresholds_v": [float(v) for v in pi.thresholds_v],
                "hysteresis_weights_m_per_v": [float(v) for v in pi.weights_m_per_v],
                "hysteresis_offset_m": pi.offset_m,
                "pi_rms_error_m": pi.rms_error_m,
            }
        return {
            "axes": axes,
            "coupling_x_to_y": self.coupling[0],
            "coupling_y_to_x": self.coupling[1],
            "plant_delay_s": self.plant_delay_s,
            "noise_rms_m": self.noise_rms_m,
            "min_coherence": float(np.nanmin(
                [self.frf.coherence[:, j, j].min() for j in self.plan.config.axes]
            )),
        }


def identify(
    plan: Plan,
    positions: npt.ArrayLike,
    template: StageParams | None = None,
    pi_thresholds_v: Sequence[float] | None = None,
) -> Identification:
    """
    Identify the stage from one run of ``plan`` (module docstring, steps 1-4).

    ``template``: the known data-sheet values (amplifier gain, stack voltage, hysteresis operator
    count, creep time constants, sensor, converters); default ccc_sim's shipped stage.
    ``pi_thresholds_v``: thresholds of the general PI fit (default 0 and the template's).
    """
    template = template or StageParams.default()
    if tuple(plan.config.axes) != (0, 1):
        raise ValueError("identify needs a plan that excites both axes (axes=(0, 1))")
    y = _check_record(plan, positions)
    frf = estimate_frf(plan, y)
    first = estimate_first_resonance(frf)
    coupling = coupling_from_frf(frf, below_hz=first / 3.0)
    q = decouple(y, coupling)
    quasi = tuple(fit_quasi_static(plan, q, axis, template) for axis in (0, 1))
    taus = creep_time_constants_s(template)
    axes = tuple(
        fit_axis(
            frf.frequencies_hz,
            frf.response[:, axis, axis],
            plan.config.sample_rate_hz,
            creep_response(frf.frequencies_hz, quasi[axis].creep_per_decade, taus),
        )
        for axis in (0, 1)
    )
    # the quasi-static motion lags the commands by the ZOH's half sample, the lag, 2 zeta / w and
    # the whole samples of transport delay the FRF found: refit with that lag when it differs
    delays = [
        ZOH_DELAY_SAMPLES + plan.config.sample_rate_hz * (
            fit.delay_s + 2.0 * fit.damping / (2.0 * math.pi * fit.resonance_hz))
        for fit in axes
    ]
    quasi = tuple(
        fit_quasi_static(plan, q, axis, template, delays[axis])
        if abs(delays[axis] - quasi[axis].input_delay_samples) > 0.02 else quasi[axis]
        for axis in (0, 1)
    )
    thresholds = (
        np.concatenate([[0.0], sim_thresholds_v(template)])
        if pi_thresholds_v is None
        else np.asarray(pi_thresholds_v, dtype=float)
    )
    pi = tuple(
        fit_prandtl_ishlinskii(plan, q, axis, thresholds, quasi[axis].creep_per_decade, template,
                               quasi[axis].input_delay_samples)
        for axis in (0, 1)
    )
    widths = []
    for axis in (0, 1):
        loop = plan.segment("loop", axis)
        widths.append(
            loop_width_fraction(plan.commands[loop.start:loop.stop, axis],
                                q[loop.start + 1:loop.stop + 1, axis])
        )
    return Identification(
        plan=plan,
        positions=y,
        frf=frf,
        coupling=coupling,
        axes=axes,  # type: ignore[arg-type]
        quasi_static=quasi,  # type: ignore[arg-type]
        prandtl_ishlinskii=pi,  # type: ignore[arg-type]
        loop_width=(widths[0], widths[1]),
        noise_rms_m=float(np.mean(frf.noise_rms_m)),
        template=template,
    )


def estimate_first_resonance(frf: FrequencyResponse) -> float:
    """Frequency of the largest direct-term magnitude (Hz), a start for the coupling band."""
    magnitude = np.nanmax(np.abs(np.stack([frf.response[:, 0, 0], frf.response[:, 1, 1]])), 0)
    return float(frf.frequencies_hz[int(np.nanargmax(magnitude))])
