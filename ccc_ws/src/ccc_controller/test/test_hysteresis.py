# SPDX-License-Identifier: Apache-2.0
"""The Prandtl-Ishlinskii model and its closed-form inverse: exact inversion, slopes, bad input."""

import numpy as np
import pytest

from ccc_controller.hysteresis import (
    forward_model,
    inverse_model,
    inverse_parameters,
    pi_model_problem,
)

# the shipped stage's shape, in V of amplifier input and m/V: 6e-6 m/V in total
THRESHOLDS = np.array([0.0, 0.83, 1.67, 2.5, 3.33, 4.17])
WEIGHTS = np.array([3.6e-6, 0.5e-6, 0.5e-6, 0.5e-6, 0.45e-6, 0.45e-6])


def _random_model(rng):
    count = int(rng.integers(1, 9))
    thresholds = np.concatenate([[0.0], np.cumsum(rng.uniform(0.1, 1.0, count))])
    weights = np.concatenate([[rng.uniform(1e-6, 5e-6)], rng.uniform(-0.1e-6, 1e-6, count)])
    assert pi_model_problem(thresholds, weights) is None
    return thresholds, weights


@pytest.mark.parametrize("seed", range(8))
def test_forward_of_inverse_is_the_identity_on_random_trajectories(seed):
    rng = np.random.default_rng(seed)
    thresholds, weights = _random_model(rng)
    forward, inverse = forward_model(thresholds, weights), inverse_model(thresholds, weights)
    # a random walk with reversals of every size, up to tens of um
    trajectory = np.cumsum(rng.normal(0.0, 1e-6, 4000)) * rng.uniform(0.2, 5.0)
    scale = float(np.max(np.abs(trajectory)))
    worst = max(abs(forward.step(inverse.step(y)) - y) for y in trajectory)
    assert worst <= 1e-12 * scale


def test_inverse_from_a_consistent_rest_state_inverts_exactly():
    forward, inverse = forward_model(THRESHOLDS, WEIGHTS), inverse_model(THRESHOLDS, WEIGHTS)
    u0 = 3.0
    forward.settle(u0)
    inverse.settle(WEIGHTS.sum() * u0)
    t = np.arange(3000) * 1e-3
    trajectory = WEIGHTS.sum() * u0 + 8e-6 * np.sin(2 * np.pi * t) * np.exp(-t)
    worst = max(abs(forward.step(inverse.step(y)) - y) for y in trajectory)
    assert worst <= 1e-12 * 26e-6


def test_inverse_slopes_are_the_inverse_partial_sums():
    r_inv, w_inv = inverse_parameters(THRESHOLDS, WEIGHTS)
    partial = np.cumsum(WEIGHTS)
    # slope of the inverse after a reversal long enough to pass r'_j: 1 / S_j
    np.testing.assert_allclose(np.cumsum(w_inv), 1.0 / partial, rtol=1e-12)
    assert r_inv[0] == 0.0 and (np.diff(r_inv) > 0).all()
    # r'_1 = w_0 r_1: the position travelled on the reversible slope until the first play engages
    assert abs(r_inv[1] - WEIGHTS[0] * THRESHOLDS[1]) < 1e-20
    # a loop: the inverse of a 0 -> 30 um -> 0 move returns below its start (hysteresis inverted)
    inverse = inverse_model(THRESHOLDS, WEIGHTS)
    up = [inverse.step(y) for y in np.linspace(0.0, 30e-6, 301)]
    down = [inverse.step(y) for y in np.linspace(30e-6, 0.0, 301)]
    assert abs(up[-1] - 30e-6 * w_inv.sum() - sum(w_inv[1:] * -r_inv[1:])) < 1e-9
    assert down[-1] < up[0] - 0.1


@pytest.mark.parametrize(
    "thresholds, weights, words",
    [
        ([0.5, 1.0], [1e-6, 1e-6], "start at 0 V"),
        ([0.0, 1.0, 1.0], [1e-6, 1e-6, 1e-6], "ascend strictly"),
        ([0.0, 1.0], [1e-6], "equal length"),
        ([], [], "non-empty"),
        ([0.0, 1.0], [-1e-6, 3e-6], "w_0 > 0"),
        ([0.0, 1.0], [1e-6, -2e-6], "partial sum"),
        ([0.0, float("nan")], [1e-6, 1e-6], "finite"),
        ([0.0, "a"], [1e-6, 1e-6], "numbers"),
    ],
)
def test_bad_models_are_refused_with_the_reason(thresholds, weights, words):
    problem = pi_model_problem(thresholds, weights)
    assert problem is not None and words in problem
    with pytest.raises(ValueError, match="hysteresis"):
        inverse_parameters(thresholds, weights)
