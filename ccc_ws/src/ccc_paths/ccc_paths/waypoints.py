# SPDX-License-Identifier: Apache-2.0
"""
CSV in: waypoints ``x,y`` / ``x,y,feed`` or a timed path ``t,x,y``, read into moves.

The format (comma separated, one point a row):

- ``x``, ``y`` in program mm (the placement's scale maps them onto the stage, as for G-code);
  ``feed`` in program mm/s; ``t`` in s. Numbers as Python writes them (``1.5``, ``-2e-3``);
  NaN and infinity are refused.
- The first row may name the columns: ``x,y``, ``x,y,feed`` or ``t,x,y`` (any case, spaces
  around the names allowed). Three columns need that header, since ``x,y,feed`` and ``t,x,y``
  cannot be told apart by their numbers; two columns without a header are ``x,y``.
- Blank rows and rows whose first non-blank character is ``#`` are skipped (comments).

Waypoints: the path starts at the first row's point and goes straight from each point to the
next (``Move.kind == "line"``, scored as contour). ``feed`` on a row is the speed of the move
that arrives at that row, as F on a G1 line (the first row's feed cell may be empty; it is not
used). Without a feed column the moves have ``feed = None`` (not rapid, not timed): how fast
they run is the planner's decision. A row repeating the previous point adds nothing.

Timed: ``t`` strictly increasing; the move arriving at row k takes exactly

    duration_k = t_k - t_(k-1)  (s)                                                        (1)

(``Move.duration``; its ``feed`` is the mean speed |p_k - p_(k-1)| / duration_k, mm/s). Only the
differences of t matter: the first row's t is the path's start. A row repeating the previous
point is a dwell of duration_k.

Every problem (a cell that is not a number, a wrong number of cells, a non-increasing t, a feed
<= 0, fewer than two distinct points) is one ProgramError naming file, line and column (the
1-based character column of the cell) and what to do.
"""

from __future__ import annotations

import math
import os
import re
from typing import Optional

from ccc_paths.gcode import read_text
from ccc_paths.toolpath import Move, ProgramError, SourceLocation

HEADERS = (("x", "y"), ("x", "y", "feed"), ("t", "x", "y"))
_NUMBER = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?")


def read_waypoints(path: str | os.PathLike[str]) -> list[Move]:
    """Read a waypoint or timed CSV file into moves (program mm, mm/s, s); raises ProgramError."""
    return parse_waypoints(read_text(path), file=os.fspath(path))


def parse_waypoints(text: str, file: str = "<string>") -> list[Move]:
    """Parse waypoint or timed CSV text into moves; raises ProgramError at the first problem."""
    columns: Optional[tuple[str, ...]] = None
    points: list[tuple[SourceLocation, list[tuple[float, int]]]] = []
    for number, raw in enumerate(text.split("\n"), start=1):
        line = raw.rstrip("\r")
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = _cells(line)
        if columns is None:
            names = tuple(cell.lower() for cell, _ in cells)
            if names in HEADERS:
                columns = names
                continue
            if not all(_NUMBER.fullmatch(cell) for cell, _ in cells):
                raise ProgramError(
                    SourceLocation(file, number, 1),
                    f"first row {line.strip()!r} is neither numbers nor a header; name the "
                    "columns x,y or x,y,feed (mm, mm/s) or t,x,y (s, mm)",
                )
            if len(cells) == 3:
                raise ProgramError(
                    SourceLocation(file, number, 1),
                    "three columns without a header; add a first row x,y,feed or t,x,y",
                )
            if len(cells) != 2:
                raise ProgramError(
                    SourceLocation(file, number, 1),
                    f"{len(cells)} cells; a row is x,y (or name the columns x,y,feed or t,x,y)",
                )
            columns = ("x", "y")
        if len(cells) != len(columns):
            raise ProgramError(
                SourceLocation(file, number, cells[min(len(cells) - 1, len(columns))][1]),
                f"{len(cells)} cells where the columns are {','.join(columns)}; give "
                f"{len(columns)} per row",
            )
        values = []
        for index, ((cell, column), name) in enumerate(zip(cells, columns)):
            if name == "feed" and cell == "" and not points:
                values.append((math.nan, column))  # the first point's feed is not used
                continue
            values.append(
                (_number(cell, name, (file, number, column), index), column)
            )
        points.append((SourceLocation(file, number, cells[0][1]), values))
    if columns is None or len(points) < 2:
        where = points[0][0] if points else None
        raise ProgramError(
            where,
            ("" if points else f"{file}: ")
            + f"{len(points)} point(s); a path needs at least two rows of numbers",
        )
    moves = _timed(points, columns) if columns[0] == "t" else _waypoints(points, columns)
    if not any(move.kind == "line" for move in moves):
        raise ProgramError(
            points[0][0], "every row is the same point; a path needs two distinct points"
        )
    return moves


def _cells(line: str) -> list[tuple[str, int]]:
    """(stripped text, 1-based column of its first character) of each comma-separated cell."""
    cells = []
    start = 0
    for piece in line.split(","):
        stripped = piece.strip()
        offset = len(piece) - len(piece.lstrip()) if stripped else 0
        cells.append((stripped, start + offset + 1))
        start += len(piece) + 1
    return cells


def _number(cell: str, name: str, at: tuple[str, int, int], index: int) -> float:
    if _NUMBER.fullmatch(cell):
        value = float(cell)
        if math.isfinite(value) and (value > 0 or name != "feed"):
            return value
    where = SourceLocation(*at)
    unit = {"t": "s", "feed": "mm/s"}.get(name, "mm")
    if not _NUMBER.fullmatch(cell):
        shown = repr(cell) if cell else "an empty cell"
        raise ProgramError(
            where,
            f"{name} (cell {index + 1}) is {shown}, not a number; write a decimal number in "
            f"{unit}",
        )
    value = float(cell)
    if not math.isfinite(value):
        raise ProgramError(where, f"{name} (cell {index + 1}) {cell} overflows; give it in {unit}")
    if name == "feed" and value <= 0:
        raise ProgramError(where, f"feed {cell} must be > 0 mm/s")
    return value


def _waypoints(
    points: list[tuple[SourceLocation, list[tuple[float, int]]]], columns: tuple[str, ...]
) -> list[Move]:
    moves: list[Move] = []
    previous = (points[0][1][0][0], points[0][1][1][0])
    for source, values in points[1:]:
        point = (values[0][0], values[1][0])
        if point == previous:
            continue
        feed = values[2][0] if len(columns) == 3 else None
        moves.append(Move(kind="line", start=previous, end=point, source=source, feed=feed))
        previous = point
    return moves


def _timed(
    points: list[tuple[SourceLocation, list[tuple[float, int]]]], columns: tuple[str, ...]
) -> list[Move]:
    moves: list[Move] = []
    t_previous = points[0][1][0][0]
    previous = (points[0][1][1][0], points[0][1][2][0])
    for source, values in points[1:]:
        (t, t_column), (x, _), (y, _) = values
        duration = t - t_previous
        if not duration > 0:
            raise ProgramError(
                SourceLocation(source.file, source.line, t_column),
                f"t = {t:g} s is not after the previous row's t = {t_previous:g} s; t must "
                "increase strictly",
            )
        point = (x, y)
        if point == previous:
            moves.append(
                Move(
                    kind="dwell",
                    start=point,
                    end=point,
                    source=source,
                    dwell_time=duration,
                    duration=duration,
                )
            )
        else:
            moves.append(
                Move(
                    kind="line",
                    start=previous,
                    end=point,
                    source=source,
                    feed=math.dist(previous, point) / duration,
                    duration=duration,
                )
            )
        previous, t_previous = point, t
    return moves
