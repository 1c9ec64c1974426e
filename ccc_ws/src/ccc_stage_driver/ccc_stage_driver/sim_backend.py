# SPDX-License-Identifier: Apache-2.0
"""
The simulated stage behind the driver's backend boundary.

The ccc_sim piezo stage, in-process.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
from numpy.typing import NDArray

from ccc_sim.model import default_stage_yaml, PiezoStage, StageParams


class SimBackend:
    """The ccc_sim piezo stage, one control period per ``sample()``."""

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

    def write(self, volts: NDArray[np.float64]) -> None:
        self._held = np.asarray(volts, float).reshape(2).copy()

    def true_position(self) -> NDArray[np.float64]:
        return np.asarray(self.stage.true_position).reshape(2)
