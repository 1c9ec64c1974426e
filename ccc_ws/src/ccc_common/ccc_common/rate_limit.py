# SPDX-License-Identifier: Apache-2.0
"""
A token bucket (ROS-free): at most ``rate`` events per second on average, ``burst`` at once.

The nodes handle parameter sets in the executor that runs their control loop: each accepted set
of a controller gain costs about 6 ms (validation with the stability bound, the law rebuilt, the
configuration published and logged), so 100 sets per second took 60 % of a core and starved the
1 kHz loop (issue #21: 968 -> 666 samples/s, a stale event). Beyond the stated rate a set is
refused at once, with the rate and when to retry, for the cost of a refusal.
"""

from __future__ import annotations

import time
from typing import Callable, Optional


class TokenBucket:
    """``take()`` is True while the rate allows one more event (``burst`` saved up at most)."""

    def __init__(
        self, rate: float, burst: float, clock: Callable[[], float] = time.monotonic
    ) -> None:
        if not (rate > 0 and burst >= 1):
            raise ValueError(f"a token bucket needs rate > 0 and burst >= 1, got {rate}, {burst}")
        self.rate, self.burst, self._clock = float(rate), float(burst), clock
        self._tokens = float(burst)
        self._at = clock()

    def _refill(self) -> float:
        now = self._clock()
        self._tokens = min(self.burst, self._tokens + (now - self._at) * self.rate)
        self._at = now
        return self._tokens

    def take(self) -> bool:
        if self._refill() >= 1.0:
            self._tokens -= 1.0
            return True
        return False

    def wait_s(self) -> float:
        """Seconds until the next event would be allowed (0 when it would be now)."""
        return max(0.0, (1.0 - self._refill()) / self.rate)

    def refusal(self, what: str) -> Optional[str]:
        """None when one more ``what`` is allowed now (and counted), else why not, in one line."""
        if self.take():
            return None
        return (
            f"too many {what}: at most {self.rate:g} per second (bursts of {self.burst:g}) so "
            f"that the control loop keeps its rate; nothing changed, retry in "
            f"{self.wait_s():.3f} s"
        )
