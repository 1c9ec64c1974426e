# SPDX-License-Identifier: Apache-2.0
"""
The stage driver's parameter table and the command guard it configures (ROS-free).

:data:`TABLE` is the one declaration of every ``stage_driver`` parameter (declarations,
``config/stage_driver.yaml`` check and docs/interfaces.md come from it); the guard's defaults are
those of :class:`ccc_stage_driver.safety.GuardConfig`, the voltage ranges the amplifier's
(:mod:`ccc_common.amplifier`).
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Optional

from ccc_common.amplifier import AMPLIFIER_INPUT_MAX_V, AMPLIFIER_INPUT_MIN_V
from ccc_common.parameter_table import names, ParameterSpec, ParameterTable, per_axis
from ccc_common.realtime import REALTIME_TABLE
from ccc_stage_driver.backend import BACKENDS
from ccc_stage_driver.nidaqmx_backend import (
    NIDAQMX_PARAMETER_DEFAULTS,
    NIDAQMX_PARAMETER_DESCRIPTIONS,
    TERMINAL_CONFIGS,
)
from ccc_stage_driver.safety import GuardConfig, SensorLimits, validate_guard_config

NODE_NAME = "stage_driver"
MODES = ("realtime", "lockstep")
_GUARD = GuardConfig()
_LIMITS = SensorLimits()
_VOLTS = {"unit": "V", "low": AMPLIFIER_INPUT_MIN_V, "high": AMPLIFIER_INPUT_MAX_V}

GUARD_TABLE: ParameterTable = (
    *per_axis("u_min", _GUARD.u_min[0], "lowest amplifier input", **_VOLTS),
    *per_axis("u_max", _GUARD.u_max[0], "highest amplifier input", **_VOLTS),
    ParameterSpec(
        "refuse_margin",
        _GUARD.refuse_margin,
        "commands beyond the limits by more than this are refused",
        unit="V",
        low=0.0,
        high=12.0,
    ),
    ParameterSpec(
        "command_timeout",
        _GUARD.timeout,
        "no command for this long: ramp to the safe value, ERROR",
        unit="s",
        low=1e-3,
        high=60.0,
    ),
    *per_axis("safe_value", _GUARD.safe_value[0], "output ramped to when commands stop", **_VOLTS),
    ParameterSpec(
        "ramp_rate",
        _GUARD.ramp_rate,
        "slew of the safety ramp and of the recovery",
        unit="V/s",
        low=1e-3,
        high=1e6,
    ),
    ParameterSpec(
        "slew_rate",
        _GUARD.slew_rate,
        "fastest change of the amplifier input, whatever is commanded (the paper's runs need "
        "3.2 V/s)",
        unit="V/s",
        low=1e-3,
        high=1e7,
    ),
    *per_axis(
        "position_min",
        _LIMITS.position_min[0],
        "soft position limit: a reading below it is a fault (safe output, latched)",
        unit="m",
        low=-1.0,
        high=1.0,
    ),
    *per_axis(
        "position_max",
        _LIMITS.position_max[0],
        "soft position limit: a reading above it is a fault (safe output, latched)",
        unit="m",
        low=-1.0,
        high=1.0,
    ),
    ParameterSpec(
        "max_speed",
        _LIMITS.max_speed,
        "a reading that moved faster than this since the last sample is a sensor fault",
        unit="m/s",
        low=1e-6,
        high=100.0,
    ),
    ParameterSpec(
        "stuck_samples",
        _LIMITS.stuck_samples,
        "a reading unchanged for this many samples while its output moved is a sensor fault",
        low=2,
        high=1000000,
    ),
    ParameterSpec(
        "stuck_output_change",
        _LIMITS.stuck_output_change,
        "how far the output must move during stuck_samples for an unchanged reading to count",
        unit="V",
        low=0.0,
        high=20.0,
    ),
)
GUARD_PARAMETERS = tuple(names(GUARD_TABLE))

INITIAL_STATES = ("active", "inactive", "unconfigured")

#: The noise-shaped DAC output (:mod:`ccc_stage_driver.noise_shaping`); writable: a switch or a
#: new notch restarts the shaper from zero error, a step of at most a few DAC codes.
NOISE_SHAPING_TABLE: ParameterTable = (
    ParameterSpec(
        "dac_noise_shaping",
        False,
        "shape the DAC's rounding error out of the flexure resonance (error feedback, outputs on "
        "the DAC's code grid: the sim model's, or 16 bit over the nidaqmx AO range)",
    ),
    ParameterSpec(
        "noise_shaping_frequency",
        400.0,
        "notch of the noise transfer function: the flexure resonance (above the Nyquist "
        "frequency its alias is notched)",
        unit="Hz",
        low=1.0,
        high=1e6,
    ),
    ParameterSpec(
        "noise_shaping_radius",
        0.5,
        "pole radius of the noise transfer function behind its zeros (0: FIR, wider notch "
        "and more noise elsewhere as it falls)",
        low=0.0,
        high=0.95,
    ),
)
NOISE_SHAPING_PARAMETERS = tuple(names(NOISE_SHAPING_TABLE))

#: The nidaqmx backend's settings (``ccc_stage_driver.nidaqmx_backend`` owns names and defaults;
#: that module imports nidaqmx only when the backend opens).
NIDAQMX_TABLE: ParameterTable = tuple(
    ParameterSpec(
        name,
        default,
        NIDAQMX_PARAMETER_DESCRIPTIONS[name][1],
        unit=NIDAQMX_PARAMETER_DESCRIPTIONS[name][0],
        choices=TERMINAL_CONFIGS if name == "daq_terminal_config" else (),
        read_only=True,
    )
    for name, default in NIDAQMX_PARAMETER_DEFAULTS.items()
)

TABLE: ParameterTable = (
    ParameterSpec("backend", "sim", "stage I/O backend", choices=BACKENDS, read_only=True),
    ParameterSpec(
        "initial_state",
        "active",
        "lifecycle state the driver takes itself to at start-up; ros2 lifecycle set moves it "
        "from there",
        choices=INITIAL_STATES,
        read_only=True,
    ),
    ParameterSpec(
        "mode",
        "realtime",
        "realtime: wall-clock sampling; lockstep: own /clock, advance on command",
        choices=MODES,
        read_only=True,
    ),
    ParameterSpec(
        "control_rate",
        1000.0,
        "sampling/control rate",
        unit="Hz",
        low=100.0,
        high=50000.0,
        read_only=True,
    ),
    ParameterSpec(
        "model_file",
        "",
        "sim backend: stage model YAML (empty: ccc_sim's config/stage.yaml)",
        read_only=True,
    ),
    ParameterSpec(
        "seed",
        0,
        "sim backend: sensor-noise seed (same seed, same run)",
        low=0,
        high=2**31 - 1,
        read_only=True,
    ),
    ParameterSpec(
        "duration",
        0.0,
        "stop sampling after this much stage time; 0 runs until stopped",
        unit="s",
        low=0.0,
        high=1e6,
        read_only=True,
    ),
    ParameterSpec("frame_id", "stage", "frame of the published positions", read_only=True),
    ParameterSpec(
        "retransmit_period",
        0.2,
        "lockstep: re-send the pending sample after this much wall time",
        unit="s",
        low=0.01,
        high=10.0,
        read_only=True,
    ),
    ParameterSpec(
        "wait_for_subscribers",
        1,
        "lockstep: take the first sample only once this many subscriptions "
        "(controller, recorder, ...) are matched on stage/position",
        low=0,
        high=100,
        read_only=True,
    ),
    ParameterSpec(
        "start_delay",
        0.5,
        "lockstep: wall time between the subscribers being matched and the first "
        "sample, so that they also match the controller's topics",
        unit="s",
        low=0.0,
        high=60.0,
        read_only=True,
    ),
    ParameterSpec(
        "clock_period",
        0.01,
        "lockstep: simulated time between /clock messages (0: every sample); the nodes "
        "need /clock only for their clocks' now(), not for the samples, which carry their stamps",
        unit="s",
        low=0.0,
        high=1.0,
        read_only=True,
    ),
    ParameterSpec(
        "max_catch_up",
        0.1,
        "realtime: after a stall the driver takes the missed ticks back to back up to this "
        "much wall time behind; beyond it the schedule restarts and the ticks are counted "
        "skipped",
        unit="s",
        low=0.0,
        high=10.0,
        read_only=True,
    ),
    *REALTIME_TABLE,
    *NIDAQMX_TABLE,
    *GUARD_TABLE,
    *NOISE_SHAPING_TABLE,
)


def guard_config_from_parameters(values: Mapping[str, Any]) -> GuardConfig:
    return GuardConfig(
        u_min=(float(values["u_min_x"]), float(values["u_min_y"])),
        u_max=(float(values["u_max_x"]), float(values["u_max_y"])),
        refuse_margin=float(values["refuse_margin"]),
        timeout=float(values["command_timeout"]),
        safe_value=(float(values["safe_value_x"]), float(values["safe_value_y"])),
        ramp_rate=float(values["ramp_rate"]),
        slew_rate=float(values["slew_rate"]),
    )


def sensor_limits_from_parameters(values: Mapping[str, Any]) -> SensorLimits:
    return SensorLimits(
        position_min=(float(values["position_min_x"]), float(values["position_min_y"])),
        position_max=(float(values["position_max_x"]), float(values["position_max_y"])),
        max_speed=float(values["max_speed"]),
        stuck_samples=int(values["stuck_samples"]),
        stuck_output_change=float(values["stuck_output_change"]),
    )


def validate_guard_parameters(values: Mapping[str, Any]) -> Optional[str]:
    not_numbers = []
    numbers = {}
    for name in GUARD_PARAMETERS:
        try:
            numbers[name] = float(values[name])
        except (TypeError, ValueError):
            not_numbers.append(f"{name}={values[name]!r}")
    if not_numbers:
        return f"{', '.join(not_numbers)}: must be numbers (V, s, V/s as described)"
    bad = [name for name, value in numbers.items() if not math.isfinite(value)]
    if bad:
        return f"{', '.join(bad)} must be finite"
    for axis in "xy":
        low, high = numbers[f"position_min_{axis}"], numbers[f"position_max_{axis}"]
        if not low < high:
            return f"position_min_{axis}={low} m must be below position_max_{axis}={high} m"
    try:
        return validate_guard_config(guard_config_from_parameters(values))
    except ValueError as exc:
        return str(exc)
