# SPDX-License-Identifier: Apache-2.0
"""
Linear stability of one axial loop on the configured plant: spectral radius, margin, gain bounds.

Plant per axis (amplifier input ``u`` V to position ``y`` m): the flexure's second-order mode

    G(s) = g w_n^2 / (s^2 + 2 zeta w_n s + w_n^2) e^{-s tau}        (g m/V, w_n = 2 pi f_n rad/s)

with the input held over each period (ZOH, the DAC) and ``tau = plant_delay`` s on top of the
loop's own sample (``y_{k+1}`` is the first measurement that sees ``u_k``: the ZOH plant is
strictly proper). With ``tau = (m + f) dt``, ``0 <= f < 1``, the exact discretisation is

    x_{k+1} = Phi x_k + Gamma_0 u_{k-m} + Gamma_1 u_{k-m-1},      y_k = [1 0] x_k
    Phi = e^{A dt},   Gamma_0 = int_0^{dt - f dt} e^{A s} ds B,
    Gamma_1 = e^{A (dt - f dt)} int_0^{f dt} e^{A s} ds B

Controller per axis, the law's discretisation (``ccc_controller.law``) with the feed-forward and
the limits left out (they do not change the loop's linear stability), e the axial error (m):

    I_k = I_{k-1} + dt Ki e_k,   v_k = Kp e_k + I_k,   u_k = N(z)[v_k]                (V)
    Kp = kp + kd,   Ki = ki + kci   (with cross-coupling; kp, ki without)

``N`` is the notch biquad (``ccc_controller.notch``; identity when off). Taking the sums is the
worst case of the cross-coupling: the contour-error vector is ``(I - t t^T) e``, the component of
``e`` normal to the path, so along the normal the axial and cross-coupling gains add, and an axis
that lies along the normal (a path moving along the other axis) sees exactly ``kp + kd`` and
``ki + kci``. The stage's hysteresis, creep, amplifier lag (3 kHz), slew limit, quantisation and
the 1 % cross-axis coupling are not in this model: it is the small-signal loop at the nominal gain
``g``. After a reversal the hysteretic stage's small-signal slope is about 80 % of ``g``, so the
real loop tolerates about 1.25x the bound computed here for the integral gains.

The closed loop ``X_{k+1} = A_cl X_k`` (``X`` = flexure state, ``I_{k-1}``, notch state, the past
``m + 1`` commands) is stable iff its spectral radius ``max |eig(A_cl)| < 1``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import functools
import math
from typing import Final

import numpy as np
from numpy.typing import NDArray

from ccc_controller.notch import Coefficients, IDENTITY

FloatArray = NDArray[np.float64]

GAIN_NAMES: Final[tuple[str, ...]] = ("kp", "ki", "kd", "kci")
GAIN_UNITS: Final[dict[str, str]] = {
    "kp": "V/m", "ki": "V/(m s)", "kd": "V/m", "kci": "V/(m s)"
}
#: the spectral radius a loop must stay below to count as stable (a margin above rounding)
STABLE_RADIUS: Final[float] = 1.0 - 1e-9


@dataclass(frozen=True)
class Plant:
    """One axis of the stage: static ``gain`` m/V, ``resonance_hz``, ``damping``, ``delay`` s."""

    gain: float
    resonance_hz: float
    damping: float
    delay: float = 0.0

    def problem(self, axis: str = "") -> str | None:
        """Why this plant cannot be modelled, or None."""
        suffix = f"_{axis}" if axis else ""
        for name, value in (
            (f"plant_gain{suffix}", self.gain),
            (f"plant_resonance{suffix}", self.resonance_hz),
            (f"plant_damping{suffix}", self.damping),
        ):
            if not (math.isfinite(value) and value > 0.0):
                return f"{name} must be a finite number > 0; got {value!r}"
        if not (math.isfinite(self.delay) and self.delay >= 0.0):
            return f"plant_delay must be a finite time >= 0 s; got {self.delay!r}"
        return None


@dataclass(frozen=True)
class AxisGains:
    """One axis's gains: ``kp`` V/m, ``ki`` V/(m s), ``kd`` V/m, ``kci`` V/(m s)."""

    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0
    kci: float = 0.0


def _expm(matrix: FloatArray) -> FloatArray:
    """Matrix exponential by scaling and squaring of a 20-term Taylor series (small matrices)."""
    norm = float(np.max(np.sum(np.abs(matrix), axis=1)))
    squarings = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    scaled = matrix / 2.0**squarings
    result = np.eye(matrix.shape[0])
    term = np.eye(matrix.shape[0])
    for order in range(1, 21):
        term = term @ scaled / order
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


def _held_input(a: FloatArray, b: FloatArray, span: float) -> tuple[FloatArray, FloatArray]:
    """``(e^{A h}, int_0^h e^{A s} ds B)`` from the augmented exponential, ``h = span`` s."""
    size = a.shape[0]
    augmented = np.zeros((size + 1, size + 1))
    augmented[:size, :size] = a * span
    augmented[:size, size] = b * span
    exponential = _expm(augmented)
    return exponential[:size, :size], exponential[:size, size]


@functools.lru_cache(maxsize=64)
def discretise(plant: Plant, dt: float) -> tuple[FloatArray, FloatArray, FloatArray, int]:
    """
    ``(Phi, Gamma_0, Gamma_1, m)`` of the ZOH plant with its delay (module docstring).

    Cached (a bisection evaluates one plant many times); the arrays are read-only.
    """
    omega = 2.0 * math.pi * plant.resonance_hz
    a = np.array([[0.0, 1.0], [-omega * omega, -2.0 * plant.damping * omega]])
    b = np.array([0.0, plant.gain * omega * omega])
    whole = plant.delay / dt
    samples = int(math.floor(whole + 1e-9))
    fraction = max(0.0, whole - samples)
    if fraction < 1e-9:
        phi, gamma_0 = _held_input(a, b, dt)
        gamma_1 = np.zeros(2)
    else:
        head, gamma_0 = _held_input(a, b, dt - fraction * dt)
        _, tail = _held_input(a, b, fraction * dt)
        phi = _expm(a * dt)
        gamma_1 = head @ tail
    for array in (phi, gamma_0, gamma_1):
        array.setflags(write=False)
    return phi, gamma_0, gamma_1, samples


def loop_matrix(
    gains: AxisGains,
    plant: Plant,
    dt: float,
    notch: Coefficients = IDENTITY,
    cross_coupling: bool = True,
) -> FloatArray:
    """``A_cl`` of one axis (module docstring); the state is ``[x, I, s1, s2, u_{k-1..k-m-1}]``."""
    kp = gains.kp + gains.kd if cross_coupling else gains.kp
    ki = gains.ki + gains.kci if cross_coupling else gains.ki
    phi, gamma_0, gamma_1, samples = discretise(plant, dt)
    b0, b1, b2, a1, a2 = notch
    chain = samples + 1
    size = 5 + chain
    integrator, s1, s2, first = 2, 3, 4, 5
    # v_k = -(kp + ki dt) y_k + I_{k-1};  u_k = b0 v_k + s1
    v = np.zeros(size)
    v[0] = -(kp + ki * dt)
    v[integrator] = 1.0
    u = b0 * v
    u[s1] += 1.0
    matrix = np.zeros((size, size))
    matrix[0:2, 0:2] = phi
    now = u if samples == 0 else np.eye(size)[first + samples - 1]
    matrix[0:2, :] += np.outer(gamma_0, now)
    matrix[0:2, first + samples] += gamma_1
    # without integral action I is a constant offset, not a mode of the loop (eigenvalue 1 of a
    # state nothing drives would read as marginally unstable)
    matrix[integrator, integrator] = 1.0 if ki != 0.0 else 0.0
    matrix[integrator, 0] = -ki * dt
    matrix[s1] = b1 * v - a1 * u
    matrix[s1, s2] += 1.0
    matrix[s2] = b2 * v - a2 * u
    matrix[first] = u
    for index in range(1, chain):
        matrix[first + index, first + index - 1] = 1.0
    return matrix


def closed_loop_spectral_radius(
    gains: AxisGains,
    plant: Plant,
    dt: float,
    notch: Coefficients = IDENTITY,
    cross_coupling: bool = True,
) -> float:
    """``max |eig(A_cl)|`` of one axis: < 1 is stable (module docstring)."""
    matrix = loop_matrix(gains, plant, dt, notch, cross_coupling)
    return float(np.max(np.abs(np.linalg.eigvals(matrix))))


def is_stable(
    gains: AxisGains,
    plant: Plant,
    dt: float,
    notch: Coefficients = IDENTITY,
    cross_coupling: bool = True,
) -> bool:
    """True when the spectral radius is below ``STABLE_RADIUS``."""
    return closed_loop_spectral_radius(gains, plant, dt, notch, cross_coupling) < STABLE_RADIUS


def _scaled(gains: AxisGains, factor: float) -> AxisGains:
    return AxisGains(gains.kp * factor, gains.ki * factor, gains.kd * factor, gains.kci * factor)


def _largest_stable(stable, start: float, relative: float, unstable: bool = False) -> float:
    """
    Bisection: the largest x >= 0 with ``stable(x)``, given ``stable(0)``; inf if unbounded.

    ``start`` is the first upper bracket tried (``unstable``: known to be unstable).
    """
    high = max(start, 1e-300)
    for _ in range(0 if unstable else 200):
        if not stable(high):
            break
        high *= 4.0
        if high > 1e30:
            return math.inf
    low = 0.0
    while high - low > relative * high:
        middle = 0.5 * (low + high)
        if stable(middle):
            low = middle
        else:
            high = middle
    return low


def gain_margin_db(
    gains: AxisGains,
    plant: Plant,
    dt: float,
    notch: Coefficients = IDENTITY,
    cross_coupling: bool = True,
) -> float:
    """
    ``20 log10(k*)`` dB: ``k*`` the factor on all the gains at which the loop turns unstable.

    Exact for the discrete loop (bisection on the spectral radius to 0.01 dB), so it accounts for
    every phase crossing at once. Negative when the loop is unstable as set; inf when no factor
    destabilises it (all gains 0).
    """
    if not any((gains.kp, gains.ki, gains.kd, gains.kci)):
        return math.inf

    def stable(factor: float) -> bool:
        return is_stable(_scaled(gains, factor), plant, dt, notch, cross_coupling)

    factor = _largest_stable(stable, 1.0, 1e-3)
    return 20.0 * math.log10(factor) if factor > 0.0 else -math.inf


def stability_bound(
    gain_name: str,
    gains: AxisGains,
    plant: Plant,
    dt: float,
    notch: Coefficients = IDENTITY,
    cross_coupling: bool = True,
    relative: float = 1e-4,
    unstable_at: float | None = None,
) -> float:
    """
    The largest value of ``gain_name`` (kp, ki, kd or kci) keeping the axis stable, others as set.

    Bisection on the spectral radius to ``relative`` (units of the gain: V/m or V/(m s)). 0 when
    the loop is unstable even with that gain at 0; inf when no value destabilises it (kd, kci
    without cross-coupling). ``unstable_at``: a value known to be unstable (saves the bracketing).
    """
    if gain_name not in GAIN_NAMES:
        raise ValueError(f"unknown gain {gain_name!r}; choose one of {GAIN_NAMES}")
    if not cross_coupling and gain_name in ("kd", "kci"):
        return math.inf

    def stable(value: float) -> bool:
        return is_stable(replace(gains, **{gain_name: value}), plant, dt, notch, cross_coupling)

    if not stable(0.0):
        return 0.0
    # a start near the resonance-limited scale: ki ~ 100 / g, kp ~ 0.05 / g
    if unstable_at is not None:
        return _largest_stable(stable, unstable_at, relative, unstable=True)
    start = (100.0 if gain_name in ("ki", "kci") else 0.05) / plant.gain
    return _largest_stable(stable, start, relative)
