# SPDX-License-Identifier: Apache-2.0
"""Tests of ccc_paths.path: profiles, sampling, continuity, exact distance and serialisation."""

import json
import math

import numpy as np
import pytest

from ccc_paths.path import (
    ArcSegment,
    ContourPath,
    DwellSegment,
    LineSegment,
    profile_progress,
    SCORED_LABELS,
)
from ccc_paths.presets import build_preset

BIAS = np.array([25e-6, 25e-6])
RADIUS = 400e-9


def mixed_path(profile: str, t0: float = 0.5) -> ContourPath:
    """
    approach-like line, dwell, line, partial arc, full circles, dwell.

    Every segment kind and boundary.
    """
    start = tuple(BIAS - [300e-9, 100e-9])
    corner = tuple(BIAS)
    arc = ArcSegment(
        center=tuple(BIAS + [0.0, RADIUS]),
        radius=RADIUS,
        start_angle=-math.pi / 2,
        sweep=math.pi / 2,
        duration=0.7,
        label="arc",
        profile=profile,
    )
    circles = ArcSegment(
        center=tuple(BIAS + [0.0, RADIUS]),
        radius=RADIUS,
        start_angle=0.0,
        sweep=-3 * 2 * math.pi,
        duration=3.0,
        label="circle",
        profile=profile,
    )
    return ContourPath(
        [
            LineSegment(start, corner, 1.5, "line", profile=profile),
            DwellSegment(corner, 0.4, "hold"),
            arc,
            circles,
            DwellSegment(circles.end_point, 0.3, "settle"),
        ],
        t0,
    )


def interior_times(path: ContourPath, count: int, margin: float) -> np.ndarray:
    """Times at least `margin` s away from every segment boundary (derivatives jump there)."""
    boundaries = path.segment_times
    times = np.linspace(boundaries[0], boundaries[-1], count)
    distance_to_boundary = np.min(np.abs(times[:, None] - boundaries[None, :]), axis=1)
    return times[distance_to_boundary > margin]


def polyline_distance(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Brute force: distance from each point to the polyline through dense samples of the path."""
    start, end = vertices[:-1], vertices[1:]
    chord = end - start
    chord_sq = np.maximum(np.sum(chord**2, axis=1), 1e-300)
    result = np.empty(len(points))
    for first in range(0, len(points), 16):
        stop = first + 16
        block = points[first:stop, None, :]
        along = np.clip(np.sum((block - start) * chord, axis=2) / chord_sq, 0.0, 1.0)
        offset = block - (start + along[..., None] * chord)
        result[first:stop] = np.min(np.hypot(offset[..., 0], offset[..., 1]), axis=1)
    return result


def dense_vertices(path: ContourPath, labels: tuple[str, ...], count: int) -> np.ndarray:
    times = [
        np.linspace(a, b, count)
        for a, b, label in zip(path.segment_times[:-1], path.segment_times[1:], path.labels)
        if label in labels
    ]
    return path.sample(np.concatenate(times)).position


# ---------------------------------------------------------------- profiles


def test_constant_profile_is_identity() -> None:
    tau = np.linspace(0.0, 1.0, 11)
    s, ds, dds = profile_progress(tau, "constant")
    np.testing.assert_array_equal(s, tau)
    np.testing.assert_array_equal(ds, 1.0)
    np.testing.assert_array_equal(dds, 0.0)


@pytest.mark.parametrize("ramp", [0.05, 0.2, 0.5])
def test_smooth_profile_rest_to_rest_and_derivatives(ramp: float) -> None:
    tau = np.linspace(0.0, 1.0, 200001)
    s, ds, dds = profile_progress(tau, "smooth", ramp)
    assert s[0] == 0.0 and abs(s[-1] - 1.0) < 1e-15
    assert ds[0] == 0.0 and ds[-1] == 0.0 and dds[0] == 0.0 and dds[-1] == 0.0
    assert np.max(ds) == pytest.approx(1.0 / (1.0 - ramp), rel=1e-12)  # cruise speed V
    assert np.all(np.diff(s) >= 0.0)
    step = tau[1] - tau[0]
    np.testing.assert_allclose(np.gradient(s, step)[1:-1], ds[1:-1], atol=1e-8)
    np.testing.assert_allclose(np.gradient(ds, step)[1:-1], dds[1:-1], atol=1e-5 / ramp)
    # Continuity at the blend joints, where a mistake would show up as a jump.
    for joint in (ramp, 1.0 - ramp):
        left, right = profile_progress(np.array([joint - 1e-12, joint + 1e-12]), "smooth", ramp)[
            1:3
        ]
        assert abs(left[1] - left[0]) < 1e-9 and abs(right[1] - right[0]) < 1e-9


def test_smooth_profile_rejects_bad_ramp() -> None:
    with pytest.raises(ValueError, match="ramp_fraction"):
        profile_progress([0.5], "smooth", 0.6)
    with pytest.raises(ValueError, match="profile"):
        profile_progress([0.5], "trapezoid")  # type: ignore[arg-type]


# ---------------------------------------------------------------- sampling


def test_line_positions_match_closed_form() -> None:
    start, end = (1e-6, 2e-6), (1.3e-6, 1.6e-6)
    path = ContourPath([LineSegment(start, end, 2.0, "line")], t0=10.0)
    times = np.linspace(10.0, 12.0, 1001)
    sample = path.sample(times)
    expected = np.array(start) + np.outer((times - 10.0) / 2.0, np.subtract(end, start))
    assert np.max(np.abs(sample.position - expected)) < 1e-18
    np.testing.assert_allclose(
        sample.velocity, np.tile(np.subtract(end, start) / 2.0, (1001, 1)), rtol=0, atol=1e-20
    )
    np.testing.assert_array_equal(sample.acceleration, 0.0)
    np.testing.assert_allclose(sample.tangent, np.tile([0.6, -0.8], (1001, 1)), atol=1e-15)
    np.testing.assert_array_equal(sample.curvature, 0.0)


@pytest.mark.parametrize("sweep", [8 * math.pi, -1.3])
def test_arc_positions_and_curvature_match_closed_form(sweep: float) -> None:
    centre, start_angle = (25e-6, 25e-6), 0.7
    path = ContourPath([ArcSegment(centre, RADIUS, start_angle, sweep, 4.0, "circle")])
    times = np.linspace(0.0, 4.0, 2001)
    angle = start_angle + sweep * times / 4.0
    sample = path.sample(times)
    expected = np.array(centre) + RADIUS * np.stack((np.cos(angle), np.sin(angle)), axis=-1)
    assert np.max(np.abs(sample.position - expected)) < 1e-15
    np.testing.assert_allclose(sample.curvature, math.copysign(1.0, sweep) / RADIUS, rtol=1e-15)
    speed = np.hypot(sample.velocity[:, 0], sample.velocity[:, 1])
    np.testing.assert_allclose(speed, RADIUS * abs(sweep) / 4.0, rtol=1e-12)
    centripetal = np.hypot(sample.acceleration[:, 0], sample.acceleration[:, 1])
    np.testing.assert_allclose(centripetal, RADIUS * (sweep / 4.0) ** 2, rtol=1e-12)


@pytest.mark.parametrize("profile", ["constant", "smooth"])
def test_velocity_and_acceleration_are_derivatives(profile: str) -> None:
    path = mixed_path(profile)
    # s: balances rounding of 25 um positions (~3e-21 m / step) against truncation (step^2)
    step = 3e-6
    times = interior_times(path, 3001, margin=10 * step)
    sample = path.sample(times)
    position_rate = (path.sample(times + step).position - path.sample(times - step).position) / (
        2 * step
    )
    velocity_rate = (path.sample(times + step).velocity - path.sample(times - step).velocity) / (
        2 * step
    )
    speed_scale = np.max(np.abs(sample.velocity))  # ~ 2.5 um/s on the circles
    accel_scale = np.max(np.abs(sample.acceleration))
    assert speed_scale > 1e-6 and accel_scale > 1e-6
    assert np.max(np.abs(position_rate - sample.velocity)) < 1e-9 * speed_scale
    assert np.max(np.abs(velocity_rate - sample.acceleration)) < 1e-8 * accel_scale


@pytest.mark.parametrize("profile", ["constant", "smooth"])
def test_tangent_is_unit_and_along_velocity(profile: str) -> None:
    path = mixed_path(profile)
    sample = path.sample(interior_times(path, 2001, margin=1e-3))
    np.testing.assert_allclose(
        np.hypot(sample.tangent[:, 0], sample.tangent[:, 1]), 1.0, atol=1e-15
    )
    speed = np.hypot(sample.velocity[:, 0], sample.velocity[:, 1])
    moving = speed > 0.0
    assert np.count_nonzero(moving) > 1000
    along = np.sum(sample.tangent[moving] * sample.velocity[moving], axis=1)
    np.testing.assert_allclose(along, speed[moving], rtol=1e-12)


def test_smooth_profile_has_no_velocity_step_and_constant_one_does() -> None:
    delta = 1e-9  # s
    smooth, constant = mixed_path("smooth"), mixed_path("constant")
    boundaries = smooth.segment_times
    for boundary in boundaries:
        before, after = smooth.sample([boundary - delta, boundary + delta]).velocity
        assert np.max(np.abs(after - before)) < 1e-14  # m/s, i.e. 1e-5 nm/s
    # Constant: the line runs at 316 nm/s, then the dwell holds, the arc runs at 898 nm/s.
    line_speed = math.hypot(300e-9, 100e-9) / 1.5
    arc_speed = RADIUS * (math.pi / 2) / 0.7
    jumps = []
    for boundary in boundaries[1:3]:
        before, after = constant.sample([boundary - delta, boundary + delta]).velocity
        jumps.append(np.hypot(*(after - before)))
    assert jumps == pytest.approx([line_speed, arc_speed], rel=1e-9)


def test_circle_returns_to_its_start_after_each_turn() -> None:
    centre = (25e-6, 25e-6)
    path = ContourPath(
        [ArcSegment(centre, RADIUS, math.pi / 4, 4 * 2 * math.pi, 4.0, "circle")], t0=3.0
    )
    start = np.array(path.segments[0].start_point)
    positions = path.sample(3.0 + np.arange(5.0)).position
    assert np.max(np.abs(positions - start)) < 1e-17
    half_turn_away = np.max(np.abs(path.sample(3.5).position - start))
    assert half_turn_away == pytest.approx(2 * RADIUS * math.cos(math.pi / 4), rel=1e-12)


def test_holds_the_end_points_outside_the_path_times() -> None:
    path = mixed_path("constant", t0=2.0)
    sample = path.sample([-5.0, 1.999, path.end_time + 1e-3, 1e3])
    first, last = path.segments[0].start_point, path.segments[-1].end_point
    np.testing.assert_array_equal(sample.position, [first, first, last, last])
    np.testing.assert_array_equal(sample.velocity, 0.0)
    np.testing.assert_array_equal(sample.acceleration, 0.0)
    np.testing.assert_array_equal(sample.segment_index, [0, 0, 4, 4])
    assert list(path.label_at([-5.0, 1e3])) == ["line", "settle"]


def test_dwell_tangent_is_that_of_the_coming_move_or_the_previous_one() -> None:
    path = mixed_path("constant")
    hold_time, settle_time = path.segment_times[1] + 0.2, path.segment_times[4] + 0.1
    sample = path.sample([hold_time, settle_time])
    # "hold" precedes the arc starting at -90 deg CCW: tangent +x. "settle" is last: the CW
    # circle's exit tangent at angle 0 is -y.
    np.testing.assert_allclose(sample.tangent, [[1.0, 0.0], [0.0, -1.0]], atol=1e-15)
    np.testing.assert_array_equal(sample.velocity, 0.0)
    np.testing.assert_array_equal(sample.curvature, 0.0)


def test_times_labels_and_segment_index() -> None:
    path = mixed_path("constant", t0=0.5)
    np.testing.assert_allclose(path.segment_times, [0.5, 2.0, 2.4, 3.1, 6.1, 6.4], atol=1e-15)
    assert path.duration == pytest.approx(5.9, abs=1e-15)
    assert path.labels == ("line", "hold", "arc", "circle", "settle")
    times = [0.5, 1.99, 2.0, 2.5, 6.1, 6.4]
    np.testing.assert_array_equal(path.sample(times).segment_index, [0, 0, 1, 2, 4, 4])
    assert list(path.label_at(times)) == ["line", "line", "hold", "arc", "settle", "settle"]
    shifted = path.with_start_time(10.0)
    np.testing.assert_allclose(shifted.segment_times, path.segment_times + 9.5, atol=1e-14)
    np.testing.assert_array_equal(shifted.sample(12.0).position, path.sample(2.5).position)
    assert SCORED_LABELS == ("line", "circle", "contour", "scan")


def test_sampling_rejects_non_finite_times() -> None:
    with pytest.raises(ValueError, match="finite"):
        mixed_path("constant").sample([0.0, math.nan])


# ---------------------------------------------------------------- construction checks


def test_continuity_check_names_segment_and_gap() -> None:
    first = LineSegment((0.0, 0.0), (1e-6, 0.0), 1.0, "a")
    second = LineSegment((1e-6 + 2e-9, 0.0), (2e-6, 0.0), 1.0, "b")
    with pytest.raises(ValueError, match=r"segment 1 \('b'\) starts 2 nm away"):
        ContourPath([first, second])
    ContourPath([first, LineSegment((1e-6 + 5e-13, 0.0), (2e-6, 0.0), 1.0, "b")])  # within 1e-12 m


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: LineSegment((0.0, 0.0), (1e-6, math.nan), 1.0, "l"), "end.*finite"),
        (lambda: LineSegment((0.0, 0.0), (1e-6, 0.0), -1.0, "l"), "duration.*> 0"),
        (lambda: LineSegment((1e-6, 0.0), (1e-6, 0.0), 1.0, "l"), "coincide"),
        (
            lambda: LineSegment(
                (0.0, 0.0),
                (1e-6, 0.0),
                1.0,
                "l",
                profile="fast",  # type: ignore[arg-type]
            ),
            "profile",
        ),
        (lambda: LineSegment((0.0, 0.0), (1e-6, 0.0), 1.0, "l", "smooth", 0.0), "ramp_fraction"),
        (lambda: LineSegment((0.0,), (1e-6, 0.0), 1.0, "l"), "start.*pair"),
        (lambda: LineSegment((0.0, 0.0), (1e-6, 0.0), 1.0, ""), "label"),
        (lambda: ArcSegment((0.0, 0.0), 0.0, 0.0, 1.0, 1.0, "a"), "radius.*> 0"),
        (lambda: ArcSegment((0.0, 0.0), 1e-6, 0.0, 0.0, 1.0, "a"), "sweep"),
        (lambda: ArcSegment((0.0, 0.0), 1e-6, math.inf, 1.0, 1.0, "a"), "start_angle.*finite"),
        (lambda: DwellSegment((0.0, 0.0), 0.0, "d"), "duration.*> 0"),
        (lambda: ContourPath([]), "at least one segment"),
        (lambda: ContourPath([DwellSegment((0.0, 0.0), 1.0, "d")]), "line or arc"),
    ],
)
def test_bad_segments_are_rejected(make, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make()


# ---------------------------------------------------------------- distance

RNG_SEED = 20060718


def test_distance_to_lines_is_exact() -> None:
    rng = np.random.default_rng(RNG_SEED)
    path = ContourPath(
        [
            LineSegment((25e-6, 25e-6), (25.3e-6, 25.2e-6), 1.0, "line"),
            LineSegment((25.3e-6, 25.2e-6), (25.3e-6, 24.9e-6), 1.0, "down"),
        ]
    )
    points = np.array([25.15e-6, 25.0e-6]) + rng.uniform(-400e-9, 400e-9, (300, 2))
    exact = path.distance(points)
    brute = polyline_distance(points, path.sample(path.segment_times).position)
    np.testing.assert_allclose(exact, brute, rtol=0, atol=1e-20)
    only_first = path.distance(points, labels=["line"])
    assert np.all(only_first >= exact) and np.any(only_first > exact + 50e-9)


def test_distance_to_full_circles_is_exact() -> None:
    rng = np.random.default_rng(RNG_SEED + 1)
    centre = np.array([25e-6, 25e-6])
    path = ContourPath([ArcSegment(tuple(centre), RADIUS, 0.3, -4 * 2 * math.pi, 4.0, "circle")])
    points = np.vstack([centre + rng.uniform(-700e-9, 700e-9, (300, 2)), centre])
    exact = path.distance(points)
    # One turn is the whole geometry; 40001 chords leave a sagitta of R (2 pi / 40000)^2 / 8 =
    # 1.2e-15 m.
    brute = polyline_distance(points, path.sample(np.linspace(0.0, 1.0, 40001)).position)
    np.testing.assert_allclose(exact, brute, rtol=0, atol=3e-15)
    assert exact[-1] == pytest.approx(RADIUS, rel=1e-12)  # the centre is R from every point


@pytest.mark.parametrize(
    ("start_angle", "sweep"), [(0.2, 1.0), (2.0, -2.5), (-3.0, 5.0), (3.0, -5.9)]
)
def test_distance_to_partial_arcs_is_exact(start_angle: float, sweep: float) -> None:
    rng = np.random.default_rng(RNG_SEED + 2)
    centre = np.array([25e-6, 25e-6])
    path = ContourPath([ArcSegment(tuple(centre), RADIUS, start_angle, sweep, 1.0, "arc")])
    # Points all around, including behind the endpoints and near the centre, where the nearest
    # point switches between the radial projection and an endpoint.
    points = np.vstack(
        [centre + rng.uniform(-800e-9, 800e-9, (300, 2)), centre + rng.normal(0, 20e-9, (20, 2))]
    )
    exact = path.distance(points)
    # Chord sagitta with 40001 samples over |sweep| <= 5.9 rad: R (5.9 / 40000)^2 / 8 = 1.1e-15 m.
    brute = polyline_distance(points, path.sample(np.linspace(0.0, 1.0, 40001)).position)
    np.testing.assert_allclose(exact, brute, rtol=0, atol=3e-15)
    radial = np.abs(np.hypot(*(points - centre).T) - RADIUS)
    assert np.any(exact > radial + 5e-9)  # some points are really nearest to an endpoint
    # On the circle, mid-way across the gap the arc leaves: a chord 2 R sin(gap / 4) to either
    # endpoint.
    gap = 2 * math.pi - abs(sweep)
    mid_gap = start_angle - math.copysign(gap / 2, sweep)
    on_circle = centre + RADIUS * np.array([math.cos(mid_gap), math.sin(mid_gap)])
    assert path.distance(on_circle) == pytest.approx(2 * RADIUS * math.sin(gap / 4), rel=1e-9)


def test_distance_around_the_line_circle_corner_is_exact() -> None:
    rng = np.random.default_rng(RNG_SEED + 3)
    path = build_preset("line_circle")
    corner = np.array(path.segments[3].start_point)
    points = corner + rng.uniform(-300e-9, 300e-9, (300, 2))
    exact = path.distance(points, labels=SCORED_LABELS)
    brute = polyline_distance(points, dense_vertices(path, SCORED_LABELS, 40001))
    # 40001 samples over 4 turns: sagitta R (8 pi / 40000)^2 / 8 = 2e-14 m.
    np.testing.assert_allclose(exact, brute, rtol=0, atol=5e-14)
    # The unscored approach passes through the corner region only via the bias point, far away
    # here.
    assert np.all(path.distance(points) <= exact)


def test_distance_input_checks() -> None:
    path = mixed_path("constant")
    assert path.distance(np.zeros((3, 4, 2))).shape == (3, 4)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 2\)"):
        path.distance(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="finite"):
        path.distance([[math.nan, 0.0]])
    with pytest.raises(ValueError, match="no segment has a label"):
        path.distance([[0.0, 0.0]], labels=["nope"])


# ---------------------------------------------------------------- serialisation


def test_to_dict_from_dict_round_trip_through_json_is_exact() -> None:
    for profile in ("constant", "smooth"):
        path = mixed_path(profile, t0=1.0 / 3.0)
        data = json.loads(json.dumps(path.to_dict()))
        assert data["format"] == "ccc_path/1"
        assert [segment["kind"] for segment in data["segments"]] == [
            "line",
            "dwell",
            "arc",
            "arc",
            "dwell",
        ]
        rebuilt = ContourPath.from_dict(data)
        assert rebuilt == path
        times = np.linspace(0.0, 7.0, 501)
        np.testing.assert_array_equal(rebuilt.sample(times).position, path.sample(times).position)
    preset = build_preset("tangent_circle", t0=12.25)
    assert ContourPath.from_dict(json.loads(json.dumps(preset.to_dict()))) == preset
    with_metadata = {**preset.to_dict(), "t0_ns": 12_250_000_000, "preset": "tangent_circle"}
    assert ContourPath.from_dict(with_metadata) == preset


def _with(data: dict, index: int, **changes) -> dict:
    copy = json.loads(json.dumps(data))
    for key, value in changes.items():
        if value is None:
            del copy["segments"][index][key]
        else:
            copy["segments"][index][key] = value
    return copy


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: {**d, "format": "ccc_path/2"}, "'format'"),
        (lambda d: {k: v for k, v in d.items() if k != "t0"}, "'t0'"),
        (lambda d: {**d, "t0": "soon"}, "'t0' must be a real number"),
        (lambda d: {**d, "segments": "line"}, "'segments' must be a list"),
        (lambda d: _with(d, 2, kind="spline"), "segment 2: field 'kind'"),
        (lambda d: _with(d, 2, radius=None), r"segment 2 \(arc\): missing field.*radius"),
        (
            lambda d: _with(d, 2, radius="big"),
            r"segment 2 \(arc\): field 'radius' must be a real number",
        ),
        (lambda d: _with(d, 2, radius=-1e-7), r"segment 2 \(arc\): .*radius \(m\) must be > 0"),
        (
            lambda d: _with(d, 0, start=[1.0, 2.0, 3.0]),
            r"segment 0 \(line\): field 'start' must be a pair",
        ),
        (lambda d: _with(d, 0, colour="red"), r"segment 0 \(line\): unknown field.*colour"),
        (lambda d: _with(d, 1, profile="smooth"), r"segment 1 \(dwell\): field 'profile'"),
        (lambda d: _with(d, 0, profile="zigzag"), r"segment 0 \(line\): .*profile must be one of"),
        (lambda d: _with(d, 1, point=[0.0, 0.0]), r"segment 1 \('hold'\) starts .* nm away"),
    ],
)
def test_malformed_dicts_are_rejected(mutate, message: str) -> None:
    data = mixed_path("constant").to_dict()
    with pytest.raises(ValueError, match=message):
        ContourPath.from_dict(mutate(data))
