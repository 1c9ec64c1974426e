# SPDX-License-Identifier: Apache-2.0
"""
Contour-error estimators against exact geometric distances computed by hand.

Every test displaces the actual position A from a reference point P on a path by ``e = P - A`` with
``|e|`` in {1, 10, 50, 100} nm over all directions (5 deg steps) and compares ``eps_n`` of each
estimator with the exact signed distance from A to the path (positive when the path lies left of
A). The circle is the paper's: 800 nm diameter (R = 400 nm).
"""

from __future__ import annotations

import numpy as np
import pytest

from ccc_controller.contour import (
    contour_error_circle,
    contour_error_curvature,
    contour_error_linear,
    ContourError,
    estimate_contour_error,
    ESTIMATORS,
)

NM = 1e-9
RADIUS = 400 * NM
ERROR_SIZES_NM = (1.0, 10.0, 50.0, 100.0)
DIRECTIONS = np.linspace(0.0, 2.0 * np.pi, 72, endpoint=False)


def _errors(size_nm: float, leading_shape: tuple[int, ...]) -> np.ndarray:
    """``e`` of length ``size_nm`` over all DIRECTIONS, shape ``leading_shape + (72, 2)``."""
    directions = np.stack((np.cos(DIRECTIONS), np.sin(DIRECTIONS)), axis=-1)
    return np.broadcast_to(size_nm * NM * directions, leading_shape + directions.shape)


def _left_normal(tangent: np.ndarray) -> np.ndarray:
    return np.stack((-tangent[..., 1], tangent[..., 0]), axis=-1)


# ---- straight line: every estimator is exact ---------------------------------------------------


@pytest.mark.parametrize("angle_deg", [0.0, 45.0, 117.0, -90.0])
@pytest.mark.parametrize("size_nm", ERROR_SIZES_NM)
def test_all_estimators_equal_point_to_line_distance_within_1e_9_nm(
    angle_deg: float, size_nm: float
) -> None:
    angle = np.radians(angle_deg)
    tangent = np.array([np.cos(angle), np.sin(angle)])
    reference = np.array([3.0e-6, -2.0e-6])
    error = _errors(size_nm, ())
    actual = reference - error
    # point-to-line: the component of (line point - A) along the line's left normal
    exact = (reference - actual) @ _left_normal(tangent)
    for method in ESTIMATORS:
        estimate = estimate_contour_error(method, error, tangent, 0.0)
        assert np.max(np.abs(estimate.signed - exact)) / NM < 1e-9, method
        # eq. (14): eps_vec = (I - t t^T) e
        projector = np.eye(2) - np.outer(tangent, tangent)
        assert np.max(np.abs(estimate.vector - error @ projector.T)) / NM < 1e-9, method


# ---- circle of radius 400 nm ----------------------------------------------------------------


def _circle_case(size_nm: float, turn: float) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """
    P at 64 points of the circle around the origin traversed left (turn=+1) or right (-1).

    Returns ``error (64, 72, 2)``, ``tangent (64, 1, 2)``, curvature and the exact signed distance
    ``sign(kappa) (|A - C| - R)`` (eq. 1; moving away from the centre of a left turn is moving
    right).
    """
    phase = np.linspace(0.0, 2.0 * np.pi, 64, endpoint=False)[:, np.newaxis]
    reference = RADIUS * np.stack((np.cos(phase), np.sin(phase)), axis=-1)
    tangent = turn * np.stack((-np.sin(phase), np.cos(phase)), axis=-1)
    error = _errors(size_nm, (64,))
    actual = reference - error
    exact = turn * (np.linalg.norm(actual, axis=-1) - RADIUS)
    return error, tangent, turn / RADIUS, exact


@pytest.mark.parametrize("turn", [1.0, -1.0])
@pytest.mark.parametrize("size_nm", ERROR_SIZES_NM)
def test_circle_estimate_is_exact_on_the_circle_within_1e_6_nm(
    size_nm: float, turn: float
) -> None:
    error, tangent, curvature, exact = _circle_case(size_nm, turn)
    estimate = contour_error_circle(error, tangent, curvature)
    assert np.max(np.abs(estimate.signed - exact)) / NM < 1e-6
    np.testing.assert_allclose(
        estimate.vector, estimate.signed[..., np.newaxis] * _left_normal(tangent), atol=1e-24
    )


@pytest.mark.parametrize("turn", [1.0, -1.0])
@pytest.mark.parametrize("size_nm", ERROR_SIZES_NM)
def test_linear_estimate_misses_kappa_et2_over_2_on_the_circle(
    size_nm: float, turn: float
) -> None:
    error, tangent, curvature, exact = _circle_case(size_nm, turn)
    along = np.sum(error * tangent, axis=-1)
    miss = exact - contour_error_linear(error, tangent).signed
    size = size_nm * NM
    # leading term kappa e_t^2 / 2, remainder third order (|kappa^2 e_t^2 e_n / 2| <= 0.19 |e|^3 /
    # R^2)
    assert np.max(np.abs(miss - 0.5 * curvature * along**2)) <= 0.21 * size**3 / RADIUS**2
    # worst case e_t = |e|: 0.00125 nm at 1 nm, 12.5 nm at 100 nm
    assert np.max(np.abs(miss)) / NM == pytest.approx(size_nm**2 / (2 * RADIUS / NM), rel=0.01)


@pytest.mark.parametrize("turn", [1.0, -1.0])
@pytest.mark.parametrize("size_nm", ERROR_SIZES_NM)
def test_curvature_estimate_error_is_third_order_on_the_circle(
    size_nm: float, turn: float
) -> None:
    error, tangent, curvature, exact = _circle_case(size_nm, turn)
    miss = np.max(np.abs(contour_error_curvature(error, tangent, curvature).signed - exact))
    # leading term -kappa^2 e_t^2 e_n / 2, at most |e|^3 / (3 sqrt(3) R^2) = 0.192 |e|^3 / R^2:
    # 1.2e-6 nm at 1 nm, 1.2e-3 nm at 10 nm, 1.29 nm at 100 nm (the fourth order adds 7 % there)
    size = size_nm * NM
    assert 0.18 * size**3 / RADIUS**2 <= miss <= 0.21 * size**3 / RADIUS**2


# ---- generic smooth path: ellipse with semi-axes 600 nm x 400 nm -------------------------------

SEMI_X = 600 * NM
SEMI_Y = 400 * NM


def _ellipse_point(parameter: np.ndarray) -> np.ndarray:
    return np.stack((SEMI_X * np.cos(parameter), SEMI_Y * np.sin(parameter)), axis=-1)


def _ellipse_derivative(parameter: np.ndarray) -> np.ndarray:
    return np.stack((-SEMI_X * np.sin(parameter), SEMI_Y * np.cos(parameter)), axis=-1)


def _exact_ellipse_distance(actual: np.ndarray, start: np.ndarray) -> np.ndarray:
    """
    Signed distance from A to the counter-clockwise ellipse.

    Brute-force scan of +-0.6 rad around P's parameter, then Newton on ``(X(u) - A) . X'(u) = 0``
    to machine precision.
    """
    window = start[..., np.newaxis] + np.linspace(-0.6, 0.6, 601)
    squared = np.sum((_ellipse_point(window) - actual[..., np.newaxis, :]) ** 2, axis=-1)
    parameter = np.take_along_axis(window, np.argmin(squared, axis=-1)[..., np.newaxis], axis=-1)[
        ..., 0
    ]
    for _ in range(8):
        offset = _ellipse_point(parameter) - actual
        first = _ellipse_derivative(parameter)
        second = -_ellipse_point(parameter)
        gradient = np.sum(offset * first, axis=-1)
        parameter = parameter - gradient / (
            np.sum(first * first, axis=-1) + np.sum(offset * second, axis=-1)
        )
    first = _ellipse_derivative(parameter)
    normal = _left_normal(first / np.linalg.norm(first, axis=-1, keepdims=True))
    return np.sum((_ellipse_point(parameter) - actual) * normal, axis=-1)


def _ellipse_misses() -> dict[tuple[str, float], float]:
    """Max |estimate - exact| (m) per (estimator, |e| nm) at 96 points of the ellipse."""
    parameter = np.linspace(0.0, 2.0 * np.pi, 96, endpoint=False)[:, np.newaxis]
    derivative = _ellipse_derivative(parameter)
    speed = np.linalg.norm(derivative, axis=-1)
    tangent = derivative / speed[..., np.newaxis]
    curvature = SEMI_X * SEMI_Y / speed**3
    misses = {}
    for size_nm in ERROR_SIZES_NM:
        error = _errors(size_nm, (96,))
        exact = _exact_ellipse_distance(
            _ellipse_point(parameter) - error, np.broadcast_to(parameter, error.shape[:-1])
        )
        for method in ESTIMATORS:
            estimate = estimate_contour_error(method, error, tangent, curvature).signed
            misses[(method, size_nm)] = float(np.max(np.abs(estimate - exact)))
    return misses


@pytest.fixture(scope="module")
def ellipse_misses() -> dict[tuple[str, float], float]:
    return _ellipse_misses()


def test_on_the_ellipse_the_linear_error_is_second_order(
    ellipse_misses: dict[tuple[str, float], float],
) -> None:
    max_curvature = SEMI_X / SEMI_Y**2  # tightest at the ends of the major axis: a / b^2
    for size_nm in ERROR_SIZES_NM:
        size = size_nm * NM
        # leading term kappa e_t^2 / 2 at the tightest point (R = 267 nm): 0.0019 nm at 1 nm, 18.7
        # nm at 100 nm
        assert ellipse_misses[("linear", size_nm)] == pytest.approx(
            0.5 * max_curvature * size**2, rel=0.02
        )


@pytest.mark.parametrize("method", ["circle", "curvature"])
def test_on_the_ellipse_the_curved_estimators_are_third_order(
    ellipse_misses: dict[tuple[str, float], float], method: str
) -> None:
    # measured: circle 1.25e-6 / 1.25e-3 / 0.158 / 1.29 nm, curvature 2.95e-6 / 2.97e-3 / 0.386 /
    # 3.22 nm
    bound_per_cubic_metre = {"circle": 1.5e12, "curvature": 3.5e12}[method]
    for size_nm in ERROR_SIZES_NM:
        assert ellipse_misses[(method, size_nm)] <= bound_per_cubic_metre * (size_nm * NM) ** 3
    # cubic: ten times the error, a thousand times the miss (1.0e3 .. 1.1e3 measured)
    for small, large in ((1.0, 10.0), (10.0, 100.0)):
        assert 900 <= ellipse_misses[(method, large)] / ellipse_misses[(method, small)] <= 1200
    # and an order of magnitude better than the linear estimate at 100 nm
    assert ellipse_misses[(method, 100.0)] < 0.2 * ellipse_misses[("linear", 100.0)]


# ---- 90 degree corner: a straight line entering a right-turning circle -------------------------
# Line y = 0 for x <= 0 (direction +x), then at Q = (0, 0) the half circle C + R (-cos phi, sin
# phi), phi in [0, pi], C = (R, 0): its tangent at Q is +y, so the path turns 90 deg left at Q and
# then right.

CORNER_CENTRE = np.array([RADIUS, 0.0])


def _exact_corner_distance(actual: np.ndarray) -> np.ndarray:
    """Signed distance to the line-plus-half-circle: the nearer of the two exact foot points."""
    line_foot = np.stack((np.minimum(actual[..., 0], 0.0), np.zeros(actual.shape[:-1])), axis=-1)
    line_offset = line_foot - actual
    line_distance = np.linalg.norm(line_offset, axis=-1)
    line_signed = np.sign(line_offset[..., 1]) * line_distance
    relative = actual - CORNER_CENTRE
    phase = np.clip(np.arctan2(relative[..., 1], -relative[..., 0]), 0.0, np.pi)
    arc_normal = np.stack((-np.cos(phase), np.sin(phase)), axis=-1)
    arc_offset = CORNER_CENTRE + RADIUS * arc_normal - actual
    arc_distance = np.linalg.norm(arc_offset, axis=-1)
    arc_signed = np.sign(np.sum(arc_offset * arc_normal, axis=-1)) * arc_distance
    return np.where(line_distance <= arc_distance, line_signed, arc_signed)


def _corner_case(
    size_nm: float, arc_length: np.ndarray, on_arc: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """
    P at arc length ``arc_length`` from Q (<= 0 on the line, >= 0 on the arc.

    Q itself belongs to the segment ``on_arc`` says); returns error, tangent, curvature and the
    exact signed distance.
    """
    phase = arc_length / RADIUS
    reference = np.where(
        on_arc[:, np.newaxis],
        CORNER_CENTRE + RADIUS * np.stack((-np.cos(phase), np.sin(phase)), axis=-1),
        np.stack((arc_length, np.zeros_like(arc_length)), axis=-1),
    )
    tangent = np.where(
        on_arc[:, np.newaxis], np.stack((np.sin(phase), np.cos(phase)), axis=-1), [1.0, 0.0]
    )
    curvature = np.where(on_arc, -1.0 / RADIUS, 0.0)
    error = _errors(size_nm, arc_length.shape)
    exact = _exact_corner_distance(reference[:, np.newaxis, :] - error)
    return error, tangent[:, np.newaxis, :], curvature[:, np.newaxis], exact


@pytest.mark.parametrize("size_nm", ERROR_SIZES_NM)
def test_at_the_corner_every_estimate_is_off_by_up_to_1_5_times_the_error(size_nm: float) -> None:
    size = size_nm * NM
    # P within 3 |e| of the corner on both sides; Q itself twice, with the line's and the arc's
    # tangent
    arc_length = np.concatenate(
        (np.linspace(-3.0 * size, 0.0, 61), np.linspace(0.0, 3.0 * size, 61))
    )
    on_arc = np.arange(arc_length.size) >= 61
    error, tangent, curvature, exact = _corner_case(size_nm, arc_length, on_arc)
    # measured worst signed errors: linear sqrt(2)|e| (P = Q with the arc's tangent, A behind Q
    # below the line: the line is nearest and the two normals differ by 90 deg); circle / curvature
    # 1.415 |e| at 1 nm growing to 1.47 / 1.48 |e| at 100 nm. |estimate| vs the unsigned distance:
    # up to |e|.
    bounds = {"linear": np.sqrt(2.0) * 1.0001, "circle": 1.49, "curvature": 1.49}
    # beyond 2 |e| from Q the smooth-path accuracy is back (linear: up to |e|^2 / 2R on the arc)
    far_bounds_nm = {
        "linear": 1.001 * size_nm**2 / 800.0,
        "circle": 1e-6,
        "curvature": 0.21 * size_nm**3 / 400.0**2,
    }
    far = np.abs(arc_length) >= 2.0 * size
    for method in ESTIMATORS:
        estimate = estimate_contour_error(method, error, tangent, curvature).signed
        worst = np.max(np.abs(estimate - exact)) / size
        assert 1.41 <= worst <= bounds[method], method
        assert np.max(np.abs(np.abs(estimate) - np.abs(exact))) <= size * (1 + 1e-9)
        assert np.max(np.abs(estimate - exact)[far]) / NM <= far_bounds_nm[method], method


# ---- API behaviour --------------------------------------------------------------------------


def test_circle_form_is_linear_at_zero_curvature_without_cancellation_at_tiny_curvature() -> None:
    tangent = np.array([0.6, 0.8])
    error = np.array([[30e-9, -70e-9], [1e-12, 2e-12]])
    linear = contour_error_linear(error, tangent).signed
    np.testing.assert_array_equal(contour_error_circle(error, tangent, 0.0).signed, linear)
    # a 1 km radius: the naive |A - C| - R loses every digit (R / |e| = 1e10); the form keeps them
    curvature = 1e-3
    along = error @ tangent
    expected = linear + 0.5 * curvature * along**2
    np.testing.assert_allclose(
        contour_error_circle(error, tangent, curvature).signed, expected, rtol=1e-12
    )


def test_estimates_broadcast_over_batches_and_return_the_vector_along_the_left_normal() -> None:
    rng = np.random.default_rng(1)
    angles = rng.uniform(0, 2 * np.pi, (5, 3))
    tangent = np.stack((np.cos(angles), np.sin(angles)), axis=-1)
    error = rng.normal(0, 50e-9, (5, 3, 2))
    curvature = rng.uniform(-1 / RADIUS, 1 / RADIUS, (5, 3))
    for method in ESTIMATORS:
        batched = estimate_contour_error(method, error, tangent, curvature)
        assert isinstance(batched, ContourError)
        assert batched.vector.shape == (5, 3, 2) and batched.signed.shape == (5, 3)
        single = estimate_contour_error(method, error[2, 1], tangent[2, 1], curvature[2, 1])
        assert single.signed.shape == () and single.vector.shape == (2,)
        np.testing.assert_array_equal(batched.signed[2, 1], single.signed)
        np.testing.assert_allclose(
            batched.vector, batched.signed[..., np.newaxis] * _left_normal(tangent), atol=1e-24
        )


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (("spline", [1e-9, 0.0], [1.0, 0.0], 0.0), "unknown contour-error estimator"),
        (("linear", [np.nan, 0.0], [1.0, 0.0], 0.0), "error contains NaN"),
        (("circle", [1e-9, 0.0], [np.inf, 0.0], 0.0), "tangent contains NaN"),
        (("circle", [1e-9, 0.0], [1.0, 0.0], np.nan), "curvature contains NaN"),
        (("circle", [1e-9, 0.0], [2e-6, 1e-6], 0.0), "unit vector"),
        (("linear", [1e-9, 0.0, 0.0], [1.0, 0.0], 0.0), r"shape \(\.\.\., 2\)"),
        (("curvature", np.zeros((3, 2)), [1.0, 0.0], np.zeros(4)), "do not broadcast"),
    ],
)
def test_bad_input_raises_value_error_saying_what_is_wrong(arguments: tuple, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        estimate_contour_error(*arguments)
