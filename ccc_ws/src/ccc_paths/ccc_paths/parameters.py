# SPDX-License-Identifier: Apache-2.0
"""
The trajectory publisher's parameter table and its mapping onto the presets (ROS-free).

:data:`TABLE` is the one declaration of every ``trajectory_publisher`` parameter (declarations,
``config/trajectory_publisher.yaml`` check and docs/interfaces.md come from it); the path defaults
are those of :class:`ccc_paths.presets.PresetParams`.
"""

from __future__ import annotations

from collections.abc import Mapping
import math
from typing import Any, Optional

from ccc_common.parameter_table import ParameterSpec, ParameterTable, per_axis
from ccc_paths.presets import PresetParams, PRESETS

NODE_NAME = "trajectory_publisher"
START_MODES = ("auto", "service")
_DEFAULT = PresetParams()
_XY_RANGE = {"unit": "m", "low": -10e-6, "high": 60e-6}

#: Parameters that are fields of PresetParams (same name).
_PRESET_FLOATS: ParameterTable = (
    ParameterSpec(
        "diameter", _DEFAULT.diameter, "circle diameter", unit="m", low=1e-9, high=50e-6
    ),
    ParameterSpec(
        "frequency",
        _DEFAULT.frequency,
        "circle revolutions per second",
        unit="Hz",
        low=1e-3,
        high=100.0,
    ),
    ParameterSpec(
        "line_duration",
        _DEFAULT.line_duration,
        "duration of the straight line",
        unit="s",
        low=1e-3,
        high=3600.0,
    ),
    ParameterSpec(
        "line_angle",
        _DEFAULT.line_angle,
        "direction of the straight line from the +x axis",
        unit="rad",
        low=-2 * math.pi,
        high=2 * math.pi,
    ),
    ParameterSpec(
        "line_length",
        _DEFAULT.line_length,
        "length of the tangent line of tangent_circle (line_circle's line is radial, R long)",
        unit="m",
        low=1e-9,
        high=50e-6,
    ),
    ParameterSpec(
        "approach_duration",
        _DEFAULT.approach_duration,
        "duration of the approach move from rest",
        unit="s",
        low=1e-3,
        high=3600.0,
    ),
    ParameterSpec(
        "settle_duration",
        _DEFAULT.settle_duration,
        "dwell before the scored path starts",
        unit="s",
        low=1e-3,
        high=3600.0,
    ),
)
_PRESET_PAIRS = ("bias", "rest")

TABLE: ParameterTable = (
    ParameterSpec("preset", "line_circle", "which of the paper's paths to run", choices=PRESETS),
    *_PRESET_FLOATS,
    *per_axis(
        "bias",
        _DEFAULT.bias[0],
        "circle centre, the bias point on the 0..50 um range",
        **_XY_RANGE,
    ),
    *per_axis(
        "rest", _DEFAULT.rest[0], "where the stage rests at 0 V, the approach's start", **_XY_RANGE
    ),
    ParameterSpec("turns", _DEFAULT.turns, "number of full circles", low=1, high=1000),
    ParameterSpec(
        "direction",
        _DEFAULT.direction,
        "circle direction: +1 counter-clockwise, -1 clockwise",
        low=-1,
        high=1,
    ),
    ParameterSpec(
        "profile",
        _DEFAULT.profile,
        "speed profile of line and circle",
        choices=("constant", "smooth"),
    ),
    ParameterSpec(
        "start_mode",
        "auto",
        "auto: start on start-up; service: wait for ~/start",
        choices=START_MODES,
    ),
    ParameterSpec(
        "start_delay",
        1.0,
        "real time: the path starts this long after it is published",
        unit="s",
        low=0.0,
        high=60.0,
    ),
    ParameterSpec(
        "sample_rate",
        1000.0,
        "reference sample rate; must equal the stage driver's control_rate",
        unit="Hz",
        low=100.0,
        high=50000.0,
        read_only=True,
    ),
    ParameterSpec(
        "chunk_size",
        1000,
        "reference samples per ccc/reference message",
        low=10,
        high=100000,
        read_only=True,
    ),
    ParameterSpec("frame_id", "stage", "frame of all published poses", read_only=True),
)
PATH_TABLE: ParameterTable = tuple(spec for spec in TABLE if not spec.read_only)


def preset_params_from_parameters(values: Mapping[str, Any]) -> PresetParams:
    """Build (and thereby validate) the preset parameters from the node's flat parameter names."""
    fields: dict[str, Any] = {spec.name: float(values[spec.name]) for spec in _PRESET_FLOATS}
    for pair in _PRESET_PAIRS:
        fields[pair] = (float(values[pair + "_x"]), float(values[pair + "_y"]))
    fields["turns"] = int(values["turns"])
    fields["direction"] = int(values["direction"])
    fields["profile"] = str(values["profile"])
    return PresetParams(**fields)


def validate_parameters(values: Mapping[str, Any]) -> Optional[str]:
    for spec in PATH_TABLE:
        problem = spec.problem(values[spec.name])
        if problem:
            return problem
    try:
        preset_params_from_parameters(values)
    except (ValueError, TypeError) as exc:
        return str(exc)
    return None
