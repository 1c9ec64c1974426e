# SPDX-License-Identifier: Apache-2.0
"""stage/guard_state: encoded by the driver, decoded by the controller, bad text refused."""

import pytest

from ccc_common import guard_state


def test_round_trip_and_holding():
    text = guard_state.encode("fault", (0.5, 0.0), "emergency stop (~/stop)")
    decoded = guard_state.decode(text)
    assert decoded == guard_state.GuardState("fault", (0.5, 0.0), "emergency stop (~/stop)")
    assert decoded.holding and guard_state.decode(guard_state.encode("stale", (0, 0))).holding
    assert not guard_state.decode(guard_state.encode("recovering", (1, 2))).holding


@pytest.mark.parametrize("text, problem", [
    ("{", "not a stage guard state"),
    ('{"state": "sleepy", "output": [0, 0]}', "unknown guard state 'sleepy'"),
    ('{"state": "ok", "output": [NaN, 0]}', "is not finite"),
    ('{"state": "ok", "output": [0]}', "not a stage guard state"),
])
def test_bad_text_is_refused_naming_what_is_wrong(text, problem):
    with pytest.raises(ValueError, match=problem.replace("(", r"\(")):
        guard_state.decode(text)
