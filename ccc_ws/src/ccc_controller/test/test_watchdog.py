# SPDX-License-Identifier: Apache-2.0
"""The divergence watchdog, ROS-free."""

from types import SimpleNamespace

import numpy as np

from ccc_controller.watchdog import DivergenceWatchdog

U_MIN, U_MAX = (0.0, 0.0), (10.0, 10.0)


def output(command, saturated, error=1e-9):
    return SimpleNamespace(
        command=np.array(command, float),
        saturated=np.array(saturated),
        error=np.full(2, error),
        contour=SimpleNamespace(vector=np.zeros(2)),
    )


def test_a_stage_at_rest_against_the_lower_limit_never_trips():
    dog = DivergenceWatchdog(20e-6, 50)
    assert all(dog.update(output((0, 0), (True, True)), U_MIN, U_MAX) is None for _ in range(5000))


def test_banging_between_the_limits_trips_after_the_saturation_time():
    dog = DivergenceWatchdog(20e-6, 50)
    banging = [output((10 * (k % 2), 0), (True, True)) for k in range(60)]
    results = [dog.update(out, U_MIN, U_MAX) for out in banging]
    tripped = [k for k, r in enumerate(results) if r]
    assert tripped[0] == 49 and "banging across 10 V" in results[49]


def test_a_large_error_while_saturated_trips_and_an_unsaturated_sample_restarts_the_count():
    dog = DivergenceWatchdog(20e-6, 50)
    for _ in range(49):
        assert dog.update(output((10, 5), (True, False), error=30e-6), U_MIN, U_MAX) is None
    assert dog.update(output((9, 5), (False, False), error=30e-6), U_MIN, U_MAX) is None
    results = [dog.update(output((10, 5), (True, False), 30e-6), U_MIN, U_MAX) for _ in range(50)]
    assert results[-1] and "error up to 3e-05 m" in results[-1] and not any(results[:-1])
