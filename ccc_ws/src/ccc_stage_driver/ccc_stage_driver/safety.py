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
- The output never changes by more than ``slew_rate`` (V/s) times the sample period, whatever
  is commanded (the paper's runs change it by at most 3.2 V/s; the default 100 V/s never binds).
- A fault (:meth:`CommandGuard.trip`: soft position limit, implausible sensor, backend error,
  emergency stop, a second commander) latches: the output ramps to ``safe_value``, every command
  is refused until :meth:`CommandGuard.reset`, which resumes from the present output.
- :class:`SensorMonitor` decides when a reading is a fault: not finite, outside the soft position
  limits, moving faster than the stage can, or stuck while the output moves.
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
    FAULT = "fault"


def float_pair(values: ArrayLike) -> tuple[float, float]:
    """
    The two numbers of a ``(2,)`` input as Python floats.

    A float64 ``(2,)`` array or a 2-tuple (what the driver passes every sample) skips numpy's
    ``reshape`` dispatch, about 1 us a call; anything else goes through it (and its errors).
    """
    if type(values) is np.ndarray and values.shape == (2,):
        x, y = values.tolist()
    elif type(values) is tuple and len(values) == 2:
        x, y = values
    else:
        x, y = np.reshape(values, 2).tolist()
    return float(x), float(y)


@dataclass(frozen=True)
class GuardConfig:
    u_min: tuple[float, float] = (DEFAULT_COMMAND_MIN_V, DEFAULT_COMMAND_MIN_V)
    u_max: tuple[float, float] = (DEFAULT_COMMAND_MAX_V, DEFAULT_COMMAND_MAX_V)
    refuse_margin: float = 0.5
    timeout: float = 0.05
    safe_value: tuple[float, float] = (0.0, 0.0)
    ramp_rate: float = 20.0
    slew_rate: float = 100.0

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
        config.slew_rate,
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
            ("slew_rate", config.slew_rate, config.slew_rate > 0, "> 0 V/s"),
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
    faults: int = 0
    fault_reason: Optional[str] = None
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
        if self.state is GuardState.FAULT:
            self.refused += 1
            return f"latched fault ({self.fault_reason}); call ~/reset once it is cleared"
        u_x, u_y = float_pair(command)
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
        if stale and self.state not in (GuardState.STALE, GuardState.FAULT):
            self.state = GuardState.STALE
            self.stale_events += 1
        if self.state in (GuardState.STALE, GuardState.FAULT):
            self.output = self._ramp_toward(self.config.safe_value, self.config.ramp_rate * dt)
        elif self.state is GuardState.RECOVERING:
            self.output = self._ramp_toward(self._target, self.config.ramp_rate * dt)
            if np.array_equal(self.output, self._target):
                self.state = GuardState.OK
        else:
            self.output = self._ramp_toward(self._target, self.config.slew_rate * dt)
        return self.output.copy()

    def trip(self, reason: str) -> bool:
        """Latch a fault (the first reason is kept); True when this call latched it."""
        if self.state is GuardState.FAULT:
            return False
        self.state, self.fault_reason = GuardState.FAULT, reason
        self.faults += 1
        return True

    def reset(self) -> Optional[str]:
        """Clear a latched fault: hold the present output until the next command, then slew."""
        if self.state is not GuardState.FAULT:
            return "no fault is latched"
        self.state, self.fault_reason = GuardState.RECOVERING, None
        self._target = self.output.copy()
        self._last_accept_time = None
        return None

    def ramp_to_safe(self, dt: float) -> NDArray[np.float64]:
        """One sample of the ramp to ``safe_value`` at ``ramp_rate`` (a stop, not a command)."""
        self.output = self._ramp_toward(self.config.safe_value, self.config.ramp_rate * dt)
        return self.output.copy()

    def at_safe_value(self) -> bool:
        return bool(np.array_equal(self.output, np.asarray(self.config.safe_value, float)))

    def _ramp_toward(self, goal: ArrayLike, step: float) -> NDArray[np.float64]:
        """
        ``output + clip(goal - output, -step, step)`` per axis (V), exactly ``goal`` once in reach.

        Exact, so a slew limit that does not bind leaves every command bit for bit as sent.
        """
        return np.array(
            [
                target
                if abs(target - current) <= step
                else current + math.copysign(step, target - current)
                for current, target in zip(self.output.tolist(), float_pair(goal))
            ]
        )


@dataclass(frozen=True)
class SensorLimits:
    """What a plausible reading is (m, m/s, samples, V)."""

    position_min: tuple[float, float] = (-1e-6, -1e-6)
    position_max: tuple[float, float] = (51e-6, 51e-6)
    max_speed: float = 0.02
    stuck_samples: int = 200
    stuck_output_change: float = 0.5


class SensorMonitor:
    """
    Sensor plausibility and soft position limits, one reading per sample.

    A reading is a fault when it is not finite, lies outside ``[position_min, position_max]``,
    moved more than ``max_speed * dt`` since the last one (faster than this stage can: a glitch or
    a disconnected sensor), or has not changed for ``stuck_samples`` samples on an axis while that
    axis's output moved by more than ``stuck_output_change`` V (a moving piezo moves the sensor).
    """

    def __init__(self, limits: SensorLimits) -> None:
        self.limits = limits
        self._previous: Optional[tuple[float, float]] = None
        self._unchanged = [0, 0]
        self._output_span = [[math.inf, -math.inf], [math.inf, -math.inf]]

    def check(self, position: ArrayLike, output: ArrayLike, dt: float) -> Optional[str]:
        x, y = float_pair(position)
        outputs = float_pair(output)
        limits = self.limits
        if not (math.isfinite(x) and math.isfinite(y)):
            return f"sensor reading ({x}, {y}) m is not finite: check the sensor and its cable"
        for axis, value in enumerate((x, y)):
            if not limits.position_min[axis] <= value <= limits.position_max[axis]:
                return (
                    f"position {'xy'[axis]} = {value:.4g} m is outside the soft limits "
                    f"{limits.position_min[axis]:.4g}..{limits.position_max[axis]:.4g} m"
                )
        previous, self._previous = self._previous, (x, y)
        if previous is None:
            return None
        for axis, (now, before) in enumerate(zip((x, y), previous)):
            if abs(now - before) > limits.max_speed * dt:
                return (
                    f"sensor {'xy'[axis]} jumped {abs(now - before):.4g} m in one sample, faster "
                    f"than the stage can move ({limits.max_speed:g} m/s): a glitch or a loose "
                    "sensor"
                )
            span = self._output_span[axis]
            if now != before:
                self._unchanged[axis], span[0], span[1] = 0, outputs[axis], outputs[axis]
                continue
            self._unchanged[axis] += 1
            span[0], span[1] = min(span[0], outputs[axis]), max(span[1], outputs[axis])
            if (
                self._unchanged[axis] >= limits.stuck_samples
                and span[1] - span[0] > limits.stuck_output_change
            ):
                return (
                    f"sensor {'xy'[axis]} stuck at {now:.6g} m for {self._unchanged[axis]} "
                    f"samples while the output moved {span[1] - span[0]:.3g} V"
                )
        return None

    def reset(self) -> None:
        self._previous = None
        self._unchanged = [0, 0]
        self._output_span = [[math.inf, -math.inf], [math.inf, -math.inf]]
