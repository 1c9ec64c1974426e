# SPDX-License-Identifier: Apache-2.0
"""
Iterative learning control and model-inverse feed-forward on the identified model (ROS-free).

The learned signal ``u_j`` (V, ``(M, 2)``: one value per sample of a trial and axis) is added to
the law's command at sample ``m`` of trial ``j`` (ccc_paths.repetition: every trial has the same
reference at the same sample). Per axis, with ``e`` the axial error and ``eps`` the contour-error
vector (``eps_vec = eps_n n``, m) recorded over trial ``j``, the update between trials is

    u_{j+1} = W Q[u_j + g_a L_a e_j + g_c L_n eps_j]                       (V)

(Barton & Alleyne, IEEE TCST 16(6), 2008: per-axis ILC with ``g_c = 0``, cross-coupled ILC with
``g_c > 0``, which learns on the contour error only and so adds stiffness along the path normal).

- **Plant** ``P(z)``: the flexure behind the DAC's hold with its delay, exactly sampled
  (:func:`ccc_controller.stability.discretise`, the controller's ``plant_*``; ``ccc_commission``
  writes the identified ones), m/V.
- **Loops**: ``C(z) = N(z) (kp + ki dt / (1 - z^-1))`` the law's feedback per axis (notch ``N``);
  along the path normal the cross-coupling gains add (``kp + kd``, ``ki + kci``;
  docs/controller.md).
  A feed-forward ``u`` moves the error by ``-P S u``, ``S = 1 / (1 + P C)``.
- **Learning filter** ``L = (P S)^-1`` (V/m): the inverse of the process sensitivity of the
  tangential (``L_a``) and the normal loop (``L_n``), applied over the whole trial in the frequency
  domain: non-causal and zero-phase where the model is exact, so the sampling zero and the delays
  need no causal inverse (a stable inversion). The trials run back to back with no reset (the
  loop's state at the end of one is the start of the next), so a trial is one period of a periodic
  signal and the filters are exact on the M-point DFT (``w_k = 2 pi k / M``, no wrap-around to
  hide). ``L`` is infinite at DC (``S`` has the integrator's zero): the mean is left to the
  integrator.
- **Robustness filter** ``Q``: zero phase, ``|Q| = 1 / (1 + (tan(w dt / 2) / tan(w_c dt / 2))^8)``,
  the magnitude of a 4th-order Butterworth run forwards and backwards (cut-off ``w_c``: -6 dB),
  times a 2nd-order high-pass at :data:`HIGH_PASS_HZ`.
- **Taper** ``W`` (:func:`trial_taper`): 0 at the trial's ends, 1 inside; the ends are dwells.

**Convergence.** On the true loop ``P' S'`` the error of the next trial is, per frequency,
``E_{j+1} = Q (1 - D) E_j`` plus what the trial does not repeat, with ``D = g_a P'S'/(P S)_a``
along the tangent and ``D = g_a P'S'_n/(P S)_a + g_c P'S'_n/(P S)_n`` along the normal. The update
contracts monotonically iff ``|Q| |1 - D| < 1`` at every frequency; :func:`convergence_bound`
checks it on the stages within ``gain_uncertainty`` and ``resonance_uncertainty`` of the model
(9 corner and centre stages x both axes x both directions) and returns the largest factor on
``(g_a, g_c)`` that still contracts: per frequency, for ``D = s D1``,
``s < (Re D1 + sqrt(Re D1^2 + |D1|^2 (1/|Q|^2 - 1))) / |D1|^2``. Where ``|Q| = 1`` and
``Re D1 <= 0`` no gain converges: ``w_c`` must go down.

**Model-inverse feed-forward** (first trial, or a path run once): the law already gives the
static inverse and ``kvel dP/dt``; the rest of the inverse of the model is added,

    u_mi = Q[(P^-1 - s_0 - jw min(kvel, T_1 / g)) r]                      (V)

``s_0 = 1/g`` with the inverse hysteresis on (it holds the static inverse), else ``kpos``; ``T_1 =
dt/2 + 2 zeta / w_n + delay`` is the model's own first-order lag, so velocity feed-forward beyond
it (an amplifier lag the model does not hold) is kept. A path run once is not periodic: this one
FFT is taken over the trial padded with its end values (:data:`PAD_SECONDS` each side).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Optional

import numpy as np
from numpy.typing import NDArray

from ccc_controller.notch import Coefficients, IDENTITY
from ccc_controller.stability import discretise, Plant

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

#: s of end-value padding on each side of a trial before the FFT
PAD_SECONDS = 0.25
#: Butterworth order of Q (run forwards and backwards: |Q| = |B|^2)
Q_ORDER = 4
#: s: the learned signal is tapered to 0 over this at both ends of a trial (trial_taper)
TAPER_SECONDS = 0.04
#: Hz: Q's high-pass corner: below it the feedback's integrator rejects the error by a factor of
#: hundreds already, and what is left there (creep, drift) does not repeat from trial to trial
HIGH_PASS_HZ = 2.0
HIGH_PASS_ORDER = 2
#: frequencies for the convergence check, per half sample rate
BOUND_GRID = 4096
#: a trial with more than this fraction of its samples missing is not learned from
MAX_MISSING_FRACTION = 0.05
FILE_FORMAT = "ccc_learned_feedforward/1"


@dataclass(frozen=True)
class AxisLoop:
    """One axis: its plant model and the law's feedback gains (V/m, V/(m s)) and notch."""

    plant: Plant
    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0
    kci: float = 0.0
    notch: Coefficients = IDENTITY
    cross_coupling: bool = True

    def gains(self, normal: bool) -> tuple[float, float]:
        """``(kp, ki)`` along the tangent, or along the normal (cross-coupling gains added)."""
        if normal and self.cross_coupling:
            return self.kp + self.kd, self.ki + self.kci
        return self.kp, self.ki


@dataclass(frozen=True)
class LearningGains:
    """``axial`` g_a and ``contour`` g_c (dimensionless), ``q_cutoff_hz`` w_c / 2 pi (Hz)."""

    axial: float = 0.5
    contour: float = 0.0
    q_cutoff_hz: float = 150.0


def _unit_circle(w: FloatArray) -> ComplexArray:
    return np.exp(1j * np.asarray(w, dtype=float))


def plant_response(plant: Plant, dt: float, w: FloatArray) -> ComplexArray:
    """``P(e^{jw})`` (m/V) at ``w`` rad/sample: ``[1 0] (zI - Phi)^-1 (G0 + G1 z^-1) z^-m``."""
    phi, gamma_0, gamma_1, samples = discretise(plant, dt)
    z = _unit_circle(w)
    zi = 1.0 / z
    b0 = gamma_0[0] + gamma_1[0] * zi
    b1 = gamma_0[1] + gamma_1[1] * zi
    det = (z - phi[0, 0]) * (z - phi[1, 1]) - phi[0, 1] * phi[1, 0]
    return ((z - phi[1, 1]) * b0 + phi[0, 1] * b1) / det * zi**samples


def notch_response(notch: Coefficients, w: FloatArray) -> ComplexArray:
    """``N(e^{jw})`` of a biquad ``(b0, b1, b2, a1, a2)``."""
    b0, b1, b2, a1, a2 = notch
    zi = 1.0 / _unit_circle(w)
    return (b0 + b1 * zi + b2 * zi * zi) / (1.0 + a1 * zi + a2 * zi * zi)


def feedback_response(loop: AxisLoop, dt: float, w: FloatArray, normal: bool) -> ComplexArray:
    """``C(e^{jw}) = N (kp + ki dt / (1 - z^-1))`` (V/m); infinite at w = 0 with ki > 0."""
    kp, ki = loop.gains(normal)
    with np.errstate(divide="ignore", invalid="ignore"):
        integral = ki * dt / (1.0 - 1.0 / _unit_circle(w))
    return notch_response(loop.notch, w) * (kp + integral)


def process_sensitivity(
    loop: AxisLoop, dt: float, w: FloatArray, normal: bool, plant: Optional[Plant] = None
) -> ComplexArray:
    """``P S = P / (1 + P C)`` (m/V) with the model's plant, or ``plant`` (a true stage)."""
    p = plant_response(plant or loop.plant, dt, w)
    return p / (1.0 + p * feedback_response(loop, dt, w, normal))


def q_response(
    cutoff_hz: float, dt: float, w: FloatArray, high_pass_hz: float = 0.0
) -> FloatArray:
    """``|Q(e^{jw})|``, zero phase (module docstring); 0 at the Nyquist frequency."""
    angle = np.tan(np.minimum(np.asarray(w, dtype=float), math.pi * (1 - 1e-12)) / 2.0)
    low_pass = 1.0 / (1.0 + (angle / math.tan(math.pi * cutoff_hz * dt)) ** (2 * Q_ORDER))
    if high_pass_hz <= 0.0:
        return low_pass
    with np.errstate(divide="ignore", over="ignore"):
        corner = math.tan(math.pi * high_pass_hz * dt) / angle
        return low_pass / (1.0 + corner ** (2 * HIGH_PASS_ORDER))


def first_order_lag(plant: Plant, dt: float) -> float:
    """``T_1 = dt/2 + 2 zeta / w_n + delay`` (s): the inverse model is ``(1 + s T_1) / g + ..``."""
    return 0.5 * dt + 2.0 * plant.damping / (2.0 * math.pi * plant.resonance_hz) + plant.delay


def _pad(dt: float, samples: int) -> int:
    return max(64, int(round(PAD_SECONDS / dt)))


def _filter(signals: list[tuple[FloatArray, ComplexArray]], pad: int, n_fft: int) -> FloatArray:
    """``sum_i IFFT(H_i FFT(x_i))`` of end-padded signals ``x_i`` (M,), cropped to M samples."""
    total = np.zeros(n_fft // 2 + 1, dtype=complex)
    length = len(signals[0][0])
    for signal, response in signals:
        padded = np.pad(signal, (pad, n_fft - length - pad), mode="edge")
        total += response * np.fft.rfft(padded)
    return np.fft.irfft(total, n_fft)[pad: pad + length]


def _fft_length(samples: int, pad: int) -> int:
    return 1 << int(math.ceil(math.log2(samples + 2 * pad)))


def trial_taper(samples: int, dt: float) -> FloatArray:
    """
    ``W_m``: 0 at a trial's first and last sample, raised-cosine to 1 over :data:`TAPER_SECONDS`.

    Consecutive trials run different tables; tapered to 0 at both ends, the command has no step at
    the boundary for the next trial to learn (the boundary is a dwell, so nothing is lost there).
    """
    ramp = min(int(round(TAPER_SECONDS / dt)), samples // 4)
    window = np.ones(samples)
    if ramp > 0:
        edge = 0.5 - 0.5 * np.cos(np.pi * np.arange(ramp) / ramp)
        window[:ramp] = edge
        window[samples - ramp:] = edge[::-1]
    return window


class LearningFilter:
    """The update ``u_{j+1} = Q[u_j + g_a L_a e_j + g_c L_n eps_j]`` for trials of M samples."""

    def __init__(
        self, loops: tuple[AxisLoop, AxisLoop], dt: float, gains: LearningGains, samples: int
    ) -> None:
        """Precompute ``Q`` and ``Q L`` on the M-point DFT grid of one trial (module docstring)."""
        self.loops, self.dt, self.gains, self.samples = loops, dt, gains, samples
        w = 2.0 * math.pi * np.fft.rfftfreq(samples)
        w[0] = 1e-300
        q = q_response(gains.q_cutoff_hz, dt, w, HIGH_PASS_HZ)
        self._q = q.astype(complex)
        self._taper = trial_taper(samples, dt)
        self._q_l: list[tuple[ComplexArray, ComplexArray]] = []
        for loop in loops:
            responses = []
            for normal in (False, True):
                inverse = q / process_sensitivity(loop, dt, w, normal)
                inverse[0] = 0.0  # the feedback's integrator holds the mean: nothing to learn
                responses.append(inverse)
            self._q_l.append((responses[0], responses[1]))

    def update(self, u: FloatArray, error: FloatArray, contour: FloatArray) -> FloatArray:
        """``u_{j+1}`` (V, (M, 2)) from ``u_j`` (V), ``e_j`` and ``eps_j`` (m), each (M, 2)."""
        g_a, g_c = self.gains.axial, self.gains.contour
        result = np.empty((self.samples, 2))
        for axis in (0, 1):
            q_l_axial, q_l_normal = self._q_l[axis]
            spectrum = (
                self._q * np.fft.rfft(u[:, axis])
                + g_a * q_l_axial * np.fft.rfft(error[:, axis])
                + g_c * q_l_normal * np.fft.rfft(contour[:, axis])
            )
            result[:, axis] = self._taper * np.fft.irfft(spectrum, self.samples)
        return result


def model_inverse_feedforward(
    reference: FloatArray,
    loops: tuple[AxisLoop, AxisLoop],
    dt: float,
    q_cutoff_hz: float,
    static_gain: tuple[float, float],
    velocity_gain: tuple[float, float],
) -> FloatArray:
    """
    ``u_mi`` (V, (M, 2)) for the reference positions ``reference`` (m, (M, 2)) (module docstring).

    ``static_gain``: ``s_0`` per axis (V/m) the law already applies to P; ``velocity_gain``: its
    ``kvel`` (V/(m/s)).
    """
    samples = len(reference)
    pad = _pad(dt, samples)
    n_fft = _fft_length(samples, pad)
    w = 2.0 * math.pi * np.fft.rfftfreq(n_fft)
    w[0] = 1e-300
    q = q_response(q_cutoff_hz, dt, w)
    result = np.empty((samples, 2))
    for axis, loop in enumerate(loops):
        plant = loop.plant
        kvel = min(float(velocity_gain[axis]), first_order_lag(plant, dt) / plant.gain)
        rest = 1.0 / plant_response(plant, dt, w) - static_gain[axis] - 1j * (w / dt) * kvel
        rest[0] = 1.0 / plant.gain - static_gain[axis]
        result[:, axis] = _filter([(reference[:, axis], q * rest)], pad, n_fft)
    return result


@dataclass(frozen=True)
class Bound:
    """The largest factor on the learning gains that contracts, and where it is set (Hz)."""

    scale: float
    frequency_hz: float
    stage: str


def uncertain_plants(
    plant: Plant, gain_uncertainty: float, resonance_uncertainty: float
) -> list[tuple[str, Plant]]:
    """The model and the stages at its gain and resonance corners (+/- the uncertainties)."""
    plants = []
    for gain_factor in (1.0 - gain_uncertainty, 1.0, 1.0 + gain_uncertainty):
        for resonance_factor in (1.0 - resonance_uncertainty, 1.0, 1.0 + resonance_uncertainty):
            label = f"gain x{gain_factor:g}, resonance x{resonance_factor:g}"
            plants.append(
                (
                    label,
                    Plant(
                        plant.gain * gain_factor,
                        plant.resonance_hz * resonance_factor,
                        plant.damping,
                        plant.delay,
                    ),
                )
            )
    return plants


def convergence_bound(
    loops: tuple[AxisLoop, AxisLoop],
    dt: float,
    gains: LearningGains,
    gain_uncertainty: float = 0.2,
    resonance_uncertainty: float = 0.1,
) -> Bound:
    """The largest ``s`` with ``|Q| |1 - s D1| < 1`` on every stage and frequency (docstring)."""
    w = math.pi * (np.arange(1, BOUND_GRID + 1) - 0.5) / BOUND_GRID
    q = q_response(gains.q_cutoff_hz, dt, w, HIGH_PASS_HZ)
    best = Bound(math.inf, 0.0, "")
    for loop in loops:
        model_a = process_sensitivity(loop, dt, w, normal=False)
        model_n = process_sensitivity(loop, dt, w, normal=True)
        for label, plant in uncertain_plants(loop.plant, gain_uncertainty, resonance_uncertainty):
            true_a = process_sensitivity(loop, dt, w, False, plant)
            true_n = process_sensitivity(loop, dt, w, True, plant)
            for d1 in (
                gains.axial * true_a / model_a,
                gains.axial * true_n / model_a + gains.contour * true_n / model_n,
            ):
                real, size = d1.real, np.abs(d1) ** 2
                with np.errstate(divide="ignore", invalid="ignore"):
                    reach = np.where(q > 0.0, 1.0 / np.maximum(q, 1e-300) ** 2 - 1.0, np.inf)
                    scale = (real + np.sqrt(real * real + size * reach)) / size
                scale = np.where(size > 0.0, scale, np.inf)
                index = int(np.argmin(scale))
                if scale[index] < best.scale:
                    best = Bound(float(scale[index]), float(w[index] / (2 * math.pi * dt)), label)
    return best


def gains_problem(
    loops: tuple[AxisLoop, AxisLoop],
    dt: float,
    gains: LearningGains,
    gain_uncertainty: float,
    resonance_uncertainty: float,
) -> Optional[str]:
    """Why these learning gains would not converge (with the bound), or None."""
    nyquist = 0.5 / dt
    if not 0.0 < gains.q_cutoff_hz < nyquist:
        return f"ilc_q_cutoff {gains.q_cutoff_hz:g} Hz must be in (0, {nyquist:g}) Hz (Nyquist)"
    if gains.axial < 0.0 or gains.contour < 0.0 or gains.axial + gains.contour <= 0.0:
        return "ilc_gain and ilc_contour_gain must be >= 0 and not both 0"
    bound = convergence_bound(loops, dt, gains, gain_uncertainty, resonance_uncertainty)
    if bound.scale > 1.0:
        return None
    where = (
        f"at {bound.frequency_hz:.1f} Hz on the stage with {bound.stage} of the model "
        f"(+/-{gain_uncertainty:g} gain, +/-{resonance_uncertainty:g} resonance)"
    )
    if bound.scale <= 1e-6:
        return (
            f"no learning gain converges with ilc_q_cutoff {gains.q_cutoff_hz:g} Hz: the model is "
            f"too uncertain {where}; lower ilc_q_cutoff"
        )
    return (
        f"ilc_gain {gains.axial:g} / ilc_contour_gain {gains.contour:g} would diverge {where}: "
        f"at most {bound.scale:.3f} x these converge (ilc_gain <= {gains.axial * bound.scale:.3g}"
        f", ilc_contour_gain <= {gains.contour * bound.scale:.3g}); lower them or ilc_q_cutoff"
    )


@dataclass(frozen=True)
class TrialSummary:
    """One trial's errors (m): RMS axial per axis, RMS and max of the contour estimate."""

    trial: int
    rms_error: tuple[float, float]
    rms_contour: float
    max_contour: float
    missing: int


def summarise(trial: int, error: FloatArray, contour: FloatArray, missing: int) -> TrialSummary:
    size = np.hypot(contour[:, 0], contour[:, 1])
    return TrialSummary(
        trial,
        (float(np.sqrt(np.mean(error[:, 0] ** 2))), float(np.sqrt(np.mean(error[:, 1] ** 2)))),
        float(np.sqrt(np.mean(size**2))),
        float(np.max(size)),
        missing,
    )


class TrialRecorder:
    """The errors of one trial, by sample; gaps (missed samples) filled linearly."""

    def __init__(self, samples: int) -> None:
        """Empty arrays for ``samples`` samples of e and eps (m, (M, 2))."""
        self.error = np.zeros((samples, 2))
        self.contour = np.zeros((samples, 2))
        self.seen = np.zeros(samples, dtype=bool)

    def record(self, index: int, error: FloatArray, contour: FloatArray) -> None:
        self.error[index] = error
        self.contour[index] = contour
        self.seen[index] = True

    def filled(self) -> tuple[FloatArray, FloatArray, int]:
        """``(e, eps, missing)``: missed samples interpolated from their neighbours."""
        missing = int(np.count_nonzero(~self.seen))
        if missing and missing < len(self.seen):
            have = np.flatnonzero(self.seen)
            gaps = np.flatnonzero(~self.seen)
            for array in (self.error, self.contour):
                for axis in (0, 1):
                    array[gaps, axis] = np.interp(gaps, have, array[have, axis])
        return self.error, self.contour, missing


def save_table(path: Path, table: FloatArray, dt: float, trial: int) -> None:
    """Write the learned signal (V, (M, 2)) atomically: ``path`` is whole or the old file."""
    path = Path(path)
    temporary = path.with_name(path.name + ".tmp.npz")
    np.savez(temporary, format=FILE_FORMAT, table=table, dt=dt, trial=trial)
    temporary.replace(path)


def load_table(path: Path, dt: float, samples: int) -> FloatArray:
    """The learned signal saved by :func:`save_table`; ValueError if it does not fit this trial."""
    try:
        with np.load(Path(path), allow_pickle=False) as data:
            if str(data["format"]) != FILE_FORMAT:
                raise ValueError(f"not a {FILE_FORMAT} file")
            table, saved_dt = np.array(data["table"], dtype=float), float(data["dt"])
    except (OSError, KeyError, ValueError) as exc:
        raise ValueError(f"cannot read the learned feed-forward {path}: {exc}") from None
    if table.shape != (samples, 2) or not math.isclose(saved_dt, dt, rel_tol=1e-9):
        raise ValueError(
            f"{path} holds {table.shape[0]} samples at {1 / saved_dt:g} Hz, this trial has "
            f"{samples} at {1 / dt:g} Hz: it was learned on another path or rate"
        )
    if not np.all(np.isfinite(table)) or np.max(np.abs(table)) > 20.0:
        raise ValueError(f"{path}: the learned signal is not finite or beyond +/-20 V")
    return table


@dataclass(frozen=True)
class CompletedTrial:
    """A trial that has ended: its index, the table it ran with (V) and its errors (m)."""

    trial: int
    table: FloatArray
    error: FloatArray
    contour: FloatArray
    missing: int

    @property
    def summary(self) -> TrialSummary:
        return summarise(self.trial, self.error, self.contour, self.missing)

    def problem(self, max_error: float) -> Optional[str]:
        """Why this trial must not be learned from, or None."""
        if self.missing > MAX_MISSING_FRACTION * len(self.error):
            return f"{self.missing} of {len(self.error)} samples missed"
        largest = float(np.max(np.abs(self.error)))
        if largest > max_error:
            # a start-up or fault transient: copying it into the next trial would repeat it
            return (
                f"axial error up to {largest * 1e6:.3g} um, more than ilc_max_error "
                f"{max_error * 1e6:.3g} um"
            )
        return None


class TrialClock:
    """Sample ``k = round((t - t_first) f_s)`` -> (trial ``k // M``, sample ``k % M``)."""

    def __init__(self, first_ns: int, rate_hz: float, samples: int, repetitions: int) -> None:
        """Trials of ``samples`` samples at ``rate_hz``, the first sample at ``first_ns``."""
        self.first_ns, self.rate_hz = int(first_ns), float(rate_hz)
        self.samples, self.repetitions = int(samples), int(repetitions)

    def locate(self, t_ns: int) -> Optional[tuple[int, int]]:
        """``(trial, index)`` of a sample time, None before the first or after the last trial."""
        k = int(round((t_ns - self.first_ns) * self.rate_hz / 1e9))
        if k < 0 or k >= self.samples * self.repetitions:
            return None
        return divmod(k, self.samples)


class TrialLearning:
    """
    The per-sample side of learning: the table's value at each sample, the errors recorded.

    ``step`` returns the feed-forward (V) for a sample and, at the first sample after a trial, that
    trial (:class:`CompletedTrial`) for the caller to update the table with
    (:meth:`LearningFilter.update`) and :meth:`install`; until then the last table stays in use.
    """

    def __init__(self, clock: TrialClock, table: Optional[FloatArray] = None) -> None:
        """Start with ``table`` (V, (M, 2)) for trial 0, zeros if None."""
        self.clock = clock
        self.table = np.zeros((clock.samples, 2)) if table is None else np.array(table, float)
        self._trial = -1
        self._recorder: Optional[TrialRecorder] = None

    def install(self, table: FloatArray) -> None:
        self.table = np.array(table, dtype=float)

    def step(
        self, t_ns: int, error: FloatArray, contour: FloatArray, apply: bool = True
    ) -> tuple[FloatArray, Optional[CompletedTrial]]:
        """The feed-forward at ``t_ns`` and the trial just completed (or None)."""
        where = self.clock.locate(t_ns)
        completed = None
        trial = self.clock.repetitions if where is None and t_ns > self.clock.first_ns else None
        if where is not None:
            trial = where[0]
        if trial is not None and trial > self._trial:
            completed = self._complete()
            if where is not None:
                self._trial = trial
                self._recorder = TrialRecorder(self.clock.samples)
        if where is None:
            return np.zeros(2), completed
        self._recorder.record(where[1], error, contour)  # type: ignore[union-attr]
        value = self.table[where[1]] if apply else np.zeros(2)
        return value, completed

    def _complete(self) -> Optional[CompletedTrial]:
        recorder, self._recorder = self._recorder, None
        if recorder is None:
            return None
        error, contour, missing = recorder.filled()
        # the table installed after the previous trial: the one this trial ran with
        return CompletedTrial(self._trial, self.table, error, contour, missing)
