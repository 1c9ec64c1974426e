# SPDX-License-Identifier: Apache-2.0
"""The token bucket bounding parameter sets: a burst, then the rate, with a reason beyond it."""

import pytest

from ccc_common.rate_limit import TokenBucket


class FakeClock:

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_a_burst_then_the_rate():
    clock = FakeClock()
    bucket = TokenBucket(20.0, 40.0, clock)
    assert [bucket.take() for _ in range(41)] == [True] * 40 + [False]
    clock.now += 0.5  # 10 more
    assert sum(bucket.take() for _ in range(100)) == 10
    clock.now += 100.0  # saved up to the burst only
    assert sum(bucket.take() for _ in range(100)) == 40


def test_the_refusal_says_the_rate_and_when_to_retry():
    clock = FakeClock()
    bucket = TokenBucket(20.0, 1.0, clock)
    assert bucket.refusal("parameter sets") is None
    assert bucket.refusal("parameter sets") == (
        "too many parameter sets: at most 20 per second (bursts of 1) so that the control loop "
        "keeps its rate; nothing changed, retry in 0.050 s"
    )


def test_nonsense_settings_are_refused():
    with pytest.raises(ValueError):
        TokenBucket(0.0, 1.0)
