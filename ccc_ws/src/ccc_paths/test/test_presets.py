# SPDX-License-Identifier: Apache-2.0
"""Tests of ccc_paths.presets: the paper's two paths (section 5.1) and their parameters."""

import dataclasses
import math

import numpy as np
import pytest

from ccc_paths.path import ArcSegment, ContourPath, DwellSegment, LineSegment
from ccc_paths.presets import build_preset, preset_params_from_dict, PresetParams, PRESETS

DELTA_T = 1e-9  # s, to sample just either side of a segment boundary


def unit_angle_between(first: np.ndarray, second: np.ndarray) -> float:
    return math.atan2(first[0] * second[1] - first[1] * second[0], float(first @ second))


def corner_angle(path: ContourPath) -> float:
    """
    Signed turn (rad) of the direction of travel from the line into the circle.

    Measured from the line (constant tangent) to the circle at its entry instant (the boundary time
    belongs to the circle).
    """
    entry = path.segment_times[3]
    before, after = path.sample([entry - 0.5, entry]).tangent
    assert path.sample(entry).segment_index[0] == 3
    return unit_angle_between(before, after)


@pytest.mark.parametrize("name", PRESETS)
@pytest.mark.parametrize("direction", [+1, -1])
def test_segments_labels_and_durations(name: str, direction: int) -> None:
    path = build_preset(name, PresetParams(direction=direction), t0=100.0)
    assert path.labels == ("approach", "settle", "line", "circle")
    assert [type(s) for s in path.segments] == [LineSegment, DwellSegment, LineSegment, ArcSegment]
    np.testing.assert_allclose(
        path.segment_times, [100.0, 102.0, 103.0, 105.0, 109.0], rtol=0, atol=1e-12
    )
    approach, settle, line, circle = path.segments
    assert approach.start == (0.0, 0.0) and approach.profile == "smooth"
    assert approach.end == line.start == settle.point
    assert line.profile == circle.profile == "constant"
    assert circle.center == (25e-6, 25e-6)
    assert circle.radius == pytest.approx(400e-9, rel=1e-15)
    assert circle.sweep == pytest.approx(direction * 8 * math.pi, rel=1e-15)
    curvature = path.sample(106.3).curvature[0]
    assert curvature == pytest.approx(direction / 400e-9, rel=1e-12)


@pytest.mark.parametrize("direction", [+1, -1])
def test_line_circle_is_radial_and_enters_with_a_right_angle(direction: int) -> None:
    path = build_preset("line_circle", PresetParams(direction=direction))
    line = path.segments[2]
    assert line.start == (25e-6, 25e-6)  # the centre
    assert line.length == pytest.approx(
        400e-9, rel=1e-12
    )  # one radius; line_length does not apply
    end_offset = np.subtract(line.end, line.start) / line.length
    np.testing.assert_allclose(end_offset, [math.sqrt(0.5), math.sqrt(0.5)], atol=1e-12)
    assert corner_angle(path) == pytest.approx(direction * math.pi / 2, abs=1e-9)


@pytest.mark.parametrize("direction", [+1, -1])
def test_tangent_circle_enters_without_a_corner(direction: int) -> None:
    path = build_preset("tangent_circle", PresetParams(direction=direction))
    line, circle = path.segments[2], path.segments[3]
    assert line.length == pytest.approx(400e-9, rel=1e-12)
    heading = np.subtract(line.end, line.start) / line.length
    np.testing.assert_allclose(heading, [math.sqrt(0.5), math.sqrt(0.5)], atol=1e-12)
    assert abs(corner_angle(path)) < 1e-9
    # Tangent means the line touches the circle only at the entry: its start lies outside the
    # circle, and the distance of the line's supporting line to the centre is exactly R.
    to_centre = np.subtract(circle.center, line.end)
    assert abs(float(to_centre @ heading)) < 1e-18
    assert np.hypot(*np.subtract(line.start, circle.center)) == pytest.approx(
        400e-9 * math.sqrt(2), rel=1e-12
    )


@pytest.mark.parametrize("name", PRESETS)
def test_speeds_line_200_nm_per_s_circle_2_51_um_per_s(name: str) -> None:
    path = build_preset(name)
    speeds = np.hypot(*path.sample([4.0, 7.3]).velocity.T)
    assert speeds[0] == pytest.approx(200e-9, rel=1e-12)
    assert speeds[1] == pytest.approx(math.pi * 800e-9, rel=1e-12)  # 2.513 um/s
    assert PresetParams().circle_speed == pytest.approx(2.5132741e-6, rel=1e-7)


@pytest.mark.parametrize("name", PRESETS)
def test_circle_closes_after_each_of_the_four_turns(name: str) -> None:
    path = build_preset(name)
    entry = np.array(path.segments[3].start_point)
    positions = path.sample(5.0 + np.arange(5.0)).position
    assert np.max(np.abs(positions - entry)) < 1e-15
    np.testing.assert_allclose(
        np.hypot(*(path.sample(np.linspace(5, 9, 101)).position - 25e-6).T), 400e-9, rtol=1e-12
    )


@pytest.mark.parametrize("name", PRESETS)
def test_approach_and_settle_are_at_rest_at_their_ends_and_oriented_like_the_line(
    name: str,
) -> None:
    path = build_preset(name)
    sample = path.sample([0.0, 1.0, 2.0, 2.5])
    speeds = np.hypot(*sample.velocity.T)
    assert speeds[0] == 0.0 and speeds[2] == 0.0 and speeds[3] == 0.0
    assert speeds[1] == pytest.approx(
        np.hypot(*path.segments[0].end) / 2.0 / 0.8, rel=1e-12
    )  # cruise V / T
    np.testing.assert_allclose(sample.tangent[3], [math.sqrt(0.5), math.sqrt(0.5)], atol=1e-15)


@pytest.mark.parametrize("name", PRESETS)
def test_smooth_profile_preset_has_no_velocity_step(name: str) -> None:
    path = build_preset(name, PresetParams(profile="smooth"))
    for boundary in path.segment_times:
        before, after = path.sample([boundary - DELTA_T, boundary + DELTA_T]).velocity
        assert np.max(np.abs(after - before)) < 1e-12  # m/s
    constant = build_preset(name)
    before, after = constant.sample(
        [constant.segment_times[3] - DELTA_T, constant.segment_times[3] + DELTA_T]
    ).velocity
    step = np.hypot(*(after - before))
    expected = (
        math.hypot(200e-9, math.pi * 800e-9)
        if name == "line_circle"
        else math.pi * 800e-9 - 200e-9
    )
    assert step == pytest.approx(expected, rel=1e-9)


def test_parameters_move_the_path() -> None:
    params = PresetParams(
        diameter=2e-6,
        frequency=0.5,
        turns=2,
        line_duration=1.0,
        line_angle=0.0,
        line_length=1e-6,
        bias=(10e-6, 20e-6),
        rest=(1e-6, 2e-6),
        approach_duration=3.0,
        settle_duration=0.5,
    )
    path = build_preset("tangent_circle", params, t0=1.0)
    np.testing.assert_allclose(path.segment_times, [1.0, 4.0, 4.5, 5.5, 9.5], atol=1e-12)
    line, circle = path.segments[2], path.segments[3]
    np.testing.assert_allclose(
        line.end, [10e-6, 19e-6], atol=1e-18
    )  # below the centre, moving +x for CCW
    np.testing.assert_allclose(line.start, [9e-6, 19e-6], atol=1e-18)
    assert circle.sweep == pytest.approx(4 * math.pi)
    assert path.segments[0].start == (1e-6, 2e-6)


def test_unknown_preset_lists_valid_names() -> None:
    with pytest.raises(ValueError, match="unknown preset 'spiral'.*line_circle.*tangent_circle"):
        build_preset("spiral")


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"diameter": 0.0}, "diameter must be > 0"),
        ({"frequency": -1.0}, "frequency must be > 0"),
        ({"turns": 0}, "turns must be a whole number >= 1"),
        ({"turns": 2.5}, "turns must be a whole number >= 1"),
        ({"line_duration": 0.0}, "line_duration must be > 0"),
        ({"settle_duration": math.nan}, "settle_duration must be finite"),
        ({"direction": 0}, r"direction must be \+1"),
        ({"direction": True}, r"direction must be \+1"),
        ({"profile": "jerky"}, "profile must be one of"),
        ({"ramp_fraction": 0.7}, "ramp_fraction"),
        (
            {"bias": (25e-6, 49.8e-6)},
            r"bias y = 49.8 um puts the circle .* outside the sensor range",
        ),
        ({"bias": (0.1e-6, 25e-6)}, "bias x"),
        ({"bias": (25e-6,)}, "bias must be a pair"),
        ({"rest": (-1e-6, 0.0)}, "rest x .* outside the sensor range"),
    ],
)
def test_invalid_parameters_are_rejected(changes: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        PresetParams(**changes)


def test_tangent_line_leaving_the_sensor_range_is_rejected() -> None:
    params = PresetParams(bias=(0.5e-6, 0.5e-6))
    build_preset("line_circle", params)  # the radial line stays inside the circle
    with pytest.raises(ValueError, match="tangent_circle: the line starts at y = -0.0656854 um"):
        build_preset("tangent_circle", params)


def test_rest_on_the_line_start_is_rejected() -> None:
    with pytest.raises(ValueError, match="approach would not move"):
        build_preset("line_circle", PresetParams(rest=(25e-6, 25e-6)))


def test_params_round_trip_through_dict() -> None:
    params = PresetParams(turns=3, direction=-1, bias=(20e-6, 30e-6), profile="smooth")
    assert preset_params_from_dict(dataclasses.asdict(params)) == params
    from_yaml = preset_params_from_dict({"turns": 4.0, "bias": [25e-6, 25e-6], "line_angle": 1})
    assert from_yaml == PresetParams(line_angle=1.0)
    assert isinstance(from_yaml.turns, int) and from_yaml.bias == (25e-6, 25e-6)
    with pytest.raises(ValueError, match=r"unknown preset parameter\(s\) \['radius'\]"):
        preset_params_from_dict({"radius": 400e-9})


def test_epoch_start_time_costs_only_picometres() -> None:
    # The trajectory publisher starts paths at epoch seconds, where a float resolves 2.4e-7 s.
    t0 = 1_765_000_000.123456789
    relative = build_preset("line_circle")
    epoch = build_preset("line_circle", t0=t0)
    times = np.arange(0.0, 9.0, 1e-3)
    error = np.abs(epoch.sample(t0 + times).position - relative.sample(times).position)
    assert np.max(error) < 5e-12  # m; the 22 um/s approach dominates
    circle = (times > 5.0) & (times < 9.0)
    assert np.max(error[circle]) < 1e-12
