# SPDX-License-Identifier: Apache-2.0
"""Program files are bounded and must be regular files; a path's sample count is bounded."""

import os

import pytest

from ccc_paths.gcode import MAX_PROGRAM_LINES, read_text
from ccc_paths.program_path import MAX_PROGRAM_MOVES, read_program
from ccc_paths.reference import MAX_REFERENCE_SAMPLES, sample_count_problem
from ccc_paths.toolpath import ProgramError


@pytest.mark.parametrize("kind", ["fifo", "directory", "device"])
def test_a_program_that_is_not_a_regular_file_is_refused_unread(tmp_path, kind):
    if kind == "fifo":
        path = tmp_path / "p.ngc"
        os.mkfifo(path)  # no writer: a plain open would block forever
        expected = "not a regular file (a FIFO)"
    elif kind == "directory":
        path, expected = tmp_path, "not a regular file (a directory)"
    else:
        path, expected = "/dev/zero", "not a regular file (a device)"
    with pytest.raises(ProgramError, match=expected.replace("(", r"\(").replace(")", r"\)")):
        read_text(path)


def test_a_program_with_too_many_lines_is_refused_before_it_is_parsed(tmp_path):
    path = tmp_path / "long.ngc"
    path.write_text("G1 X0 Y0 F10\n" * (MAX_PROGRAM_LINES + 1))
    with pytest.raises(ProgramError, match=f"program too long: {MAX_PROGRAM_LINES + 1} lines, "
                                           f"limit {MAX_PROGRAM_LINES} lines"):
        read_program(str(path))


def test_a_program_with_too_many_moves_is_refused_before_it_is_planned(tmp_path):
    path = tmp_path / "moves.ngc"
    count = MAX_PROGRAM_MOVES + 1
    path.write_text("G21 G90 G1 F10\n" + "".join(
        f"X{(i % 2) * 0.001:.3f} Y{(i // 2) * 1e-6:.6f}\n" for i in range(1, count + 1)))
    with pytest.raises(ProgramError, match=f"program too long: {count} moves, "
                                           f"limit {MAX_PROGRAM_MOVES}"):
        read_program(str(path))


def test_a_path_longer_than_the_sample_limit_is_refused_with_its_count():
    assert sample_count_problem(1005.0, 1000.0, "the line_circle path") == (
        "the line_circle path is 1005001 samples (1005 s at 1000 Hz), limit "
        f"{MAX_REFERENCE_SAMPLES}: fewer turns, a faster path or a lower sample_rate"
    )
    assert sample_count_problem(6.0, 1000.0, "the line_circle path") is None
    assert "limit" in sample_count_problem(float("inf"), 1000.0, "x")
