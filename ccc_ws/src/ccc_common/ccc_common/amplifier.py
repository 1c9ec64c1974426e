# SPDX-License-Identifier: Apache-2.0
"""
The piezo amplifier's input range and gain: the one place these facts live (ROS-free).

The paper's rig drives PSt 1000 piezo stacks through an SVR 1000-3 amplifier: input -2..+10 V, gain
100 V/V, i.e. -200..+1000 V on the piezo. The stacks take -200 V at most in reverse, so no command
limit of the controller or the driver may leave this range; the default operating limits are the
unipolar 0..10 V. The stage model (ccc_sim) clips its amplifier input to the same range.
"""

from __future__ import annotations

from typing import Final

AMPLIFIER_GAIN_V_PER_V: Final[float] = 100.0
"""Amplifier output (piezo) volts per volt of control input."""

AMPLIFIER_INPUT_MIN_V: Final[float] = -2.0
AMPLIFIER_INPUT_MAX_V: Final[float] = 10.0
"""Hard range of the amplifier's control input (V)."""

DEFAULT_COMMAND_MIN_V: Final[float] = 0.0
DEFAULT_COMMAND_MAX_V: Final[float] = 10.0
"""The unipolar operating limits the shipped configurations use (V)."""
