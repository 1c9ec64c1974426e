# SPDX-License-Identifier: Apache-2.0
"""
A program file (G-code or CSV) -> the ContourPath the trajectory publisher runs (ROS-free).

The steps, each of which may raise ProgramError naming file:line:column:

1. read: :func:`ccc_paths.gcode.read_gcode` or :func:`ccc_paths.waypoints.read_waypoints`, by
   the file's extension (:data:`PROGRAM_SUFFIXES`) or the given format;
2. place into the stage frame (:func:`ccc_paths.placement.place`: point = offset + R(rotation)
   scale p, scale in m per program mm);
3. check the placed moves' exact extent against the stage range (:func:`check_range`);
4. plan the feed (:func:`ccc_paths.planner.plan`), after an approach from the rest point at
   max_speed (label "approach") and a settle dwell ("settle"), as the presets start: neither is
   scored (docs: SCORED_LABELS).

A rapid (G0) that stops before a contour move is followed by a settle dwell too: the loop lags
the reference by about v tau (tau ~ 40 ms with the shipped gains), ~400 nm at a 10 um/s rapid, and
a contour move started at once would score that lag as contour error (84 nm measured on
examples/circle_arcs.ngc through the nodes without it). It is a CNC's exact-stop "in position"
wait, as a fixed time since the reference cannot see the stage.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
import math
import os
from typing import Any, Optional

from ccc_paths.gcode import read_gcode
from ccc_paths.path import ContourPath, DwellSegment, Segment
from ccc_paths.placement import check_range, place, Placement
from ccc_paths.planner import feed_cap_summary, plan, PlannerLimits
from ccc_paths.toolpath import Move, Point, ProgramError, SourceLocation
from ccc_paths.waypoints import read_waypoints

PROGRAM_SUFFIXES = {
    ".ngc": "gcode",
    ".gcode": "gcode",
    ".nc": "gcode",
    ".tap": "gcode",
    ".csv": "csv",
}
PATH_FORMATS = ("auto", "gcode", "csv")
APPROACH_LABEL = "approach"
SETTLE_LABEL = "settle"


@dataclass(frozen=True)
class ProgramSource:
    """
    What a program path is made of: the file, how to read it, placement, planner limits.

    rest (m): where the stage rests, the approach's start (None: no approach); settle_duration
    (s): the dwell between the approach and the program (0: none).
    """

    path_file: str
    path_format: str
    placement: Placement
    limits: PlannerLimits
    rest: Optional[Point] = None
    settle_duration: float = 0.0


def program_format(path_file: str, path_format: str = "auto") -> str:
    """
    "gcode" or "csv": path_format itself, or for "auto" the one of the file's extension.

    ProgramError for an unknown format or extension, saying which are known.
    """
    if path_format not in PATH_FORMATS:
        raise ProgramError(
            None, f"path_format {path_format!r} is not one of {', '.join(PATH_FORMATS)}"
        )
    if path_format != "auto":
        return path_format
    suffix = os.path.splitext(path_file)[1].lower()
    if suffix not in PROGRAM_SUFFIXES:
        raise ProgramError(
            None,
            f"{path_file}: cannot tell the program format from the extension {suffix!r}; use "
            f"one of {', '.join(PROGRAM_SUFFIXES)} or set path_format to gcode or csv",
        )
    return PROGRAM_SUFFIXES[suffix]


#: The most moves planned: the planner takes about 75 us and 4.8 kB per move (issue #21: 100,000
#: moves in 7.7 s and 479 MiB), so a program costs at most about 4 s and 240 MiB to plan.
MAX_PROGRAM_MOVES = 50_000


def read_program(path_file: str, path_format: str = "auto") -> list[Move]:
    """The file's moves in program mm, mm/s and s (ProgramError on any fault)."""
    if not path_file:
        raise ProgramError(None, "path_file is empty: give a G-code or CSV file")
    if program_format(path_file, path_format) == "gcode":
        moves = read_gcode(path_file)
    else:
        moves = read_waypoints(path_file)
    if len(moves) > MAX_PROGRAM_MOVES:
        raise ProgramError(
            None, f"{path_file}: program too long: {len(moves)} moves, limit "
            f"{MAX_PROGRAM_MOVES}; split the program or merge its collinear moves"
        )
    return moves


def load_path(
    path_file: str,
    placement: Placement,
    limits: PlannerLimits,
    stage_low: Point,
    stage_high: Point,
    *,
    path_format: str = "auto",
    rest: Optional[Point] = None,
    settle_duration: float = 0.0,
    t0: float = 0.0,
) -> ContourPath:
    """
    Read, place, range-check and plan a program (module docstring), started at t0 (s).

    stage_low, stage_high (m): the box every placed move must stay in (the sensor range).
    With rest (m) the path starts there at rest and approaches the program's first point along a
    straight planned line at limits.max_speed, then dwells settle_duration s.
    """
    moves = place(read_program(path_file, path_format), placement)
    if not moves:
        raise ProgramError(None, f"{path_file}: the program has no moves")
    check_range(moves, stage_low, stage_high)
    program = plan(moves, limits)
    segments: list[Segment] = []
    first = moves[0].start
    if rest is not None and math.dist(rest, first) > 0.0:
        approach = Move("line", rest, first, SourceLocation(path_file, 0), rapid=True)
        try:
            check_range([approach], stage_low, stage_high)
        except ProgramError as error:
            raise ProgramError(
                None,
                f"the approach from the rest point ({rest[0] * 1e6:g}, {rest[1] * 1e6:g}) um to "
                f"{path_file}'s start: {error.reason}",
            ) from None
        segments += [replace(s, label=APPROACH_LABEL) for s in plan([approach], limits).segments]
    if segments and settle_duration > 0.0:
        segments.append(DwellSegment(first, settle_duration, SETTLE_LABEL))
    for index, segment in enumerate(program.segments):
        segments.append(segment)
        following = program.segments[index + 1] if index + 1 < len(program.segments) else None
        if (
            settle_duration > 0.0
            and segment.label == "rapid"
            and following is not None
            and following.label not in ("rapid", "dwell")
            and _stops(segment)
        ):
            segments.append(DwellSegment(segment.end_point, settle_duration, SETTLE_LABEL))
    return ContourPath(segments, t0)


def _stops(segment: Segment) -> bool:
    """Whether a planned segment ends at rest (a settle dwell may follow it without a step)."""
    plan_ = getattr(segment, "plan", None)
    if plan_ is None:
        return False
    peak = float(max(abs(v) for v in plan_.boundaries()[2]))
    return abs(plan_.exit_speed) <= 1e-9 * peak


def load_source(
    source: ProgramSource, stage_low: Point, stage_high: Point, t0: float = 0.0
) -> ContourPath:
    """load_path for a ProgramSource."""
    return load_path(
        source.path_file,
        source.placement,
        source.limits,
        stage_low,
        stage_high,
        path_format=source.path_format,
        rest=source.rest,
        settle_duration=source.settle_duration,
        t0=t0,
    )


def feed_cap_note(source: ProgramSource) -> Optional[str]:
    """The planner's one line on feeds held down by the limits (None: every feed is reached)."""
    moves = place(read_program(source.path_file, source.path_format), source.placement)
    return feed_cap_summary(moves, source.limits)


def source_from_parameters(values: Mapping[str, Any]) -> ProgramSource:
    """
    The trajectory publisher's flat parameters -> ProgramSource (ValueError when out of range).

    path_file, path_format, path_scale (m per program mm), path_offset_x/_y (m), path_rotation
    (rad), max_speed (m/s), max_acceleration (m/s^2), max_jerk (m/s^3), contour_tolerance (m),
    rest_x/_y (m), settle_duration (s).
    """
    return ProgramSource(
        path_file=str(values["path_file"]),
        path_format=str(values["path_format"]),
        placement=Placement(
            scale=float(values["path_scale"]),
            offset=(float(values["path_offset_x"]), float(values["path_offset_y"])),
            rotation=float(values["path_rotation"]),
        ),
        limits=PlannerLimits(
            float(values["max_speed"]),
            float(values["max_acceleration"]),
            float(values["max_jerk"]),
            float(values["contour_tolerance"]),
        ),
        rest=(float(values["rest_x"]), float(values["rest_y"])),
        settle_duration=float(values["settle_duration"]),
    )
