# SPDX-License-Identifier: Apache-2.0
"""
A tool path: the geometric moves of a program (G-code, CSV) before feed-rate planning.

The contract between the program readers (:mod:`ccc_paths.gcode`, :mod:`ccc_paths.waypoints`),
the placement into the stage frame (:mod:`ccc_paths.placement`) and the feed-rate planner
(:mod:`ccc_paths.planner`). Every move keeps where it came from, so a check that fails later
(range, planning) names the file, line and column that caused it.

Units: a reader returns points in program millimetres (G20 inches are converted to mm) and feeds
in program mm/s; :func:`ccc_paths.placement.place` maps them into the stage frame (m, m/s) with a
scale in m per program mm, an offset and a rotation. Dwell times are in s throughout.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Optional

Point = tuple[float, float]
MoveKind = Literal["line", "arc", "dwell"]


@dataclass(frozen=True)
class SourceLocation:
    """Where a move was written: file, 1-based line and column (0 when not known)."""

    file: str
    line: int
    column: int = 0

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}"
        return f"{where}:{self.column}" if self.column else where


class ProgramError(ValueError):
    """A program that cannot run: the message names the file, line and column and the fix."""

    def __init__(self, location: Optional[SourceLocation], message: str) -> None:
        self.location = location
        self.reason = message
        super().__init__(f"{location}: {message}" if location is not None else message)


@dataclass(frozen=True)
class Move:
    """
    One move of a tool path.

    ``line``: straight from ``start`` to ``end`` (m). ``arc``: from ``start`` to ``end`` about
    ``center`` (m), clockwise when ``clockwise`` (G2), else counter-clockwise (G3); ``start ==
    end`` is a full circle. ``dwell``: stay at ``start`` (``== end``) for ``dwell_time`` s.
    ``feed`` m/s: the programmed feed rate; ``None`` for a rapid (G0) move, which the planner
    runs at its maximum speed. ``rapid`` moves are not scored as contour. ``duration`` s: a timed
    move (CSV ``t,x,y``) that must take exactly this long; ``None`` lets the planner choose.
    """

    kind: MoveKind
    start: Point
    end: Point
    source: SourceLocation
    feed: Optional[float] = None
    center: Optional[Point] = None
    clockwise: bool = False
    dwell_time: float = 0.0
    rapid: bool = False
    duration: Optional[float] = None
