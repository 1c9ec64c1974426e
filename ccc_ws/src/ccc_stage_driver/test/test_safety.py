# SPDX-License-Identifier: Apache-2.0
"""The command guard: refuse, clamp, stale ramp, recovery (ROS-free)."""

import math

import numpy as np
import pytest

from ccc_stage_driver.safety import CommandGuard, GuardConfig, GuardState

DT = 1e-3


def guard(**kw) -> CommandGuard:
    return CommandGuard(GuardConfig(**kw))


def test_accepted_commands_are_clamped_to_the_limits():
    g = guard()
    assert g.offer((10.4, -0.3), now=0.0) is None
    np.testing.assert_array_equal(g.update(0.0, DT), [10.0, 0.0])


@pytest.mark.parametrize(
    "command", [(math.nan, 1.0), (1.0, math.inf), (10.6, 1.0), (-0.6, 1.0), (50.0, 50.0)]
)
def test_non_finite_and_far_out_of_range_commands_are_refused_and_change_nothing(command):
    g = guard()
    g.offer((2.0, 3.0), 0.0)
    g.update(0.0, DT)
    reason = g.offer(command, 0.001)
    assert reason and ("finite" in reason or "outside" in reason)
    assert g.refused == 1
    np.testing.assert_array_equal(g.update(0.001, DT), [2.0, 3.0])


def test_stale_commands_ramp_to_the_safe_value_at_the_ramp_rate_then_recover_without_a_step():
    g = guard(timeout=0.05, ramp_rate=20.0, safe_value=(0.0, 0.0))
    g.offer((4.0, 2.0), 0.0)
    t, outputs = 0.0, []
    for _ in range(400):  # 0.4 s with no command
        t += DT
        outputs.append(g.update(t, DT))
    outputs = np.array(outputs)
    assert g.state is GuardState.STALE and g.stale_events == 1
    assert np.max(np.abs(np.diff(outputs, axis=0))) <= 20.0 * DT + 1e-12  # never steps
    np.testing.assert_allclose(outputs[-1], [0.0, 0.0])
    # held for the timeout, then 4 V at 20 V/s takes 0.2 s
    assert outputs[48, 0] == 4.0 and outputs[260, 0] == 0.0
    recovering = []
    for k in range(1, 200):  # commands resume, one per sample
        g.offer((1.0, 0.5), t + k * DT)
        recovering.append(g.update(t + k * DT, DT))
    assert g.state is GuardState.OK
    assert np.max(np.abs(np.diff(np.array(recovering), axis=0))) <= 20.0 * DT + 1e-12
    np.testing.assert_allclose(recovering[-1], [1.0, 0.5])


@pytest.mark.parametrize(
    "kw, fragment",
    [
        ({"u_min": (5.0, 0.0), "u_max": (4.0, 10.0)}, "crossed"),
        ({"timeout": 0.0}, "timeout"),
        ({"safe_value": (11.0, 0.0)}, "safe_value"),
        ({"ramp_rate": math.nan}, "finite"),
    ],
)
def test_invalid_guard_settings_are_rejected(kw, fragment):
    with pytest.raises(ValueError, match=fragment):
        GuardConfig(**kw)
