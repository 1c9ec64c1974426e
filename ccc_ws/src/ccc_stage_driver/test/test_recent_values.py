# SPDX-License-Identifier: Apache-2.0
"""RecentValues against a deque of the same stream: the same percentiles and max."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from ccc_stage_driver.recent_values import RecentValues


@pytest.mark.parametrize("count", [1, 7, 5000, 5001, 12345])
def test_the_newest_values_give_the_deques_percentiles(count):
    rng = np.random.default_rng(count)
    stream = rng.integers(-2_000, 3_000_000, count).tolist()
    recent, reference = RecentValues(5000), deque(maxlen=5000)
    for value in stream:
        recent.append(value)
        reference.append(value)
    assert len(recent) == len(reference) == min(count, 5000)
    expected = np.percentile(np.fromiter(reference, float), [50, 99, 99.9]).tolist()
    assert recent.percentiles([50, 99, 99.9]) == expected
    assert recent.largest() == max(reference)
    assert sorted(recent.values().tolist()) == sorted(float(v) for v in reference)


def test_an_empty_ring_is_falsy_and_a_size_below_one_is_refused():
    recent = RecentValues(3)
    assert not recent and len(recent) == 0
    recent.append(1.5)
    assert recent and recent.largest() == 1.5
    with pytest.raises(ValueError, match="at least 1"):
        RecentValues(0)
    with pytest.raises(ValueError):
        recent.values()[0] = 2.0  # read-only: a report cannot change what it reads
