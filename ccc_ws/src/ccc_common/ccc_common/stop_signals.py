# SPDX-License-Identifier: Apache-2.0
"""
SIGINT and SIGTERM as a flag the main loop polls: a handler that takes no lock.

A handler that calls ``threading.Event.set()`` takes the event's lock. A second signal that
lands while the first handler holds it (Ctrl-C pressed twice; ``timeout -s INT``, which signals
the process and then its process group) runs the handler again on the same thread, which waits
for that lock forever: the launcher hung this way for 15 min, deaf to every further signal.
Appending to a list takes no lock. ROS-free.
"""

from __future__ import annotations

import signal
import time
from types import FrameType
from typing import Optional, Sequence

__all__ = ["StopSignals"]


class StopSignals:
    """Install handlers for ``signals``; ``received`` lists what arrived, in order."""

    def __init__(self, signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM)) -> None:
        self.received: list[int] = []
        for signum in signals:
            signal.signal(signum, self._on_signal)

    def _on_signal(self, signum: int, _frame: Optional[FrameType]) -> None:
        self.received.append(signum)  # atomic, lock-free: safe to re-enter

    def __bool__(self) -> bool:
        return bool(self.received)

    def wait(self, poll_s: float = 0.1) -> int:
        """Sleep until a signal arrived (checked every ``poll_s``); the first one's number."""
        while not self.received:
            time.sleep(poll_s)
        return self.received[0]
