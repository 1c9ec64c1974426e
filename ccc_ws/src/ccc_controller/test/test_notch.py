# SPDX-License-Identifier: Apache-2.0
"""The notch biquad: gain at the centre, -3 dB edges, DC, the filter state and bad input."""

import math

import numpy as np
import pytest

from ccc_controller.notch import (
    frequency_response,
    IDENTITY,
    notch_coefficients,
    notch_damping,
    NotchFilter,
    NotchSpec,
    steady_state,
)


def _root(function, low, high):
    """Bisection to 1e-12 Hz (no scipy: the package does not depend on it)."""
    f_low = function(low)
    while high - low > 1e-12 * max(1.0, high):
        middle = 0.5 * (low + high)
        f_middle = function(middle)
        if (f_middle > 0) == (f_low > 0):
            low, f_low = middle, f_middle
        else:
            high = middle
    return 0.5 * (low + high)


CASES = [
    # f0 Hz, B Hz, depth, dt s
    (400.0, 100.0, 0.0, 1e-3),
    (400.0, 40.0, 0.1, 1e-3),
    (250.0, 60.0, 0.0, 1e-3),
    (200.0, 50.0, 0.0, 1e-3),
    (700.0, 120.0, 0.3, 1e-4),
]


def _edges(coefficients, f0, depth, dt):
    level = math.sqrt((1.0 + depth * depth) / 2.0)

    def gap(f):
        return abs(frequency_response(coefficients, f, dt)) - level

    return _root(gap, 1e-6, f0), _root(gap, f0, 0.5 / dt * (1 - 1e-9))


@pytest.mark.parametrize("f0, bandwidth, depth, dt", CASES)
def test_centre_gain_is_the_depth_and_dc_is_unity(f0, bandwidth, depth, dt):
    coefficients = notch_coefficients(f0, bandwidth, depth, dt)
    assert abs(abs(frequency_response(coefficients, f0, dt)) - depth) < 1e-9
    assert abs(abs(frequency_response(coefficients, 0.0, dt)) - 1.0) < 1e-12
    # unity at Nyquist too (z = -1): a notch, not a low-pass
    assert abs(abs(frequency_response(coefficients, 0.5 / dt, dt)) - 1.0) < 1e-9
    # centre is the minimum of the magnitude
    grid = np.linspace(1.0, 0.5 / dt - 1.0, 4001)
    gains = [abs(frequency_response(coefficients, f, dt)) for f in grid]
    assert min(gains) >= depth - 1e-9


@pytest.mark.parametrize("f0, bandwidth, depth, dt", CASES)
def test_bandwidth_is_the_exact_digital_half_power_width(f0, bandwidth, depth, dt):
    low, high = _edges(notch_coefficients(f0, bandwidth, depth, dt), f0, depth, dt)
    assert abs((high - low) - bandwidth) < 1e-6 * bandwidth


@pytest.mark.parametrize(
    "f0, bandwidth, dt", [(200.0, 50.0, 1e-3), (300.0, 60.0, 1e-3), (400.0, 100.0, 1e-4)]
)
def test_minus_3_db_points_at_f0_plus_minus_half_bandwidth(f0, bandwidth, dt):
    low, high = _edges(notch_coefficients(f0, bandwidth, 0.0, dt), f0, 0.0, dt)
    assert abs(low / (f0 - bandwidth / 2) - 1.0) < 0.02
    assert abs(high / (f0 + bandwidth / 2) - 1.0) < 0.02


def test_near_nyquist_edges_shift_down_by_the_warping_but_keep_the_width():
    # 400 Hz at 1 kHz: tan(theta_1) tan(theta_2) = tan(theta_0)^2 moves both edges ~10 Hz down
    low, high = _edges(notch_coefficients(400.0, 100.0, 0.0, 1e-3), 400.0, 0.0, 1e-3)
    assert 335.0 < low < 345.0 and 435.0 < high < 445.0
    assert abs(high - low - 100.0) < 1e-6


def test_damping_tends_to_half_the_relative_bandwidth_at_a_fast_rate():
    assert abs(notch_damping(400.0, 40.0, 1e-7) - 0.05) < 1e-6
    assert abs(notch_damping(400.0, 40.0, 1e-3) - 0.05) > 0.05  # the warping is not negligible


def test_filter_attenuates_a_sine_at_the_centre_to_the_depth():
    dt, f0, depth = 1e-3, 400.0, 0.1
    notch = NotchFilter(notch_coefficients(f0, 100.0, depth, dt))
    k = np.arange(20000)
    outputs = np.array([notch.step(x) for x in np.sin(2 * np.pi * f0 * dt * k)])
    steady = outputs[10000:]
    assert abs(np.sqrt(2.0 * np.mean(steady**2)) - depth) < 1e-6


def test_filter_step_response_settles_to_the_input_and_settle_holds_it():
    coefficients = notch_coefficients(400.0, 100.0, 0.0, 1e-3)
    notch = NotchFilter(coefficients)
    outputs = [notch.step(2.5) for _ in range(2000)]
    assert abs(outputs[-1] - 2.5) < 1e-12
    rested = NotchFilter(coefficients)
    rested.settle(-1.75)
    assert (rested.s1, rested.s2) == steady_state(coefficients, -1.75)
    outputs = [rested.step(-1.75) for _ in range(100)]
    assert max(abs(y + 1.75) for y in outputs) < 1e-14


def test_output_does_not_advance_the_state():
    notch = NotchFilter(notch_coefficients(300.0, 50.0, 0.2, 1e-3), (0.3, -0.2))
    first = notch.output(1.0)
    assert notch.output(1.0) == first and (notch.s1, notch.s2) == (0.3, -0.2)
    notch.commit(1.0, first)
    assert (notch.s1, notch.s2) != (0.3, -0.2)


def test_identity_passes_the_input_through():
    notch = NotchFilter(IDENTITY)
    assert [notch.step(x) for x in (1.0, -2.0, 3.5)] == [1.0, -2.0, 3.5]
    assert NotchSpec().coefficients(1e-3) == IDENTITY and not NotchSpec().active


@pytest.mark.parametrize(
    "args, words",
    [
        ((500.0, 50.0, 0.0, 1e-3), "Nyquist"),
        ((600.0, 50.0, 0.0, 1e-3), "Nyquist"),
        ((-10.0, 50.0, 0.0, 1e-3), "Nyquist"),
        ((400.0, 0.0, 0.0, 1e-3), "-3 dB"),
        ((400.0, 500.0, 0.0, 1e-3), "-3 dB"),
        ((400.0, 50.0, 1.0, 1e-3), "[0, 1)"),
        ((400.0, 50.0, -0.1, 1e-3), "[0, 1)"),
        ((400.0, 50.0, 0.0, 0.0), "dt"),
        ((float("nan"), 50.0, 0.0, 1e-3), "finite"),
        ((True, 50.0, 0.0, 1e-3), "finite"),
    ],
)
def test_bad_input_is_refused_with_the_reason(args, words):
    with pytest.raises(ValueError) as raised:
        notch_coefficients(*args)
    assert words in str(raised.value)
    assert NotchSpec(*args[:3]).problem(args[3]) is not None or args[0] == 0.0
