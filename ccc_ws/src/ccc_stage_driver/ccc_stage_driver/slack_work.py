# SPDX-License-Identifier: Apache-2.0
"""
Timed housekeeping put off into a real-time loop's slack (ROS-free).

The driver's 1 Hz report takes 0.5-1 ms here (percentiles of the last 5000 ticks, 30
key/values) and its 5 Hz graph check 0.1-0.4 ms. Run when their timers fire, they may start just
before a deadline and make that tick late: at 2 kHz that was 1 % of the ticks, the p99 (104 us
against 30 us without them, under a CPU hog at SCHED_FIFO 80). After the answer to the present
sample they have the rest of the period. The rules:

- while ticking, work waits; the answer to a sample runs all of it;
- without an answer, work that fell due at sample k runs at tick k + 2 (the tick after next);
- work still waiting when its timer fires again runs at once (a second without a tick reports);
- not ticking (lockstep, inactive), work runs at once.
"""

from __future__ import annotations

from typing import Callable

Work = Callable[[], None]


class SlackWork:
    """The work waiting for the slack, by the sample k current when it fell due."""

    def __init__(self) -> None:
        self._waiting: dict[Work, int] = {}

    def __bool__(self) -> bool:
        return bool(self._waiting)

    def offer(self, work: Work, k: int, ticking: bool) -> None:
        """A timer's ``work`` fell due at sample ``k``: wait for the slack, or run it now."""
        if not ticking or work in self._waiting:
            self._waiting.pop(work, None)
            work()
        else:
            self._waiting[work] = k

    def done(self, work: Work) -> None:
        """``work`` ran by another way (a report on a state change): it waits no more."""
        self._waiting.pop(work, None)

    def after_answer(self) -> None:
        """An answer came: the rest of the period is slack, run everything waiting."""
        self._run(lambda due_k: True)

    def at_tick(self, k: int) -> None:
        """Tick ``k`` was taken: run what fell due before the previous tick, unanswered since."""
        self._run(lambda due_k: k > due_k + 1)

    def _run(self, due: Callable[[int], bool]) -> None:
        for work, due_k in list(self._waiting.items()):
            if due(due_k) and self._waiting.pop(work, None) is not None:
                work()
