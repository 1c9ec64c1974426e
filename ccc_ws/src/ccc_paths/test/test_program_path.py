# SPDX-License-Identifier: Apache-2.0
"""Tests of ccc_paths.program_path: program file -> placed, checked, planned ContourPath."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from ccc_common.parameter_table import defaults
from ccc_paths.parameters import PROGRAM_TABLE, TABLE, validate_parameters
from ccc_paths.path import ContourPath, SCORED_LABELS
from ccc_paths.placement import Placement
from ccc_paths.planner import PlannerLimits
from ccc_paths.program_path import load_path, program_format, source_from_parameters
from ccc_paths.toolpath import ProgramError

EXAMPLES = Path(__file__).resolve().parents[4] / "examples"
LIMITS = PlannerLimits(10e-6, 1e-4, 1e-2, 0.0)
CENTRE = Placement(scale=1e-6, offset=(25e-6, 25e-6))
LOW, HIGH = (0.0, 0.0), (50e-6, 50e-6)


def write(tmp_path: Path, name: str, text: str) -> str:
    file = tmp_path / name
    file.write_text(text, encoding="utf-8")
    return str(file)


def test_the_shipped_square_is_placed_checked_and_planned(tmp_path: Path) -> None:
    square = EXAMPLES / "square_corners.ngc"
    if not square.exists():
        pytest.skip("examples/square_corners.ngc is not in this tree")
    path = load_path(str(square), CENTRE, LIMITS, LOW, HIGH, rest=(0.0, 0.0), settle_duration=1.0)
    assert path.labels[:2] == ("approach", "settle")
    assert path.labels.count("contour") == 4 and "rapid" in path.labels
    times = np.arange(path.t0, path.end_time, 1e-4)
    sample = path.sample(times)
    speed = np.hypot(sample.velocity[:, 0], sample.velocity[:, 1])
    contour = np.isin(path.label_at(times), SCORED_LABELS)
    # F150 in program mm/min is 2.5 mm/s, times 1e-6 m/mm: 2.5 um/s on the scored edges.
    assert speed[contour].max() == pytest.approx(2.5e-6, rel=1e-9)
    assert speed.max() <= LIMITS.max_speed * (1 + 1e-9)
    along = np.einsum("ij,ij->i", sample.acceleration, sample.tangent)
    assert np.abs(along).max() <= LIMITS.max_acceleration * (1 + 1e-9)
    # The edges are the programmed 2 um square about (25 um, 25 um), corners stopped at.
    edges = [s for s in path.segments if s.label == "contour"]
    corners = np.array([edge.start for edge in edges] + [edges[-1].end]) - 25e-6
    np.testing.assert_allclose(corners, [[-1e-6, -1e-6], [1e-6, -1e-6], [1e-6, 1e-6],
                                         [-1e-6, 1e-6], [-1e-6, -1e-6]], rtol=0, atol=1e-18)
    corner_times = [path.segment_times[path.segments.index(edge)] for edge in edges]
    assert np.hypot(*path.sample(corner_times).velocity.T).max() < 1e-18
    assert path.distance(sample.position[contour], ["contour"]).max() < 1e-18
    # The path description round trip the controller and the report rely on.
    assert ContourPath.from_dict(json.loads(json.dumps(path.to_dict()))) == path


def test_placement_rotates_and_scales_a_csv_program(tmp_path: Path) -> None:
    file = write(tmp_path, "l.csv", "x,y,feed\n0,0,\n2,0,1\n2,1,1\n")
    rotated = Placement(scale=1e-6, offset=(25e-6, 25e-6), rotation=math.pi / 2)
    path = load_path(file, rotated, LIMITS, LOW, HIGH)
    ends = np.array([path.segments[0].start, path.segments[0].end, path.segments[1].end])
    np.testing.assert_allclose(ends - 25e-6, [[0, 0], [0, 2e-6], [-1e-6, 2e-6]], atol=1e-20)
    assert path.labels == ("contour", "contour")
    speed = np.hypot(*path.sample(np.linspace(0, path.duration, 2001)).velocity.T)
    assert speed.max() == pytest.approx(1e-6, rel=1e-9)  # 1 program mm/s = 1 um/s


def test_program_errors_name_file_line_and_column(tmp_path: Path) -> None:
    outside = write(tmp_path, "far.ngc", "G21 G90\nG1 X10 F60\nG1 X30\n")
    with pytest.raises(ProgramError, match=r"far\.ngc:3:\d+: .*leaves the stage range"):
        load_path(outside, CENTRE, LIMITS, LOW, HIGH)
    timed = write(tmp_path, "fast.csv", "t,x,y\n0,0,0\n0.01,1,0\n")
    with pytest.raises(ProgramError, match=r"fast\.csv:3:1: timed move .*at least"):
        load_path(timed, CENTRE, LIMITS, LOW, HIGH)
    with pytest.raises(ProgramError, match=r"extension '\.txt'.*path_format"):
        program_format("program.txt")
    assert program_format("A.NGC") == "gcode" and program_format("p.txt", "csv") == "csv"
    with pytest.raises(ProgramError, match="cannot read the program"):
        load_path(str(tmp_path / "missing.ngc"), CENTRE, LIMITS, LOW, HIGH)


def test_parameters_map_onto_the_program_source() -> None:
    values = {**defaults(TABLE), "path_file": "examples/square_corners.ngc"}
    source = source_from_parameters(values)
    assert source.placement == Placement(scale=1e-6, offset=(25e-6, 25e-6), rotation=0.0)
    assert source.limits == PlannerLimits(10e-6, 1e-4, 1e-2, 0.0)
    assert source.rest == (0.0, 0.0) and source.settle_duration == values["settle_duration"]
    assert {spec.name for spec in PROGRAM_TABLE if spec.read_only} == {"path_file", "path_format"}
    assert validate_parameters(values) is None
    assert "max_jerk" in validate_parameters({**values, "max_jerk": 0.0})


def test_an_approach_from_outside_the_range_is_refused(tmp_path: Path) -> None:
    file = write(tmp_path, "p.csv", "x,y\n0,0\n1,0\n")
    path = load_path(file, CENTRE, LIMITS, LOW, HIGH, rest=(0.0, 0.0), settle_duration=0.5)
    assert path.labels == ("approach", "settle", "contour")
    approach = path.segments[0]
    assert approach.start == (0.0, 0.0) and approach.end == (25e-6, 25e-6)
    # 35.4 um at max_speed 10 um/s with S-curve ends of 0.11 s: 3.64 s.
    assert approach.duration == pytest.approx(35.355e-6 / 10e-6 + 0.11, rel=1e-3)
    with pytest.raises(ProgramError, match=r"approach from the rest point \(-5, 0\) um"):
        load_path(file, CENTRE, LIMITS, LOW, HIGH, rest=(-5e-6, 0.0))


def test_a_rapid_that_stops_before_a_contour_move_is_followed_by_a_settle(tmp_path: Path) -> None:
    file = write(tmp_path, "r.ngc", "G21 G90\nG0 X1\nG1 Y1 F60\nG0 X3\nG1 X4\n")
    path = load_path(file, CENTRE, LIMITS, LOW, HIGH, settle_duration=0.25)
    # G0 X1 stops at the 90 deg corner: settle; G0 X3 runs on into the collinear G1 X4 at the
    # G1's 1 um/s (a tangent junction), where a dwell would step the velocity: none.
    assert path.labels == ("rapid", "settle", "contour", "rapid", "contour")
    assert path.segments[1].duration == 0.25
    junction = path.segment_times[4]
    assert np.hypot(*path.sample(junction).velocity[0]) == pytest.approx(1e-6, rel=1e-9)


def test_a_csv_in_metres_runs_with_path_scale_one(tmp_path: Path) -> None:
    """SI programs (path_scale 1.0) are accepted; whether they fit the stage is the limit."""
    metres = write(tmp_path, "si.csv", "x,y\n0,0\n2.0e-6,0\n2.0e-6,1.0e-6\n")
    millimetres = write(tmp_path, "mm.csv", "x,y\n0,0\n2,0\n2,1\n")
    values = {**defaults(TABLE), "path_file": metres, "path_scale": 1.0, "path_offset_x": 25e-6}
    assert validate_parameters(values) is None
    si = load_path(metres, source_from_parameters(values).placement, LIMITS, LOW, HIGH)
    mm = load_path(millimetres, CENTRE, LIMITS, LOW, HIGH)
    np.testing.assert_allclose(
        [s.end for s in si.segments], [s.end for s in mm.segments], rtol=0, atol=1e-18
    )
    assert si.duration == pytest.approx(mm.duration, rel=1e-12)
    # the same file read as micrometres per unit would not fit: the range check says so
    with pytest.raises(ProgramError, match="leaves the stage range"):
        load_path(metres, Placement(scale=30.0, offset=(25e-6, 25e-6)), LIMITS, LOW, HIGH)
    assert "path_scale" in validate_parameters({**values, "path_scale": 2.0})
