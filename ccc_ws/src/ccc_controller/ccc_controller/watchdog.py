# SPDX-License-Identifier: Apache-2.0
"""
The controller's divergence watchdog (ROS-free).

A loop whose gains are beyond its stability bound bangs between the amplifier limits while its
error grows; holding a saturated command then only drives the stage harder. The watchdog trips
when the command has stayed saturated (on either axis) for ``saturation_samples`` samples and,
during that run, either swung across more than half the amplifier range (chattering) or had an
axial or contour error beyond ``divergence_error`` (m). A stage at rest against the lower limit is
saturated but neither, so it never trips.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
from numpy.typing import ArrayLike


class DivergenceWatchdog:
    """Feed it every law output; :meth:`update` returns why it tripped, once, else None."""

    def __init__(self, divergence_error: float, saturation_samples: int) -> None:
        self.divergence_error = float(divergence_error)
        self.saturation_samples = max(1, int(saturation_samples))
        self.reset()

    def reset(self) -> None:
        self._run = 0
        self._run_max_error = 0.0
        self._low = np.full(2, np.inf)
        self._high = np.full(2, -np.inf)

    def update(self, out: Any, u_min: ArrayLike, u_max: ArrayLike) -> Optional[str]:
        """
        Take one :class:`ccc_controller.law.ControlOutput`; the reason when the loop diverges.

        ``u_min``, ``u_max`` V: the amplifier range the command saturates at.
        """
        if not out.saturated.any():  # the common case, once per sample: no numpy dispatch
            if self._run:
                self.reset()
            return None
        command = np.reshape(out.command, 2)
        error = max(float(np.max(np.abs(out.error))), float(np.max(np.abs(out.contour.vector))))
        self._run += 1
        self._run_max_error = max(self._run_max_error, error)
        self._low = np.minimum(self._low, command)
        self._high = np.maximum(self._high, command)
        if self._run < self.saturation_samples:
            return None
        span = float(np.max(self._high - self._low))
        chattering = span > 0.5 * float(np.min(np.asarray(u_max) - np.asarray(u_min)))
        if not chattering and self._run_max_error <= self.divergence_error:
            return None
        return (
            f"diverging: the command stayed saturated for {self._run} samples"
            + (f", banging across {span:.3g} V" if chattering else "")
            + f", error up to {self._run_max_error:.3g} m (divergence_error "
            f"{self.divergence_error:g} m); commands stopped, the driver ramps to its safe value; "
            "fix the gains, then ~/reset"
        )
