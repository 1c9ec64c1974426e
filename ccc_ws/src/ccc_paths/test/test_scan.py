# SPDX-License-Identifier: Apache-2.0
"""Tests of ccc_paths.scan: raster, spiral and Lissajous scans as exact line/arc paths."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from ccc_common.parameter_table import defaults
from ccc_paths.parameters import (
    path_params_from_parameters,
    scan_params_from_parameters,
    SCAN_TABLE,
    TABLE,
    validate_parameters,
)
from ccc_paths.path import ArcSegment, ContourPath, LineSegment, SCORED_LABELS
from ccc_paths.presets import build_path, PATH_PRESETS, PresetParams, PRESETS
from ccc_paths.scan import (
    _extent,
    _fitted_turn,
    _raster_scan,
    build_scan,
    DEFAULT_TOLERANCE,
    LissajousParams,
    RasterParams,
    scan_params_from_dict,
    SCANS,
    smooth_turnaround,
    SpiralParams,
)

NM = 1e-9


@pytest.fixture(scope="module")
def built() -> dict[str, ContourPath]:
    """Every scan with its default parameters, built once (the Lissajous fit takes ~1 s)."""
    return {name: build_scan(name) for name in SCANS}


@pytest.fixture(scope="module")
def lissajous(built: dict[str, ContourPath]) -> ContourPath:
    return built["lissajous"]


@pytest.fixture(scope="module")
def spiral(built: dict[str, ContourPath]) -> ContourPath:
    return built["spiral"]


def exit_tangent(segment: LineSegment | ArcSegment) -> np.ndarray:
    if isinstance(segment, LineSegment):
        return np.subtract(segment.end, segment.start) / segment.length
    angle = segment.start_angle + segment.sweep
    return math.copysign(1.0, segment.sweep) * np.array([-math.sin(angle), math.cos(angle)])


def entry_tangent(segment: LineSegment | ArcSegment) -> np.ndarray:
    if isinstance(segment, LineSegment):
        return np.subtract(segment.end, segment.start) / segment.length
    angle = segment.start_angle
    return math.copysign(1.0, segment.sweep) * np.array([-math.sin(angle), math.cos(angle)])


def largest_gap_and_kink(path: ContourPath) -> tuple[float, float]:
    """(largest position gap m, largest tangent turn rad) between consecutive moving segments."""
    segments = path.segments
    gaps, kinks = [], []
    # Segment 0 is the approach, which ends at rest: the lead-in's direction may differ.
    for before, after in zip(segments[1:-1], segments[2:]):
        gaps.append(math.dist(before.end_point, after.start_point))
        first, second = exit_tangent(before), entry_tangent(after)
        cross = first[0] * second[1] - first[1] * second[0]
        kinks.append(abs(math.atan2(cross, float(first @ second))))
    return max(gaps), max(kinks)


def scan_times(path: ContourPath, count: int) -> np.ndarray:
    """Times from the lead-in start to the end, excluding the boundary instants' velocity steps."""
    start, end = path.segment_times[1], path.end_time
    return np.linspace(start, end, count)[1:-1]


def windowed_distance(path: ContourPath, times: np.ndarray, points: np.ndarray) -> np.ndarray:
    """
    Exact distance (ContourPath.distance) of points to the scored segments near ``times`` (s).

    A point of the true curve at time t lies by the segment active at t (the arcs keep the curve's
    time law), so windows of 50 segments (+-4) hold its nearest arc and keep the cost linear.
    """
    segments = path.segments
    index = np.clip(np.searchsorted(path.segment_times, times, side="right") - 1, 0, None)
    result = np.full(len(times), np.inf)
    for low in range(0, len(segments), 50):
        chosen = (index >= low) & (index < low + 50)
        if chosen.any():
            window = ContourPath(segments[max(0, low - 4):low + 54])
            result[chosen] = window.distance(points[chosen], ["scan"])
    return result


def true_spiral(params: SpiralParams, theta: np.ndarray) -> np.ndarray:
    r = params.a * theta
    angle = params.direction * theta
    return np.stack(
        (params.center[0] + r * np.cos(angle), params.center[1] + r * np.sin(angle)), axis=-1
    )


# --- raster -----------------------------------------------------------------------------------


def test_raster_lines_spacing_and_labels() -> None:
    params = RasterParams()
    path = build_scan("raster", params, t0=5.0)
    lines = [s for s in path.segments if s.label == "scan"]
    assert len(lines) == 21
    assert path.labels[:2] == ("approach", "approach") and path.labels[-1] == "approach"
    # one semicircle per gap (2 v^2 / d <= a_max) and an overscan line at both ends of each line
    arcs = [s for s in path.segments if isinstance(s, ArcSegment)]
    assert len(arcs) == 20 and all(s.label == "turnaround" for s in arcs)
    assert path.labels.count("turnaround") == 20 + 2 * 21
    assert path.segments[0].profile == "smooth" and path.segments[0].start == (0.0, 0.0)
    for index, line in enumerate(lines):
        assert line.length == pytest.approx(20e-6, rel=1e-12)
        assert line.start[1] == pytest.approx(15e-6 + index * 1e-6, abs=1e-18)
        assert line.end[1] == line.start[1]
        heading = 1.0 if index % 2 == 0 else -1.0
        assert np.sign(line.end[0] - line.start[0]) == heading
        assert line.duration == pytest.approx(1.0, rel=1e-12)  # 20 um at 20 um/s
    low = np.min([line.start for line in lines], axis=0)
    high = np.max([line.end for line in lines], axis=0)
    np.testing.assert_allclose(0.5 * (low + high), [25e-6, 25e-6], atol=1e-18)
    # Scored: the lines (L / v each); not: approach, leads, overscans, semicircles (pi d / 2 / v).
    v, overscan, lead = params.speed, params.overscan, params.lead_length
    scored = sum(s.duration for s in path.segments if s.label in SCORED_LABELS)
    turnaround = sum(s.duration for s in path.segments if s.label == "turnaround")
    assert scored == pytest.approx(21 * params.line_length / v, rel=1e-12)
    semicircles = 20 * math.pi * 0.5 * params.line_spacing / v
    assert turnaround == pytest.approx(semicircles + 42 * overscan / v, rel=1e-12)
    moving = 2 * lead / v + scored + turnaround
    assert path.duration == pytest.approx(params.approach_duration + moving, rel=1e-12)
    labels = path.label_at(scan_times(path, 100001))
    assert np.mean(np.isin(labels, SCORED_LABELS)) == pytest.approx(scored / moving, abs=2e-3)


@pytest.mark.parametrize(
    "params",
    [
        RasterParams(),
        RasterParams(line_spacing=0.2e-6, lines=11, angle=0.3),  # omega: R = v^2 / a > d / 2
        RasterParams(line_spacing=0.5e-6, speed=30e-6, max_acceleration=2e-3, angle=-2.0),
    ],
)
def test_raster_speed_is_constant_and_the_turnarounds_respect_the_acceleration_limit(
    params: RasterParams,
) -> None:
    path = build_scan("raster", params)
    sample = path.sample(scan_times(path, 400001))
    labels = path.label_at(sample.t)
    speed = np.hypot(*sample.velocity.T)
    # lead-in, lines, turnarounds and lead-out all run at the scan speed: |v| continuous
    assert np.max(np.abs(speed / params.speed - 1.0)) < 1e-12
    acceleration = np.hypot(*sample.acceleration.T)
    turning = labels == "turnaround"
    radius = max(0.5 * params.line_spacing, params.speed**2 / params.max_acceleration)
    assert np.max(acceleration[turning]) <= params.max_acceleration * (1.0 + 1e-12)
    assert np.max(acceleration[turning]) == pytest.approx(params.speed**2 / radius, rel=1e-9)
    assert np.max(acceleration[~turning]) == 0.0
    gap, kink = largest_gap_and_kink(path)
    assert gap < 1e-12 and kink < 1e-12
    # the turnarounds turn the heading by exactly pi (sum of the signed sweeps of each one)
    turns = [s.sweep for s in path.segments if isinstance(s, ArcSegment)]
    per_turn = len(turns) // (params.lines - 1)
    sums = np.add.reduceat(turns, np.arange(0, len(turns), per_turn))
    np.testing.assert_allclose(np.abs(sums), math.pi, rtol=1e-12)
    lines = [s for s in path.segments if s.label == "scan"]
    direction = np.subtract(lines[0].end, lines[0].start) / lines[0].length
    np.testing.assert_allclose(direction, [math.cos(params.angle), math.sin(params.angle)],
                               atol=1e-12)


def test_the_omega_turnaround_stays_within_its_computed_bulge() -> None:
    params = RasterParams(line_spacing=0.2e-6, lines=3)  # R = 0.4 um, beta = acos(1 / 1.6)
    path = build_scan("raster", params)
    radius, beta = 0.4e-6, math.acos((0.2e-6 + 0.8e-6) / 1.6e-6)
    points = path.sample(scan_times(path, 200001)).position
    turning = path.label_at(scan_times(path, 200001)) == "turnaround"
    right = 35e-6 + params.overscan + radius * (1.0 + 2.0 * math.sin(beta))
    assert np.max(points[turning, 0]) == pytest.approx(right, abs=1e-12)
    assert np.max(points[turning, 0]) <= right + 1e-15


FAST_RASTER = RasterParams(  # 20 lines/s on 20 um lines, 1 um apart (the raster)
    lines=5, speed=400e-6, max_acceleration=0.32, turnaround="smooth"
)


@pytest.mark.parametrize("max_acceleration", [0.1, 0.2, 0.32])
def test_a_smooth_turnaround_spans_the_spacing_and_peaks_at_the_bound(
    max_acceleration: float,
) -> None:
    turn = smooth_turnaround(1e-6, 400e-6, max_acceleration)
    np.testing.assert_allclose(turn.end_point(), [0.0, 1e-6], atol=1e-18)
    assert turn.peak_acceleration == pytest.approx(max_acceleration, rel=1e-9)
    assert float(turn.heading(turn.length)) == pytest.approx(math.pi, abs=1e-15)
    # gentler bounds give longer turns: 13.8 ms at 0.32 m/s^2 (an arc's semicircle: 3.9 ms)
    assert turn.length / 400e-6 > {0.1: 0.05, 0.2: 0.025, 0.32: 0.0135}[max_acceleration]


def test_a_loose_bound_gives_the_shortest_smooth_turn_below_it() -> None:
    loose, looser = smooth_turnaround(1e-6, 400e-6, 1.0), smooth_turnaround(1e-6, 400e-6, 10.0)
    assert loose == looser and loose.peak_acceleration < 1.0
    assert loose.length < smooth_turnaround(1e-6, 400e-6, 0.4).length


def test_the_fitted_smooth_turn_is_within_the_tolerance_of_its_curve() -> None:
    turn = smooth_turnaround(1e-6, 400e-6, 0.32)
    path = ContourPath(list(_fitted_turn(turn)), 0.0)
    s = np.linspace(0.0, turn.length, 20001)
    points, _ = turn.curve()(s)
    distance = np.array([path.distance(point) for point in points[::20]])
    assert distance.max() <= DEFAULT_TOLERANCE
    assert path.duration == pytest.approx(turn.length / turn.speed, rel=1e-6)


def test_smooth_turnarounds_raise_the_acceleration_from_zero_instead_of_stepping_it() -> None:
    arcs = build_scan(
        "raster", dataclasses.replace(FAST_RASTER, turnaround="arc", max_acceleration=10.0)
    )
    smooth = build_scan("raster", FAST_RASTER)
    lines = [  # the same scored lines
        [(s.start, s.end) for s in path.segments if s.label == "scan"] for path in (arcs, smooth)
    ]
    assert lines[0] == lines[1]
    # the first arc after the overscan line: the acceleration steps to its peak, or starts at ~0
    for path, first_step in ((arcs, (0.32, 0.32)), (smooth, (0.0, 1e-4))):
        sample = path.sample(scan_times(path, 400001))
        leads = path.label_at(sample.t) == "approach"  # the smooth raster's speed up from rest
        speed = np.hypot(*sample.velocity.T)
        assert np.max(np.abs(speed[~leads] / 400e-6 - 1.0)) < 1e-12
        acceleration = np.hypot(*sample.acceleration.T)
        assert np.max(acceleration) == pytest.approx(0.32, rel=0.01)
        entering = [
            after for before, after in zip(path.segments, path.segments[1:])
            if before.label == "turnaround" and isinstance(before, LineSegment)
            and isinstance(after, ArcSegment)
        ]
        assert len(entering) == 4
        steps = [400e-6**2 / arc.radius for arc in entering]
        assert first_step[0] * (1 - 1e-9) <= min(steps) <= max(steps) <= first_step[1] * (1 + 1e-9)
        gap, kink = largest_gap_and_kink(path)
        assert gap < 1e-12 and kink < 1e-9
    # the biarcs are a staircase of the smooth curvature: stairs of under 15 % of the peak, each
    # 0.2 ms long (arcs: one stair of 100 %)
    turn = [s for s in smooth.segments if isinstance(s, ArcSegment)][: len(_fitted_turn(
        smooth_turnaround(1e-6, 400e-6, 0.32)))]
    curvature = [math.copysign(1.0 / s.radius, s.sweep) for s in turn]
    assert np.max(np.abs(np.diff(curvature))) * 400e-6**2 < 0.15 * 0.32
    assert max(s.duration for s in turn) < 0.4e-3


@pytest.mark.parametrize(
    "params",
    [
        RasterParams(),
        RasterParams(lines=2),
        RasterParams(lines=6, line_spacing=0.3e-6, angle=2.5, overscan=0.0),
        RasterParams(lines=7, line_spacing=0.2e-6, angle=-0.7, lead_length=0.0),
        dataclasses.replace(FAST_RASTER, lines=6, angle=0.4),
    ],
)
def test_the_range_check_sees_the_whole_raster_from_its_ends(params: RasterParams) -> None:
    """The check in RasterParams builds lines 0, 1, N-3..N-1 only: their extent is the whole."""
    full = _extent(build_scan("raster", params).segments[1:])
    ends = _extent(_raster_scan(params, ends_only=True))
    np.testing.assert_array_equal(ends[0], full[0])
    np.testing.assert_array_equal(ends[1], full[1])


# --- spiral -----------------------------------------------------------------------------------


@pytest.mark.parametrize("tolerance", [0.05 * NM, 0.01 * NM])
@pytest.mark.parametrize("direction", [1, -1])
def test_spiral_arcs_are_within_the_tolerance_of_the_true_spiral(
    tolerance: float, direction: int
) -> None:
    params = SpiralParams(tolerance=tolerance, direction=direction)
    path = build_scan("spiral", params)
    theta = np.linspace(params.inner_radius / params.a, params.outer_radius / params.a, 200001)
    # time at which the scan passes theta: true length from the start over the speed
    integrand = params.a * np.sqrt(1.0 + theta**2)
    steps = 0.5 * (integrand[1:] + integrand[:-1]) * np.diff(theta)
    walked = np.concatenate(([0.0], np.cumsum(steps)))
    times = path.segment_times[2] + walked / params.speed
    error = windowed_distance(path, times, true_spiral(params, theta))
    assert np.max(error) <= tolerance
    assert np.max(error) > 0.2 * tolerance  # the fit uses the tolerance, not far more arcs
    arcs = [s for s in path.segments if s.label == "scan"]
    assert all(np.sign(s.sweep) == direction for s in arcs if isinstance(s, ArcSegment))
    gap, kink = largest_gap_and_kink(path)
    assert gap < 1e-12 and kink < 1e-9


def test_spiral_runs_at_constant_speed_with_the_true_length(spiral: ContourPath) -> None:
    params = SpiralParams()
    sample = spiral.sample(scan_times(spiral, 400001))
    speed = np.hypot(*sample.velocity.T)
    assert np.max(np.abs(speed / params.speed - 1.0)) < 1e-12
    assert np.max(np.hypot(*sample.acceleration.T)) <= params.max_acceleration
    # True length of r = a theta: the integral of a sqrt(1 + theta^2) dtheta.
    theta = np.linspace(params.inner_radius / params.a, params.outer_radius / params.a, 2000001)
    integrand = params.a * np.sqrt(1.0 + theta**2)
    true_length = float(np.sum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(theta)))
    scan_duration = sum(s.duration for s in spiral.segments if s.label == "scan")
    # the arcs weave within the tolerance about the spiral: 0.04 nm longer in its 311 um
    assert scan_duration * params.speed == pytest.approx(true_length, abs=0.2 * NM)
    radius = np.hypot(*(sample.position - np.asarray(params.center)).T)
    scanning = spiral.label_at(sample.t) == "scan"
    assert np.min(radius[scanning]) >= params.inner_radius - params.tolerance
    assert np.max(radius[scanning]) <= params.outer_radius + params.tolerance


# --- Lissajous --------------------------------------------------------------------------------


def test_lissajous_arcs_follow_the_curve_and_its_speed(lissajous: ContourPath) -> None:
    params = LissajousParams()
    start = lissajous.segment_times[2]  # after approach and lead-in
    t = np.linspace(0.0, params.periods * params.period, 200001)  # 8 per arc
    true = params.position(t)
    error = windowed_distance(lissajous, start + t, true)
    assert np.max(error) <= params.tolerance
    inner = t[1:-1]  # the lead-in / lead-out boundaries belong to the neighbouring segment
    sample = lissajous.sample(start + inner)
    speed = np.hypot(*sample.velocity.T)
    true_speed = np.hypot(*params.velocity(inner).T)
    speed_error = np.max(np.abs(speed / true_speed - 1.0))
    assert speed_error <= params.speed_tolerance
    assert speed_error > 0.3 * params.speed_tolerance
    # the arcs keep the time law: where the path is at t vs the true curve at t
    lag = np.hypot(*(sample.position - params.position(inner)).T)
    assert np.max(lag) < 0.2 * NM
    gap, kink = largest_gap_and_kink(lissajous)
    assert gap < 1e-12 and kink < 1e-9


def test_lissajous_closes_after_its_period(lissajous: ContourPath) -> None:
    params = LissajousParams()
    assert params.ratio == (5, 6)
    assert params.period == pytest.approx(20.0, rel=1e-15)
    scans = [s for s in lissajous.segments if s.label == "scan"]
    assert sum(s.duration for s in scans) == pytest.approx(20.0, abs=1e-9)
    assert math.dist(scans[0].start_point, scans[-1].end_point) < 1e-15
    two = build_scan("lissajous", LissajousParams(periods=2, speed_tolerance=5e-3))
    assert sum(s.duration for s in two.segments if s.label == "scan") == pytest.approx(
        40.0, abs=1e-9
    )


def test_a_looser_speed_tolerance_needs_fewer_arcs(lissajous: ContourPath) -> None:
    loose = build_scan("lissajous", LissajousParams(speed_tolerance=1e-2))
    sample = loose.sample(loose.segment_times[2] + np.linspace(1e-6, 20.0 - 1e-6, 100001))
    true_speed = np.hypot(*LissajousParams().velocity(np.linspace(1e-6, 20.0 - 1e-6, 100001)).T)
    assert np.max(np.abs(np.hypot(*sample.velocity.T) / true_speed - 1.0)) <= 1e-2
    assert len(loose.segments) < 0.2 * len(lissajous.segments)


# --- all scans --------------------------------------------------------------------------------


@pytest.mark.parametrize("name", SCANS)
def test_every_scan_stays_inside_the_stage_and_round_trips(
    name: str, built: dict[str, ContourPath]
) -> None:
    path = built[name]
    sample = path.sample(np.linspace(path.t0, path.end_time, 200001))
    assert np.min(sample.position) >= 0.0 and np.max(sample.position) <= 50e-6
    assert path.labels[0] == "approach" and path.segments[0].profile == "smooth"
    assert path.segments[1].label == "approach" and path.segments[1].length == pytest.approx(2e-6)
    assert set(path.labels) <= {"approach", "scan", "turnaround"}
    assert "scan" in SCORED_LABELS and "turnaround" not in SCORED_LABELS
    assert ContourPath.from_dict(json.loads(json.dumps(path.to_dict()))) == path
    assert build_path(name) == path


def test_start_time_and_dispatch() -> None:
    assert build_scan("raster", t0=3.0) == build_scan("raster").with_start_time(3.0)
    assert build_path("raster", RasterParams(lines=3), 2.0) == build_scan(
        "raster", RasterParams(lines=3), 2.0
    )
    assert build_path("line_circle").labels == ("approach", "settle", "line", "circle")
    with pytest.raises(ValueError, match="unknown path 'square'"):
        build_path("square")


def test_lead_length_zero_starts_the_scan_after_the_approach() -> None:
    path = build_scan("spiral", SpiralParams(lead_length=0.0))
    assert path.labels[0] == "approach" and path.labels[1] == "scan"
    assert path.labels[-1] == "scan"


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: RasterParams(lines=0), "lines must be a whole number >= 1"),
        (lambda: RasterParams(lines=2.5), "lines must be a whole number"),
        (lambda: RasterParams(speed=0.0), "speed must be > 0"),
        (lambda: RasterParams(line_length=float("nan")), "line_length must be finite"),
        (lambda: RasterParams(lead_length=-1e-6), "lead_length must be >= 0"),
        (lambda: RasterParams(overscan=-1e-6), "overscan must be >= 0"),
        (lambda: RasterParams(center=(3e-6, 25e-6)), "raster: the path reaches x"),
        (lambda: RasterParams(lines=60), "raster: the path reaches y"),
        (lambda: RasterParams(rest=(0.0, 60e-6)), "rest y = 60 um is outside"),
        (lambda: SpiralParams(inner_radius=10e-6), "inner_radius (10 um) must be below"),
        (lambda: SpiralParams(direction=0), "direction must be +1"),
        (lambda: SpiralParams(tolerance=0.2e-6), "below a tenth of the pitch"),
        (lambda: SpiralParams(inner_radius=0.1e-6), "raise inner_radius to about 0.4 um"),
        (lambda: SpiralParams(outer_radius=25.5e-6), "spiral: the path reaches"),
        (lambda: LissajousParams(frequency_y=math.pi / 10), "not a ratio p : q"),
        (lambda: LissajousParams(frequency_x=0.3), "almost stops"),
        (lambda: LissajousParams(frequency_x=25.0, frequency_y=30.0), "peak acceleration"),
        (lambda: LissajousParams(amplitude_x=26e-6), "lissajous: the path reaches x"),
        (lambda: LissajousParams(speed_tolerance=0.2), "speed_tolerance must be < 0.1"),
        (lambda: LissajousParams(periods=0), "periods must be a whole number >= 1"),
    ],
)
def test_bad_parameters_raise_one_clear_error(make, message: str) -> None:
    with pytest.raises(ValueError) as error:
        make()
    assert message in str(error.value)


def test_build_errors() -> None:
    with pytest.raises(ValueError, match="unknown scan 'zigzag'"):
        build_scan("zigzag")
    with pytest.raises(ValueError, match="raster needs RasterParams, got SpiralParams"):
        build_scan("raster", SpiralParams())
    lead_in_start = build_scan("raster").segments[1].start
    with pytest.raises(ValueError, match="so the approach would not move"):
        build_scan("raster", RasterParams(rest=lead_in_start))
    with pytest.raises(ValueError, match="arc fit needs more than"):
        build_scan("lissajous", LissajousParams(speed_tolerance=1e-6, periods=5))
    with pytest.raises(ValueError, match="unknown spiral parameter"):
        scan_params_from_dict("spiral", {"radius": 1e-6})
    with pytest.raises(ValueError, match="spiral is a scan"):
        build_path("spiral", PresetParams())
    assert scan_params_from_dict("spiral", {"pitch": 2e-6}) == SpiralParams(pitch=2e-6)


# --- the trajectory publisher's parameters ----------------------------------------------------


def test_the_node_parameters_map_onto_the_scans() -> None:
    values = defaults(TABLE)
    assert PATH_PRESETS == PRESETS + SCANS
    spec = {s.name: s for s in TABLE}["preset"]
    assert set(SCANS) <= set(spec.choices)
    for name in SCANS:
        params = scan_params_from_parameters(name, values)
        assert params == type(params)()  # table defaults are the dataclass defaults
        assert path_params_from_parameters({**values, "preset": name}) == params
        prefixed = {s.name for s in SCAN_TABLE if s.name.startswith(name + "_")}
        own = {f.name for f in dataclasses.fields(params)} - {
            "center", "rest", "approach_duration", "sensor_range"
        }
        assert prefixed == {f"{name}_{field}" for field in own}
        assert validate_parameters({**values, "preset": name}) is None
    moved = {**values, "bias_x": 5e-6, "bias_y": 30e-6}
    params = scan_params_from_parameters("raster", {**moved, "bias_x": 20e-6})
    assert params.center == (20e-6, 30e-6)
    assert validate_parameters({**moved, "preset": "line_circle"}) is None
    problem = validate_parameters({**moved, "preset": "raster"})
    assert problem is not None and "raster: the path reaches x" in problem
    problem = validate_parameters({**values, "preset": "lissajous", "lissajous_phase": 0.2618})
    assert problem is not None and "almost stops" in problem
