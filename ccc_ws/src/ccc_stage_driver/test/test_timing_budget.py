# SPDX-License-Identifier: Apache-2.0
"""The timing budget of a hardware-timed loop (ccc_stage_driver.timing_budget), without ROS."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ccc_stage_driver.timing_budget import (
    assess,
    EDGE_CREEP,
    EdgeEstimate,
    HIGH_QUANTILE,
    measure_round_trips,
    PROBE_GAP_PERIODS,
    RoundTrips,
    T_MARGIN_MIN_S,
    T_RESERVE_S,
    wake_early_ns,
)


def trips(call_s: float, n: int = 20, late: int = 0, probe_late: bool = True) -> RoundTrips:
    """``n`` round trips whose reads and writes all take ``call_s``."""
    return RoundTrips(
        wait_s=(0.001,) * n,
        read_s=(call_s,) * n,
        write_s=(call_s,) * n,
        late=(True,) * late + (False,) * (n - late),
        probe_late=probe_late,
    )


def test_the_model_with_its_numbers_one_after_the_other_and_pipelined() -> None:
    call = 1.0e-3  # 1 ms a call: gRPC on this machine
    margin = max(T_MARGIN_MIN_S, 0.25 * call)
    budget = assess(trips(call), 100.0)
    assert budget.wall_clock and not budget.pipelined
    # t_wake = t_write + t_call + t_margin; T_min = t_wake + t_read + T_reserve
    assert budget.wake_early_s == pytest.approx(call + call + margin)
    assert budget.min_period_s == pytest.approx(3 * call + margin + T_RESERVE_S)
    assert budget.max_rate_hz == pytest.approx(1.0 / (3.45e-3))
    assert budget.fits  # 100 Hz: 10 ms
    piped = assess(trips(call), 100.0, pipelined=True)
    # one round trip: t_wake = t_call + t_margin; T_min = t_wake + T_reserve
    assert piped.wake_early_s == pytest.approx(call + margin)
    assert piped.min_period_s == pytest.approx(call + margin + T_RESERVE_S)
    assert piped.max_rate_hz > 2.3 * budget.max_rate_hz  # 690 Hz instead of 290


def test_an_unfit_rate_is_refused_in_one_line_with_the_measured_cost_and_the_rate_that_fits():
    budget = assess(trips(1.7e-3), 1000.0, pipelined=True)  # 1.7 ms a call at 1 kHz
    assert budget.wall_clock and not budget.fits
    line = budget.refusal("the nidaqmx backend (NI gRPC Device Server 10.0.0.2:31763)")
    assert line and "\n" not in line
    assert "control_rate 1000 Hz cannot be held" in line and "10.0.0.2:31763" in line
    assert "one call 1.70 ms" in line
    # f_max = 1 / (1.7 + 0.425 + 0.2 ms) = 430 Hz, said as a rate one can type
    assert "at most 430 Hz" in line
    assert assess(trips(1.7e-3), 400.0, pipelined=True).refusal("x") is None


def test_the_cost_is_a_high_quantile_of_the_calls_so_one_stall_does_not_set_it() -> None:
    calls = (1e-3,) * 19 + (20e-3,)  # one 20 ms VM stall among 1 ms calls
    measured = RoundTrips((1e-3,) * 20, calls, calls, (False,) * 20, True)
    budget = assess(measured, 200.0, pipelined=True)
    assert HIGH_QUANTILE < 0.95 and budget.call_s == pytest.approx(1e-3)
    assert budget.fits


def test_a_virtual_clock_has_no_budget_and_the_driver_keeps_its_default_wake() -> None:
    budget = assess(trips(5e-3, probe_late=False), 1000.0)
    assert not budget.wall_clock and budget.fits and budget.refusal("x") is None
    assert budget.max_rate_hz == float("inf") and "virtual time" in budget.describe()
    assert wake_early_ns(budget, 300_000, 1e6) == 300_000
    assert wake_early_ns(None, 300_000, 1e6) == 300_000
    # late dry waits: a running clock, even if the probe said nothing
    assert assess(trips(5e-3, late=3, probe_late=False), 1000.0).wall_clock


def test_the_wake_up_is_the_measured_one_plus_half_the_slack_within_the_period() -> None:
    budget = assess(trips(1e-3), 100.0, pipelined=True)  # T_min 1.45 ms of 10 ms
    slack = 10e-3 - budget.min_period_s
    assert wake_early_ns(budget, 300_000, 1e7) == round((budget.wake_early_s + slack / 2) * 1e9)
    tight = assess(trips(1e-3), 1.0 / budget.min_period_s, pipelined=True)  # no slack
    assert wake_early_ns(tight, 300_000, budget.min_period_s * 1e9) == pytest.approx(
        budget.wake_early_s * 1e9, abs=1
    )
    slow = assess(trips(8e-3), 100.0, pipelined=True)  # longer than the period allows
    assert wake_early_ns(slow, 300_000, 1e7) == 9_000_000  # 90 % of 10 ms


def test_the_dry_round_trips_are_timed_call_by_call_and_the_probe_waits_after_a_gap() -> None:
    ticks = itertools.count()
    clock = lambda: next(ticks) * 1e-3  # noqa: E731 (every clock read 1 ms later)
    calls, slept = [], []
    lates = iter([True] + [False] * 5 + [True])  # the idle first wait, 5 rounds, the probe

    def wait() -> bool:
        calls.append("wait")
        return next(lates)

    measured = measure_round_trips(
        wait,
        lambda: calls.append("read"),
        lambda: calls.append("write"),
        0.01,
        rounds=5,
        clock=clock,
        sleep=slept.append,
    )
    assert calls == ["wait", "read", "write"] * 6 + ["wait", "read"]
    for durations in (measured.wait_s, measured.read_s, measured.write_s):
        assert durations == pytest.approx((1e-3,) * 5)
    assert measured.late == (False,) * 5 and measured.probe_late
    assert slept == [pytest.approx(PROBE_GAP_PERIODS * 0.01)]


def test_bad_input_is_refused() -> None:
    with pytest.raises(ValueError, match="at least one"):
        assess(RoundTrips((), (), (), (), False), 100.0)
    with pytest.raises(ValueError, match="positive rate"):
        assess(trips(1e-3), 0.0)


# ---- the edge estimate --------------------------------------------------------------------------

PERIOD_NS = 5_000_000  # 200 Hz


def returns(edges_ns, latencies_ns):
    """The returns of the waits for ``edges_ns``, each its edge plus its way back."""
    return [int(e + lat) for e, lat in zip(edges_ns, latencies_ns)]


def test_edge_estimate_follows_the_earliest_returns_not_the_last():
    """Returns 0.3-0.9 ms after their edges (as traced over gRPC): the edge within 0.45 ms."""
    rng = np.random.default_rng(0)
    edges = 1_000_000_000 + PERIOD_NS * np.arange(2000)
    latencies = rng.uniform(0.3e6, 0.9e6, edges.size)
    estimate = EdgeEstimate(PERIOD_NS)
    errors = []
    for edge, returned in zip(edges, returns(edges, latencies)):
        estimate.on_time(returned)
        errors.append(estimate.edge_ns - edge)
    errors = np.array(errors[20:])
    # the last return alone would put the edge 0.3-0.9 ms late; the estimate sits near the least
    assert 0.3e6 <= errors.min() and errors.max() <= 0.45e6, (errors.min(), errors.max())
    assert np.median(errors) <= 0.35e6
    assert estimate.next_edge_ns() == round(estimate.edge_ns + PERIOD_NS)


def test_one_stalled_answer_moves_the_next_deadline_by_one_percent_of_the_stall():
    estimate = EdgeEstimate(PERIOD_NS)
    for k in range(10):
        estimate.on_time(k * PERIOD_NS + 300_000)
    before = estimate.next_edge_ns()
    estimate.on_time(10 * PERIOD_NS + 300_000 + 3_000_000)  # answered 3 ms late
    assert estimate.next_edge_ns() - before == PERIOD_NS + round(EDGE_CREEP * 3_000_000)


@pytest.mark.parametrize("ppm", [-200.0, 200.0])
def test_edge_estimate_follows_a_card_clock_that_drifts(ppm):
    """A card's clock 200 ppm fast or slow: the estimate stays within 0.1 ms of the returns."""
    period = PERIOD_NS * (1 + ppm * 1e-6)
    edges = period * np.arange(20_000)  # 100 s
    estimate = EdgeEstimate(PERIOD_NS)
    for edge in edges:
        estimate.on_time(int(edge + 300_000))
    assert abs(estimate.edge_ns - (edges[-1] + 300_000)) < 100_000


def test_a_late_wait_skips_the_edges_that_passed():
    estimate = EdgeEstimate(PERIOD_NS)
    assert estimate.next_edge_ns() is None
    estimate.on_time(1_000_000)
    estimate.late(1_000_000 + 2 * PERIOD_NS + 1_000)  # two edges passed unwaited
    assert estimate.next_edge_ns() == 1_000_000 + 3 * PERIOD_NS
    estimate.reset()
    assert estimate.next_edge_ns() is None


def test_after_a_pause_the_estimate_resumes_at_the_next_edge():
    """A second without waits (a backend retry): the next return is that edge, not 200 behind."""
    estimate = EdgeEstimate(PERIOD_NS)
    for k in range(10):
        estimate.on_time(k * PERIOD_NS + 300_000)
    estimate.on_time(210 * PERIOD_NS + 300_000)
    assert estimate.next_edge_ns() == 211 * PERIOD_NS + 300_000
    # an answer 3/4 of a period late is still the next edge's
    estimate.on_time(211 * PERIOD_NS + 300_000 + 3_700_000)
    assert abs(estimate.next_edge_ns() - (212 * PERIOD_NS + 300_000)) < 0.02 * 3_700_000
