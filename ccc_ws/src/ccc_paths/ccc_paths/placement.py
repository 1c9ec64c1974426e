# SPDX-License-Identifier: Apache-2.0
"""
Placement of a program into the stage frame, and the range check before anything moves.

A program point p (program mm) goes to the stage point (m)

    P = offset + R(rotation) @ (scale * p),   R(a) = [[cos a, -sin a], [sin a, cos a]]    (1)

with ``scale`` in m per program mm (1e-3: the program's millimetres are true millimetres; 1e-6:
a program millimetre is a micrometre on the stage), ``offset`` in m (where the program origin
lands) and ``rotation`` in rad (counter-clockwise). Arc centres map by (1) too; feeds scale by
``scale`` (program mm/s -> m/s); dwell times and durations stay. A rotation and a positive scale
keep the turning sense, so G2 stays clockwise.

:func:`check_range` tests the exact extent of every move: a line's end points, and for an arc
also the points at the axis angles 0, 90, 180, 270 deg that it sweeps through (a full circle
has all four), since an arc bulges beyond its end points.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
import math

from ccc_paths.toolpath import Move, Point, ProgramError

#: A coordinate this far beyond a limit (relative to the box span) is float rounding, not outside.
RANGE_SLACK_RELATIVE = 1e-9
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Placement:
    """Scale (m per program mm), offset (m) and rotation (rad) of a program on the stage, (1)."""

    scale: float = 1e-3
    offset: tuple[float, float] = (0.0, 0.0)
    rotation: float = 0.0

    def __post_init__(self) -> None:
        if not (isinstance(self.scale, (int, float)) and math.isfinite(self.scale)) or not (
            self.scale > 0
        ):
            raise ValueError(f"placement scale must be a finite number > 0 m/mm, got {self.scale}")
        if len(self.offset) != 2 or not all(
            isinstance(v, (int, float)) and math.isfinite(v) for v in self.offset
        ):
            raise ValueError(f"placement offset must be two finite numbers (m), got {self.offset}")
        if not (isinstance(self.rotation, (int, float)) and math.isfinite(self.rotation)):
            raise ValueError(f"placement rotation must be finite (rad), got {self.rotation}")
        object.__setattr__(self, "offset", (float(self.offset[0]), float(self.offset[1])))

    def point(self, point: Point) -> Point:
        """Map a program point, in program mm, into the stage frame (m) by (1)."""
        cos, sin = math.cos(self.rotation), math.sin(self.rotation)
        x, y = self.scale * point[0], self.scale * point[1]
        return (self.offset[0] + cos * x - sin * y, self.offset[1] + sin * x + cos * y)


def place(moves: Sequence[Move], placement: Placement) -> list[Move]:
    """The moves in the stage frame (m, m/s): points and centres by (1), feeds times scale."""
    point = placement.point
    kept = [field.name for field in fields(Move)]  # any field added to Move is carried along
    placed = []
    for move in moves:
        values = {name: getattr(move, name) for name in kept}
        values["start"] = point(move.start)
        values["end"] = point(move.end)
        if move.center is not None:
            values["center"] = point(move.center)
        if move.feed is not None:
            values["feed"] = move.feed * placement.scale
        placed.append(Move(**values))
    return placed


def move_extent(move: Move) -> tuple[Point, Point]:
    """
    The exact bounding box (low corner, high corner) of one move.

    An arc of radius r about c adds c + r (cos theta, sin theta) for each axis angle theta in
    {0, pi/2, pi, 3 pi/2} inside its sweep from the start angle (counter-clockwise for G3,
    clockwise for G2; a full circle sweeps 2 pi).
    """
    xs = [move.start[0], move.end[0]]
    ys = [move.start[1], move.end[1]]
    if move.kind == "arc" and move.center is not None:
        cx, cy = move.center
        radius = math.dist(move.start, move.center)
        a0 = math.atan2(move.start[1] - cy, move.start[0] - cx)
        a1 = math.atan2(move.end[1] - cy, move.end[0] - cx)
        sign = -1.0 if move.clockwise else 1.0
        sweep = _TWO_PI if move.start == move.end else (sign * (a1 - a0)) % _TWO_PI
        for quarter, (ux, uy) in enumerate(((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))):
            if (sign * (quarter * math.pi / 2.0 - a0)) % _TWO_PI <= sweep:
                xs.append(cx + radius * ux)
                ys.append(cy + radius * uy)
    return (min(xs), min(ys)), (max(xs), max(ys))


def check_range(
    moves: Sequence[Move], low: tuple[float, float], high: tuple[float, float]
) -> None:
    """
    Raise ProgramError at the first move whose exact extent leaves the box [low, high] (m).

    The message names the move's source line and column and each overshoot in um.
    """
    for axis in range(2):
        if not (math.isfinite(low[axis]) and math.isfinite(high[axis]) and low[axis] < high[axis]):
            raise ValueError(f"range low {low} must be below high {high}, both finite (m)")
    slack = [RANGE_SLACK_RELATIVE * (high[axis] - low[axis]) for axis in range(2)]
    for move in moves:
        lowest, highest = move_extent(move)
        problems = []
        for axis, name in enumerate("xy"):
            if lowest[axis] < low[axis] - slack[axis]:
                problems.append(
                    f"{name} reaches {lowest[axis] * 1e6:.3f} um, "
                    f"{_um(low[axis] - lowest[axis])} below the low limit "
                    f"{low[axis] * 1e6:.3f} um"
                )
            if highest[axis] > high[axis] + slack[axis]:
                problems.append(
                    f"{name} reaches {highest[axis] * 1e6:.3f} um, "
                    f"{_um(highest[axis] - high[axis])} beyond the high limit "
                    f"{high[axis] * 1e6:.3f} um"
                )
        if problems:
            what = "arc" if move.kind == "arc" else move.kind
            raise ProgramError(
                move.source,
                f"this {what} leaves the stage range ({'; '.join(problems)}); change the "
                "placement (scale, offset, rotation) or the program",
            )


def _um(overshoot: float) -> str:
    """An overshoot (m) in um: to the nm, or in full below 0.5 nm (so it never reads 0.000)."""
    microns = overshoot * 1e6
    return f"{microns:.3f} um" if microns >= 5e-4 else f"{microns:.3g} um"
