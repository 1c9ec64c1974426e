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
from typing import Optional, Protocol

import numpy as np
from numpy.typing import NDArray


class StageBackend(Protocol):
    """What the driver needs from a stage: two calls per control period."""

    def sample(self) -> NDArray[np.float64]:
        """Measured (x, y) position in m at this sampling instant."""
        ...

    def write(self, volts: NDArray[np.float64]) -> None:
        """Amplifier input (x, y) in V, held until the next write."""
        ...

    def true_position(self) -> Optional[NDArray[np.float64]]:
        """The noise-free position (m) where the backend knows it (simulation), else None."""
        ...


#: Backend name -> "module:class". Imported only when chosen, so a hardware install needs no
#: simulator libraries and the simulator needs no vendor driver.
BACKEND_CLASSES = {"sim": "ccc_stage_driver.sim_backend:SimBackend"}
BACKENDS = tuple(BACKEND_CLASSES)


def make_backend(
    name: str,
    control_rate_hz: float,
    model_file: str,
    seed: int,
    initial_command: NDArray[np.float64],
) -> StageBackend:
    if name in BACKEND_CLASSES:
        module, cls = BACKEND_CLASSES[name].split(":")
        backend: StageBackend = getattr(importlib.import_module(module), cls)(
            control_rate_hz, model_file, seed, initial_command
        )
        return backend
    raise ValueError(
        f"backend '{name}' is not available; use one of {', '.join(BACKENDS)} "
        "(hardware backends plug in behind the same sample()/write() boundary)"
    )
