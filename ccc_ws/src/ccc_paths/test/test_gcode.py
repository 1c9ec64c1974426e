# SPDX-License-Identifier: Apache-2.0
"""Tests of ccc_paths.gcode: every supported word, every refusal, with file, line and column."""

from __future__ import annotations

import math
from pathlib import Path
import time

import pytest

from ccc_paths.gcode import (
    ARC_RELATIVE_TOLERANCE,
    MM_PER_INCH,
    parse_gcode,
    read_gcode,
)
from ccc_paths.toolpath import Move, ProgramError

EXAMPLES = Path(__file__).resolve().parents[4] / "examples"


def only(moves: list[Move], kind: str) -> list[Move]:
    return [move for move in moves if move.kind == kind]


def error_of(text: str, file: str = "prog.ngc") -> ProgramError:
    with pytest.raises(ProgramError) as caught:
        parse_gcode(text, file=file)
    return caught.value


def assert_at(error: ProgramError, line: int, column: int, *words: str) -> None:
    """The error names prog.ngc:line:column and says each of ``words``."""
    assert error.location is not None
    assert (error.location.file, error.location.line, error.location.column) == (
        "prog.ngc",
        line,
        column,
    ), str(error)
    assert str(error).startswith(f"prog.ngc:{line}:{column}: ")
    for word in words:
        assert word in str(error), str(error)


def test_lines_rapid_and_feed() -> None:
    moves = parse_gcode("G21 G90\nG0 X1 Y2\nG1 X4 Y6 F120\nX4 Y10\n")
    assert [m.kind for m in moves] == ["line", "line", "line"]
    rapid, feed_move, modal = moves
    assert rapid.rapid and rapid.feed is None
    assert (rapid.start, rapid.end) == ((0.0, 0.0), (1.0, 2.0))
    assert not feed_move.rapid
    assert feed_move.feed == pytest.approx(2.0, rel=1e-15)  # 120 mm/min
    assert (feed_move.start, feed_move.end) == ((1.0, 2.0), (4.0, 6.0))
    # modal G1 and F: "X4 Y10" is a G1 at 2 mm/s
    assert modal.end == (4.0, 10.0) and modal.feed == pytest.approx(2.0) and not modal.rapid
    assert [(m.source.line, m.source.column) for m in moves] == [(2, 1), (3, 1), (4, 1)]


def test_source_column_is_the_motion_word() -> None:
    moves = parse_gcode("N5 F60 G1 X1\nN6   Y3")
    assert (moves[0].source.line, moves[0].source.column) == (1, 8)
    assert (moves[1].source.line, moves[1].source.column) == (2, 6)  # the first axis word


def test_word_forms_case_comments_and_line_numbers() -> None:
    text = (
        "%\n"
        "(a header comment)\n"
        "n10 g21 g17 g90 g94 g40 g49 g54 (CAM preamble)\n"
        "N20 G01 X1. Y.5 F+60 ; trailing comment\n"
        "N30 G1 X 2 (spaced word) Y-1\n"
        "G1X3Y-1\n"
        "M30\n"
        "%\n"
    )
    moves = parse_gcode(text)
    assert [m.end for m in moves] == [(1.0, 0.5), (2.0, -1.0), (3.0, -1.0)]
    assert all(m.feed == pytest.approx(1.0) for m in moves)


def test_program_end_and_tape_markers_stop_reading() -> None:
    after_m2 = parse_gcode("G1 X1 F60\nM2\nG41 this is never read (\n")
    assert len(after_m2) == 1
    after_percent = parse_gcode("%\nG1 X1 F60\n%\nG1 X9\n")
    assert [m.end for m in after_percent] == [(1.0, 0.0)]
    same_line = parse_gcode("G1 X2 F60 M30\nG1 X5\n")
    assert [m.end for m in same_line] == [(2.0, 0.0)]


def test_inches_convert_positions_centres_and_feed() -> None:
    moves = parse_gcode("G20 G1 X1 F10\nG2 X3 Y0 I1 J0\nG21 G1 X100\n")
    assert moves[0].end == (MM_PER_INCH, 0.0)
    assert moves[0].feed == pytest.approx(10 * 25.4 / 60, rel=1e-15)  # 4.2333 mm/s
    assert moves[1].center == pytest.approx((2 * MM_PER_INCH, 0.0), abs=1e-12)
    assert moves[1].end == pytest.approx((3 * MM_PER_INCH, 0.0), abs=1e-12)
    # G21 again: X100 is mm; the feed keeps the mm/s it was programmed as
    assert moves[2].end == (100.0, 0.0)
    assert moves[2].feed == pytest.approx(4.2333333, rel=1e-7)


def test_incremental_mode() -> None:
    moves = parse_gcode("G0 X1 Y1\nG91 G1 X2 F60\nY3\nX-2 Y-3\nG90 G1 X0 Y0\n")
    assert [m.end for m in moves] == [(1.0, 1.0), (3.0, 1.0), (3.0, 4.0), (1.0, 1.0), (0.0, 0.0)]


def test_incremental_full_circle_of_accumulated_rounding_closes() -> None:
    # ten steps of 0.1 leave x at 0.9999999999999999: G90 X1 is still the full circle
    text = "G91 G1 F60\n" + "X0.1\n" * 10 + "G90 G2 X1 Y0 I1 J0\n"
    circle = parse_gcode(text)[-1]
    assert circle.start[0] != 1.0
    assert circle.kind == "arc" and circle.start == circle.end
    assert circle.center == pytest.approx((2.0, 0.0), abs=1e-12)


def test_arc_centre_and_radius_forms_agree() -> None:
    """A quarter, a half and a three-quarter arc, each written with I/J and with R."""
    cases = [
        # (end, I, J, R, clockwise): start is (10, 0)
        ((0.0, 10.0), -10.0, 0.0, 10.0, False),  # G3 quarter about the origin
        ((0.0, -10.0), -10.0, 0.0, 10.0, True),  # G2 quarter about the origin
        ((0.0, -10.0), -10.0, 0.0, -10.0, False),  # G3 three quarters: R < 0
        ((0.0, 10.0), -10.0, 0.0, -10.0, True),  # G2 three quarters: R < 0
        ((-10.0, 0.0), -10.0, 0.0, 10.0, False),  # half circle: R = chord / 2
    ]
    for end, i, j, radius, clockwise in cases:
        g = "G2" if clockwise else "G3"
        start = f"G0 X10 Y0\nF60\n{g} X{end[0]:g} Y{end[1]:g}"
        by_centre = parse_gcode(f"{start} I{i:g} J{j:g}\n")[-1]
        by_radius = parse_gcode(f"{start} R{radius:g}\n")[-1]
        for arc in (by_centre, by_radius):
            assert arc.kind == "arc" and arc.clockwise == clockwise
            assert arc.end == end
        assert by_centre.center == pytest.approx((0.0, 0.0), abs=1e-12)
        assert by_radius.center == pytest.approx((0.0, 0.0), abs=1e-12), (g, end, radius)


def test_radius_form_centre_off_the_chord() -> None:
    # G2 from (0, 0) to (10, 0) with R 13: the centre 12 below the chord (5-12-13 triangle)
    arc = parse_gcode("F60 G2 X10 Y0 R13")[0]
    assert arc.center == pytest.approx((5.0, -12.0), abs=1e-12)
    arc = parse_gcode("F60 G3 X10 Y0 R13")[0]
    assert arc.center == pytest.approx((5.0, 12.0), abs=1e-12)
    arc = parse_gcode("F60 G3 X10 Y0 R-13")[0]
    assert arc.center == pytest.approx((5.0, -12.0), abs=1e-12)


def test_full_circle_with_centre_form() -> None:
    arc = parse_gcode("G0 X5 Y0\nG2 I-5 J0 F60\n")[-1]
    assert arc.start == arc.end == (5.0, 0.0)
    assert arc.center == (0.0, 0.0) and arc.clockwise


def test_centre_within_tolerance_moves_onto_the_bisector() -> None:
    # end radius 10.005 vs start 10: 0.05 % off, accepted; the centre is then equidistant
    arc = parse_gcode("G0 X10 Y0\nG3 X0 Y10.005 I-10 J0 F60\n")[-1]
    cx, cy = arc.center
    r0 = math.dist(arc.start, arc.center)
    r1 = math.dist(arc.end, arc.center)
    assert abs(r1 - r0) < 1e-12
    assert math.dist((cx, cy), (0.0, 0.0)) < 0.01  # moved by less than the mismatch


def test_arc_mismatch_beyond_tolerance_is_refused() -> None:
    # start radius 10, end radius 10.02: 0.2 % > 0.1 % (tolerance 0.01 mm)
    error = error_of("G0 X10 Y0\nG3 X0 Y10.02 I-10 J0 F60\n")
    assert_at(error, 2, 1, "10.02 mm from the centre", "start is 10 mm", "0.02 mm", "I/J")
    # and just inside: 10.0099 is 0.099 % off
    parse_gcode("G0 X10 Y0\nG3 X0 Y10.0099 I-10 J0 F60\n")
    assert ARC_RELATIVE_TOLERANCE == 1e-3


def test_dwell() -> None:
    moves = parse_gcode("G0 X1\nG4 P0.25\nG4 P0\nG1 X2 F60\n")
    assert [m.kind for m in moves] == ["line", "dwell", "line"]  # P0 is no dwell
    dwell = moves[1]
    assert dwell.dwell_time == 0.25 and dwell.start == dwell.end == (1.0, 0.0)
    assert dwell.feed is None and (dwell.source.line, dwell.source.column) == (2, 1)


def test_constant_z_is_accepted() -> None:
    moves = parse_gcode("G0 Z-0.1\nG0 X1 Z-0.1\nG1 X2 Z-0.1 F60\nZ-0.1\nG91 G1 X1 Z0\n")
    assert [m.end for m in moves] == [(1.0, 0.0), (2.0, 0.0), (3.0, 0.0)]


def test_zero_length_moves_are_dropped() -> None:
    moves = parse_gcode("G0 X0 Y0\nG1 X1 F60\nG1 X1\nG80\nG1\n")
    assert [m.end for m in moves] == [(1.0, 0.0)]


def test_g80_cancels_motion() -> None:
    assert_at(error_of("G1 X1 F60\nG80\nX2\n"), 3, 1, "no motion mode", "G0, G1, G2 or G3")


@pytest.mark.parametrize(
    ("text", "line", "column", "words"),
    [
        # outside the subset
        ("G1 X1 F60\nG41 D1\n", 2, 1, ("G41", "cutter radius compensation")),
        ("G81 X1 Y1 R2\n", 1, 1, ("G81", "outside the supported subset", "G0 G1 G2 G3")),
        ("G18\n", 1, 1, ("G18", "only the XY plane (G17)")),
        ("G19\n", 1, 1, ("G19", "only the XY plane (G17)")),
        ("G93 G1 X1 F1\n", 1, 1, ("G93", "G94")),
        ("G91.1\n", 1, 1, ("G91.1", "arc distance")),
        ("G64 P0.01\n", 1, 1, ("G64", "contour tolerance")),
        ("G92 X0\n", 1, 1, ("G92", "placement's offset")),
        ("G1.5 X1\n", 1, 1, ("G1.5", "outside the supported subset")),
        ("G1.25 X1\n", 1, 1, ("G1.25", "not a G code")),
        ("G1 X1 F60\nM3 S1000\n", 2, 1, ("M3", "only M2 and M30")),
        ("G1 X1 F60 S3\n", 1, 11, ("spindle",)),
        ("T1 M6\n", 1, 1, ("tools",)),
        ("G17 G2 X1 Y1 K1 F60\n", 1, 14, ("K", "I and J")),
        ("O100 sub\n", 1, 1, ("O-words",)),
        ("G1 X1 F60\nG1 A5\n", 2, 4, ("A words", "outside the supported subset")),
        ("G0 X1e3\n", 1, 6, ("E words", "exponent")),
        ("/G1 X1 F60\n", 1, 1, ("block delete",)),
        ("G1 X#1 F60\n", 1, 5, ("parameters and expressions",)),
        ("G1 X[1+2] F60\n", 1, 5, ("parameters and expressions",)),
        ("G1 X1 F60 %\n", 1, 11, ("'%'", "tape marker")),
        ("G1 X1 F60 @\n", 1, 11, ("unexpected character",)),
        ("G1 X1 F60 \u00df1\n", 1, 11, ("unexpected character",)),
        # malformed words
        ("G1 X F60\n", 1, 4, ("word 'X' has no number", "X1.5")),
        ("G1 x1..2 F60\n", 1, 7, ("malformed number",)),
        ("G1 X1 Y" + "9" * 400 + " F60\n", 1, 7, ("too large",)),
        ("G0 X1 (open comment\n", 1, 7, ("not closed",)),
        ("G0 X1 (outer (inner) )\n", 1, 14, ("nested",)),
        ("G0 N5 X1\n", 1, 4, ("N (line number) must be the first word",)),
        ("N1.5 G0 X1\n", 1, 1, ("whole number",)),
        ("G0 X1 X2\n", 1, 7, ("X appears twice",)),
        ("G0 X1 G1 Y2 F60\n", 1, 7, ("G1 and G0 are both motion codes",)),
        ("G20 G21\n", 1, 5, ("units",)),
        ("G1 X1 F60 M2 M30\n", 1, 14, ("two program ends",)),
        # modal and feed errors
        ("X1 Y1\n", 1, 1, ("X with no motion mode",)),
        ("G0 X1\nG1 X2\n", 2, 1, ("feed move before any F", "F60")),
        ("G2 X10 Y0 R5\n", 1, 1, ("feed move before any F",)),
        ("G1 X1 F0\n", 1, 7, ("F0 must be > 0",)),
        ("G1 X1 F-5\n", 1, 7, ("F-5 must be > 0",)),
        ("G0 X1 I2\n", 1, 7, ("I is only read with G2/G3",)),
        ("G1 X1 R2 F60\n", 1, 7, ("R is only read with G2/G3",)),
        ("G0 X1 P2\n", 1, 7, ("P is only read with G4",)),
        # dwell
        ("G4\n", 1, 1, ("G4 needs P",)),
        ("G4 P-1\n", 1, 4, ("P-1 must be >= 0",)),
        ("G4 P1 X2\n", 1, 7, ("X on a G4 line",)),
        # Z
        ("G0 Z5\nG1 X1 Z-0.1 F60\n", 2, 7, ("Z move to -0.1 mm from Z 5 mm", "prog.ngc:1:4")),
        ("G91 G0 Z1\n", 1, 8, ("G91 Z1", "XY only")),
        # arcs
        ("F60 G2 X10 Y0\n", 1, 5, ("G2 needs the centre",)),
        ("F60 G3 X10 Y0 I5 R5\n", 1, 18, ("both I/J and R",)),
        ("F60 G2 I0 J0\n", 1, 5, ("I/J of zero",)),
        ("G0 X3 Y4\nF60 G3 R5\n", 2, 5, ("end point equal to the start", "I/J")),
        ("F60 G2 X10 Y0 R0\n", 1, 15, ("R0",)),
        ("F60 G2 X10 Y0 R4.99\n", 1, 15, ("radius 4.99 mm is shorter", "5 mm")),
        ("G0 X10 Y0\nF60 G3 X0 Y10.5 I-10 J0\n", 2, 5, ("10.5 mm from the centre",)),
    ],
)
def test_every_error_names_line_and_column(
    text: str, line: int, column: int, words: tuple[str, ...]
) -> None:
    assert_at(error_of(text), line, column, *words)


def test_radius_a_hair_short_of_half_the_chord_is_a_half_circle() -> None:
    # R 4.999 against a half chord of 5: 0.02 % short, within 0.1 %, taken as a half circle
    arc = parse_gcode("F60 G2 X10 Y0 R4.999\n")[0]
    assert arc.center == pytest.approx((5.0, 0.0), abs=1e-12)


def test_empty_program_is_an_error_naming_the_file() -> None:
    error = error_of("(only a comment)\nG21 G90\nM2\n")
    assert error.location is None
    assert str(error).startswith("prog.ngc: ") and "no moves" in str(error)


def test_nothing_partial_is_returned() -> None:
    # a good first move does not escape an error further down
    with pytest.raises(ProgramError, match=r"prog\.ngc:3:1: G41"):
        parse_gcode("G1 X1 F60\nG1 X2\nG41\n", file="prog.ngc")


def test_read_gcode_files(tmp_path: Path) -> None:
    path = tmp_path / "square.ngc"
    path.write_text("\ufeffG1 X1 F60\r\nG1 Y1\r\n", encoding="utf-8")  # BOM and CRLF
    moves = read_gcode(path)
    assert [m.end for m in moves] == [(1.0, 0.0), (1.0, 1.0)]
    assert moves[1].source.file == str(path) and moves[1].source.line == 2
    missing = tmp_path / "missing.ngc"
    with pytest.raises(ProgramError, match="missing.ngc: cannot read the program"):
        read_gcode(missing)
    latin = tmp_path / "latin.ngc"
    latin.write_bytes(b"G1 X1 F60\n(caf\xe9)\n")
    with pytest.raises(ProgramError, match=r"latin.ngc:2:5: byte 0xe9 is not UTF-8"):
        read_gcode(latin)


@pytest.mark.parametrize("name", ["square_corners.ngc", "circle_arcs.ngc", "lettering.ngc"])
def test_shipped_examples_read(name: str) -> None:
    moves = read_gcode(EXAMPLES / name)
    feed_moves = [m for m in moves if m.kind != "dwell" and not m.rapid]
    assert feed_moves and all(m.feed is not None and m.feed > 0 for m in feed_moves)
    for before, after in zip(moves, moves[1:]):
        assert after.start == before.end  # one connected path


def test_square_example_geometry() -> None:
    moves = read_gcode(EXAMPLES / "square_corners.ngc")
    corners = [m.end for m in moves if m.kind == "line" and not m.rapid]
    xs = sorted({round(x, 9) for x, _ in corners})
    ys = sorted({round(y, 9) for _, y in corners})
    assert len(xs) == 2 and len(ys) == 2
    assert xs[1] - xs[0] == pytest.approx(ys[1] - ys[0])  # a square


def test_circle_example_uses_both_arc_forms() -> None:
    text = (EXAMPLES / "circle_arcs.ngc").read_text()
    code = "\n".join(line.split("(")[0].split(";")[0] for line in text.splitlines())
    assert " R" in code and " I" in code
    arcs = only(read_gcode(EXAMPLES / "circle_arcs.ngc"), "arc")
    assert all(m.clockwise for m in arcs)
    centres = {(round(m.center[0], 9), round(m.center[1], 9)) for m in arcs}
    radii = {round(math.dist(m.start, m.center), 9) for m in arcs}
    assert len(centres) == 1 and len(radii) == 1  # one circle, whatever the form


def test_parse_time_of_a_10000_line_program() -> None:
    lines = ["G21 G90 G17 F60"]
    for k in range(5000):
        lines.append(f"N{k} G1 X{k % 7 + 0.5:.4f} Y{k % 5:.4f} ; a line")
        lines.append(f"G2 X{k % 7 + 1.5:.4f} Y{k % 5:.4f} R0.5 (a half circle)")
    text = "\n".join(lines)
    started = time.perf_counter()
    moves = parse_gcode(text)
    elapsed = time.perf_counter() - started
    assert len(moves) == 10000
    assert elapsed < 2.0, f"{elapsed:.3f} s for 10,001 lines"
