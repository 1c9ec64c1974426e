# SPDX-License-Identifier: Apache-2.0
"""
The simulated stage behind the driver's backend boundary.

The ccc_sim piezo stage, in-process.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Optional

import numpy as np
from numpy.typing import NDArray

from ccc_sim.model import default_stage_yaml, PiezoStage, StageParams


class SimBackend:
    """The ccc_sim piezo stage, one control period per ``sample()``."""

    hardware_timed = False

    def __init__(
        self,
        control_rate_hz: float,
        model_file: str = "",
        seed: int = 0,
        initial_command: Optional[NDArray[np.float64]] = None,
    ) -> None:
        path = Path(model_file) if model_file else default_stage_yaml()
        self.model_file = path
        self.stage = PiezoStage(StageParams.from_yaml(path), control_rate_hz, batch=1, seed=seed)
        self._held = (
            np.zeros(2)
            if initial_command is None
            else np.asarray(initial_command, float).reshape(2)
        )
        self._first = True

    def sample(self) -> NDArray[np.float64]:
        if not self._first:
            self.stage.step(self._held.reshape(1, 2))
        self._first = False
        return np.asarray(self.stage.measure()).reshape(2)

    def connect(self) -> None:
        """Nothing to acquire: the model is in this process."""

    def wait_for_sample_clock(self) -> bool:
        return False  # the driver's deadlines are the clock

    def arm_missed_clock_fault(self, armed: bool) -> None:
        """No sample clock of its own: nothing to miss."""

    lost_samples = 0  # every sample is the model's next: none can be lost

    def take_skipped_edges(self) -> int:
        """The driver's deadlines are the clock: it counts its own skipped ticks."""
        return 0

    def write(self, volts: NDArray[np.float64]) -> None:
        self._held = np.asarray(volts, float).reshape(2).copy()

    @property
    def last_written(self) -> NDArray[np.float64]:
        """The amplifier input held now (V): what a test of the safe shutdown reads."""
        return self._held.copy()

    @property
    def acknowledged_output(self) -> NDArray[np.float64]:
        """In-process, every write takes: the input held now (V)."""
        return self._held.copy()

    def pipeline_calls(self, enabled: bool) -> bool:
        """No transport to overlap: never."""
        return False

    def close(self, safe_volts: NDArray[np.float64]) -> Optional[str]:
        self.write(safe_volts)
        return None

    def true_position(self) -> NDArray[np.float64]:
        return np.asarray(self.stage.true_position).reshape(2)


def create(
    control_rate_hz: float, parameters: Mapping[str, Any], initial_command: NDArray[np.float64]
) -> SimBackend:
    """The driver's factory (:data:`ccc_stage_driver.backend.BACKEND_CLASSES`)."""
    return SimBackend(
        control_rate_hz, str(parameters["model_file"]), int(parameters["seed"]), initial_command
    )
