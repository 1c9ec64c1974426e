# SPDX-License-Identifier: Apache-2.0
"""
A noise-shaped DAC output: error-feedback quantisation with a notch at the flexure (ROS-free).

A plain 16-bit DAC (0.305 mV, 1.83 nm of travel) rounds every command; its white rounding error
excites the lightly damped flexure resonance (Q ~ 17 at 400 Hz). Error feedback moves that error
out of the resonance. Per sample k and axis (V):

    v_k   = u_k + f_k,                 f = F(z) e, strictly causal (F has no z^0 term)
    u_q,k = clip(low + lsb rint((v_k - low) / lsb), out_min, out_max)       (on the code grid)
    e_k   = clip(u_q,k - v_k, -lsb / 2, lsb / 2)                            (fed back)

so that, while the output does not clip, ``u_q = u + NTF(z) e`` with ``NTF = 1 + F``:

    NTF(z) = (1 - 2 c z^-1 + z^-2) / (1 - 2 rho c z^-1 + rho^2 z^-2),   c = cos(2 pi f_r dt)
    F(z)   = ((2 rho c - 2 c) z^-1 + (1 - rho^2) z^-2) / (1 - 2 rho c z^-1 + rho^2 z^-2)

The zero pair sits on the unit circle at ``f_r`` (or at its alias, when ``f_r`` is above the
Nyquist frequency: ``cos`` folds it), the poles at radius ``rho`` behind it set the notch's width
(``rho = 0`` is the FIR ``1 - 2 c z^-1 + z^-2``). Clipping the fed-back error keeps the filter
from winding up when the output saturates: ``|e| <= lsb / 2`` always, so
``|f| <= ||F||_1 lsb / 2``.

The outputs are ``low + code lsb`` (V), whole codes, so the stage model's own DAC
(``ccc_sim.model``: ``code = rint(u / lsb - low / lsb)``) passes them through unchanged.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: The nidaqmx backend's AO resolution (NI X-series AO: 16 bit over the AO range).
NIDAQMX_AO_BITS = 16
#: Commands of at most this many elements (1-D) take the Python-float path.
_FLOAT_PATH_SIZE = 8


@dataclasses.dataclass(frozen=True)
class DacGrid:
    """The DAC's code grid: ``low_v + code * lsb_v`` for ``code = 0 .. codes - 1`` (V)."""

    lsb_v: float
    low_v: float
    high_v: float  # the top code, low_v + (codes - 1) lsb_v

    @staticmethod
    def from_bits(bits: int, range_min_v: float, range_max_v: float) -> "DacGrid":
        """``lsb = (max - min) / 2**bits``, top code ``min + (2**bits - 1) lsb`` (V)."""
        lsb = (range_max_v - range_min_v) / 2.0**bits
        return DacGrid(lsb, float(range_min_v), range_min_v + (2.0**bits - 1.0) * lsb)


def dac_grid(backend: str, values: Mapping[str, Any]) -> DacGrid:
    """
    The code grid of the backend's DAC, from the driver's parameter values.

    ``sim``: the stage model's ``dac_bits`` over ``dac_min_v .. dac_max_v`` (``model_file``, or
    ccc_sim's config/stage.yaml); ``nidaqmx``: 16 bit over ``daq_ao_min .. daq_ao_max``.
    """
    if backend == "sim":
        from pathlib import Path

        from ccc_sim.model import default_stage_yaml, StageParams

        model_file = str(values.get("model_file", ""))
        params = StageParams.from_yaml(Path(model_file) if model_file else default_stage_yaml())
        return DacGrid.from_bits(params.dac_bits, params.dac_min_v, params.dac_max_v)
    if backend == "nidaqmx":
        return DacGrid.from_bits(
            NIDAQMX_AO_BITS, float(values["daq_ao_min"]), float(values["daq_ao_max"])
        )
    raise ValueError(
        f"no DAC resolution is known for backend '{backend}'; use sim or nidaqmx, or set "
        "dac_noise_shaping false"
    )


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


class NoiseShapedQuantizer:
    """
    The error-feedback quantiser of the module docstring, element-wise over any array shape.

    ``lsb_v``, ``low_v``, ``high_v``: the DAC grid (V; ``high_v`` the top code). ``frequency_hz``:
    the notch ``f_r`` (Hz); ``radius``: ``rho`` in [0, 0.95]; ``dt``: the sample period (s).
    ``output_min`` / ``output_max`` (V, broadcast against the commands, e.g. per axis): a
    narrower output range, rounded inward to the grid (the guard's limits). The state takes the
    shape of the first command (or of ``reset``).
    """

    def __init__(
        self,
        lsb_v: float,
        low_v: float,
        high_v: float,
        frequency_hz: float,
        radius: float,
        dt: float,
        *,
        output_min: Optional[ArrayLike] = None,
        output_max: Optional[ArrayLike] = None,
    ) -> None:
        lsb_v, low_v, high_v = (
            _number(n, v) for n, v in (("lsb_v", lsb_v), ("low_v", low_v), ("high_v", high_v))
        )
        frequency_hz, radius, dt = (
            _number(n, v)
            for n, v in (("frequency_hz", frequency_hz), ("radius", radius), ("dt", dt))
        )
        if lsb_v <= 0.0 or high_v < low_v:
            raise ValueError(
                f"the DAC grid needs lsb_v > 0 and high_v >= low_v, got lsb_v={lsb_v} V, "
                f"low_v={low_v} V, high_v={high_v} V"
            )
        if frequency_hz <= 0.0 or dt <= 0.0:
            raise ValueError(
                f"frequency_hz ({frequency_hz} Hz) and dt ({dt} s) must be positive"
            )
        if not 0.0 <= radius <= 0.95:
            raise ValueError(f"radius must be in [0, 0.95] (pole radius of the NTF), got {radius}")
        self.lsb_v, self.low_v, self.high_v = lsb_v, low_v, high_v
        self.frequency_hz, self.radius, self.dt = frequency_hz, radius, dt
        self.inv_lsb = 1.0 / lsb_v
        self.code_offset = -low_v / lsb_v
        top = float(round((high_v - low_v) / lsb_v))
        lowest = np.zeros(()) if output_min is None else self._code_inward(output_min, np.ceil)
        highest = (
            np.full((), top) if output_max is None else self._code_inward(output_max, np.floor)
        )
        self.code_min = np.clip(lowest, 0.0, top)
        self.code_max = np.clip(highest, 0.0, top)
        if np.any(self.code_min > self.code_max):
            raise ValueError(
                f"no DAC code lies in the output range {output_min}..{output_max} V "
                f"(grid {low_v}..{high_v} V, step {lsb_v} V)"
            )
        c = math.cos(2.0 * math.pi * frequency_hz * dt)
        self.b1 = 2.0 * radius * c - 2.0 * c
        self.b2 = 1.0 - radius * radius
        self.a1 = -2.0 * radius * c
        self.a2 = radius * radius
        # the array path's e_{k-1}, e_{k-2}, f_{k-1}, f_{k-2} (V); the float path's per element
        self._state: Optional[list[NDArray[np.float64]]] = None
        self.reset()

    def _code_inward(self, volts: ArrayLike, rounding: Any) -> NDArray[np.float64]:
        v = np.asarray(volts, dtype=float)
        if not np.all(np.isfinite(v)):
            raise ValueError(f"output limits must be finite, got {volts!r}")
        # a limit already on the grid stays there despite rounding noise in the division
        codes = v * self.inv_lsb + self.code_offset
        near = np.rint(codes)
        return np.where(np.abs(codes - near) < 1e-6, near, rounding(codes))

    def ntf(self, frequency_hz: ArrayLike) -> NDArray[np.complex128]:
        """``NTF(e^{j 2 pi f dt})`` (dimensionless) at the given frequencies (Hz)."""
        z1 = np.exp(-2j * np.pi * np.asarray(frequency_hz, dtype=float) * self.dt)
        c = math.cos(2.0 * math.pi * self.frequency_hz * self.dt)
        numerator = 1.0 - 2.0 * c * z1 + z1 * z1
        return np.asarray(numerator / (1.0 + self.a1 * z1 + self.a2 * z1 * z1))

    def reset(self, u: Optional[ArrayLike] = None) -> None:
        """Forget the fed-back error; the state takes ``u``'s shape (None: the next command's)."""
        self._shape: Optional[tuple[int, ...]] = None
        self._state = None
        self._floats: list[list[float]] = []
        if u is None:
            return
        shape = np.shape(np.asarray(u, dtype=float))
        self._shape = shape
        if len(shape) == 1 and shape[0] <= _FLOAT_PATH_SIZE:
            lows = np.broadcast_to(self.code_min, shape).tolist()
            highs = np.broadcast_to(self.code_max, shape).tolist()
            # per element: e_{k-1}, e_{k-2}, f_{k-1}, f_{k-2} (V), lowest and highest code
            self._floats = [[0.0, 0.0, 0.0, 0.0, lo, hi] for lo, hi in zip(lows, highs)]
        else:
            self._state = [np.zeros(shape) for _ in range(4)]

    def __call__(self, u: ArrayLike) -> NDArray[np.float64]:
        """``u_q`` (V) on the code grid for the command ``u`` (V); see the module docstring."""
        command = np.asarray(u, dtype=float)
        if self._shape != command.shape:
            if self._shape is not None:
                raise ValueError(
                    f"command shape {command.shape} differs from the state's {self._shape}; "
                    "call reset(u) first"
                )
            self.reset(command)
        if self._floats:
            return self._small(command.tolist())
        if not np.all(np.isfinite(command)):
            raise ValueError(f"the command must be finite volts, got {u!r}")
        assert self._state is not None
        e1, e2, f1, f2 = self._state
        f = self.b1 * e1 + self.b2 * e2 - self.a1 * f1 - self.a2 * f2
        v = command + f
        code = np.clip(np.rint(v * self.inv_lsb + self.code_offset), self.code_min, self.code_max)
        quantised = self.low_v + code * self.lsb_v
        half = 0.5 * self.lsb_v
        error = np.clip(quantised - v, -half, half)
        self._state = [error, e1, f, f1]
        return np.asarray(quantised)

    def _small(self, command: list[float]) -> NDArray[np.float64]:
        """
        The same equations in Python floats, per element: the driver's two axes each period.

        numpy costs ~30 us per call on a 2-vector, this a few. The operands and the order of
        every operation are those of the array path, so both give the same bits (``round`` is
        ``rint``'s round-half-to-even).
        """
        b1, b2, a1, a2 = self.b1, self.b2, self.a1, self.a2
        inv_lsb, code_offset, low_v, lsb_v = self.inv_lsb, self.code_offset, self.low_v, self.lsb_v
        half = 0.5 * lsb_v
        out = []
        for u, state in zip(command, self._floats):
            if not math.isfinite(u):
                raise ValueError(f"the command must be finite volts, got {command!r}")
            e1, e2, f1, f2, lowest, highest = state
            f = b1 * e1 + b2 * e2 - a1 * f1 - a2 * f2
            v = u + f
            code = min(max(float(round(v * inv_lsb + code_offset)), lowest), highest)
            quantised = low_v + code * lsb_v
            out.append(quantised)
            state[:4] = min(max(quantised - v, -half), half), e1, f, f1
        return np.array(out)
