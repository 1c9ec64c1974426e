# SPDX-License-Identifier: Apache-2.0
"""The command guard: refuse, clamp, stale ramp, recovery (ROS-free)."""

import math

import numpy as np
import pytest

from ccc_stage_driver.safety import (
    CommandGuard,
    GuardConfig,
    GuardState,
    SensorLimits,
    SensorMonitor,
)

DT = 1e-3


def guard(**kw) -> CommandGuard:
    kw.setdefault("slew_rate", 1e6)  # these tests are about refusal, clamping and ramps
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


def test_the_slew_limit_bounds_every_change_and_passes_slower_commands_bit_for_bit():
    g = CommandGuard(GuardConfig(slew_rate=100.0))
    outputs = []
    for k in range(30):
        g.offer((2.0, 0.0031415), k * DT)
        outputs.append(g.update(k * DT, DT))
    outputs = np.array(outputs)
    np.testing.assert_allclose(outputs[:5, 0], [0.1, 0.2, 0.3, 0.4, 0.5])
    assert np.max(np.abs(np.diff(outputs[:, 0]))) <= 0.1 + 1e-12
    assert outputs[-1, 0] == 2.0 and outputs[0, 1] == 0.0031415  # in reach: exactly as sent


def test_a_fault_latches_ramps_to_safe_refuses_commands_and_reset_resumes_without_a_step():
    g = guard(ramp_rate=20.0, safe_value=(0.0, 0.0))
    g.offer((3.0, 1.0), 0.0)
    g.update(0.0, DT)
    assert g.trip("position x out of the soft limits") and not g.trip("second reason")
    assert g.state is GuardState.FAULT and g.fault_reason == "position x out of the soft limits"
    outputs = [g.update(k * DT, DT) for k in range(1, 200)]
    assert np.max(np.abs(np.diff(outputs, axis=0))) <= 20.0 * DT + 1e-12
    assert g.at_safe_value()
    reason = g.offer((3.0, 1.0), 0.2)
    assert reason and "latched fault" in reason and "~/reset" in reason
    assert g.reset() is None and g.state is GuardState.RECOVERING
    assert g.reset() == "no fault is latched"
    resumed = []
    for k in range(100):
        g.offer((1.0, 0.5), 0.3 + k * DT)
        resumed.append(g.update(0.3 + k * DT, DT))
    assert np.max(np.abs(np.diff(resumed, axis=0))) <= 20.0 * DT + 1e-12
    assert g.state is GuardState.OK


def monitor(**kw) -> SensorMonitor:
    return SensorMonitor(SensorLimits(**kw))


def test_the_sensor_monitor_passes_a_moving_noisy_stage():
    m = monitor()
    rng = np.random.default_rng(0)
    for k in range(2000):
        xy = 25e-6 + 10e-6 * np.sin(2 * np.pi * k * DT) + rng.normal(0, 1e-9, 2)
        assert m.check(xy, (2.5, 2.5), DT) is None


@pytest.mark.parametrize(
    "readings, fragment",
    [
        ([(math.nan, 1e-6)], "not finite"),
        ([(60e-6, 1e-6)], "soft limits"),
        ([(1e-6, -5e-6)], "soft limits"),
        ([(1e-6, 1e-6), (40e-6, 1e-6)], "faster than the stage"),
    ],
)
def test_the_sensor_monitor_names_what_is_implausible(readings, fragment):
    m = monitor()
    results = [m.check(r, (1.0, 1.0), DT) for r in readings]
    assert results[-1] and fragment in results[-1]
    assert all(r is None for r in results[:-1])


def test_a_stuck_sensor_is_a_fault_only_while_the_output_moves():
    m = monitor(stuck_samples=50, stuck_output_change=0.5)
    for k in range(500):  # at rest, commands constant: identical readings are fine
        assert m.check((1e-6, 1e-6), (0.0, 0.0), DT) is None
    m.reset()
    results = [m.check((1e-6, 2e-6 + k * 1e-9), (0.02 * k, 0.0), DT) for k in range(60)]
    stuck = [r for r in results if r]
    assert stuck and "sensor x stuck" in stuck[0] and results.index(stuck[0]) == 50
