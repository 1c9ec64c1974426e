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


def test_a_safe_hold_of_the_driver_suspends_it_and_the_way_back_is_not_blamed_on_the_gains():
    watchdog = DivergenceWatchdog(20e-6, 50, reacquire_samples=300)
    watchdog.driver_held("stale")
    # the stage sits at the safe value, far from the path, the command saturated: no judgement
    assert all(watchdog.update(output((10.0, 10.0), True, 35e-6), U_MIN, U_MAX) is None
               for _ in range(500))
    watchdog.driver_follows()
    # coming back from 35 um saturated at one limit for 200 samples: the hold's doing
    assert all(watchdog.update(output((10.0, 10.0), True, 35e-6), U_MIN, U_MAX) is None
               for _ in range(200))
    assert watchdog.update(output((1.0, 1.0), False, 1e-6), U_MIN, U_MAX) is None  # back
    assert not watchdog.reacquiring
    # from now on the usual rule: saturated with a large error trips after 50 samples
    reasons = [watchdog.update(output((10.0, 10.0), True, 35e-6), U_MIN, U_MAX) for _ in range(50)]
    assert reasons[-1].startswith("diverging")


def test_a_stage_that_does_not_come_back_after_a_hold_is_named_as_such():
    watchdog = DivergenceWatchdog(20e-6, 50, reacquire_samples=300)
    watchdog.driver_held("fault: emergency stop (~/stop)")
    watchdog.driver_follows()
    saturated = output((10.0, 10.0), True, 35e-6)
    reasons = [watchdog.update(saturated, U_MIN, U_MAX) for _ in range(300)]
    assert reasons[:-1] == [None] * 299
    assert reasons[-1].startswith("the stage did not come back within divergence_error")
    assert "fault: emergency stop (~/stop)" in reasons[-1]


def test_chattering_on_the_way_back_still_trips():
    watchdog = DivergenceWatchdog(20e-6, 50, reacquire_samples=3000)
    watchdog.driver_held("stale")
    watchdog.driver_follows()
    reasons = [watchdog.update(output((10.0 if i % 2 else 0.0, 0.0), True, 35e-6), U_MIN, U_MAX)
               for i in range(50)]
    assert reasons[-1].startswith("diverging") and "banging across 10 V" in reasons[-1]


def test_a_controller_started_beside_a_running_path_brings_the_stage_back_unblamed():
    """Restarted mid-path, the stage 25 um off at the safe value: judged as after a hold."""
    watchdog = DivergenceWatchdog(20e-6, 50, reacquire_samples=300)
    watchdog.reacquire("this controller started")
    far = output((10.0, 10.0), True, 25.4e-6)
    assert all(watchdog.update(far, U_MIN, U_MAX) is None for _ in range(200))
    assert watchdog.update(output((1.0, 1.0), False, 1e-6), U_MIN, U_MAX) is None  # on the path
    reasons = [watchdog.update(far, U_MIN, U_MAX) for _ in range(50)]  # then the usual rule
    assert reasons[-1].startswith("diverging") and not any(reasons[:-1])
    never_back = DivergenceWatchdog(20e-6, 50, reacquire_samples=300)
    never_back.reacquire("this controller started")
    reasons = [never_back.update(far, U_MIN, U_MAX) for _ in range(300)]
    assert reasons[:-1] == [None] * 299
    assert "in 300 samples after this controller started" in reasons[-1]


def test_a_controller_started_at_the_path_start_is_judged_from_its_first_sample():
    watchdog = DivergenceWatchdog(20e-6, 50, reacquire_samples=3000)
    watchdog.reacquire("this controller started")
    assert watchdog.update(output((0.0, 0.0), False, 1e-9), U_MIN, U_MAX) is None
    reasons = [watchdog.update(output((10.0, 5.0), True, 30e-6), U_MIN, U_MAX) for _ in range(50)]
    assert reasons[-1].startswith("diverging") and not any(reasons[:-1])
