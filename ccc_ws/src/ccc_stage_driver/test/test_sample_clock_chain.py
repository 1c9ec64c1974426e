# SPDX-License-Identifier: Apache-2.0
"""The sample clock chain: each wait sent as the last returns, the loop only takes the answers."""

from __future__ import annotations

from concurrent.futures import Future
import threading
import time

import pytest

from ccc_stage_driver.sample_clock_chain import chain_depth, SampleClockChain


class LateError(RuntimeError):
    """What the card says when a wait came after its edge (the chain goes on)."""


class FakeClock:
    """Edges the test makes; each wait blocks until the next one (or fails as told)."""

    def __init__(self) -> None:
        self.edges = threading.Semaphore(0)
        self.waits_sent = 0
        self.reads_sent = 0
        self.previous_reads: list[Future | None] = []
        self.fail_next: BaseException | None = None
        self.edge = 0
        self._lock = threading.Lock()

    def wait(self) -> int:
        with self._lock:
            self.waits_sent += 1
        if not self.edges.acquire(timeout=10.0):
            raise TimeoutError("the test made no edge")
        with self._lock:
            self.edge += 1
            error, self.fail_next = self.fail_next, None
        if error is not None:
            raise error
        return self.edge

    def read(self, previous: Future | None) -> Future:
        with self._lock:
            self.reads_sent += 1
            self.previous_reads.append(previous)
        future: Future = Future()
        future.set_result(("sample", self.reads_sent))
        return future


def wait_for(condition, what: str, timeout: float = 5.0) -> None:
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.001)


@pytest.fixture
def clock_and_chain():
    clock = FakeClock()
    chain = SampleClockChain(
        clock.wait, clock.read, depth=4, goes_on=lambda error: isinstance(error, LateError)
    )
    yield clock, chain
    chain.close()
    for _ in range(8):  # a wait still blocked in the fake returns
        clock.edges.release()


def test_each_wait_is_sent_when_the_last_returns_not_when_the_loop_takes(clock_and_chain):
    clock, chain = clock_and_chain
    assert clock.waits_sent == 0  # nothing before the first take: the clock is not waited on
    clock.edges.release()
    first = chain.take(5.0)
    assert [answer.response for answer in first] == [1]
    # the next wait is already at the card, before the loop asks for it
    wait_for(lambda: clock.waits_sent == 2, "the second wait")
    for edge in (2, 3, 4):
        clock.edges.release()
        wait_for(lambda: clock.waits_sent == edge + 1, f"the wait after edge {edge}")
    answers = chain.take(5.0)  # a loop three edges late finds all three, oldest first
    assert [answer.response for answer in answers] == [2, 3, 4]
    assert all(answer.error is None for answer in answers)
    assert [a.returned_ns for a in answers] == sorted(a.returned_ns for a in answers)
    # each read was made after the one before (HWTSP: a read overtaking takes its sample)
    assert clock.previous_reads[0] is None
    assert clock.previous_reads[1] is first[0].read
    assert clock.previous_reads[2] is answers[0].read


def test_answers_nobody_takes_pause_the_chain_at_its_depth_and_a_take_restarts_it(
    clock_and_chain,
):
    clock, chain = clock_and_chain
    clock.edges.release()
    chain.take(5.0)
    for _ in range(10):  # the loop stopped taking (deactivated, stalled)
        clock.edges.release()
    wait_for(lambda: chain.pauses == 1, "the pause")
    time.sleep(0.05)
    assert clock.waits_sent == 1 + 4  # depth answers, then no more waits
    answers = chain.take(5.0)
    assert len(answers) == 4
    chain.take(5.0)  # restarted: the next wait goes out (and the card says how late it is)
    assert clock.waits_sent >= 6


def test_a_late_wait_goes_on_any_other_error_stops_until_the_next_take(clock_and_chain):
    clock, chain = clock_and_chain
    clock.fail_next = LateError("-209802")
    clock.edges.release()
    (late,) = chain.take(5.0)
    assert isinstance(late.error, LateError)
    wait_for(lambda: clock.waits_sent == 2, "the wait after a late one")
    clock.fail_next = ConnectionError("UNAVAILABLE")
    clock.edges.release()
    (failed,) = chain.take(5.0)
    assert isinstance(failed.error, ConnectionError)
    time.sleep(0.05)
    assert clock.waits_sent == 2  # stopped: the caller paces the retries
    clock.edges.release()
    (retried,) = chain.take(5.0)
    assert retried.error is None and retried.response == 3  # the retry's own edge


def test_stop_forgets_the_answers_and_the_wait_in_flight(clock_and_chain):
    clock, chain = clock_and_chain
    clock.edges.release()
    chain.take(5.0)
    wait_for(lambda: clock.waits_sent == 2, "the wait in flight")
    chain.stop()
    clock.edges.release()  # the wait in flight comes back after the stop: dropped
    time.sleep(0.05)
    with pytest.raises(TimeoutError, match="no sample clock answer within 0.05 s"):
        chain.take(0.05)  # restarted: a new wait, no edge yet
    clock.edges.release()
    (answer,) = chain.take(5.0)
    assert answer.response == 3  # not the dropped edge 2


def test_close_ends_the_thread_and_refuses_takes():
    clock = FakeClock()
    chain = SampleClockChain(clock.wait, clock.read, depth=2)
    chain.close()
    chain._thread.join(2.0)
    assert not chain._thread.is_alive()
    with pytest.raises(RuntimeError, match="closed"):
        chain.take(1.0)


def test_the_depth_is_fifty_milliseconds_of_edges_and_never_below_two():
    assert chain_depth(100.0) == 5
    assert chain_depth(200.0) == 10
    assert chain_depth(10.0) == 2
    with pytest.raises(ValueError, match="depth must be at least 1"):
        SampleClockChain(lambda: None, lambda previous: Future(), depth=0)
