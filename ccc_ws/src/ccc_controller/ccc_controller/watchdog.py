# SPDX-License-Identifier: Apache-2.0
"""
The controller's divergence watchdog (ROS-free).

A loop whose gains are beyond its stability bound bangs between the amplifier limits while its
error grows; holding a saturated command then only drives the stage harder. The watchdog trips
when the command has stayed saturated (on either axis) for ``saturation_samples`` samples and,
during that run, either swung across more than half the amplifier range (chattering) or had an
axial or contour error beyond ``divergence_error`` (m). A stage at rest against the lower limit is
saturated but neither, so it never trips.

While the stage driver holds its output safe (stale commands, a latched fault) the stage does not
follow the commands at all: :meth:`DivergenceWatchdog.driver_held` suspends the judgement. When
the driver follows again the stage is brought back from wherever the hold left it, saturated
with a large error for as long as that takes: that is the hold's doing, not the gains'. Until
the error first comes back within ``divergence_error`` (at most ``reacquire_samples`` samples)
only chattering counts; a stage that does not come back in that time is reported as what it is.
A controller starts the same way (:meth:`DivergenceWatchdog.reacquire`): one started, or
restarted, while a path runs finds the stage wherever it was left, tens of um from the path, and
brings it there saturated; that is the start's doing, not the gains'. Started at the path's start
the error is within ``divergence_error`` at once and the judgement is the usual one.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
from numpy.typing import ArrayLike


class DivergenceWatchdog:
    """Feed it every law output; :meth:`update` returns why it tripped, once, else None."""

    def __init__(
        self, divergence_error: float, saturation_samples: int, reacquire_samples: int = 2000
    ) -> None:
        self.divergence_error = float(divergence_error)
        self.saturation_samples = max(1, int(saturation_samples))
        self.reacquire_samples = max(1, int(reacquire_samples))
        self.held: Optional[str] = None  # why the driver holds its output safe
        self.reacquiring = 0  # samples left to come back after a hold
        self._reacquire_cause = ""  # why the stage may be far from the path
        self.reset()

    def driver_held(self, reason: str) -> None:
        """The driver holds its output safe (``reason``): nothing to judge until it follows."""
        self.held = reason
        self._reacquire_cause = f"the stage driver held its output safe ({reason})"
        self.reacquiring = 0
        self.reset()

    def driver_follows(self) -> None:
        """The driver follows commands again: the stage comes back from where the hold left it."""
        if self.held is None:
            self.reset()
            return
        self.held = None
        self.reacquire(self._reacquire_cause)

    def reacquire(self, cause: str) -> None:
        """The stage may be far from the path (``cause``: why): judged as after a hold."""
        self._reacquire_cause = cause
        self.reacquiring = self.reacquire_samples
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
        if self.held is not None:
            return None
        if self.reacquiring:
            return self._reacquire(out, u_min, u_max)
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

    def _reacquire(self, out: Any, u_min: ArrayLike, u_max: ArrayLike) -> Optional[str]:
        """After a hold: chattering still trips; the error only once the stage is back or late."""
        error = max(float(np.max(np.abs(out.error))), float(np.max(np.abs(out.contour.vector))))
        if error <= self.divergence_error:
            self.reacquiring = 0
            self.reset()
            return None
        self.reacquiring -= 1
        if not self.reacquiring:
            return (
                f"the stage did not come back within divergence_error {self.divergence_error:g} m "
                f"of the path in {self.reacquire_samples} samples after {self._reacquire_cause}; "
                f"error {error:.3g} m; commands stopped, the driver ramps to its safe value; "
                "check the stage and the driver, then ~/reset"
            )
        if not out.saturated.any():
            if self._run:
                self.reset()
            return None
        command = np.reshape(out.command, 2)
        self._run += 1
        self._low = np.minimum(self._low, command)
        self._high = np.maximum(self._high, command)
        span = float(np.max(self._high - self._low))
        if self._run < self.saturation_samples or not span > 0.5 * float(
            np.min(np.asarray(u_max) - np.asarray(u_min))
        ):
            return None
        return (
            f"diverging: the command stayed saturated for {self._run} samples, banging across "
            f"{span:.3g} V while the stage came back after a hold; commands stopped, the driver "
            "ramps to its safe value; fix the gains, then ~/reset"
        )
