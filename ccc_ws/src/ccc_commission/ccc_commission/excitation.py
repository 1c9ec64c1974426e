# SPDX-License-Identifier: Apache-2.0
"""
The identification experiment as data: one command sequence (V, amplifier input) and its segments.

ROS-free. The same plan runs offline on ``ccc_sim.model`` and through the stage driver's topics
(``ccc_commission.identify_node``): sample k of ``stage/position`` is answered with
``plan.commands[k]``, so the experiment is identical in both.

Why a Schroeder-phase multisine for the frequency response (and not a swept sine or PRBS):
- it is periodic: after one transient period the response is in periodic steady state, so the DFT
  of an integer number of periods has no leakage and gives the FRF exactly at the excited lines
  (every line from ``f_min_hz`` to ``f_max_hz`` at a resolution of ``1 / period_s``) from a few
  periods; averaging P periods divides the noise by sqrt(P) and their spread gives the coherence;
- Schroeder phases ``phi_k = -pi k (k - 1) / K`` give a crest factor near 1.7, so at a given peak
  deviation (the safe amplitude) every line gets about as much power as a flat spectrum allows;
- its sample-to-sample change is bounded by construction (scaled to ``max_slew_v_per_s``, below
  the driver's slew limit, which would otherwise distort it); a PRBS jumps by its full amplitude
  every switch (slew-limited by the driver and the amplifier: not linear), and a swept sine needs a
  slow sweep (minutes at 1 % damping) and windowing for the same resolution.
Sampled data: the command is held for one period (ZOH) and the sample k answers command k-1, so
the FRF from the sequences u_k, y_k is that of the ZOH-discretised stage (one sample of delay
included); lines up to 450 Hz stay below the Nyquist limit (500 Hz at 1 kHz), a resonance above it
appears aliased (at fs - f_n) and is resolved by the fitted ZOH model (``identification``).

The other segments: a fast ramp from 0 V to the bias and a hold (the creep step, both axes), a slow
triangular cycle per axis (the quasi-static hysteresis loop), a ramp back to 0 V.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt

from ccc_common.amplifier import AMPLIFIER_INPUT_MAX_V, AMPLIFIER_INPUT_MIN_V

FloatArray = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class ExcitationConfig:
    """
    What the experiment does (SI: Hz, V, s, V/s). Construction validates every field.

    - ``bias_v``: operating point of the multisine (mid-range of the 0..10 V input);
    - ``amplitude_v``: largest deviation of the multisine from the bias (small against the
      hysteresis thresholds, so the stage is linear around the bias);
    - ``max_slew_v_per_s``: largest command change per second anywhere in the plan (keep it below
      the driver's ``slew_rate``, 100 V/s by default);
    - ``cycle_low_v`` .. ``cycle_high_v``: the triangular hysteresis cycle (keep the position
      inside the sensor range: about 6 um/V on the shipped stage, 50 um range);
    - ``hold_s``: the creep step's hold at the bias; ``settle_s``: at 0 V before it.
    """

    sample_rate_hz: float = 1000.0
    bias_v: float = 5.0
    amplitude_v: float = 0.05
    f_min_hz: float = 1.0
    f_max_hz: float = 450.0
    period_s: float = 1.0
    periods: int = 3
    transient_periods: int = 1
    max_slew_v_per_s: float = 80.0
    ramp_rate_v_per_s: float = 50.0
    settle_s: float = 0.2
    hold_s: float = 3.0
    cycle_low_v: float = 1.0
    cycle_high_v: float = 6.5
    cycle_period_s: float = 3.0
    cycles: int = 2
    axes: tuple[int, ...] = (0, 1)

    def __post_init__(self) -> None:
        def require(ok: bool, message: str) -> None:
            if not ok:
                raise ValueError(f"excitation: {message}")

        for name in (
            "sample_rate_hz", "amplitude_v", "f_min_hz", "f_max_hz", "period_s",
            "max_slew_v_per_s", "ramp_rate_v_per_s", "hold_s", "cycle_period_s",
        ):
            value = getattr(self, name)
            require(
                isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0,
                f"{name} must be a finite number > 0, got {value!r}",
            )
        require(self.settle_s >= 0.0, f"settle_s must be >= 0 s, got {self.settle_s}")
        nyquist = self.sample_rate_hz / 2.0
        require(
            self.f_min_hz < self.f_max_hz < nyquist,
            f"need f_min_hz < f_max_hz < the Nyquist limit {nyquist} Hz, got "
            f"{self.f_min_hz} .. {self.f_max_hz}",
        )
        samples = self.period_s * self.sample_rate_hz
        require(
            abs(samples - round(samples)) < 1e-9,
            f"period_s * sample_rate_hz must be a whole number of samples, got {samples}",
        )
        require(
            self.f_min_hz * self.period_s >= 1.0 - 1e-9,
            f"f_min_hz must be >= 1 / period_s = {1.0 / self.period_s} Hz (the line spacing)",
        )
        require(self.periods >= 2, f"periods must be >= 2 (for the coherence), got {self.periods}")
        require(self.transient_periods >= 1, "transient_periods must be >= 1")
        require(self.cycles >= 2, f"cycles must be >= 2 (the first wipes the history), got "
                f"{self.cycles}")
        require(set(self.axes) <= {0, 1} and len(set(self.axes)) == len(self.axes) > 0,
                f"axes must be a non-empty subset of (0, 1), got {self.axes}")
        low, high = AMPLIFIER_INPUT_MIN_V, AMPLIFIER_INPUT_MAX_V
        require(
            low <= self.bias_v - self.amplitude_v and self.bias_v + self.amplitude_v <= high,
            f"bias_v +/- amplitude_v ({self.bias_v} +/- {self.amplitude_v} V) must stay in the "
            f"amplifier input range {low} .. {high} V",
        )
        require(
            low <= self.cycle_low_v < self.cycle_high_v <= high,
            f"need {low} <= cycle_low_v < cycle_high_v <= {high} V, got {self.cycle_low_v} .. "
            f"{self.cycle_high_v}",
        )
        require(
            self.ramp_rate_v_per_s <= self.max_slew_v_per_s,
            "ramp_rate_v_per_s must not exceed max_slew_v_per_s",
        )
        leg_rate = 2.0 * (self.cycle_high_v - self.cycle_low_v) / self.cycle_period_s
        require(
            leg_rate <= self.max_slew_v_per_s,
            f"the cycle's legs move at {leg_rate} V/s, above max_slew_v_per_s: lengthen "
            "cycle_period_s",
        )

    @property
    def dt(self) -> float:
        """Sample period (s)."""
        return 1.0 / self.sample_rate_hz


@dataclasses.dataclass(frozen=True)
class Segment:
    """Samples ``start`` .. ``stop`` (exclusive) of a plan: ``kind`` on ``axis`` (-1: both)."""

    kind: str  # "settle", "step", "multisine", "cycle" ("loop": its last triangle), "return"
    axis: int
    start: int
    stop: int


@dataclasses.dataclass(frozen=True, eq=False)
class Multisine:
    """
    One period of the multisine (deviation from the bias, V).

        m(n) = A sum_k cos(2 pi k n / N + phi_k),  phi_k = -pi k (k - 1) / K   (Schroeder)
    over the lines ``lines`` (DFT bins of an N-sample period), shifted circularly so the period
    starts and ends near 0 V (no jump from the bias).
    """

    samples: FloatArray
    lines: npt.NDArray[np.int64]
    line_amplitude_v: float


@dataclasses.dataclass(frozen=True, eq=False)
class Plan:
    """The whole experiment: ``commands`` (n, 2) V, its segments and the multisine."""

    config: ExcitationConfig
    commands: FloatArray
    segments: tuple[Segment, ...]
    multisine: Multisine

    @property
    def duration_s(self) -> float:
        """Length of the plan in seconds of stage time."""
        return self.commands.shape[0] * self.config.dt

    def segment(self, kind: str, axis: int) -> Segment:
        """The segment of ``kind`` on ``axis`` (ValueError if the plan has none)."""
        for segment in self.segments:
            if segment.kind == kind and segment.axis == axis:
                return segment
        raise ValueError(f"the plan has no {kind!r} segment on axis {axis}")


def schroeder_multisine(config: ExcitationConfig) -> Multisine:
    """The multisine of ``config``, scaled to both ``amplitude_v`` and ``max_slew_v_per_s``."""
    n = round(config.period_s * config.sample_rate_hz)
    k_min = math.ceil(config.f_min_hz * config.period_s - 1e-9)
    k_max = math.floor(config.f_max_hz * config.period_s + 1e-9)
    lines = np.arange(k_min, k_max + 1)
    count = lines.size
    index = np.arange(1, count + 1)
    phases = -np.pi * index * (index - 1) / count
    spectrum = np.zeros(n // 2 + 1, dtype=complex)
    spectrum[lines] = np.exp(1j * phases) * n / 2.0
    unit = np.fft.irfft(spectrum, n)  # sum_k cos(2 pi k t / N + phi_k), amplitude 1 per line
    step = np.diff(unit, append=unit[:1])
    scale = min(
        config.amplitude_v / np.abs(unit).max(),
        config.max_slew_v_per_s * config.dt / np.abs(step).max(),
    )
    # start where the signal and its predecessor are nearest 0 V: entering from the bias and
    # leaving to it (after whole periods) then jumps by less than one step
    shift = int(np.argmin(np.abs(unit) + np.abs(np.roll(unit, 1))))
    samples = np.roll(unit, -shift) * scale
    # the circular shift rotates every line's phase; the DFT of the shifted period is what the
    # analysis divides by, so it needs no bookkeeping here
    return Multisine(samples=samples, lines=lines, line_amplitude_v=float(scale))


def _ramp(start: float, stop: float, rate: float, dt: float) -> FloatArray:
    """Samples moving from ``start`` to ``stop`` at ``rate`` V/s, ``stop`` included."""
    count = max(1, math.ceil(abs(stop - start) / (rate * dt)))
    return start + (stop - start) * np.arange(1, count + 1) / count


def build_plan(config: ExcitationConfig | None = None) -> Plan:
    """
    The command sequence of the identification (n, 2) V and its segments.

    settle at 0 V; ramp both axes to the bias and hold (``step``, the creep step); per axis a
    multisine (``transient_periods + periods`` periods, the other axis at the bias); per axis
    the cycle: ramp to ``cycle_low_v``, ``cycles`` triangles to ``cycle_high_v`` and back, ramp to
    the bias; at last both axes ramp to 0 V (``return``). Every sample-to-sample change is at most
    ``max_slew_v_per_s * dt`` and every command lies in the amplifier input range.
    """
    config = config or ExcitationConfig()
    dt = config.dt
    bias = config.bias_v
    pieces: list[FloatArray] = []
    segments: list[Segment] = []
    length = 0

    def add(kind: str, axis: int, block: FloatArray) -> None:
        nonlocal length
        pieces.append(block)
        segments.append(Segment(kind, axis, length, length + block.shape[0]))
        length += block.shape[0]

    def on_axis(axis: int, values: FloatArray) -> FloatArray:
        block = np.full((values.size, 2), bias)
        block[:, axis] = values
        return block

    settle = max(1, round(config.settle_s / dt))
    add("settle", -1, np.zeros((settle, 2)))
    ramp = _ramp(0.0, bias, config.ramp_rate_v_per_s, dt)
    hold = np.full(round(config.hold_s / dt), bias)
    add("step", -1, np.repeat(np.concatenate([ramp, hold])[:, None], 2, axis=1))

    multisine = schroeder_multisine(config)
    repeats = config.transient_periods + config.periods
    for axis in config.axes:
        add("multisine", axis, on_axis(axis, bias + np.tile(multisine.samples, repeats)))

    leg = _ramp(config.cycle_low_v, config.cycle_high_v,
                2.0 * (config.cycle_high_v - config.cycle_low_v) / config.cycle_period_s, dt)
    triangle = np.concatenate([leg, leg[::-1][1:], [config.cycle_low_v]])
    approach = _ramp(bias, config.cycle_low_v, config.ramp_rate_v_per_s, dt)
    leave = _ramp(config.cycle_low_v, bias, config.ramp_rate_v_per_s, dt)
    for axis in config.axes:
        values = np.concatenate([approach, np.tile(triangle, config.cycles), leave])
        add("cycle", axis, on_axis(axis, values))
        loop_stop = length - leave.size
        segments.append(Segment("loop", axis, loop_stop - triangle.size, loop_stop))

    back = _ramp(bias, 0.0, config.ramp_rate_v_per_s, dt)
    add("return", -1, np.repeat(np.concatenate([back, np.zeros(settle)])[:, None], 2, axis=1))

    commands = np.concatenate(pieces)
    check_commands(commands, config)
    return Plan(config, commands, tuple(segments), multisine)


def check_commands(commands: FloatArray, config: ExcitationConfig) -> None:
    """Raise ``ValueError`` if a command leaves the input range or changes faster than allowed."""
    low, high = AMPLIFIER_INPUT_MIN_V, AMPLIFIER_INPUT_MAX_V
    if not np.isfinite(commands).all() or commands.min() < low or commands.max() > high:
        raise ValueError(
            f"plan commands span {commands.min()} .. {commands.max()} V, outside the amplifier "
            f"input range {low} .. {high} V"
        )
    previous = np.vstack([np.zeros((1, 2)), commands[:-1]])
    fastest = float(np.abs(commands - previous).max()) / config.dt
    if fastest > config.max_slew_v_per_s * (1.0 + 1e-9):
        raise ValueError(
            f"plan commands change at up to {fastest:.4g} V/s, above max_slew_v_per_s "
            f"{config.max_slew_v_per_s} V/s"
        )
