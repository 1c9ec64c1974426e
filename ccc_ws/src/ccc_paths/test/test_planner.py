# SPDX-License-Identifier: Apache-2.0
"""Tests of ccc_paths.planner and the "planned" time law of ccc_paths.path (numbers, no ROS)."""

import json
import math
import time

import numpy as np
import pytest

from ccc_paths.path import ContourPath, LineSegment, PLANNED, SpeedPlan
from ccc_paths.planner import (
    corner_speed,
    peak_speed,
    plan,
    PlannerLimits,
    ramp_distance,
    ramp_time,
    reachable_speed,
    TANGENT_ANGLE,
)
from ccc_paths.toolpath import Move, ProgramError, SourceLocation

CENTRE = np.array([25e-6, 25e-6])
LIMITS = PlannerLimits(
    max_speed=10e-6, max_acceleration=1e-4, max_jerk=1e-2, contour_tolerance=0.0
)


def at(line: int, file: str = "test.ngc") -> SourceLocation:
    return SourceLocation(file, line, 1)


def point(x: float, y: float) -> tuple[float, float]:
    """Program offsets in m from the stage centre."""
    return (float(CENTRE[0] + x), float(CENTRE[1] + y))


def polyline(points, feed: float, file: str = "test.ngc") -> list[Move]:
    return [
        Move("line", points[i], points[i + 1], at(i + 1, file), feed=feed)
        for i in range(len(points) - 1)
    ]


def dense(path: ContourPath, step: float = 1e-5):
    times = np.arange(path.t0, path.end_time, step)
    return times, path.sample(times)


def path_derivatives(path: ContourPath, step: float = 1e-5):
    """Speed (m/s), acceleration along the path (m/s^2), its numerical derivative (m/s^3)."""
    times, sample = dense(path, step)
    speed = np.hypot(sample.velocity[:, 0], sample.velocity[:, 1])
    along = np.einsum("ij,ij->i", sample.acceleration, sample.tangent)
    jerk = np.gradient(along, times)
    return times, sample, speed, along, jerk


def mixed_program() -> list[Move]:
    """Corners, a tangent arc, a short move, a rapid, a dwell: every junction kind."""
    a, b, c = point(-8e-6, -8e-6), point(2e-6, -8e-6), point(2e-6, -4e-6)
    centre = point(0.0, -4e-6)  # arc from c (angle 0) ccw a quarter to (0, -2 um)
    d = point(0.0, -2e-6)
    e = point(-0.05e-6, -2e-6)  # 50 nm: too short to reach the feed
    f = point(-6e-6, 6e-6)
    return [
        Move("line", a, b, at(1), feed=8e-6),
        Move("line", b, c, at(2), feed=8e-6),  # tangent into the arc
        Move("arc", c, d, at(3), feed=8e-6, center=centre, clockwise=False),
        Move("line", d, e, at(4), feed=8e-6),  # tangent out of the arc
        Move("dwell", e, e, at(5), dwell_time=0.05),
        Move("line", e, f, at(6), rapid=True),
        Move("line", f, a, at(7), feed=3e-6),
    ]


# ---------------------------------------------------------------- limits


def test_speed_acceleration_and_jerk_never_exceed_the_limits() -> None:
    path = plan(mixed_program(), LIMITS)
    assert path.labels == ("contour",) * 4 + ("dwell", "rapid", "contour")
    times, sample, speed, along, jerk = path_derivatives(path)
    inner = slice(2, -2)  # np.gradient is one-sided at the ends
    assert speed.max() <= LIMITS.max_speed * (1 + 1e-9)
    assert np.abs(along).max() <= LIMITS.max_acceleration * (1 + 1e-9)
    assert np.abs(jerk[inner]).max() <= LIMITS.max_jerk * 1.01
    # The limits are reached (the checks above could fail): the rapid cruises at max_speed.
    assert speed.max() >= LIMITS.max_speed * (1 - 1e-9)
    assert np.abs(along).max() >= LIMITS.max_acceleration * (1 - 1e-9)
    assert np.abs(jerk[inner]).max() >= LIMITS.max_jerk * 0.99
    # Numerically, the sampled velocity and acceleration are derivatives of the position.
    np.testing.assert_allclose(
        np.gradient(sample.position, times, axis=0)[inner], sample.velocity[inner], atol=2e-9
    )
    # Feeds: never above the programmed feed of the move being run.
    for index, feed in ((0, 8e-6), (1, 8e-6), (2, 8e-6), (3, 8e-6), (6, 3e-6)):
        on_move = sample.segment_index == index
        assert speed[on_move].max() <= feed * (1 + 1e-9)
    # The dwell holds still, the path starts and ends at rest.
    assert speed[sample.segment_index == 4].max() == 0.0
    assert speed[0] == 0.0 and np.hypot(*path.sample(path.end_time).velocity[0]) < 1e-18


def test_arc_speed_is_cut_by_the_centripetal_and_jerk_limits() -> None:
    for radius in (50e-9, 100e-9, 1e-6):
        start = point(radius, 0.0)
        full = [Move("arc", start, start, at(1), feed=10e-6, center=point(0, 0))]
        path = plan(full, LIMITS)
        _, sample, speed, along, jerk = path_derivatives(path, step=2e-6)
        expected = min(
            10e-6,
            math.sqrt(LIMITS.max_acceleration * radius),
            (LIMITS.max_jerk * radius**2) ** (1 / 3),
        )
        assert speed.max() == pytest.approx(expected, rel=1e-9)
        centripetal = speed**2 / radius
        assert centripetal.max() <= LIMITS.max_acceleration * (1 + 1e-9)
        assert np.abs(along).max() <= LIMITS.max_acceleration * (1 + 1e-9)
        # The reference stays on the circle (the planner changes time, not geometry).
        assert path.distance(sample.position).max() < 1e-15
    # At R = 100 nm the centripetal limit binds: v = sqrt(a R) = 3.16 um/s, not the feed.
    assert math.sqrt(LIMITS.max_acceleration * 100e-9) == pytest.approx(3.162e-6, rel=1e-3)


# ---------------------------------------------------------------- corners


def corner_program(deflection: float, feed: float = 8e-6) -> list[Move]:
    direction = (math.cos(deflection), math.sin(deflection))
    a, b = point(-10e-6, 0.0), point(0.0, 0.0)
    c = point(10e-6 * direction[0], 10e-6 * direction[1])
    return polyline([a, b, c], feed)


@pytest.mark.parametrize("degrees", [10.0, 45.0, 90.0, 135.0])
def test_corner_speed_follows_the_junction_deviation_rule(degrees: float) -> None:
    deflection = math.radians(degrees)
    tolerance = 2e-9
    limits = PlannerLimits(10e-6, 1e-4, 1e-2, contour_tolerance=tolerance)
    path = plan(corner_program(deflection), limits)
    corner_time = path.segment_times[1]
    before = path.sample(np.nextafter(corner_time, -np.inf))
    after = path.sample(corner_time)
    speed_in = float(np.hypot(*before.velocity[0]))
    speed_out = float(np.hypot(*after.velocity[0]))
    half = math.sin((math.pi - deflection) / 2)
    expected = min(8e-6, math.sqrt(1e-4 * tolerance * half / (1 - half)))
    assert speed_in == pytest.approx(expected, rel=1e-9)
    assert speed_out == pytest.approx(expected, rel=1e-9)
    # The velocity direction steps at the corner by 2 v sin(phi / 2): the honest price of an
    # exact geometry passed at speed.
    step = float(np.hypot(*(after.velocity[0] - before.velocity[0])))
    assert step == pytest.approx(2 * expected * math.sin(deflection / 2), rel=1e-6)
    # A looser tolerance passes faster, a zero tolerance stops.
    assert corner_speed(deflection, PlannerLimits(10e-6, 1e-4, 1e-2, 4 * tolerance)) > expected
    assert corner_speed(deflection, LIMITS) == 0.0


def test_exact_stop_square_never_leaves_the_geometry() -> None:
    h = 5e-6
    corners = [point(-h, -h), point(h, -h), point(h, h), point(-h, h), point(-h, -h)]
    path = plan(polyline(corners, feed=8e-6), LIMITS)
    _, sample, speed, _, _ = path_derivatives(path, step=1e-5)
    assert path.distance(sample.position).max() <= 1e-12
    # No overshoot: along each side the position never passes the side's end corner.
    for index in range(4):
        on_side = sample.segment_index == index
        start, end = np.array(corners[index]), np.array(corners[index + 1])
        along = (sample.position[on_side] - start) @ (end - start) / np.sum((end - start) ** 2)
        assert along.min() >= 0.0 and along.max() <= 1.0
        assert np.all(np.diff(along) >= 0.0)  # never backs up
    corner_speeds = np.hypot(*path.sample(path.segment_times).velocity.T)
    assert corner_speeds.max() < 1e-18  # m/s: at rest, up to rounding
    # Each 10 um side: S-curve to 8 um/s, cruise, S-curve to rest; time from the closed form.
    ramp = 8e-6 / 1e-4 + 1e-4 / 1e-2  # T(dv) with dv >= a^2 / j
    expected_side = 2 * ramp + (10e-6 - 2 * ramp_distance(0.0, 8e-6, 1e-4, 1e-2)) / 8e-6
    np.testing.assert_allclose(np.diff(path.segment_times), expected_side, rtol=1e-12)


def test_tangent_junctions_pass_at_full_speed() -> None:
    path = plan(mixed_program()[:4], LIMITS)
    speeds = np.hypot(*path.sample(path.segment_times[1:4]).velocity.T)
    assert speeds[0] == 0.0  # line -> line at 90 deg: a corner, stopped
    assert speeds[1] == pytest.approx(8e-6, rel=1e-12)  # line -> tangent arc at the feed
    # arc -> tangent line of the same speed limit: one run, one S-curve, so the stop at the end
    # of the last 50 nm begins on the arc; speed and acceleration run on across the junction.
    assert reachable_speed(0.0, 50e-9, 1e-4, 1e-2) < speeds[2] < 8e-6
    end_of_arc = path.segment_times[3]
    across = path.sample([np.nextafter(end_of_arc, -np.inf), end_of_arc])
    along = np.einsum("ij,ij->i", across.acceleration, across.tangent)
    assert along[0] < -0.1 * LIMITS.max_acceleration
    assert along[1] == pytest.approx(along[0], rel=1e-6)
    np.testing.assert_allclose(across.velocity[1], across.velocity[0], rtol=0, atol=1e-15)
    # A kink of just over TANGENT_ANGLE is a corner: it stops (contour_tolerance 0).
    kinked = plan(corner_program(2 * TANGENT_ANGLE), LIMITS)
    assert np.hypot(*kinked.sample(kinked.segment_times[1]).velocity[0]) == 0.0
    straight = plan(corner_program(0.5 * TANGENT_ANGLE), LIMITS)
    assert np.hypot(*straight.sample(straight.segment_times[1]).velocity[0]) == pytest.approx(
        8e-6, rel=1e-12
    )


def test_a_chain_of_short_tangent_moves_is_one_s_curve() -> None:
    """200 collinear 20 nm moves take as long as one 4 um move: no stair of per-move S-curves."""
    points = [point(-2e-6 + 20e-9 * i, 0.0) for i in range(201)]
    path = plan(polyline(points, feed=10e-6), LIMITS)
    single = plan(polyline([points[0], points[-1]], feed=10e-6), LIMITS)
    assert path.duration == pytest.approx(single.duration, rel=1e-9)
    ramp = 10e-6 / 1e-4 + 1e-4 / 1e-2
    expected = 2 * ramp + (4e-6 - 2 * ramp_distance(0.0, 10e-6, 1e-4, 1e-2)) / 10e-6
    assert single.duration == pytest.approx(expected, rel=1e-12)
    times = np.linspace(path.t0, path.end_time, 3001)
    np.testing.assert_allclose(
        path.sample(times).velocity, single.sample(times).velocity, rtol=0, atol=1e-15
    )
    # Each move of a chain that reached max_speed never goes above it.
    junction = np.hypot(*path.sample(path.segment_times).velocity.T)
    assert junction.max() == pytest.approx(10e-6, rel=1e-12)
    assert junction[0] == 0.0 and junction[-1] < 1e-18
    _, _, speed, along, jerk = path_derivatives(path, step=1e-5)
    assert np.abs(along).max() <= 1e-4 * (1 + 1e-9)
    assert np.abs(jerk[2:-2]).max() <= 1e-2 * 1.01


# ---------------------------------------------------------------- timed moves


def test_timed_moves_keep_their_times_and_bad_ones_are_named() -> None:
    a, b, c = point(0.0, 0.0), point(2e-6, 0.0), point(2e-6, 1e-6)
    csv = [
        Move("line", a, b, at(2, "pts.csv"), duration=1.0),
        Move("line", b, c, at(3, "pts.csv"), duration=0.5),
    ]
    path = plan(csv, LIMITS, t0=3.0)
    np.testing.assert_allclose(path.segment_times, [3.0, 4.0, 4.5], rtol=0, atol=1e-15)
    np.testing.assert_allclose(path.sample([3.0, 4.0, 4.5]).position, [a, b, c], atol=1e-18)
    _, _, speed, along, _ = path_derivatives(path, step=1e-5)
    assert np.abs(along).max() <= 1e-4 * (1 + 1e-9) and speed.max() <= 10e-6
    too_fast = [Move("line", a, b, at(2, "pts.csv"), duration=0.1)]  # 20 um/s > max_speed
    with pytest.raises(ProgramError, match=r"pts\.csv:2:1: timed move .* at least"):
        plan(too_fast, LIMITS)
    # 2 um in 0.25 s needs 8 um/s average: possible for the speed, not with a = 1e-5 m/s^2.
    gentle = PlannerLimits(10e-6, 1e-5, 1e-2, 0.0)
    with pytest.raises(ProgramError, match=r"pts\.csv:2:1: .*max_acceleration 1e-05"):
        plan([Move("line", a, b, at(2, "pts.csv"), duration=0.25)], gentle)


# ---------------------------------------------------------------- errors, serialisation, size


def test_bad_programs_and_limits_are_rejected() -> None:
    a, b, c = point(0, 0), point(1e-6, 0), point(1e-6, 1e-6)
    gap = [Move("line", a, b, at(1), feed=1e-6), Move("line", c, a, at(2), feed=1e-6)]
    with pytest.raises(ProgramError, match=r"test\.ngc:2:1: .*1000 nm away"):
        plan(gap, LIMITS)
    with pytest.raises(ProgramError, match=r"test\.ngc:1:1: feed rate"):
        plan([Move("line", a, b, at(1), feed=-1.0)], LIMITS)
    with pytest.raises(ProgramError, match="no move of non-zero length"):
        plan([Move("dwell", a, a, at(1), dwell_time=1.0)], LIMITS)
    with pytest.raises(ValueError, match="max_jerk must be finite and > 0"):
        PlannerLimits(1e-5, 1e-4, 0.0, 0.0)
    with pytest.raises(ValueError, match="contour_tolerance must be finite and >= 0"):
        PlannerLimits(1e-5, 1e-4, 1e-2, -1e-9)


def test_planned_paths_round_trip_through_json_exactly() -> None:
    path = plan(mixed_program(), LIMITS, t0=1.0 / 3.0)
    data = json.loads(json.dumps(path.to_dict()))
    assert data["segments"][0]["profile"] == PLANNED
    assert set(data["segments"][0]["plan"]) == {"entry_speed", "entry_acceleration", "pieces"}
    rebuilt = ContourPath.from_dict(data)
    assert rebuilt == path
    times = np.linspace(path.t0, path.end_time, 4001)
    one, two = path.sample(times), rebuilt.sample(times)
    np.testing.assert_array_equal(one.position, two.position)
    np.testing.assert_array_equal(one.velocity, two.velocity)
    np.testing.assert_array_equal(one.acceleration, two.acceleration)
    data["segments"][0]["plan"]["pieces"][0][0] *= 2.0
    with pytest.raises(ValueError, match=r"segment 0 \(line\): .*the plan (lasts|covers)"):
        ContourPath.from_dict(data)


def test_speed_plan_checks_its_pieces() -> None:
    with pytest.raises(ValueError, match="speed goes negative"):
        SpeedPlan(1e-6, ((1.0, -1e-5),))
    with pytest.raises(ValueError, match=r"piece 0: duration \(s\) must be > 0"):
        SpeedPlan(1e-6, ((0.0, 0.0),))
    with pytest.raises(ValueError, match="needs a SpeedPlan"):
        LineSegment((0.0, 0.0), (1e-6, 0.0), 1.0, "l", PLANNED)
    with pytest.raises(ValueError, match="a plan needs profile 'planned'"):
        LineSegment((0.0, 0.0), (1e-6, 0.0), 1.0, "l", plan=SpeedPlan(1e-6, ((1.0, 0.0),)))
    uniform_plan = SpeedPlan(1e-6, ((1.0, 0.0),))
    uniform = LineSegment((0.0, 0.0), (1e-6, 0.0), 1.0, "l", PLANNED, plan=uniform_plan)
    sample = ContourPath([uniform]).sample([0.0, 0.5, 1.0])
    np.testing.assert_allclose(sample.position[:, 0], [0.0, 0.5e-6, 1e-6], rtol=0, atol=1e-21)
    np.testing.assert_allclose(sample.velocity[:, 0], 1e-6, rtol=1e-15)


def test_a_10000_move_program_plans_quickly_and_within_limits() -> None:
    rng = np.random.default_rng(20261217)
    # A random walk of 10,000 short lines with every third junction tangent: corners and cruises.
    steps = rng.uniform(-100e-9, 100e-9, (10_000, 2))
    steps[2::3] = steps[1::3][: len(steps[2::3])] * 0.7
    points = [tuple(p) for p in CENTRE + np.vstack(([0.0, 0.0], np.cumsum(steps, axis=0)))]
    moves = polyline(points, feed=5e-6)
    limits = PlannerLimits(10e-6, 1e-4, 1e-2, contour_tolerance=1e-9)
    started = time.perf_counter()
    path = plan(moves, limits)
    elapsed = time.perf_counter() - started
    assert len(path.segments) == 10_000
    assert elapsed < 10.0, f"planning 10,000 moves took {elapsed:.2f} s"
    times = np.linspace(path.t0, path.end_time, 400_001)
    sample = path.sample(times)
    speed = np.hypot(sample.velocity[:, 0], sample.velocity[:, 1])
    along = np.einsum("ij,ij->i", sample.acceleration, sample.tangent)
    assert speed.max() <= 5e-6 * (1 + 1e-9)
    assert np.abs(along).max() <= 1e-4 * (1 + 1e-9)
    # Every sample lies on the line of its own segment, between its ends.
    ends = np.array(points)
    start, end = ends[sample.segment_index], ends[sample.segment_index + 1]
    chord = end - start
    offset = sample.position - start
    fraction = np.einsum("ij,ij->i", offset, chord) / np.einsum("ij,ij->i", chord, chord)
    cross = chord[:, 0] * offset[:, 1] - chord[:, 1] * offset[:, 0]
    off_line = np.abs(cross) / np.hypot(chord[:, 0], chord[:, 1])
    assert off_line.max() < 1e-15 and fraction.min() >= 0.0 and fraction.max() <= 1.0


def test_a_picometre_move_inside_a_long_run_plans() -> None:
    """Cutting a 40 um S-curve at a 1 pm move: rounding stays within the plan's tolerance."""
    a, b = point(-20e-6, -20e-6), point(0.0, -20e-6)
    c, d = point(1e-12, -20e-6), point(20e-6, -20e-6)
    path = plan(polyline([a, b, c, d], feed=10e-6), LIMITS)
    single = plan(polyline([a, d], feed=10e-6), LIMITS)
    assert path.duration == pytest.approx(single.duration, rel=1e-12)
    tiny = path.segments[1]
    assert tiny.length == pytest.approx(1e-12, rel=1e-3)
    assert tiny.duration == pytest.approx(1e-12 / 10e-6, rel=1e-6)  # crossed at max_speed


@pytest.mark.parametrize("seed", range(4))
def test_random_timed_moves_take_exactly_their_time(seed: int) -> None:
    """Random timed corners (stops): any time above the S-curve's minimum is kept exactly."""
    rng = np.random.default_rng(seed)
    corners = np.cumsum(rng.uniform(-2e-6, 2e-6, (30, 2)), axis=0) + CENTRE
    lengths = np.hypot(*np.diff(corners, axis=0).T)
    a, j, cap = LIMITS.max_acceleration, LIMITS.max_jerk, LIMITS.max_speed
    peaks = [peak_speed(0.0, 0.0, length, cap, a, j) for length in lengths]
    shortest = np.array(
        [2 * ramp_time(p, a, j) + (n - 2 * ramp_distance(0.0, p, a, j)) / p
         for p, n in zip(peaks, lengths)]
    )
    durations = shortest * rng.uniform(1.0001, 3.0, lengths.size)

    def program(times) -> list[Move]:
        return [
            Move("line", tuple(corners[i]), tuple(corners[i + 1]), at(i + 2, "t.csv"),
                 duration=float(times[i]))
            for i in range(lengths.size)
        ]

    path = plan(program(durations), LIMITS)
    np.testing.assert_allclose(np.diff(path.segment_times), durations, rtol=1e-12)
    _, _, speed, along, jerk = path_derivatives(path, step=5e-5)
    assert speed.max() <= cap * (1 + 1e-9)
    assert np.abs(along).max() <= a * (1 + 1e-9)
    assert np.abs(jerk[2:-2]).max() <= j * 1.01
    # 0.1 % under the minimum of move 7 (CSV line 9): refused, named.
    too_short = durations.copy()
    too_short[7] = shortest[7] * 0.999
    with pytest.raises(ProgramError, match=r"t\.csv:9:1: timed move"):
        plan(program(too_short), LIMITS)
