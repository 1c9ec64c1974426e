# SPDX-License-Identifier: Apache-2.0
"""
``stage/guard_state``: the stage driver's command guard as its controller needs to know it.

Latched ``std_msgs/String`` JSON, sent when the guard changes state: ``{"state": "ok" | "stale" |
"recovering" | "fault", "output": [x, y] (V, the output at the change), "reason": str, "holds":
int}``, ``holds`` counting the holds so far (stale events and faults), so that a controller that
was not listening (paused, busy) while a hold began and ended still learns of it. While
the driver holds its output safe (``stale``: no command for its timeout; ``fault``: latched) the
stage does not follow the controller, so a saturated command then is not the gains' doing; at
``recovering`` the driver follows commands again, slewing from ``output``.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
import math

#: States in which the driver does not apply the controller's commands.
HOLDING = ("stale", "fault")
STATES = ("ok", "stale", "recovering", "fault")


@dataclass(frozen=True)
class GuardState:
    state: str
    output: tuple[float, float]
    reason: str = ""
    holds: int = 0

    @property
    def holding(self) -> bool:
        return self.state in HOLDING


def encode(state: str, output: tuple[float, float], reason: str = "", holds: int = 0) -> str:
    return json.dumps({"state": state, "output": [float(output[0]), float(output[1])],
                       "reason": reason, "holds": int(holds)})


def decode(text: str) -> GuardState:
    """The message's content; ValueError naming what is wrong."""
    try:
        document = json.loads(text)
        state, (x, y), reason = document["state"], document["output"], document.get("reason", "")
        x, y, holds = float(x), float(y), int(document.get("holds", 0))
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"not a stage guard state ({type(exc).__name__}: {exc})") from None
    if state not in STATES:
        raise ValueError(f"unknown guard state {state!r} (one of {', '.join(STATES)})")
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"guard output {[x, y]} V is not finite")
    return GuardState(state, (x, y), str(reason), holds)
