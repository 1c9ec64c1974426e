# SPDX-License-Identifier: Apache-2.0
"""Tests of ccc_paths.waypoints: waypoint and timed CSV, and every refusal with line and column."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from ccc_paths.toolpath import ProgramError
from ccc_paths.waypoints import parse_waypoints, read_waypoints

EXAMPLES = Path(__file__).resolve().parents[4] / "examples"


def error_of(text: str) -> ProgramError:
    with pytest.raises(ProgramError) as caught:
        parse_waypoints(text, file="path.csv")
    return caught.value


def test_plain_xy_waypoints() -> None:
    moves = parse_waypoints("0,0\n1,0\n1,2\n")
    assert [(m.start, m.end) for m in moves] == [((0, 0), (1, 0)), ((1, 0), (1, 2))]
    assert all(m.kind == "line" and m.feed is None and not m.rapid for m in moves)
    assert all(m.duration is None for m in moves)
    assert [(m.source.line, m.source.column) for m in moves] == [(2, 1), (3, 1)]


def test_header_comments_blank_rows_and_spaces() -> None:
    text = "# a comment\n\n  X , Y \n 0.5 , -1e-3\n   # indented comment\n2.5,   4\n"
    moves = parse_waypoints(text)
    assert len(moves) == 1
    assert moves[0].start == (0.5, -0.001) and moves[0].end == (2.5, 4.0)
    assert (moves[0].source.line, moves[0].source.column) == (6, 1)


def test_feed_column_is_the_speed_arriving_at_the_row() -> None:
    moves = parse_waypoints("x,y,feed\n0,0,\n3,4,2.5\n3,0,0.5\n")
    assert [m.feed for m in moves] == [2.5, 0.5]
    assert [m.end for m in moves] == [(3.0, 4.0), (3.0, 0.0)]
    # a first-row feed is checked, but not used
    assert parse_waypoints("x,y,feed\n0,0,9\n1,0,1\n")[0].feed == 1.0


def test_repeated_waypoint_adds_nothing() -> None:
    moves = parse_waypoints("0,0\n1,0\n1,0\n2,0\n")
    assert [m.end for m in moves] == [(1.0, 0.0), (2.0, 0.0)]


def test_timed_rows_give_durations_mean_feeds_and_dwells() -> None:
    moves = parse_waypoints("t,x,y\n10,0,0\n12,3,4\n12.5,3,4\n13.5,3,0\n")
    assert [m.kind for m in moves] == ["line", "dwell", "line"]
    assert [m.duration for m in moves] == [2.0, 0.5, 1.0]
    assert moves[0].feed == pytest.approx(2.5, rel=1e-15)  # 5 mm in 2 s
    assert moves[1].dwell_time == 0.5 and moves[1].start == moves[1].end == (3.0, 4.0)
    assert moves[2].feed == pytest.approx(4.0, rel=1e-15)
    assert sum(m.duration for m in moves) == pytest.approx(13.5 - 10.0)


@pytest.mark.parametrize(
    ("text", "line", "column", "words"),
    [
        ("0,0\n1,abc\n", 2, 3, ("y (cell 2) is 'abc', not a number", "mm")),
        ("0,0\n1,\n", 2, 3, ("y (cell 2) is an empty cell",)),
        ("0,0\nnan,1\n", 2, 1, ("x (cell 1) is 'nan', not a number",)),
        ("0,0\n1,inf\n", 2, 3, ("'inf', not a number",)),
        ("0,0\n1,1e400\n", 2, 3, ("overflows",)),
        ("0,0\n1,2,3\n", 2, 5, ("3 cells where the columns are x,y", "give 2 per row")),
        ("x,y,feed\n0,0,1\n1,2\n", 3, 3, ("2 cells where the columns are x,y,feed",)),
        ("0,0,1\n1,1,1\n", 1, 1, ("three columns without a header", "x,y,feed or t,x,y")),
        ("0\n1\n", 1, 1, ("1 cells",)),
        ("a,b\n0,0\n", 1, 1, ("neither numbers nor a header", "t,x,y")),
        ("x,y,feed\n0,0,\n1,0,0\n", 3, 5, ("feed 0 must be > 0 mm/s",)),
        ("x,y,feed\n0,0,\n1,0,-2\n", 3, 5, ("feed -2 must be > 0",)),
        ("x,y,feed\n0,0,\n1,0,\n", 3, 5, ("feed (cell 3) is an empty cell",)),
        ("t,x,y\n0,0,0\n1,1,0\n1,2,0\n", 4, 1, ("t = 1 s is not after", "t = 1 s", "strictly")),
        ("t,x,y\n0,0,0\n1,1,0\n0.5,2,0\n", 4, 1, ("t = 0.5 s is not after",)),
        ("t,x,y\n0,0,0\n 2 ,1,0\n1,2,0\n", 4, 1, ("not after the previous row's t = 2 s",)),
        ("x,y\n1,1\n", 2, 1, ("1 point(s)", "at least two")),
        ("0,0\n0,0\n", 1, 1, ("the same point",)),
        ("t,x,y\n0,1,1\n1,1,1\n", 2, 1, ("the same point",)),
    ],
)
def test_every_error_names_line_and_column(
    text: str, line: int, column: int, words: tuple[str, ...]
) -> None:
    error = error_of(text)
    assert error.location is not None, str(error)
    assert (error.location.line, error.location.column) == (line, column), str(error)
    assert str(error).startswith(f"path.csv:{line}:{column}: ")
    for word in words:
        assert word in str(error), str(error)


def test_no_points_names_the_file() -> None:
    for text in ("", "# only a comment\n", "x,y,feed\n"):
        error = error_of(text)
        assert error.location is None and str(error).startswith("path.csv: 0 point(s)")


def test_read_waypoints_file(tmp_path: Path) -> None:
    path = tmp_path / "w.csv"
    path.write_text("x,y\r\n0,0\r\n1,1\r\n", encoding="utf-8")
    moves = read_waypoints(path)
    assert moves[0].end == (1.0, 1.0) and moves[0].source.file == str(path)
    with pytest.raises(ProgramError, match="nothing.csv: cannot read"):
        read_waypoints(tmp_path / "nothing.csv")


def test_shipped_star_waypoints() -> None:
    moves = read_waypoints(EXAMPLES / "star_waypoints.csv")
    assert len(moves) == 5 and moves[-1].end == pytest.approx(moves[0].start, abs=1e-6)
    # every point on the unit circle, every turn 144 deg
    for move in moves:
        assert math.hypot(*move.end) == pytest.approx(1.0, abs=1e-6)
    assert {m.feed for m in moves} == {2.5, 1.5}


def test_shipped_timed_raster() -> None:
    moves = read_waypoints(EXAMPLES / "timed_raster.csv")
    assert sum(m.duration for m in moves) == pytest.approx(10.5)
    lines = [m for m in moves if m.kind == "line"]
    assert [m.feed for m in lines] == pytest.approx([1.0] * len(lines))  # 1 mm/s throughout
    assert moves[-1].kind == "dwell" and moves[-1].dwell_time == pytest.approx(1.0)
