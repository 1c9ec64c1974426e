# SPDX-License-Identifier: Apache-2.0
"""
What the stage driver does with commands before they reach the amplifier (ROS-free).

- A command with a non-finite component, or outside
  ``[u_min - refuse_margin, u_max + refuse_margin]``, is refused (counted, the previous output
  stays): a controller saturates at the limits itself, so a value well beyond them means a broken
  or mis-configured sender.
- Every accepted command is clamped to ``[u_min, u_max]`` (the amplifier's input range).
- When no accepted command arrived for ``timeout`` seconds the output ramps toward ``safe_value``
  at ``ramp_rate`` (V/s) and the state is ERROR; when commands resume, the output slews toward them
  at the same rate (state WARN, "recovering") and then follows them again (OK). The ramp never
  steps the piezo, which would excite the flexure's resonance.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
import math
from typing import Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ccc_common.amplifier import DEFAULT_COMMAND_MAX_V, DEFAULT_COMMAND_MIN_V


class GuardState(Enum):
    OK = "ok"
    STALE = "stale"
    RECOVERING = "recovering"


@dataclass(frozen=True)
class GuardConfig:
    u_min: tuple[float, float] = (DEFAULT_COMMAND_MIN_V, DEFAULT_COMMAND_MIN_V)
    u_max: tuple[float, float] = (DEFAULT_COMMAND_MAX_V, DEFAULT_COMMAND_MAX_V)
    refuse_margin: float = 0.5
    timeout: float = 0.05
    safe_value: tuple[float, float] = (0.0, 0.0)
    ramp_rate: float = 20.0

    def __post_init__(self) -> None:
        reason = validate_guard_config(self)
        if reason:
            raise ValueError(reason)


def validate_guard_config(config: GuardConfig) -> Optional[str]:
    numbers = [
        *config.u_min,
        *config.u_max,
        config.refuse_margin,
        config.timeout,
        *config.safe_value,
        config.ramp_rate,
    ]
    if not all(np.isfinite(numbers)):
        return f"guard settings must be finite numbers, got {config}"
    for axis in range(2):
        if not config.u_min[axis] < config.u_max[axis]:
            return (
                f"voltage limits crossed on axis {'xy'[axis]}: u_min={config.u_min[axis]} V must "
                "be below "
                f"u_max={config.u_max[axis]} V"
            )
        if not config.u_min[axis] <= config.safe_value[axis] <= config.u_max[axis]:
            return (
                f"safe_value {config.safe_value[axis]} V on axis {'xy'[axis]} lies outside the "
                "voltage limits "
                f"{config.u_min[axis]}..{config.u_max[axis]} V; choose a safe value within them"
            )
    problems = [
        f"{name} must be {rule}, got {value}"
        for name, value, ok, rule in (
            ("refuse_margin", config.refuse_margin, config.refuse_margin >= 0, ">= 0 V"),
            ("timeout", config.timeout, config.timeout > 0, "> 0 s"),
            ("ramp_rate", config.ramp_rate, config.ramp_rate > 0, "> 0 V/s"),
        )
        if not ok
    ]
    return "; ".join(problems) or None


@dataclass
class CommandGuard:
    config: GuardConfig
    output: NDArray[np.float64] = field(default_factory=lambda: np.zeros(2))
    state: GuardState = GuardState.OK
    refused: int = 0
    stale_events: int = 0
    _target: NDArray[np.float64] = field(default_factory=lambda: np.zeros(2))
    _last_accept_time: Optional[float] = None

    def __post_init__(self) -> None:
        self.output = np.asarray(self.output, float).reshape(2).copy()
        self._target = self.output.copy()

    def offer(self, command: ArrayLike, now: float) -> Optional[str]:
        """
        Take a command (V) received at ``now`` (s).

        Returns None when accepted, else why it was refused. Two axes in plain floats: numpy's
        per-call overhead on 2-vectors was 10 % of the driver's CPU (issue #8's profile).
        """
        u_x, u_y = (float(v) for v in np.reshape(command, 2))
        (lo_x, lo_y), (hi_x, hi_y) = self.config.u_min, self.config.u_max
        margin = self.config.refuse_margin
        if not (math.isfinite(u_x) and math.isfinite(u_y)):
            reason = f"command {[u_x, u_y]} V is not finite"
        elif not (
            lo_x - margin <= u_x <= hi_x + margin and lo_y - margin <= u_y <= hi_y + margin
        ):
            reason = (
                f"command {[u_x, u_y]} V is outside the limits {[lo_x, lo_y]}..{[hi_x, hi_y]} V "
                f"by more than {margin} V"
            )
        else:
            reason = None
        if reason:
            self.refused += 1
            return reason
        self._target = np.array([min(max(u_x, lo_x), hi_x), min(max(u_y, lo_y), hi_y)])
        self._last_accept_time = now
        if self.state is GuardState.STALE:
            self.state = GuardState.RECOVERING
        return None

    def update(self, now: float, dt: float) -> NDArray[np.float64]:
        """The amplifier input to hold for the next ``dt`` seconds (V)."""
        stale = (
            self._last_accept_time is not None
            and now - self._last_accept_time > self.config.timeout
        )
        if stale and self.state is not GuardState.STALE:
            self.state = GuardState.STALE
            self.stale_events += 1
        if self.state is GuardState.STALE:
            self.output = self._ramp_toward(self.config.safe_value, dt)
        elif self.state is GuardState.RECOVERING:
            self.output = self._ramp_toward(self._target, dt)
            if np.array_equal(self.output, self._target):
                self.state = GuardState.OK
        else:
            self.output = self._target.copy()
        return self.output.copy()

    def _ramp_toward(self, goal: ArrayLike, dt: float) -> NDArray[np.float64]:
        """``output + clip(goal - output, -step, step)``, step = ramp_rate * dt (V)."""
        step = self.config.ramp_rate * dt
        return np.array(
            [
                current + min(max(float(target) - current, -step), step)
                for current, target in zip(self.output.tolist(), np.reshape(goal, 2).tolist())
            ]
        )
