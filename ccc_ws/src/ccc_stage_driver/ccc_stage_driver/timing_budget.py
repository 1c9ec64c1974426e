# SPDX-License-Identifier: Apache-2.0
"""
The timing budget of a hardware-timed loop: whether the card's sample clock can be held.

On a card's sample clock (DAQmx hardware-timed single point) one control period holds, in order
(docs/hardware.md, "Timing model")::

    edge k ─► wait returns ─► read y_k ─► publish, command arrives ─► (sleep) ─► write u ─► wait
              (t_ret)         (t_read)     (t_reserve)                          (t_write)  (t_req)

The write and the wait's request must reach the card before edge k + 1, or the write goes out
one edge late and the wait reports a missed sample clock (a latched fault while active; with
the pipelined calls only when a sample was lost, :mod:`ccc_stage_driver.sample_clock_chain`). The
driver writes as soon as the command for sample k is there, and at the latest ``t_wake`` before
the next edge (counted from the wait's return, the driver's view of the edge). Calls made one
after the other (the local driver; gRPC on an emulator's virtual clock)::

    t_wake = t_write,hi + t_call,hi + t_margin
    T_min  = t_wake + t_read,hi + T_RESERVE_S                                    [s]

Pipelined (gRPC on a card's clock, :meth:`NidaqmxBackend.pipeline_calls`: the waits and reads
on their own thread, each wait sent as the last returns; the write in flight while the loop
takes the next edge, so a period holds one round trip of the write)::

    t_wake = t_call,hi + t_margin
    T_min  = t_wake + T_RESERVE_S                                                [s]

The wake-up counts from the wait's answer, which the driver sees half a round trip after the
edge, and the requests reach the card half a round trip after they leave: hence a whole
``t_call`` in ``t_wake``.

and ``f_max = 1 / T_min`` (Hz). ``t_call`` is one call's round trip, ``hi`` the HIGH_QUANTILE of
the measured calls, ``t_margin = max(T_MARGIN_MIN_S, MARGIN_FRACTION * t_call,hi)``.
``control_rate`` above ``f_max`` cannot be held and is refused at activation. Over gRPC each call
is a network round trip, so this is a hard limit of the transport; with the local driver the
calls take microseconds.

The figures come from a few dry round trips (wait, read, write the present output) the driver
makes while configuring (:func:`measure_round_trips`). A last probe waits after an idle gap of
PROBE_GAP_PERIODS periods: a card's clock ran on and reports the missed edge; an emulator on
virtual time (one edge per wait) does not, and no budget applies to it. ROS-free.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Callable, Optional, Sequence

import numpy as np

#: The measured round trips the budget rests on (the first, after the idle clock, is dropped).
DRY_ROUNDS = 20
#: Quantile of the measured calls taken as their cost (the jitter above it is the margin's).
HIGH_QUANTILE = 0.75
#: Least margin on top of the measured calls (s): the wake-up itself overshoots by ~60 us.
T_MARGIN_MIN_S = 200e-6
#: Margin as a fraction of a call's round trip: its jitter grows with it (load, network).
MARGIN_FRACTION = 0.25
#: Time left for publishing the sample and taking the command (s), each ~50-100 us of CPU.
T_RESERVE_S = 200e-6
#: The probe's idle gap (periods): a clock that runs on reports the edges it made meanwhile.
PROBE_GAP_PERIODS = 1.5


@dataclasses.dataclass(frozen=True)
class RoundTrips:
    """Durations (s) of the dry round trips: wait, read and write of each, and late waits."""

    wait_s: tuple[float, ...]
    read_s: tuple[float, ...]
    write_s: tuple[float, ...]
    late: tuple[bool, ...]
    probe_late: bool  # the wait after the idle gap reported missed edges: a running clock


@dataclasses.dataclass(frozen=True)
class TimingBudget:
    """What the measured calls allow at ``rate_hz`` (all times in s)."""

    rate_hz: float
    wall_clock: bool  # False: an emulator on virtual time (no edge waits for the loop)
    pipelined: bool  # the period's calls in flight together (one round trip)
    call_s: float  # t_call,hi, of the reads and writes
    read_s: float  # t_read,hi
    write_s: float  # t_write,hi
    wake_early_s: float  # t_wake
    min_period_s: float  # T_min
    late_waits: int

    @property
    def max_rate_hz(self) -> float:
        """f_max = 1 / T_min (Hz); unbounded on a virtual clock."""
        return float("inf") if not self.wall_clock else 1.0 / self.min_period_s

    @property
    def fits(self) -> bool:
        """The rate can be held (always on a virtual clock)."""
        return not self.wall_clock or self.rate_hz <= self.max_rate_hz

    def describe(self) -> str:
        """One line: the measured calls and what they allow."""
        calls = (
            f"one call {self.call_s * 1e3:.2f} ms (read {self.read_s * 1e3:.2f}, write "
            f"{self.write_s * 1e3:.2f})" + (", pipelined" if self.pipelined else "")
        )
        if not self.wall_clock:
            return f"{calls}; the sample clock runs on virtual time (no budget applies)"
        return (
            f"{calls}; a period needs {self.min_period_s * 1e3:.2f} ms (wake "
            f"{self.wake_early_s * 1e3:.2f} ms before the edge): up to "
            f"{self.max_rate_hz:.0f} Hz"
        )

    def refusal(self, where: str) -> Optional[str]:
        """None when the rate fits, else one line: the measured cost and the rate that fits."""
        if self.fits:
            return None
        return (
            f"control_rate {self.rate_hz:g} Hz cannot be held on {where}: {self.describe()} "
            f"({self.late_waits} of the dry waits were late); set control_rate to at most "
            f"{_round_down(self.max_rate_hz):g} Hz, or run the driver on the machine with the "
            'card (daq_grpc_address: "")'
        )


def _round_down(rate_hz: float) -> float:
    """A rate a user would type, at or below ``rate_hz``: 10 Hz steps (5 below 100 Hz)."""
    step = 10.0 if rate_hz >= 100.0 else 5.0
    return max(step, step * np.floor(rate_hz / step))


def measure_round_trips(
    wait: Callable[[], bool],
    read: Callable[[], object],
    write: Callable[[], None],
    period_s: float,
    rounds: int = DRY_ROUNDS,
    clock: Callable[[], float] = time.perf_counter,
    sleep: Callable[[float], None] = time.sleep,
) -> RoundTrips:
    """
    ``rounds + 1`` dry periods (wait, read, write), timed, then the probe; the first is dropped.

    The first wait finds the clock ran on while nobody waited, so it says nothing of the loop.
    The probe sleeps PROBE_GAP_PERIODS periods, then waits and reads once. Exceptions of the
    calls propagate.
    """
    waits, reads, writes, late = [], [], [], []
    for index in range(rounds + 1):
        started = clock()
        was_late = bool(wait())
        waited = clock()
        read()
        was_read = clock()
        write()
        written = clock()
        if index:
            waits.append(waited - started)
            reads.append(was_read - waited)
            writes.append(written - was_read)
            late.append(was_late)
    sleep(PROBE_GAP_PERIODS * period_s)
    probe_late = bool(wait())
    read()
    return RoundTrips(tuple(waits), tuple(reads), tuple(writes), tuple(late), probe_late)


def assess(trips: RoundTrips, rate_hz: float, pipelined: bool = False) -> TimingBudget:
    """
    The budget at ``rate_hz`` from measured round trips (module docstring for the model).

    ``pipelined``: the backend keeps the period's calls in flight together.
    """
    if not trips.wait_s or not rate_hz > 0.0:
        raise ValueError("assess needs at least one measured round trip and a positive rate")
    reads = np.asarray(trips.read_s, float)
    writes = np.asarray(trips.write_s, float)
    late = int(sum(trips.late))
    # a virtual clock makes an edge per wait and never reports one late; a card's clock runs
    # on, so the probe after the idle gap is late (and so is a loop too slow for it)
    wall_clock = trips.probe_late or late > 0
    read_hi = float(np.quantile(reads, HIGH_QUANTILE))
    write_hi = float(np.quantile(writes, HIGH_QUANTILE))
    call_hi = float(np.quantile(np.concatenate([reads, writes]), HIGH_QUANTILE))
    margin_s = max(T_MARGIN_MIN_S, MARGIN_FRACTION * call_hi)
    if pipelined:
        wake_early_s = call_hi + margin_s
        min_period_s = wake_early_s + T_RESERVE_S
    else:
        wake_early_s = write_hi + call_hi + margin_s
        min_period_s = wake_early_s + read_hi + T_RESERVE_S
    return TimingBudget(
        rate_hz=float(rate_hz),
        wall_clock=wall_clock,
        pipelined=bool(pipelined),
        call_s=call_hi,
        read_s=read_hi,
        write_s=write_hi,
        wake_early_s=wake_early_s,
        min_period_s=min_period_s,
        late_waits=late,
    )


def wake_early_ns(budget: Optional[TimingBudget], default_ns: int, period_ns: float) -> int:
    """
    How long before the next edge the driver writes at the latest (ns).

    ``t_wake + (T - T_min) / 2``: the period's slack beyond the budget is split between the
    command's round trip (before the write) and the transport's jitter (after it), since the
    measured calls say nothing of a stall of either. ``default_ns`` without a budget (not
    measured, or a virtual clock, where the calls say nothing of a card's edge). Never more than
    90 % of the period, so a wake-up always waits for an edge it can still make.
    """
    if budget is None or not budget.wall_clock:
        return int(default_ns)
    slack_s = max(0.0, period_ns / 1e9 - budget.min_period_s)
    return int(min(round((budget.wake_early_s + slack_s / 2.0) * 1e9), 0.9 * period_ns))


def summary(values: Sequence[float]) -> str:
    """``median/p90/max`` in ms, for logs and benchmarks."""
    array = np.asarray(values, float) * 1e3
    return (
        f"{np.median(array):.2f}/{np.quantile(array, HIGH_QUANTILE):.2f}/{array.max():.2f} ms"
    )


#: How far each on-time wait pulls the edge estimate toward its return (fraction of the excess):
#: enough to follow a card's clock that runs slower than this machine's (100 ppm is 0.5 us a
#: period at 200 Hz, followed once the estimate lags 50 us), little enough that one return
#: delayed by a stall moves it by 1 %.
EDGE_CREEP = 0.01


class EdgeEstimate:
    """
    When the card's sample clock edges happen, on this machine's monotonic clock (ns).

    A wait returns at its edge plus the answer's way back (half a round trip, and any stall of
    the transport or the scheduler: 0.3-0.9 ms over loopback gRPC with 0.7 ms of latency,
    traced), so one return is a late, noisy view of its edge, and a deadline counted from the
    last return starts late after every slow answer (traced at 200 Hz: a deadline 5.8 ms after
    the one before, and its wait missed the edge). The edges are periodic, so the estimate is
    the earliest return, carried one period per edge, crept toward the returns by EDGE_CREEP::

        n   = max(1, floor((r_k - e_(k-1)) / T + 1/4))
        e_k = min(e_(k-1) + n T, r_k)
        e_k = e_k + EDGE_CREEP (r_k - e_k)                                      [ns]

    ``r_k``: the return of the wait for edge k; ``T``: the period; ``n``: the edges since the
    last wait, 1 unless the loop paused (a backend retry, a ramp): a return up to 3/4 of a
    period late still counts as the next edge's. ROS-free.
    """

    def __init__(self, period_ns: float) -> None:
        self.period_ns = float(period_ns)
        self.edge_ns: Optional[float] = None  # the last edge waited for

    def reset(self) -> None:
        """Forget the edges: found again from the next waits (at activation)."""
        self.edge_ns = None

    def edges_since(self, returned_ns: int) -> int:
        """``n``: the edges since the last one waited for, by a return at ``returned_ns``."""
        if self.edge_ns is None:
            return 1
        return max(1, math.floor((returned_ns - self.edge_ns) / self.period_ns + 0.25))

    def on_time(self, returned_ns: int) -> None:
        """A wait returned at ``returned_ns``, on time: its edge is the next one."""
        if self.edge_ns is None:
            self.edge_ns = float(returned_ns)
            return
        edges = self.edges_since(returned_ns)
        edge = min(self.edge_ns + edges * self.period_ns, float(returned_ns))
        self.edge_ns = edge + EDGE_CREEP * (returned_ns - edge)

    def late(self, now_ns: int) -> None:
        """A wait that was late returned at ``now_ns``, at once, off the edges: those passed."""
        if self.edge_ns is not None and now_ns > self.edge_ns:
            self.edge_ns += self.period_ns * ((now_ns - self.edge_ns) // self.period_ns)

    def next_edge_ns(self) -> Optional[int]:
        """The edge after the last one waited for; None before any wait."""
        return None if self.edge_ns is None else round(self.edge_ns + self.period_ns)
