"""The backend boundary of the stage driver: read the sensors, write the amplifier, nothing else.

A backend is sampled once per control period. ``sample()`` returns the measured position at the
sampling instant; ``write(volts)`` sets the amplifier input, held (zero-order hold, the DAC) until
the next write. A hardware backend (DAQ card + capacitive-sensor conditioner) implements the same
two calls; the simulated one advances the ccc_sim stage model by one period inside ``sample()``, so
it sees exactly the command that was held during that period.

ROS-free.
"""
from __future__ import annotations

from pathlib import Path as FilePath
from typing import Optional, Protocol

import numpy as np
from numpy.typing import NDArray

from ccc_sim.model import PiezoStage, StageParams, default_stage_yaml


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


class SimBackend:
    """The ccc_sim piezo stage, in-process, one control period per ``sample()``."""

    def __init__(self, control_rate_hz: float, model_file: str = "", seed: int = 0,
                 initial_command: NDArray[np.float64] | None = None) -> None:
        path = FilePath(model_file) if model_file else default_stage_yaml()
        self.model_file = path
        self.stage = PiezoStage(StageParams.from_yaml(path), control_rate_hz, batch=1, seed=seed)
        self._held = np.zeros(2) if initial_command is None else np.asarray(initial_command, float).reshape(2)
        self._first = True

    def sample(self) -> NDArray[np.float64]:
        if not self._first:
            self.stage.step(self._held.reshape(1, 2))
        self._first = False
        return np.asarray(self.stage.measure()).reshape(2)

    def write(self, volts: NDArray[np.float64]) -> None:
        self._held = np.asarray(volts, float).reshape(2).copy()

    def true_position(self) -> NDArray[np.float64]:
        return np.asarray(self.stage.true_position).reshape(2)


BACKENDS = ("sim",)


def make_backend(name: str, control_rate_hz: float, model_file: str, seed: int,
                 initial_command: NDArray[np.float64]) -> StageBackend:
    if name == "sim":
        return SimBackend(control_rate_hz, model_file, seed, initial_command)
    raise ValueError(f"backend '{name}' is not available; use one of {', '.join(BACKENDS)} "
                     "(hardware backends plug in behind the same sample()/write() boundary)")
