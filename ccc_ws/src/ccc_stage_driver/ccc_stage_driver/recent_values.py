# SPDX-License-Identifier: Apache-2.0
"""
The newest N numbers of a stream, for percentiles in a report (ROS-free).

A real-time loop appends one number per tick (its lateness, a round trip) and a 1 Hz report
reads percentiles of the last 5000. Kept in a ``deque``, the report's conversion alone
(``np.fromiter`` over 5000 Python numbers) took 150 us here, twice per report, in the loop's
slack; in a preallocated float64 ring the percentiles read the ring in place (about 90 us for
three of 5000), and an append stores one number, allocating nothing.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np


class RecentValues:
    """The newest ``size`` values appended (their order is not kept: percentiles, the largest)."""

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ValueError(f"RecentValues needs a size of at least 1, got {size}")
        self._ring = np.zeros(size)
        self._appended = 0

    def append(self, value: float) -> None:
        self._ring[self._appended % len(self._ring)] = value
        self._appended += 1

    def __len__(self) -> int:
        return min(self._appended, len(self._ring))

    def values(self) -> np.ndarray:
        """The values held, as a read-only view (in ring order, not arrival order)."""
        view = self._ring[: len(self)]
        view.flags.writeable = False
        return view

    def percentiles(self, q: Sequence[float]) -> list[float]:
        """``np.percentile`` of the values held (linear interpolation), as floats."""
        return np.percentile(self.values(), q).tolist()

    def largest(self) -> float:
        return float(self.values().max())
