# SPDX-License-Identifier: Apache-2.0
"""
The trajectory publisher's parameter table and its mapping onto the presets (ROS-free).

:data:`TABLE` is the one declaration of every ``trajectory_publisher`` parameter (declarations,
``config/trajectory_publisher.yaml`` check and docs/interfaces.md come from it); the path defaults
are those of :class:`ccc_paths.presets.PresetParams` and, for the scans (``raster_*``,
``spiral_*``, ``lissajous_*``), of the dataclasses in :mod:`ccc_paths.scan`.
"""

from __future__ import annotations

from collections.abc import Mapping
import dataclasses
import math
from typing import Any, Optional

from ccc_common.parameter_table import ParameterSpec, ParameterTable, per_axis
from ccc_paths.presets import build_path, PATH_PRESETS, PresetParams
from ccc_paths.program_path import source_from_parameters
from ccc_paths.repetition import MAX_REPETITIONS, repeat_path
from ccc_paths.scan import (
    LissajousParams,
    RasterParams,
    SCAN_PARAMS,
    ScanParams,
    SCANS,
    SpiralParams,
    TURNAROUNDS,
)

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

# --- the scans (ccc_paths.scan): parameter <scan>_<field>; center, rest and approach_duration are
# the presets' bias_x/y, rest_x/y and approach_duration.
_RASTER, _SPIRAL, _LISSAJOUS = RasterParams(), SpiralParams(), LissajousParams()
_SHARED_SCAN_FIELDS = ("center", "rest", "approach_duration", "sensor_range")
_LENGTH = {"unit": "m", "low": 1e-9, "high": 50e-6}
_SPEED = {"unit": "m/s", "low": 1e-9, "high": 1e-3}
_ACCELERATION = {"unit": "m/s^2", "low": 1e-6, "high": 10.0}
_LEAD = {"unit": "m", "low": 0.0, "high": 50e-6}
_TOLERANCE = {"unit": "m", "low": 1e-12, "high": 1e-6}
_ANGLE = {"unit": "rad", "low": -2 * math.pi, "high": 2 * math.pi}
SCAN_TABLE: ParameterTable = (
    ParameterSpec("raster_lines", _RASTER.lines, "raster: number of lines", low=1, high=10000),
    ParameterSpec("raster_line_length", _RASTER.line_length, "raster: line length", **_LENGTH),
    ParameterSpec(
        "raster_line_spacing", _RASTER.line_spacing, "raster: distance between lines", **_LENGTH
    ),
    ParameterSpec(
        "raster_speed", _RASTER.speed, "raster: speed on lines and turnarounds", **_SPEED
    ),
    ParameterSpec("raster_angle", _RASTER.angle, "raster: fast axis from the +x axis", **_ANGLE),
    ParameterSpec(
        "raster_max_acceleration",
        _RASTER.max_acceleration,
        "raster: bound on the turnarounds' acceleration (smooth ones peak at it)",
        **_ACCELERATION,
    ),
    ParameterSpec(
        "raster_turnaround",
        _RASTER.turnaround,
        "raster: turnaround shape: arc (acceleration steps to v^2 / R) or smooth "
        "(continuous curvature, acceleration rises from 0)",
        choices=TURNAROUNDS,
    ),
    ParameterSpec(
        "raster_overscan",
        _RASTER.overscan,
        "raster: unscored straight run past both ends of each line",
        **_LEAD,
    ),
    ParameterSpec(
        "raster_lead_length",
        _RASTER.lead_length,
        "raster: lead-in and lead-out lines at scan speed (0: none)",
        **_LEAD,
    ),
    ParameterSpec(
        "spiral_outer_radius", _SPIRAL.outer_radius, "spiral: radius where it ends", **_LENGTH
    ),
    ParameterSpec(
        "spiral_inner_radius", _SPIRAL.inner_radius, "spiral: radius where it starts", **_LENGTH
    ),
    ParameterSpec("spiral_pitch", _SPIRAL.pitch, "spiral: radial distance of turns", **_LENGTH),
    ParameterSpec("spiral_speed", _SPIRAL.speed, "spiral: constant linear speed", **_SPEED),
    ParameterSpec(
        "spiral_direction",
        _SPIRAL.direction,
        "spiral: +1 counter-clockwise, -1 clockwise",
        low=-1,
        high=1,
    ),
    ParameterSpec(
        "spiral_tolerance",
        _SPIRAL.tolerance,
        "spiral: largest distance of the true spiral from its arcs",
        **_TOLERANCE,
    ),
    ParameterSpec(
        "spiral_max_acceleration",
        _SPIRAL.max_acceleration,
        "spiral: bound on v^2 kappa at the inner radius",
        **_ACCELERATION,
    ),
    ParameterSpec(
        "spiral_lead_length",
        _SPIRAL.lead_length,
        "spiral: lead-in and lead-out lines at scan speed (0: none)",
        **_LEAD,
    ),
    ParameterSpec(
        "lissajous_amplitude_x", _LISSAJOUS.amplitude_x, "lissajous: x amplitude", **_LENGTH
    ),
    ParameterSpec(
        "lissajous_amplitude_y", _LISSAJOUS.amplitude_y, "lissajous: y amplitude", **_LENGTH
    ),
    ParameterSpec(
        "lissajous_frequency_x",
        _LISSAJOUS.frequency_x,
        "lissajous: x frequency (x : y a ratio of whole numbers <= 100)",
        unit="Hz",
        low=1e-3,
        high=100.0,
    ),
    ParameterSpec(
        "lissajous_frequency_y",
        _LISSAJOUS.frequency_y,
        "lissajous: y frequency",
        unit="Hz",
        low=1e-3,
        high=100.0,
    ),
    ParameterSpec(
        "lissajous_phase", _LISSAJOUS.phase, "lissajous: phase of x against y", **_ANGLE
    ),
    ParameterSpec(
        "lissajous_periods",
        _LISSAJOUS.periods,
        "lissajous: whole periods 1 / gcd(fx, fy) of the pattern",
        low=1,
        high=1000,
    ),
    ParameterSpec(
        "lissajous_tolerance",
        _LISSAJOUS.tolerance,
        "lissajous: largest distance of the true curve from its arcs",
        **_TOLERANCE,
    ),
    ParameterSpec(
        "lissajous_speed_tolerance",
        _LISSAJOUS.speed_tolerance,
        "lissajous: largest relative error of the arcs' speed",
        low=1e-6,
        high=0.05,
    ),
    ParameterSpec(
        "lissajous_max_acceleration",
        _LISSAJOUS.max_acceleration,
        "lissajous: bound on the figure's peak acceleration",
        **_ACCELERATION,
    ),
    ParameterSpec(
        "lissajous_lead_length",
        _LISSAJOUS.lead_length,
        "lissajous: lead-in and lead-out lines at scan speed (0: none)",
        **_LEAD,
    ),
)

# --- a program file instead of a preset (ccc_paths.program_path): read, placed, range-checked
# and feed-planned at start; placement and planner limits may change before a ~/start.
_PATH_FORMATS = ("auto", "gcode", "csv")
PROGRAM_TABLE: ParameterTable = (
    ParameterSpec(
        "path_file",
        "",
        "G-code (.ngc .gcode .nc .tap) or CSV (.csv) program run instead of the preset; "
        "empty: the preset",
        read_only=True,
    ),
    ParameterSpec(
        "path_format",
        "auto",
        "how path_file is read: auto (by its extension), gcode or csv",
        choices=_PATH_FORMATS,
        read_only=True,
    ),
    ParameterSpec(
        "path_scale",
        1e-6,
        "program placement: m on the stage per program unit (1e-6: a program mm is a um; "
        "1.0: a CSV in metres); the range check against the stage is the real limit",
        unit="m/unit",
        # wide on purpose: what limits a placement is whether it fits the stage (checked on
        # every move before anything moves), not the unit a program is written in
        low=1e-12,
        high=1.0,
    ),
    *per_axis(
        "path_offset",
        25e-6,
        "program placement: where the program origin lands on the stage",
        **_XY_RANGE,
    ),
    ParameterSpec(
        "path_rotation",
        0.0,
        "program placement: counter-clockwise rotation about the program origin",
        unit="rad",
        low=-2 * math.pi,
        high=2 * math.pi,
    ),
    ParameterSpec(
        "max_speed",
        10e-6,
        "feed planner: highest path speed (the speed of rapid moves and of the approach)",
        unit="m/s",
        low=1e-9,
        high=1e-3,
    ),
    ParameterSpec(
        "max_acceleration",
        1e-4,
        "feed planner: highest acceleration along the path and centripetal v^2 / R on arcs",
        unit="m/s^2",
        low=1e-9,
        high=10.0,
    ),
    ParameterSpec(
        "max_jerk",
        1e-2,
        "feed planner: highest jerk along the path",
        unit="m/s^3",
        low=1e-9,
        high=1e4,
    ),
    ParameterSpec(
        "contour_tolerance",
        0.0,
        "feed planner: junction deviation of a corner's speed (0: stop at every corner)",
        unit="m",
        low=0.0,
        high=1e-6,
    ),
)

TABLE: ParameterTable = (
    ParameterSpec(
        "preset",
        "line_circle",
        "which path to run: one of the paper's or a scan",
        choices=PATH_PRESETS,
    ),
    *_PRESET_FLOATS,
    *per_axis(
        "bias",
        _DEFAULT.bias[0],
        "circle or scan centre, the bias point on the 0..50 um range",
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
    *SCAN_TABLE,
    *PROGRAM_TABLE,
    ParameterSpec(
        "repetitions",
        1,
        "run the path this many times on one time base, a return move and a dwell between "
        "(ccc_paths.repetition): the trials of iterative learning control",
        low=1,
        high=MAX_REPETITIONS,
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
#: Hz: the sample rate a live change is checked at when the caller does not give the node's
_SPECS_SAMPLE_RATE = next(spec.default for spec in TABLE if spec.name == "sample_rate")


def preset_params_from_parameters(values: Mapping[str, Any]) -> PresetParams:
    """Build (and thereby validate) the preset parameters from the node's flat parameter names."""
    fields: dict[str, Any] = {spec.name: float(values[spec.name]) for spec in _PRESET_FLOATS}
    for pair in _PRESET_PAIRS:
        fields[pair] = (float(values[pair + "_x"]), float(values[pair + "_y"]))
    fields["turns"] = int(values["turns"])
    fields["direction"] = int(values["direction"])
    fields["profile"] = str(values["profile"])
    return PresetParams(**fields)


def scan_params_from_parameters(name: str, values: Mapping[str, Any]) -> ScanParams:
    """
    Build (and thereby validate) scan ``name``'s parameters from the node's flat names.

    Field f of the scan's dataclass is parameter ``<name>_f``; its center, rest and
    approach_duration are the presets' bias_x/y, rest_x/y and approach_duration.
    """
    if name not in SCANS:
        raise ValueError(f"unknown scan {name!r}; valid names are {SCANS}")
    cls = SCAN_PARAMS[name]
    fields: dict[str, Any] = {
        "center": (float(values["bias_x"]), float(values["bias_y"])),
        "rest": (float(values["rest_x"]), float(values["rest_y"])),
        "approach_duration": float(values["approach_duration"]),
    }
    for field in dataclasses.fields(cls):
        if field.name not in _SHARED_SCAN_FIELDS:
            kind = type(field.default)
            fields[field.name] = kind(values[f"{name}_{field.name}"])
    return cls(**fields)  # type: ignore[no-any-return]


def path_params_from_parameters(values: Mapping[str, Any]) -> PresetParams | ScanParams:
    """The parameters of the selected ``preset``: PresetParams or its scan's dataclass."""
    if values["preset"] in SCANS:
        return scan_params_from_parameters(values["preset"], values)
    return preset_params_from_parameters(values)


def validate_parameters(values: Mapping[str, Any]) -> Optional[str]:
    for spec in PATH_TABLE:
        problem = spec.problem(values[spec.name])
        if problem:
            return problem
    try:
        preset_params_from_parameters(values)
        if values["preset"] in SCANS:
            # Only the selected scan: the others may not fit around a bias chosen for this one.
            scan_params_from_parameters(values["preset"], values)
        if values.get("path_file"):
            source_from_parameters(values)  # a program's repetitions are checked when planned
        elif int(values["repetitions"]) > 1:
            path = build_path(values["preset"], path_params_from_parameters(values))
            rate = float(values.get("sample_rate", _SPECS_SAMPLE_RATE))
            repeat_path(path, int(values["repetitions"]), rate)
    except (ValueError, TypeError) as exc:
        return str(exc)
    return None
