# SPDX-License-Identifier: Apache-2.0
"""
The backend boundary of the stage driver: read the sensors, write the amplifier, nothing else.

A backend is sampled once per control period. ``sample()`` returns the measured position at the
sampling instant; ``write(volts)`` sets the amplifier input, held (zero-order hold, the DAC) until
the next write. A hardware backend (DAQ card + capacitive-sensor conditioner) implements the same
two calls; the simulated one (:mod:`ccc_stage_driver.sim_backend`) advances the ccc_sim stage model
by one period inside ``sample()``, so it sees exactly the command that was held during that period.

ROS-free.
"""

from __future__ import annotations

import importlib
from typing import Any, Mapping, Optional, Protocol

import numpy as np
from numpy.typing import NDArray


class BackendUnavailable(RuntimeError):
    """The backend cannot be opened; the message says in one line what is missing and the fix."""


class BackendFault(RuntimeError):
    """The backend failed while running (a device error, a lost connection): one line."""


class StageBackend(Protocol):
    """What the driver needs from a stage (the lifecycle calls and two calls per period)."""

    #: True when the backend's sample clock paces the loop (``wait_for_sample_clock``), False
    #: when the driver's own deadlines do.
    hardware_timed: bool
    #: Sample clock edges whose samples nobody read, as the backend could tell (0 without a
    #: sample clock of its own).
    lost_samples: int

    def connect(self) -> None:
        """Acquire the device and start its clocks (lifecycle configure); BackendUnavailable."""
        ...

    def wait_for_sample_clock(self) -> bool:
        """Block until the next sample clock (hardware-timed backends); True if it was late."""
        ...

    def arm_missed_clock_fault(self, armed: bool) -> None:
        """Armed: a missed sample clock (after the first wait) raises BackendFault once."""
        ...

    def take_skipped_edges(self) -> int:
        """Sample clock edges since the last call the loop took too late (samples lost)."""
        ...

    def sample(self) -> NDArray[np.float64]:
        """Measured (x, y) position in m at this sampling instant."""
        ...

    def write(self, volts: NDArray[np.float64]) -> None:
        """Amplifier input (x, y) in V, held until the next write."""
        ...

    def pipeline_calls(self, enabled: bool) -> bool:
        """Keep a period's calls in flight together where the transport allows; True if so."""
        ...

    @property
    def acknowledged_output(self) -> Optional[NDArray[np.float64]]:
        """The last amplifier input (V) the device confirmed writing; None before any."""
        ...

    def true_position(self) -> Optional[NDArray[np.float64]]:
        """The noise-free position (m) where the backend knows it (simulation), else None."""
        ...

    def close(self, safe_volts: NDArray[np.float64]) -> Optional[str]:
        """Write ``safe_volts`` last and release the device; never raises (a problem: returned)."""
        ...


#: Backend name -> "module:factory", each ``factory(control_rate_hz, parameters,
#: initial_command)`` with the driver's parameter values. Imported only when chosen, so a hardware
#: install needs no simulator libraries and the simulator needs no vendor driver.
BACKEND_CLASSES = {
    "sim": "ccc_stage_driver.sim_backend:create",
    "nidaqmx": "ccc_stage_driver.nidaqmx_backend:create",
}
BACKENDS = tuple(BACKEND_CLASSES)


def make_backend(
    name: str,
    control_rate_hz: float,
    parameters: Mapping[str, Any],
    initial_command: NDArray[np.float64],
) -> StageBackend:
    if name not in BACKEND_CLASSES:
        raise ValueError(f"backend '{name}' is not available; use one of {', '.join(BACKENDS)}")
    module, factory = BACKEND_CLASSES[name].split(":")
    try:
        create = getattr(importlib.import_module(module), factory)
    except ImportError as exc:
        raise BackendUnavailable(
            f"backend '{name}' cannot be loaded ({exc}); install what it needs (README)"
        ) from None
    backend: StageBackend = create(control_rate_hz, parameters, initial_command)
    return backend
