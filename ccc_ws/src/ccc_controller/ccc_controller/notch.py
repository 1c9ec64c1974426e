# SPDX-License-Identifier: Apache-2.0
"""
Discrete notch filter (biquad) for the controller command: design and state.

The continuous notch (frequency ``f0`` Hz, ``w0 = 2 pi f0`` rad/s, linear depth ``d`` at the
centre, ``0 <= d < 1``; ``d = 0`` is a full notch)

    H(s) = (s^2 + 2 d zeta w0 s + w0^2) / (s^2 + 2 zeta w0 s + w0^2)

has unity gain at DC and at high frequency and gain ``d`` at ``w0``. It is discretised by the
bilinear transform prewarped at the centre, ``s = (2 / dt) (1 - z^-1) / (1 + z^-1)`` with the
analogue centre ``W0 = (2 / dt) tan(w0 dt / 2)``, so the digital gain at ``f0`` is exactly ``d``.
With ``T = tan(w0 dt / 2)``:

    a0 = 1 + 2 zeta T + T^2
    b0 = (1 + 2 d zeta T + T^2) / a0,   b1 = 2 (T^2 - 1) / a0,   b2 = (1 - 2 d zeta T + T^2) / a0
    a1 = 2 (T^2 - 1) / a0,              a2 = (1 - 2 zeta T + T^2) / a0

    H(z) = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)

The bandwidth ``B`` (Hz) is the -3 dB width of the full notch (``d = 0``): the distance between
the two frequencies ``f1 < f0 < f2`` where ``|H| = 1/sqrt(2)``, exactly in the *digital* domain.
With ``theta = w dt / 2`` the digital edges satisfy ``tan(theta_1) tan(theta_2) = T^2`` and
``tan(theta_2) - tan(theta_1) = 2 zeta T``, so ``theta_2 - theta_1 = pi B dt`` gives

    zeta = tan(pi B dt) / sin(w0 dt)                                              (-)

(for ``B << f0`` the edges are ``f0 -/+ B/2``; ``zeta -> B / (2 f0)`` as ``dt -> 0``). For a
partial notch (``d > 0``) the same edges are where ``|H|^2 = (1 + d^2) / 2``, halfway between the
centre and unity in power.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from numbers import Real
from typing import Final

#: ``(b0, b1, b2, a1, a2)`` of a biquad normalised to ``a0 = 1``.
Coefficients = tuple[float, float, float, float, float]

#: The identity biquad (no notch).
IDENTITY: Final[Coefficients] = (1.0, 0.0, 0.0, 0.0, 0.0)


def _number(name: str, value: object, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number in {unit}; got {value!r}")
    return float(value)


def notch_problem(
    frequency_hz: float, bandwidth_hz: float, depth: float, dt: float, name: str = "notch"
) -> str | None:
    """
    The reason a notch cannot be built, or None.

    ``frequency_hz`` in (0, 1 / (2 dt)) (below the Nyquist frequency), ``bandwidth_hz`` in (0, 1 /
    (2 dt)), ``depth`` in [0, 1), ``dt`` > 0 s. ``name`` prefixes the message (e.g. ``notch_x``).
    """
    try:
        dt = _number("dt", dt, "s")
        frequency_hz = _number(f"{name} frequency", frequency_hz, "Hz")
        bandwidth_hz = _number(f"{name} bandwidth", bandwidth_hz, "Hz")
        depth = _number(f"{name} depth", depth, "(linear gain at the centre)")
    except ValueError as bad:
        return str(bad)
    if dt <= 0.0:
        return f"dt must be a sample period > 0 s; got {dt!r}"
    nyquist = 0.5 / dt
    if not 0.0 < frequency_hz < nyquist:
        return (
            f"{name} frequency = {frequency_hz!r} Hz must lie in (0, {nyquist:g}) Hz, below the "
            "Nyquist frequency of the control rate; use 0 to switch the notch off"
        )
    if not 0.0 < bandwidth_hz < nyquist:
        return (
            f"{name} bandwidth = {bandwidth_hz!r} Hz must lie in (0, {nyquist:g}) Hz (the -3 dB "
            "width of the notch)"
        )
    if not 0.0 <= depth < 1.0:
        return (
            f"{name} depth = {depth!r} must lie in [0, 1): the linear gain at the centre "
            "(0 = full notch, 0.1 = -20 dB)"
        )
    return None


def notch_damping(frequency_hz: float, bandwidth_hz: float, dt: float) -> float:
    """``zeta = tan(pi B dt) / sin(2 pi f0 dt)``: the pole damping of the -3 dB width ``B``."""
    return math.tan(math.pi * bandwidth_hz * dt) / math.sin(2.0 * math.pi * frequency_hz * dt)


def notch_coefficients(
    frequency_hz: float, bandwidth_hz: float, depth: float, dt: float
) -> Coefficients:
    """
    ``(b0, b1, b2, a1, a2)`` of the prewarped bilinear notch (module docstring for the equations).

    ``frequency_hz`` centre (Hz, below Nyquist), ``bandwidth_hz`` -3 dB width (Hz), ``depth``
    linear gain at the centre (0 <= depth < 1), ``dt`` sample period (s). ``ValueError`` with the
    reason for inputs out of range.
    """
    problem = notch_problem(frequency_hz, bandwidth_hz, depth, dt)
    if problem is not None:
        raise ValueError(problem)
    zeta = notch_damping(float(frequency_hz), float(bandwidth_hz), float(dt))
    tangent = math.tan(math.pi * float(frequency_hz) * float(dt))
    squared = tangent * tangent
    a0 = 1.0 + 2.0 * zeta * tangent + squared
    b0 = (1.0 + 2.0 * float(depth) * zeta * tangent + squared) / a0
    b2 = (1.0 - 2.0 * float(depth) * zeta * tangent + squared) / a0
    # b1 = a1: the numerator and denominator share the s^2 and w0^2 terms
    a1 = 2.0 * (squared - 1.0) / a0
    b1 = a1
    a2 = (1.0 - 2.0 * zeta * tangent + squared) / a0
    return b0, b1, b2, a1, a2


def frequency_response(coefficients: Coefficients, frequency_hz: float, dt: float) -> complex:
    """``H(e^{j w dt})`` of a biquad at ``frequency_hz`` (Hz) for the sample period ``dt`` (s)."""
    b0, b1, b2, a1, a2 = coefficients
    angle = 2.0 * math.pi * frequency_hz * dt
    z1 = complex(math.cos(angle), -math.sin(angle))
    return (b0 + b1 * z1 + b2 * z1 * z1) / (1.0 + a1 * z1 + a2 * z1 * z1)


def steady_state(coefficients: Coefficients, value: float) -> tuple[float, float]:
    """
    The direct-form-II-transposed state at rest under a constant input ``value``.

    Taking the output equal to the input (DC gain 1): ``s1 = (1 - b0) x``, ``s2 = (b2 - a2) x``;
    then ``y = b0 x + s1 = x`` and the state stays put (``b0 + b1 + b2 = 1 + a1 + a2``).
    """
    b0, _, b2, _, a2 = coefficients
    return (1.0 - b0) * value, (b2 - a2) * value


@dataclass(frozen=True)
class NotchSpec:
    """One notch: centre ``frequency_hz`` (0 = off), -3 dB ``bandwidth_hz``, linear ``depth``."""

    frequency_hz: float = 0.0
    bandwidth_hz: float = 0.0
    depth: float = 0.0

    @property
    def active(self) -> bool:
        """False when the notch is off (frequency 0)."""
        return self.frequency_hz != 0.0

    def problem(self, dt: float, name: str = "notch") -> str | None:
        """Why this notch cannot run at ``dt`` (None if off or valid)."""
        if isinstance(self.frequency_hz, Real) and self.frequency_hz == 0.0:
            return None
        return notch_problem(self.frequency_hz, self.bandwidth_hz, self.depth, dt, name)

    def coefficients(self, dt: float) -> Coefficients:
        """The biquad at ``dt``; ``IDENTITY`` when off."""
        if not self.active:
            return IDENTITY
        return notch_coefficients(self.frequency_hz, self.bandwidth_hz, self.depth, dt)


class NotchFilter:
    """
    One biquad in direct form II transposed, on Python floats.

    Per sample (``x`` input, ``y`` output, both V):

        y  = b0 x + s1
        s1 = b1 x - a1 y + s2
        s2 = b2 x - a2 y

    The transposed form keeps the state at the level of the signal (not amplified by ``1/(1 -
    pole)`` as in direct form II), which matters for a lightly damped notch at a low ``f0 dt``.
    """

    def __init__(self, coefficients: Coefficients, state: tuple[float, float] = (0.0, 0.0)):
        self.coefficients = coefficients
        self.s1, self.s2 = float(state[0]), float(state[1])

    def settle(self, value: float) -> None:
        """Set the state to rest under the constant input ``value`` (``steady_state``)."""
        self.s1, self.s2 = steady_state(self.coefficients, value)

    def output(self, value: float) -> float:
        """``y = b0 x + s1`` without advancing the state."""
        return self.coefficients[0] * value + self.s1

    def commit(self, value: float, output: float) -> None:
        """Advance the state with the input ``value`` and its output ``output``."""
        _, b1, b2, a1, a2 = self.coefficients
        self.s1 = b1 * value - a1 * output + self.s2
        self.s2 = b2 * value - a2 * output

    def step(self, value: float) -> float:
        """Filter one sample."""
        output = self.output(value)
        self.commit(value, output)
        return output
