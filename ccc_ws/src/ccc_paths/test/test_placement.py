# SPDX-License-Identifier: Apache-2.0
"""Tests of ccc_paths.placement: scale, offset, rotation onto the stage, and the range check."""

from __future__ import annotations

import math

import pytest

from ccc_paths.gcode import parse_gcode
from ccc_paths.placement import check_range, move_extent, place, Placement
from ccc_paths.toolpath import Move, ProgramError, SourceLocation
from ccc_paths.waypoints import parse_waypoints

UM = 1e-6
SQUARE = "G0 X-1 Y-1\nG1 X1 F150\nY1\nX-1\nY-1\n"  # 2 program units a side about the origin
STAGE_LOW, STAGE_HIGH = (0.0, 0.0), (50 * UM, 50 * UM)
HERE = SourceLocation("t.ngc", 1, 1)


def arc(start: tuple[float, float], end: tuple[float, float], clockwise: bool) -> Move:
    return Move("arc", start, end, HERE, feed=1.0, center=(0.0, 0.0), clockwise=clockwise)


def test_rotation_of_a_known_square() -> None:
    placement = Placement(scale=UM, offset=(25 * UM, 25 * UM), rotation=math.pi / 4)
    moves = place(parse_gcode(SQUARE), placement)
    corners = [m.end for m in moves]
    d = math.sqrt(2.0) * UM  # the half diagonal of a 2 um square, now along the axes
    expected = [(25 * UM, 25 * UM - d), (25 * UM + d, 25 * UM), (25 * UM, 25 * UM + d)]
    expected += [(25 * UM - d, 25 * UM), (25 * UM, 25 * UM - d)]
    for corner, wanted in zip(corners, expected):
        assert math.dist(corner, wanted) < 1e-18, (corner, wanted)  # m: far below 1 pm
    # the program origin lands on the offset: the first (rapid) move starts there
    assert moves[0].start == (25 * UM, 25 * UM)
    # each side keeps its 2 um length
    for move in moves[1:]:
        assert math.dist(move.start, move.end) == pytest.approx(2 * UM, rel=1e-12)


def test_feeds_scale_times_stay_and_arcs_keep_their_sense() -> None:
    program = "G0 X1 Y0\nG2 X0 Y-1 I-1 J0 F150\nG4 P0.5\nG3 X1 Y0 R1\n"
    placement = Placement(scale=2 * UM, offset=(10 * UM, 20 * UM), rotation=math.pi / 2)
    original = parse_gcode(program)
    moves = place(original, placement)
    rapid, cw_arc, dwell, ccw_arc = moves
    assert rapid.rapid and rapid.feed is None
    assert cw_arc.feed == pytest.approx(2.5 * 2 * UM, rel=1e-15)  # 2.5 mm/s -> 5 um/s
    assert cw_arc.clockwise and not ccw_arc.clockwise
    # centre (0, 0) -> offset; start (1, 0) -> offset + R(90 deg) (2 um, 0) = offset + (0, 2 um)
    assert cw_arc.center == (10 * UM, 20 * UM)
    assert math.dist(cw_arc.start, (10 * UM, 22 * UM)) < 1e-20
    assert dwell.dwell_time == 0.5 and dwell.start == dwell.end
    assert [m.source for m in moves] == [m.source for m in original]
    timed = place(parse_waypoints("t,x,y\n0,0,0\n2,3,4\n"), placement)[0]
    assert timed.duration == 2.0 and timed.feed == pytest.approx(2.5 * 2 * UM, rel=1e-15)


def test_default_placement_is_true_millimetres() -> None:
    moves = place(parse_gcode("G1 X0.02 Y0.01 F60\n"), Placement())
    assert moves[0].end == pytest.approx((20 * UM, 10 * UM), rel=1e-15)
    assert moves[0].feed == pytest.approx(1e-3, rel=1e-15)  # 60 mm/min = 1 mm/s


@pytest.mark.parametrize(
    ("move", "low", "high"),
    [
        # quarter G3 from 0 to 90 deg: only its own end points
        (arc((1.0, 0.0), (0.0, 1.0), False), (0.0, 0.0), (1.0, 1.0)),
        # the G2 the other way round sweeps 270 deg through -90 and 180 deg
        (arc((1.0, 0.0), (0.0, 1.0), True), (-1.0, -1.0), (1.0, 1.0)),
        # a full circle has all four axis points
        (arc((0.6, 0.8), (0.6, 0.8), True), (-1.0, -1.0), (1.0, 1.0)),
        # 10 deg to 80 deg crosses no axis angle: the box of its end points
        (
            arc((math.cos(0.1745), math.sin(0.1745)), (math.cos(1.396), math.sin(1.396)), False),
            (math.cos(1.396), math.sin(0.1745)),
            (math.cos(0.1745), math.sin(1.396)),
        ),
        # 80 deg to 100 deg over the top: y reaches the radius, 1.0, above both ends (0.985)
        (
            arc((math.cos(1.396), math.sin(1.396)), (-math.cos(1.396), math.sin(1.396)), False),
            (-math.cos(1.396), math.sin(1.396)),
            (math.cos(1.396), 1.0),
        ),
        (Move("line", (3.0, -1.0), (-2.0, 4.0), HERE, feed=1.0), (-2.0, -1.0), (3.0, 4.0)),
        (Move("dwell", (3.0, -1.0), (3.0, -1.0), HERE, dwell_time=1.0), (3.0, -1.0), (3.0, -1.0)),
    ],
)
def test_exact_extent(move: Move, low: tuple[float, float], high: tuple[float, float]) -> None:
    lowest, highest = move_extent(move)
    assert lowest == pytest.approx(low, abs=1e-15)
    assert highest == pytest.approx(high, abs=1e-15)


def test_range_check_passes_a_centred_program_and_one_touching_the_edge() -> None:
    circle = "G0 X1 Y0\nG2 I-1 J0 F150\n"
    centred = place(parse_gcode(circle), Placement(UM, (25 * UM, 25 * UM)))
    check_range(centred, STAGE_LOW, STAGE_HIGH)
    # rotated by 90 deg, the circle's rightmost point lands on 50 um up to float rounding
    touching = place(parse_gcode(circle), Placement(UM, (49 * UM, 25 * UM), math.pi / 2))
    assert move_extent(touching[1])[1][0] == pytest.approx(50 * UM, abs=1e-20)
    check_range(touching, STAGE_LOW, STAGE_HIGH)


def test_range_check_slack_is_float_rounding_only() -> None:
    def line_to(x: float) -> list[Move]:
        return [Move("line", (25 * UM, 25 * UM), (x, 25 * UM), HERE, feed=1e-6)]

    check_range(line_to(50 * UM + 1e-14), STAGE_LOW, STAGE_HIGH)  # 1e-14 m: rounding
    with pytest.raises(ProgramError, match=r"x reaches 50\.000 um, 1e-06 um beyond"):
        check_range(line_to(50 * UM + 1e-12), STAGE_LOW, STAGE_HIGH)  # 1 pm: outside


def test_range_check_names_the_arc_that_bulges_out_with_the_overshoot() -> None:
    # line 3's arc over the top (centre at the origin): its ends are at y = 0.5, its top at 1
    program = "G0 X-0.8660254 Y0.5\nF150\nG2 X0.8660254 Y0.5 R1\nG1 Y-0.5\n"
    moves = place(parse_gcode(program, file="bulge.ngc"), Placement(UM, (25 * UM, 25 * UM)))
    high = (50 * UM, 25.9 * UM)  # the ends (25.5 um) are inside, the top (26 um) is not
    with pytest.raises(ProgramError) as caught:
        check_range(moves, STAGE_LOW, high)
    error = caught.value
    assert (error.location.file, error.location.line, error.location.column) == ("bulge.ngc", 3, 1)
    assert "y reaches 26.000 um, 0.100 um beyond the high limit 25.900 um" in str(error)
    assert "this arc leaves the stage range" in str(error)


def test_range_check_names_the_first_offending_move_and_every_side() -> None:
    # the square at scale 30 um per unit is 60 um wide: the first move out is the rapid to the
    # corner (-30, -30) um from the origin (25, 25): 5 um below 0 on both axes
    moves = place(parse_gcode(SQUARE, file="big.ngc"), Placement(30 * UM, (25 * UM, 25 * UM)))
    with pytest.raises(ProgramError) as caught:
        check_range(moves, STAGE_LOW, STAGE_HIGH)
    message = str(caught.value)
    assert message.startswith("big.ngc:1:1: this line leaves the stage range")
    assert "x reaches -5.000 um, 5.000 um below the low limit 0.000 um" in message
    assert "y reaches -5.000 um, 5.000 um below the low limit 0.000 um" in message
    # shifted up by 5 um, the rapid fits, and the bottom edge (line 2) is the first one out
    moves = place(parse_gcode(SQUARE, file="big.ngc"), Placement(30 * UM, (30 * UM, 30 * UM)))
    with pytest.raises(ProgramError, match=r"^big\.ngc:2:1: .*x reaches 60\.000 um, 10\.000 um "):
        check_range(moves, STAGE_LOW, STAGE_HIGH)


def test_range_check_names_a_csv_row() -> None:
    csv = parse_waypoints("x,y\n0,0\n10,0\n30,0\n", file="w.csv")
    moves = place(csv, Placement(UM, (25 * UM, 0)))
    with pytest.raises(ProgramError, match=r"^w\.csv:4:1: .*x reaches 55\.000 um, 5\.000 um "):
        check_range(moves, STAGE_LOW, STAGE_HIGH)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"scale": 0.0},
        {"scale": -1e-6},
        {"scale": math.nan},
        {"scale": math.inf},
        {"offset": (0.0,)},
        {"offset": (0.0, math.nan)},
        {"rotation": math.inf},
    ],
)
def test_bad_placement_is_refused(kwargs: dict) -> None:
    with pytest.raises(ValueError, match="placement"):
        Placement(**kwargs)


def test_bad_range_is_refused() -> None:
    moves = place(parse_gcode(SQUARE), Placement(UM))
    with pytest.raises(ValueError, match="below high"):
        check_range(moves, (0.0, 0.0), (0.0, 50 * UM))
    with pytest.raises(ValueError, match="below high"):
        check_range(moves, (0.0, math.nan), (50 * UM, 50 * UM))
