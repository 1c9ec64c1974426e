# SPDX-License-Identifier: Apache-2.0
"""
ccc_tools.analysis.

Exact contour/axial errors from measured positions, statistics, figure helpers.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from ccc_paths.path import ArcSegment, ContourPath, DwellSegment, LineSegment, SCORED_LABELS
from ccc_tools.analysis import (
    AFTER_END,
    align_run,
    ALL_SCORED,
    BEFORE_START,
    central_speed,
    choose_magnification,
    filtered_positions,
    magnified_trace,
    moving_average,
    nearest_on_path,
    PolylinePath,
    project_onto_polyline,
    segment_index,
    segment_metrics,
    segment_outline,
    SegmentIndex,
)

NM = 1e-9
RADIUS = 400 * NM
CENTER = (25e-6, 25e-6)
T0_NS = 50_000_000_000  # the path starts at t = 50 s
RATE_NS = 1_000_000  # 1 kHz


def line_then_circle() -> ContourPath:
    """
    A 45 deg line of 400 nm in 1 s ending on the circle's bottom point.

    Two CCW turns in 2 s.
    """
    end = (CENTER[0], CENTER[1] - RADIUS)
    start = (end[0] - RADIUS * math.cos(math.pi / 4), end[1] - RADIUS * math.sin(math.pi / 4))
    return ContourPath(
        [
            LineSegment(start, end, 1.0, "line"),
            ArcSegment(CENTER, RADIUS, -math.pi / 2, 4 * math.pi, 2.0, "circle"),
        ],
        t0=50.0,
    )


def stamps(first_ms: int, last_ms: int) -> np.ndarray:
    return T0_NS + np.arange(first_ms, last_ms + 1, dtype=np.int64) * RATE_NS


def test_projection_onto_a_polyline_finds_the_foot_on_the_nearest_segment() -> None:
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    points = np.array([[0.5, -0.2], [1.3, 0.4], [0.2, 1.1], [2.0, 2.0], [0.5, 0.6]])
    nearest, distance = project_onto_polyline(square, points)
    np.testing.assert_allclose(
        nearest, [[0.5, 0.0], [1.0, 0.4], [0.2, 1.0], [1.0, 1.0], [0.5, 1.0]], atol=1e-15
    )
    np.testing.assert_allclose(distance, [0.2, 0.3, 0.1, math.sqrt(2.0), 0.4], atol=1e-15)


def test_projection_merges_repeated_vertices_and_handles_a_single_point() -> None:
    dwell_then_line = np.array([[0, 0], [0, 0], [0, 0], [2, 0]], dtype=float)
    nearest, distance = project_onto_polyline(dwell_then_line, [[1.0, 0.5], [-1.0, 0.0]])
    np.testing.assert_allclose(nearest, [[1.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(distance, [0.5, 1.0])
    nearest, distance = project_onto_polyline([[1.0, 1.0]], [[4.0, 5.0]])
    np.testing.assert_allclose(nearest, [[1.0, 1.0]])
    np.testing.assert_allclose(distance, [5.0])


def test_projection_onto_a_finely_sampled_circle_matches_eq_1() -> None:
    angles = np.linspace(0.0, 2 * math.pi, 1001)
    circle = np.stack(
        [CENTER[0] + RADIUS * np.cos(angles), CENTER[1] + RADIUS * np.sin(angles)], axis=-1
    )
    rng = np.random.default_rng(3)
    phi = rng.uniform(0, 2 * math.pi, 500)
    radius = RADIUS + rng.uniform(-30, 30, 500) * NM
    points = np.stack(
        [CENTER[0] + radius * np.cos(phi), CENTER[1] + radius * np.sin(phi)], axis=-1
    )
    _, distance = project_onto_polyline(circle, points)
    # Chord sagitta of this polyline: (2 pi R / 1000)^2 / (8 R) = 2e-12 m.
    np.testing.assert_allclose(distance, np.abs(radius - RADIUS), atol=3e-12)


def test_contour_and_axial_errors_of_known_offsets_on_line_and_circle() -> None:
    path = line_then_circle()
    t_ns = stamps(-200, 3200)  # 0.2 s before the start, 0.2 s after the end
    t = t_ns / 1e9
    reference = path.sample(t).position
    labels = path.label_at(t)
    measured = reference.copy()
    normal = np.array([-math.sin(math.pi / 4), math.cos(math.pi / 4)])
    on_line = (t >= 50.0) & (labels == "line")
    measured[on_line] += 3 * NM * normal
    on_circle = (t <= 53.0) & (labels == "circle")
    tau = t[on_circle] - 51.0
    angle = -math.pi / 2 + 2 * math.pi * tau
    ripple = 4 * NM * np.sin(2 * math.pi * 5 * tau)
    measured[on_circle] = np.stack(
        [
            CENTER[0] + (RADIUS + ripple) * np.cos(angle),
            CENTER[1] + (RADIUS + ripple) * np.sin(angle),
        ],
        axis=-1,
    )
    measured[t > 53.0] += 80 * NM  # off the path after the end: must not be scored

    series = align_run(path, t_ns, measured)
    assert series.label[0] == BEFORE_START and series.label[-1] == AFTER_END
    np.testing.assert_allclose(series.t[[0, -1]], [-0.2, 3.2], atol=1e-12)
    np.testing.assert_allclose(series.contour_error[series.label == "line"], 3 * NM, atol=1e-14)
    np.testing.assert_allclose(
        series.contour_error[series.label == "circle"], np.abs(ripple), atol=1e-14
    )
    np.testing.assert_allclose(
        series.axial_error[series.label == "line"],
        np.tile(-3 * NM * normal, (1000, 1)),
        atol=1e-14,
    )

    metrics = {m.label: m for m in segment_metrics(series, ("line", "circle"))}
    assert metrics["line"].samples == 1000 and metrics["circle"].samples == 2001
    assert metrics[ALL_SCORED].samples == 3001
    assert metrics["line"].contour_max == pytest.approx(3 * NM, abs=1e-14)
    assert metrics["line"].axial_x_rms == pytest.approx(3 * NM * math.sqrt(0.5), abs=1e-14)
    assert metrics["circle"].contour_max == pytest.approx(np.max(np.abs(ripple)), abs=1e-14)
    assert metrics["circle"].contour_rms == pytest.approx(np.sqrt(np.mean(ripple**2)), abs=1e-14)
    radial_x = ripple * np.cos(angle)
    assert metrics["circle"].axial_x_max == pytest.approx(np.max(np.abs(radial_x)), abs=1e-14)
    assert metrics["circle"].axial_y_rms == pytest.approx(
        np.sqrt(np.mean((ripple * np.sin(angle)) ** 2)), abs=1e-14
    )
    everything = np.concatenate([np.full(1000, 3 * NM), np.abs(ripple)])
    assert metrics[ALL_SCORED].contour_rms == pytest.approx(
        np.sqrt(np.mean(everything**2)), abs=1e-14
    )
    assert math.isnan(metrics["line"].controller_max) and metrics["line"].controller_samples == 0


def test_commands_and_controller_errors_are_matched_by_identical_stamp() -> None:
    path = line_then_circle()
    t_ns = stamps(0, 99)
    measured = path.sample(t_ns / 1e9).position
    command_ns = t_ns[::2]  # every other sample answered
    commands = np.stack([np.arange(50) * 0.1, -np.arange(50) * 0.1], axis=-1)
    contour_ns = np.concatenate([t_ns[:10], t_ns[:1]])  # the first stamp republished
    eps_n = np.concatenate([np.arange(10) * NM, [-7 * NM]])
    series = align_run(
        path,
        t_ns[::-1],
        measured[::-1],
        command_stamps_ns=command_ns,
        commands=commands,
        contour_stamps_ns=contour_ns,
        contour_eps_n=eps_n,
    )
    np.testing.assert_array_equal(series.stamp_ns, t_ns)  # sorted by stamp
    np.testing.assert_allclose(series.command[::2], commands)
    assert np.all(np.isnan(series.command[1::2]))
    np.testing.assert_allclose(
        series.controller_eps_n[:10], np.concatenate([[-7 * NM], np.arange(1, 10) * NM])
    )
    assert np.all(np.isnan(series.controller_eps_n[10:]))
    metrics = segment_metrics(series, ("line",))[0]
    assert metrics.controller_samples == 10
    assert metrics.controller_max == pytest.approx(9 * NM)
    assert metrics.controller_rms == pytest.approx(
        math.sqrt((49 + sum(k * k for k in range(1, 10))) / 10) * NM
    )


def test_polyline_fallback_interpolates_in_time_and_measures_distance() -> None:
    times = np.array([10.0, 11.0, 12.0])
    polyline = PolylinePath(times, [[0.0, 0.0], [1e-6, 0.0], [1e-6, 1e-6]])
    np.testing.assert_allclose(
        polyline.sample([9.0, 10.5, 11.25, 13.0]).position,
        [[0, 0], [0.5e-6, 0], [1e-6, 0.25e-6], [1e-6, 1e-6]],
    )
    series = align_run(
        polyline, np.array([10_500_000_000, 11_500_000_000]), [[0.5e-6, 2e-9], [1.003e-6, 0.5e-6]]
    )
    np.testing.assert_allclose(series.contour_error, [2e-9, 3e-9], rtol=1e-9)
    assert list(series.label) == ["path", "path"]


def test_magnification_follows_the_1_2_5_series() -> None:
    assert choose_magnification(25 * NM, 800 * NM) == 5.0  # 0.25 * 800 / 25 = 8
    assert choose_magnification(1 * NM, 800 * NM) == 200.0  # limit 200
    assert choose_magnification(0.3 * NM, 800 * NM) == 500.0  # limit 666
    assert choose_magnification(300 * NM, 800 * NM) == 1.0
    assert choose_magnification(0.0, 800 * NM) == 1.0
    with pytest.raises(ValueError, match="max_error"):
        choose_magnification(math.nan, 1.0)


def test_magnified_trace_scales_the_offset_from_the_nearest_reference_point() -> None:
    reference = np.array([[0.0, 0.0], [1e-6, 0.0]])
    trace = magnified_trace(reference, [[0.3e-6, 2e-9], [0.7e-6, -1e-9]], 10.0)
    np.testing.assert_allclose(trace, [[0.3e-6, 20e-9], [0.7e-6, -10e-9]], atol=1e-18)
    with pytest.raises(ValueError, match="magnification"):
        magnified_trace(reference, [[0.0, 0.0]], 0.0)


def test_bad_input_is_rejected_with_a_reason() -> None:
    path = line_then_circle()
    with pytest.raises(ValueError, match="finite"):
        align_run(path, np.array([T0_NS]), [[math.nan, 0.0]])
    with pytest.raises(ValueError, match=r"shape \(N, 2\)"):
        align_run(path, np.array([T0_NS]), [1.0, 2.0])
    with pytest.raises(ValueError, match="integer nanoseconds"):
        align_run(path, np.array([50.0]), [[0.0, 0.0]])
    with pytest.raises(ValueError, match="no measured positions"):
        align_run(path, np.array([], dtype=np.int64), np.zeros((0, 2)))
    series = align_run(path, stamps(-5, -1), np.zeros((5, 2)) + CENTER)
    with pytest.raises(ValueError, match="no measured sample lies on a scored segment"):
        segment_metrics(series, ("line", "circle"))
    with pytest.raises(ValueError, match="decrease"):
        PolylinePath([2.0, 1.0], [[0.0, 0.0], [1.0, 0.0]])


def rounded_square(
    segments: int = 2000, side: float = 20e-6, corner: float = 1e-6, speed: float = 2e-6
) -> ContourPath:
    """
    A G-code-like square at (15, 15) um: each edge split into short lines, quarter-arc corners.

    (segments - 4) / 4 lines per edge and four CCW corner arcs of radius ``corner``, all labelled
    "contour", at ``speed`` m/s.
    """
    per_edge = (segments - 4) // 4
    straight = side - 2 * corner
    parts: list[LineSegment | ArcSegment] = []
    point = (15e-6 + corner, 15e-6)
    for dx, dy in ((1, 0), (0, 1), (-1, 0), (0, -1)):
        for i in range(per_edge):
            a = (point[0] + dx * straight * i / per_edge, point[1] + dy * straight * i / per_edge)
            b = (
                point[0] + dx * straight * (i + 1) / per_edge,
                point[1] + dy * straight * (i + 1) / per_edge,
            )
            parts.append(LineSegment(a, b, straight / per_edge / speed, "contour"))
        end = parts[-1].end_point
        center = (end[0] - dy * corner, end[1] + dx * corner)
        arc = ArcSegment(
            center,
            corner,
            math.atan2(end[1] - center[1], end[0] - center[0]),
            math.pi / 2,
            corner * math.pi / 2 / speed,
            "contour",
        )
        parts.append(arc)
        point = arc.end_point
    return ContourPath(parts, t0=50.0)


def mixed_path() -> ContourPath:
    """Lines, a CW partial arc, a dwell, a full CCW circle and a CCW partial arc over 2 pi."""
    a = (20e-6, 20e-6)
    b = (21e-6, 20e-6)
    cw = ArcSegment((21e-6, 19.5e-6), 0.5e-6, math.pi / 2, -math.pi, 1.0, "contour")
    c = cw.end_point
    full = ArcSegment((c[0], c[1] + 0.3e-6), 0.3e-6, -math.pi / 2, 2 * math.pi, 1.0, "contour")
    d = (c[0] - 1e-6, c[1])
    wide = ArcSegment((d[0], d[1] + 0.2e-6), 0.2e-6, -math.pi / 2, 1.5 * math.pi, 1.0, "scan")
    return ContourPath(
        [
            LineSegment(a, b, 1.0, "contour"),
            cw,
            DwellSegment(c, 0.2, "dwell"),
            full,
            LineSegment(c, d, 1.0, "rapid"),
            wide,
        ]
    )


def test_segment_index_gives_the_exact_distance_and_a_foot_on_the_segments() -> None:
    path = mixed_path()
    rng = np.random.default_rng(7)
    near = path.sample(rng.uniform(0.0, path.duration, 3000)).position
    points = np.concatenate(
        [
            near + rng.normal(0.0, 20 * NM, near.shape),
            near + rng.normal(0.0, 1e-6, near.shape),  # far: many candidates per point
            [cw_center := (21e-6, 19.5e-6)],  # the CW arc's centre: equidistant from it
        ]
    )
    for labels in (None, ["contour"], ["scan", "rapid", "dwell"]):
        foot, distance = nearest_on_path(path, points, labels)
        exact = path.distance(points, labels)
        np.testing.assert_allclose(distance, exact, rtol=0.0, atol=1e-18)
        gaps = points - foot
        np.testing.assert_allclose(np.hypot(gaps[:, 0], gaps[:, 1]), exact, atol=1e-18)
        # The foot lies on the chosen segments (distance 0 to rounding).
        assert np.max(path.distance(foot, labels)) < 1e-19
    cw_only = SegmentIndex([path.segments[1]])
    foot, distance, segment = cw_only.nearest([cw_center])
    assert distance[0] == pytest.approx(0.5e-6, abs=1e-18) and segment[0] == 0
    np.testing.assert_allclose(foot, [path.segments[1].start_point], atol=1e-18)
    assert segment_index(path, ["contour"]).distance(cw_center) == pytest.approx(
        0.1e-6, abs=1e-18
    )  # the full circle of radius 0.3 um centred 0.2 um below
    with pytest.raises(ValueError, match="no segment has a label"):
        segment_index(path, ["circle"])
    with pytest.raises(ValueError, match="at least one segment"):
        SegmentIndex([])


def test_many_segment_run_scores_the_exact_distances_fast() -> None:
    """2,000 segments, 60,000 samples: the known offsets back, to 1e-12 m, in well under 3 s."""
    path = rounded_square()
    assert len(path.segments) == 2000
    t_ns = T0_NS + np.floor(np.linspace(0.0, path.duration, 60_000) * 1e9).astype(np.int64)
    sample = path.sample(t_ns / 1e9)
    normal = np.stack((-sample.tangent[:, 1], sample.tangent[:, 0]), axis=-1)
    rng = np.random.default_rng(11)
    offset = rng.uniform(-8.0, 8.0, t_ns.size) * NM  # well inside the 1 um corner radius
    measured = sample.position + offset[:, None] * normal
    started = time.perf_counter()
    series = align_run(path, t_ns, measured)
    overall = segment_metrics(series, SCORED_LABELS)[-1]
    elapsed = time.perf_counter() - started
    # Independently: a point offset d along the normal of a line or an arc of radius 1 um >> |d|
    # is |d| from the path; and the slow reference, the loop over all 2,000 segments.
    assert overall.samples == 60_000
    assert overall.contour_max == pytest.approx(np.max(np.abs(offset)), abs=1e-12)
    assert overall.contour_rms == pytest.approx(np.sqrt(np.mean(offset**2)), abs=1e-12)
    np.testing.assert_allclose(series.contour_error, np.abs(offset), rtol=0.0, atol=1e-12)
    every = path.distance(measured[::20], SCORED_LABELS)
    np.testing.assert_allclose(series.contour_error[::20], every, rtol=0.0, atol=1e-18)
    assert elapsed < 3.0, f"scoring took {elapsed:.2f} s"


def test_moving_average_is_centred_and_keeps_lines() -> None:
    np.testing.assert_allclose(
        moving_average(np.array([0.0, 1.0, 4.0, 9.0, 16.0, 25.0]), 1),
        [0.0, 5 / 3, 14 / 3, 29 / 3, 50 / 3, 25.0],
    )
    ramp = np.stack((np.arange(20.0), -3.0 * np.arange(20.0)), axis=-1)
    np.testing.assert_allclose(moving_average(ramp, 4), ramp, atol=1e-12)  # zero phase: no lag
    with pytest.raises(ValueError, match="half"):
        moving_average(ramp, -1)


def test_filtered_position_keeps_an_offset_and_cuts_white_noise_by_sqrt_n() -> None:
    path = line_then_circle()
    t_ns = stamps(0, 2999)
    t = (t_ns - T0_NS) / 1e9
    reference = path.sample(t_ns / 1e9).position
    shifted = reference + np.array([2 * NM, -1 * NM])
    filtered, samples = filtered_positions(t, reference, shifted)
    assert samples == 9  # 9 ms at 1 kHz
    np.testing.assert_allclose(filtered, shifted, atol=1e-20)
    assert filtered_positions(t[::2], reference[::2], shifted[::2])[1] == 5  # 500 Hz: 4.5 -> 5
    noisy = reference + np.random.default_rng(5).normal(0.0, 1 * NM, reference.shape)
    series = align_run(path, t_ns, noisy)
    filtered, samples = filtered_positions(series.t, series.reference, series.measured)
    scored = np.isin(series.label, ("line", "circle"))
    _, filtered_error = nearest_on_path(path, filtered[scored], ["line", "circle"])
    raw_rms = np.sqrt(np.mean(series.contour_error[scored] ** 2))
    filtered_rms = np.sqrt(np.mean(filtered_error**2))
    assert raw_rms / NM == pytest.approx(1.0, abs=0.05)  # the normal component of 1 nm noise
    assert filtered_rms / raw_rms == pytest.approx(1 / math.sqrt(samples), rel=0.1)


def test_outline_traces_lines_and_arcs_exactly() -> None:
    arc = ArcSegment(CENTER, RADIUS, 0.3, -2.0, 1.0, "contour")
    points = segment_outline(arc)
    radius = np.hypot(points[:, 0] - CENTER[0], points[:, 1] - CENTER[1])
    np.testing.assert_allclose(radius, RADIUS, rtol=1e-12)
    np.testing.assert_allclose(points[[0, -1]], [arc.start_point, arc.end_point], atol=1e-18)
    assert points.shape[0] - 1 == math.ceil(2.0 / math.radians(0.5))
    line = LineSegment((0.0, 0.0), (1e-6, 2e-6), 1.0, "contour")
    np.testing.assert_array_equal(segment_outline(line), [[0.0, 0.0], [1e-6, 2e-6]])


def test_central_speed_of_uniform_motion() -> None:
    t = np.arange(50) * 1e-3
    positions = np.stack((3e-6 * t, 4e-6 * t), axis=-1)
    np.testing.assert_allclose(central_speed(t, positions, 4), 5e-6, rtol=1e-9)
