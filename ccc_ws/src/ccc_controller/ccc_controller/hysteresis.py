# SPDX-License-Identifier: Apache-2.0
"""
Prandtl-Ishlinskii (PI) hysteresis model and its closed-form inverse, for the feed-forward.

The forward model of one axis maps the amplifier input ``u`` (V) to the position ``y`` (m):

    y_k = sum_{i=0..n} w_i F_{r_i}[u]_k                                           (m)
    F_r[u]_k = z_k = max(u_k - r, min(u_k + r, z_{k-1}))                           (V)

with play operators ``F_r`` of half-width ``r`` (V), thresholds ``0 = r_0 < r_1 < ... < r_n``
(``F_0[u] = u``, the reversible part) and weights ``w_i`` (m/V), ``w_0 > 0`` and every partial sum
``S_j = w_0 + ... + w_j > 0`` (the loop's slope stays positive). The inverse is again a PI model
(Kuhnen 2003, closed form), from the position ``y`` (m) to the input (V):

    u_k = sum_{j=0..n} w'_j F_{r'_j}[y]_k
    r'_j = sum_{i=0..j} w_i (r_j - r_i)                                            (m)
    w'_0 = 1 / w_0,   w'_j = -w_j / (S_j S_{j-1})                                  (V/m)

so ``sum_j w'_j = 1 / S_n``: after a long monotone move the inverse's slope is the inverse of the
full forward slope. ``PI[PI^-1[y]] = y`` exactly (up to rounding) when both start from consistent
operator states: all operators of both at rest at the same point (``z_i = u_0`` and ``z'_j = y_0``
with ``y_0 = S_n u_0``; ``PlayOperators.settle``), e.g. 0 and 0.

Initial state. A stack that was driven over its range and back to 0 V (``ccc_sim``'s reset state,
eq. (H1) of docs/stage_model.md) sits on the descending branch: every forward operator at its
upper edge, ``z_i = u + r_i = r_i``. The stage reads its position from there,
``P = PI[u] - C`` with the offset

    C = sum_{i=0..n} w_i r_i                                                       (m)

(``descending_offset``), so ``P = 0`` at 0 V. The inverse consistent with that state takes
``y = P + C`` and starts with its own operators on their upper edges, ``z'_j = y_0 + r'_j``
(``PlayOperators.descend``); then ``PI[PI^-1[P + C]] - C = P`` from the first sample on, and
``u_0 = sum_j w'_j (C + r'_j) = 0`` at ``P_0 = 0``. Started at rest instead ("virgin", all
operators at ``y_0``), the inverse expects a loop that the stage is not on: after the first
large move the stage lags the target by ``C``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: Where the inverse model's play operators start (module docstring): "descending" (after a full
#: up/down cycle, ``ccc_sim``'s reset state) or "virgin" (all at rest at the first reference).
HYSTERESIS_INITIAL_STATES: Final[tuple[str, ...]] = ("descending", "virgin")


def pi_model_problem(
    thresholds: ArrayLike, weights: ArrayLike, name: str = "hysteresis"
) -> str | None:
    """
    Why ``(thresholds, weights)`` is not an invertible forward PI model, or None.

    ``thresholds`` (V, of amplifier input): finite, first exactly 0, strictly ascending.
    ``weights`` (m/V): finite, the same length, ``w_0 > 0`` and every partial sum ``> 0``.
    """
    try:
        r = np.asarray(thresholds, dtype=np.float64)
        w = np.asarray(weights, dtype=np.float64)
    except (TypeError, ValueError):
        return (
            f"{name}_thresholds and {name}_weights must be lists of numbers (V, m/V); got "
            f"{thresholds!r} and {weights!r}"
        )
    if r.ndim != 1 or w.ndim != 1 or r.size == 0 or r.size != w.size:
        return (
            f"{name}_thresholds and {name}_weights must be non-empty lists of equal length; got "
            f"{r.size} thresholds and {w.size} weights"
        )
    if not (np.isfinite(r).all() and np.isfinite(w).all()):
        return f"{name}_thresholds and {name}_weights must be finite (V, m/V)"
    if r[0] != 0.0 or (np.diff(r) <= 0.0).any():
        return (
            f"{name}_thresholds must start at 0 V (the reversible part) and ascend strictly; got "
            f"{r.tolist()}"
        )
    partial = np.cumsum(w)
    if w[0] <= 0.0 or (partial <= 0.0).any():
        return (
            f"{name}_weights must have w_0 > 0 and every partial sum w_0 + ... + w_j > 0 (m/V; "
            f"a loop whose slope turns negative has no inverse); got {w.tolist()}"
        )
    return None


def inverse_parameters(
    thresholds: ArrayLike, weights: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """
    ``(r', w')`` of the inverse PI model (module docstring): thresholds m, weights V/m.

    ``ValueError`` with the reason when the forward model is not invertible.
    """
    problem = pi_model_problem(thresholds, weights)
    if problem is not None:
        raise ValueError(problem)
    r = np.asarray(thresholds, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    partial = np.cumsum(w)
    inverse_thresholds = np.array(
        [float(np.dot(w[: j + 1], r[j] - r[: j + 1])) for j in range(r.size)]
    )
    inverse_weights = np.empty_like(w)
    inverse_weights[0] = 1.0 / w[0]
    inverse_weights[1:] = -w[1:] / (partial[1:] * partial[:-1])
    return inverse_thresholds, inverse_weights


def descending_offset(thresholds: ArrayLike, weights: ArrayLike) -> float:
    """
    ``C = sum_i w_i r_i`` (m): the forward model's output at 0 V on the descending branch.

    ``thresholds`` V, ``weights`` m/V; the sum runs in operator order (same bits everywhere).
    ``ValueError`` with the reason when the forward model is not invertible.
    """
    problem = pi_model_problem(thresholds, weights)
    if problem is not None:
        raise ValueError(problem)
    total = 0.0
    for threshold, weight in zip(np.asarray(thresholds).tolist(), np.asarray(weights).tolist()):
        total += float(weight) * float(threshold)
    return total


@dataclass
class PlayOperators:
    """
    A weighted sum of play operators with state, on Python floats: ``sum_i w_i F_{r_i}``.

    ``thresholds`` (input units, ascending, first 0), ``weights`` (output per input unit). The
    state ``z_i`` starts at 0; ``settle(x)`` puts every operator at rest at ``x`` (``z_i = x``),
    ``descend(x)`` on its upper edge at ``x`` (``z_i = x + r_i``, the descending branch).
    The sum runs in operator order, so the same numbers give the same bits wherever they run.
    """

    thresholds: tuple[float, ...]
    weights: tuple[float, ...]
    state: list[float]

    @classmethod
    def of(cls, thresholds: Sequence[float], weights: Sequence[float]) -> PlayOperators:
        """Operators at rest at 0."""
        r = tuple(float(value) for value in thresholds)
        w = tuple(float(value) for value in weights)
        if len(r) != len(w) or not all(math.isfinite(value) for value in r + w):
            raise ValueError("thresholds and weights must be finite and of equal length")
        return cls(r, w, [0.0] * len(r))

    def settle(self, value: float) -> None:
        """Every operator at rest at ``value``: ``z_i = value``."""
        self.state = [float(value)] * len(self.thresholds)

    def descend(self, x: float) -> None:
        """All operators on their upper edges after a long descent to ``x``: ``z_i = x + r_i``."""
        self.state = [float(x) + threshold for threshold in self.thresholds]

    def output(self) -> float:
        """``sum_i w_i z_i`` of the present state."""
        total = 0.0
        for weight, play in zip(self.weights, self.state):
            total += weight * play
        return total

    def step(self, value: float) -> float:
        """Advance every operator with the input ``value``; return ``sum_i w_i z_i``."""
        state = self.state
        total = 0.0
        for index, (threshold, weight) in enumerate(zip(self.thresholds, self.weights)):
            low = value - threshold
            high = value + threshold
            play = state[index]
            play = high if play > high else play
            play = low if play < low else play
            state[index] = play
            total += weight * play
        return total


def forward_model(thresholds: ArrayLike, weights: ArrayLike) -> PlayOperators:
    """The forward PI model ``u (V) -> y (m)``, at rest at 0."""
    problem = pi_model_problem(thresholds, weights)
    if problem is not None:
        raise ValueError(problem)
    return PlayOperators.of(np.asarray(thresholds).tolist(), np.asarray(weights).tolist())


def inverse_model(thresholds: ArrayLike, weights: ArrayLike) -> PlayOperators:
    """The inverse PI model ``y (m) -> u (V)`` of the forward ``(thresholds, weights)``."""
    inverse_thresholds, inverse_weights = inverse_parameters(thresholds, weights)
    return PlayOperators.of(inverse_thresholds.tolist(), inverse_weights.tolist())
