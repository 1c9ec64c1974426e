# SPDX-License-Identifier: Apache-2.0
"""
The paper's two experiment paths (section 5.1).

A 45 deg line for 2 s, then 4 circles of 800 nm diameter at 1 Hz, entered with a corner
(``line_circle``) or tangentially (``tangent_circle``).

Every preset is, in order: ``approach`` (smooth line from the rest point to the line's start; not
scored), ``settle`` (dwell at the line's start; not scored), ``line``, ``circle`` (the scored
labels, path.SCORED_LABELS). How the paper's open points are read is in docs/paths.md.

The scans of ccc_paths.scan (raster, spiral, lissajous) are registered beside them:
PATH_PRESETS lists every name and build_path builds any of them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
import math
from typing import Any

from ccc_paths.path import (
    ArcSegment,
    ContourPath,
    DEFAULT_RAMP_FRACTION,
    DwellSegment,
    finite_number,
    LineSegment,
    Point,
    point_pair,
    positive_number,
    Profile,
    PROFILES,
)
from ccc_paths.scan import build_scan, ScanParams, SCANS

PRESETS = ("line_circle", "tangent_circle")
#: Every path the trajectory publisher builds by name: the paper's PRESETS, then the scans of
#: scanning-probe microscopy (ccc_paths.scan: raster, spiral, lissajous).
PATH_PRESETS = PRESETS + SCANS


@dataclass(frozen=True)
class PresetParams:
    """
    Numbers of a preset path (SI: m, s, Hz, rad).

    diameter: circle diameter (m); frequency: circle revolutions per second (Hz); turns: number of
    full circles; line_duration (s); line_angle: direction of travel of the line from +x (rad);
    line_length (m, tangent_circle only: the line_circle line is radial and one radius long); bias:
    circle centre (m); rest: where the stage sits at 0 V and the approach starts (m);
    approach_duration, settle_duration (s); direction: +1 counter-clockwise, -1 clockwise circles;
    profile: speed profile of the line and the circle (the approach is always smooth);
    ramp_fraction: blend fraction of every smooth segment (path.profile_progress); sensor_range:
    measurement range per axis, 0..sensor_range (m); every path point must lie in it.
    """

    diameter: float = 800e-9
    frequency: float = 1.0
    turns: int = 4
    line_duration: float = 2.0
    line_angle: float = math.pi / 4
    line_length: float = 400e-9
    bias: Point = (25e-6, 25e-6)
    rest: Point = (0.0, 0.0)
    approach_duration: float = 2.0
    settle_duration: float = 1.0
    direction: int = +1
    profile: Profile = "constant"
    ramp_fraction: float = DEFAULT_RAMP_FRACTION
    sensor_range: float = 50e-6

    def __post_init__(self) -> None:
        for name in (
            "diameter",
            "frequency",
            "line_duration",
            "line_length",
            "approach_duration",
            "settle_duration",
            "sensor_range",
        ):
            object.__setattr__(self, name, positive_number(getattr(self, name), name))
        object.__setattr__(self, "line_angle", finite_number(self.line_angle, "line_angle"))
        object.__setattr__(self, "turns", _whole_number(self.turns))
        if isinstance(self.direction, bool) or self.direction not in (1, -1):
            raise ValueError(
                "direction must be +1 (counter-clockwise) or -1 (clockwise), got "
                f"{self.direction!r}"
            )
        object.__setattr__(self, "direction", int(self.direction))
        if self.profile not in PROFILES:
            raise ValueError(f"profile must be one of {PROFILES}, got {self.profile!r}")
        ramp = finite_number(self.ramp_fraction, "ramp_fraction")
        if not 0.0 < ramp <= 0.5:
            raise ValueError(
                "ramp_fraction must be in (0, 0.5] (fraction of the duration per blend), got "
                f"{ramp!r}"
            )
        object.__setattr__(self, "ramp_fraction", ramp)
        object.__setattr__(self, "bias", point_pair(self.bias, "bias"))
        object.__setattr__(self, "rest", point_pair(self.rest, "rest"))
        radius = self.radius
        for axis, centre in zip("xy", self.bias):
            if centre - radius < 0.0 or centre + radius > self.sensor_range:
                raise ValueError(
                    f"bias {axis} = {centre * 1e6:g} um puts the circle (radius {radius * 1e9:g} "
                    "nm) outside the "
                    f"sensor range 0..{self.sensor_range * 1e6:g} um; choose bias in "
                    f"{radius * 1e6:g}..{(self.sensor_range - radius) * 1e6:g} um"
                )
        for axis, coordinate in zip("xy", self.rest):
            if not 0.0 <= coordinate <= self.sensor_range:
                raise ValueError(
                    f"rest {axis} = {coordinate * 1e6:g} um is outside the sensor range "
                    f"0..{self.sensor_range * 1e6:g} um"
                )

    @property
    def radius(self) -> float:
        """Diameter / 2 (m)."""
        return 0.5 * self.diameter

    @property
    def circle_duration(self) -> float:
        """Turns / frequency (s)."""
        return self.turns / self.frequency

    @property
    def circle_speed(self) -> float:
        """Pi diameter frequency (m/s): the cruise speed on the circle, constant profile."""
        return math.pi * self.diameter * self.frequency


def _whole_number(value: Any) -> int:
    number = finite_number(value, "turns")
    if number != int(number) or number < 1:
        raise ValueError(f"turns must be a whole number >= 1 (full circles), got {value!r}")
    return int(number)


def preset_params_from_dict(data: Mapping[str, Any]) -> PresetParams:
    """
    Build PresetParams from a mapping of field names (e.g. a YAML parameter file).

    Missing fields keep their defaults, unknown keys raise ValueError. Inverse of
    dataclasses.asdict.
    """
    if not isinstance(data, Mapping):
        raise ValueError(f"preset parameters must be a mapping, got {type(data).__name__}")
    known = [field.name for field in fields(PresetParams)]
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ValueError(f"unknown preset parameter(s) {unknown}; valid names are {known}")
    return PresetParams(**data)


def _line_and_circle(name: str, params: PresetParams) -> tuple[LineSegment, ArcSegment]:
    """
    The scored part of a preset.

    The 45 deg line ending at the circle entry E, then the circle from E.

    a = line_angle, C = bias, R = diameter / 2, d = direction, sweep = d turns 2 pi.
    line_circle:    radial line C -> E = C + R (cos a, sin a); circle start angle a
                    (the circle's tangent at E is d (-sin a, cos a): a 90 deg corner).
    tangent_circle: circle start angle phi = a - d pi/2, E' = C + R (cos phi, sin phi), where the
                    circle travels along (cos a, sin a);
                    line E' - line_length (cos a, sin a) -> E'.
    """
    centre = params.bias
    radius = params.radius
    heading = (math.cos(params.line_angle), math.sin(params.line_angle))
    if name == "line_circle":
        entry_angle = params.line_angle
        line_length = radius
    else:
        entry_angle = params.line_angle - params.direction * math.pi / 2
        line_length = params.line_length
    circle = ArcSegment(
        center=centre,
        radius=radius,
        start_angle=entry_angle,
        sweep=params.direction * params.turns * 2.0 * math.pi,
        duration=params.circle_duration,
        label="circle",
        profile=params.profile,
        ramp_fraction=params.ramp_fraction,
    )
    entry = circle.start_point
    line_start = (
        (centre[0], centre[1])
        if name == "line_circle"
        else (entry[0] - line_length * heading[0], entry[1] - line_length * heading[1])
    )
    line = LineSegment(
        start=line_start,
        end=entry,
        duration=params.line_duration,
        label="line",
        profile=params.profile,
        ramp_fraction=params.ramp_fraction,
    )
    return line, circle


def build_preset(name: str, params: PresetParams = PresetParams(), t0: float = 0.0) -> ContourPath:
    """
    The preset path `name` (one of PRESETS) started at absolute time t0 (s).

    Segments: approach (smooth line rest -> line start, approach_duration), settle (dwell at the
    line start, settle_duration), line (line_duration), circle (turns circles in turns / frequency
    s). line_circle: the line is radial from the circle centre C = bias outward at line_angle, R
    long (line_length is ignored), and meets the circle with a 90 deg corner. tangent_circle: the
    line is line_length long at line_angle and tangent to the circle at its entry.
    """
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; valid names are {PRESETS}")
    line, circle = _line_and_circle(name, params)
    for axis, coordinate in zip("xy", line.start):
        if not 0.0 <= coordinate <= params.sensor_range:
            raise ValueError(
                f"{name}: the line starts at {axis} = {coordinate * 1e6:g} um, outside the sensor "
                "range "
                f"0..{params.sensor_range * 1e6:g} um; shorten line_length or move bias"
            )
    if params.rest == line.start:
        raise ValueError(
            f"{name}: rest {params.rest} is the line's start, so the approach would not move; "
            "move rest"
        )
    approach = LineSegment(
        start=params.rest,
        end=line.start,
        duration=params.approach_duration,
        label="approach",
        profile="smooth",
        ramp_fraction=params.ramp_fraction,
    )
    settle = DwellSegment(point=line.start, duration=params.settle_duration, label="settle")
    return ContourPath([approach, settle, line, circle], t0)


def build_path(
    name: str, params: PresetParams | ScanParams | None = None, t0: float = 0.0
) -> ContourPath:
    """
    The path ``name`` (one of PATH_PRESETS) started at absolute time t0 (s).

    A paper preset takes PresetParams (build_preset), a scan its scan dataclass
    (scan.build_scan); None means the defaults.
    """
    if name in SCANS:
        if isinstance(params, PresetParams):
            raise ValueError(f"{name} is a scan: give its scan parameters, not PresetParams")
        return build_scan(name, params, t0)
    if name not in PRESETS:
        raise ValueError(f"unknown path {name!r}; valid names are {PATH_PRESETS}")
    if params is None:
        params = PresetParams()
    if not isinstance(params, PresetParams):
        raise ValueError(f"{name} needs PresetParams, got {type(params).__name__}")
    return build_preset(name, params, t0)
