# SPDX-License-Identifier: Apache-2.0
"""
The card's sample clock waited for on a thread of its own: each wait sent as the last returns.

Over a network (an NI gRPC Device Server) a Wait For Next Sample Clock must reach the card
before its edge, or DAQmx reports the edge missed: a latched fault while the driver is active.
Sent by the control loop, the wait leaves whenever the loop gets round to it, after the
executor's wake-up, a diagnostics report, the command's round trip; traced at 200 Hz, those put
it after its edge now and then (docs/hardware.md). Here the next wait, with an HWTSP read,
leaves as soon as the previous wait is answered, so it reaches the card one round trip
after the previous edge whatever the loop does::

    sent_(k+1) = answered_k,   on time  <=>   t_rtt + t_dispatch < T                      [s]

(``T``: the period; the loop only takes the answers, :meth:`SampleClockChain.take`). A loop that
takes them late loses the samples of the edges in between (HWTSP has no buffer): ``take``
returns every answer since the last, oldest first, and the caller counts the older ones skipped.
Answers nobody takes pile up to ``depth``; then the chain pauses (the loop is not sampling: it
was deactivated, or stalled for ``depth`` periods), and the next ``take`` starts it again: its
first wait finds the clock ran on and the card reports the missed edges, as it should.

The calls are given as callables, so the chain knows no gRPC: ``wait()`` blocks until the edge
and returns the response or raises; ``read(previous)`` returns a future of the read, made once
the previous read is answered (HWTSP takes the sample of the latest edge not read yet, so a read
overtaking the one before would take its sample; a read that reached the card after its edge's
sample was taken waits for the next edge and answers with that one, so the caller matches reads
to edges by when they came back, not by the wait they were sent with:
``NidaqmxBackend._read_of_edge``); ``goes_on(error)``: an error after which the chain goes on
(DAQmx's "late" -209802: an edge was missed, the clock runs on). Any other error stops it until
the next ``take``: the caller sets the pace of the retries. ROS-free.
"""

from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass
import threading
import time
from typing import Any, Callable, Optional

__all__ = ["EdgeAnswer", "SampleClockChain", "chain_depth"]

#: How long the loop may leave the answers untaken before the chain pauses (s).
PAUSE_AFTER_S = 0.05


def chain_depth(control_rate_hz: float) -> int:
    """Answers kept for the loop before the chain pauses: ``PAUSE_AFTER_S`` of edges, >= 2."""
    return max(2, round(PAUSE_AFTER_S * control_rate_hz))


@dataclass
class EdgeAnswer:
    """One wait's outcome: its response (or the error it raised) and the read sent with it."""

    response: Any
    error: Optional[BaseException]
    read: Optional[Future]
    returned_ns: int  # monotonic time the answer reached this process


class SampleClockChain:
    """The waits (and reads) of the card's clock, kept in flight by one thread (module doc)."""

    def __init__(
        self,
        wait: Callable[[], Any],
        read: Callable[[Optional[Future]], Future],
        depth: int,
        goes_on: Callable[[BaseException], bool] = lambda error: False,
        name: str = "sample clock",
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        if depth < 1:
            raise ValueError(f"depth must be at least 1, got {depth}")
        self._wait = wait
        self._read = read
        self._goes_on = goes_on
        self.depth = depth
        self._clock_ns = clock_ns
        self._changed = threading.Condition()
        self._answers: list[EdgeAnswer] = []
        self._running = False  # sending waits (False: stopped, or failed at the last answer)
        self._generation = 0  # a stop forgets the call in flight: its answer is dropped
        self._in_flight = False
        self._closed = False
        #: Times the chain paused because the loop left ``depth`` answers untaken.
        self.pauses = 0
        # started now, before the loop: it inherits the caller's scheduling policy, and a thread
        # start in the loop costs 0.1-6 ms (traced)
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def take(self, timeout_s: float) -> list[EdgeAnswer]:
        """
        Every answer since the last take, oldest first; blocks until there is one.

        Starts the chain if it was stopped, paused or failed and nothing is left to take (a
        failed wait is retried only when the caller asks again: it sets the pace of retries).
        TimeoutError after ``timeout_s`` without an answer.
        """
        with self._changed:
            if self._closed:
                raise RuntimeError("the sample clock chain is closed")
            if not self._running and not self._answers:  # stopped, paused or failed: go on
                self._running = True
                self._changed.notify_all()
            deadline = time.monotonic() + timeout_s
            while not self._answers:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    raise TimeoutError(f"no sample clock answer within {timeout_s:g} s")
                self._changed.wait(remaining)
            taken, self._answers = self._answers, []
            self._changed.notify_all()  # a pause ends
            return taken

    def stop(self, settle_s: float = 0.0) -> None:
        """
        Send no more waits and forget the answers not taken (their reads cancelled).

        Waits up to ``settle_s`` for the wait in flight to come back, so the task has no second
        wait on it when the caller makes its own.
        """
        with self._changed:
            self._running = False
            self._generation += 1
            dropped, self._answers = self._answers, []
            self._changed.notify_all()
            deadline = time.monotonic() + settle_s
            while self._in_flight and time.monotonic() < deadline:
                self._changed.wait(max(0.0, deadline - time.monotonic()))
        for answer in dropped:
            if answer.read is not None:
                answer.read.cancel()

    def close(self, settle_s: float = 0.0) -> None:
        """Stop, and end the thread once its call in flight is back."""
        self.stop(settle_s)
        with self._changed:
            self._closed = True
            self._changed.notify_all()

    def _run(self) -> None:
        last_read: Optional[Future] = None
        while True:
            with self._changed:
                while not self._closed and (
                    not self._running or len(self._answers) >= self.depth
                ):
                    if self._running:  # the loop left `depth` answers: nobody is sampling
                        self.pauses += 1
                        self._running = False
                    self._changed.wait()
                if self._closed:
                    return
                generation = self._generation
                self._in_flight = True
            read: Optional[Future] = None
            error: Optional[BaseException] = None
            response: Any = None
            try:
                # sent with its wait, the read is answered right after the edge (a read sent
                # once the edge has passed costs the loop a round trip: at 200 Hz its commands
                # then came too late for the gains, and the controller's watchdog tripped)
                read = self._read(last_read)
                response = self._wait()
            except BaseException as exc:  # the caller raises it, in its own thread
                error = exc
            returned_ns = self._clock_ns()
            last_read = read
            with self._changed:
                self._in_flight = False
                if generation == self._generation and not self._closed:
                    self._answers.append(EdgeAnswer(response, error, read, returned_ns))
                    if error is not None and not self._goes_on(error):
                        self._running = False  # the caller decides; its next take retries
                elif read is not None:
                    read.cancel()
                self._changed.notify_all()
