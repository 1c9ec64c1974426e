# SPDX-License-Identifier: Apache-2.0
"""
A fake NI gRPC Device Server: NI-DAQmx's gRPC service in front of the ccc_sim piezo stage.

It serves the ``nidaqmx_grpc.NiDAQmx`` service of the stubs the nidaqmx wheel ships
(``nidaqmx._stubs``), so the real ``nidaqmx`` library (``nidaqmx.Task`` with
``GrpcSessionOptions``, stream readers and writers) talks to it exactly as to NI's server on a
machine with a DAQ card. Only what :mod:`ccc_stage_driver.nidaqmx_backend` and the library need is
implemented (about 17 calls); everything else answers UNIMPLEMENTED.

The device is a PCIe-6363-like card ``Dev1`` (AI 0..31, AO 0..3, +/-10 V) wired as the paper's
rig: AO ``ao0``/``ao1`` drive the x/y amplifier inputs, i.e. the stage model's input u (V); AI
``ai0``/``ai1`` read the x/y capacitive-sensor conditioners, ``volts = position * scale + offset``
(default 0.2 V/um = 2e5 V/m, offset 0) of the stage model's measured position (m). The stage
model's DAC and ADC (16 bit, +/-10 V, ``ccc_sim/config/stage.yaml``) stand for the card's.

Two clocks (``clock``, ``--clock``):

``virtual`` (default): one control period per sample clock, so a run is deterministic and
independent of the gRPC cost (~0.4 ms per call):

* ``StartTask`` on the AI task (hardware-timed single point, rate from ``CfgSampClkTiming``)
  builds a fresh ``PiezoStage`` at that rate with the server's seed.
* Each ``WaitForNextSampleClock`` on the AI task is one sample clock edge: the first one is
  sample 0 (nothing moves); every later one advances the stage one period with the AO value held
  during that period, then the AI converts (one ``measure()``). At the edge the AO task (timed
  off ``/Dev1/ai/SampleClock``) latches the sample written since the previous edge; it is held
  from this edge to the next. A value written after sample k therefore drives the stage from
  sample k + 1 on, as on the card. An on-demand (untimed) AO write updates the output at once.
* ``ReadAnalogF64`` returns the sample of the current edge; reading it a second time waits for the
  next edge first (hardware-timed single point reads take the next sample).

``wall``: the sample clock runs on this machine's monotonic clock at the AI task's rate from its
start (edge n at ``t_start + n / rate``), as a card's does, whoever waits:

* the stage advances one period per edge with the AO value held over it, and the AI converts at
  every edge; a sample nobody read before the next edge is lost (HWTSP has no buffer);
* ``WaitForNextSampleClock`` returns at the next edge after the previous wait. When edges passed
  since then, the loop was late: the wait returns at once and reports them, as DAQmx does, with
  -209802 (one or two missed, -209803 three or more), or, with the task's real-time property
  "convert late errors to warnings" set (``SetRealTimeAttributeBool``, attribute 8942), with
  ``is_late`` and the warning +209802;
* an AO write is latched at the next edge after it arrives (the last write before an edge wins);
* ``ReadAnalogF64`` returns the latest edge's sample if it was not read yet, else waits for the
  next edge.

Every call can be given a transport latency (``call_latency_s`` + uniform jitter of
``call_jitter_s`` either side, ``--call-latency 0.7ms --call-jitter 0.2ms``): half of it before
the call reaches the card, half before the answer leaves, as on a network.

Fault injection, in-process (:meth:`FakeDaqServer.inject`, :meth:`FakeDaqServer.inject_late`,
:meth:`FakeDaqServer.inject_stall`: one call held on its way in) or from the command line
(``--fail-after N --error CODE``, ``--late-after N``). A DAQmx error goes
out as ni/grpc-device sends it (``ApiErrorAndDescriptionToStatus``): gRPC status UNKNOWN, the
details DAQmx's extended error info (the text, then ``Task Name:`` and ``Status Code:`` lines),
and the code in the trailing metadata ``ni-error: <code>``; nidaqmx's gRPC interpreter raises
``nidaqmx.errors.DaqError`` with that code and those details. Every AO write is recorded
(:attr:`FakeDaqServer.ao_writes`, ``--record-writes PATH``: one JSON line per write).

Run as a process (prints its bound address ``host:port`` as the first line, then serves until
SIGINT/SIGTERM)::

    python -m ccc_stage_driver.daqmx_fake_server --port 0 --seed 0 --record-writes /tmp/ao.jsonl

ROS-free; needs ``nidaqmx[grpc]`` (grpcio, protobuf).
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import os
from pathlib import Path
import random
import re
import signal
import sys
import threading
import time
from typing import Any, Callable, IO, Optional, Sequence

import grpc
from nidaqmx._stubs import nidaqmx_pb2, nidaqmx_pb2_grpc
from nidaqmx.error_codes import DAQmxErrors
import numpy as np

from ccc_common.stop_signals import StopSignals
from ccc_sim.model import default_stage_yaml, PiezoStage, StageParams
from ccc_stage_driver.nidaqmx_backend import started_thread_pool

# DAQmx constants as raw numbers on the wire (nidaqmx.constants / nidaqmx.error_codes)
HW_TIMED_SINGLE_POINT = 12522  # AcquisitionType.HW_TIMED_SINGLE_POINT
VOLTS = 10348  # VoltageUnits.VOLTS
ERROR_INVALID_TASK = DAQmxErrors.INVALID_TASK.value  # -200088
ERROR_DUPLICATE_TASK = DAQmxErrors.DUPLICATE_TASK.value
ERROR_INVALID_DEVICE_ID = DAQmxErrors.INVALID_DEVICE_ID.value
ERROR_PHYSICAL_CHAN_DOES_NOT_EXIST = DAQmxErrors.PHYSICAL_CHAN_DOES_NOT_EXIST.value
ERROR_INVALID_ATTRIBUTE_VALUE = DAQmxErrors.INVALID_ATTRIBUTE_VALUE.value
ERROR_VOLTAGE_OUTSIDE_RANGE = DAQmxErrors.SUPPLIED_VOLTAGE_DATA_OUTSIDE_SPECIFIED_RANGE.value
ERROR_WRITE_NOT_RUNNING = DAQmxErrors.CANNOT_WRITE_WHEN_AUTO_START_FALSE_AND_TASK_NOT_RUNNING.value
ERROR_MISSED_SAMPLE_CLOCK = DAQmxErrors.WAIT_FOR_NEXT_SAMP_CLK_DETECTED_MISSED_SAMP_CLK.value
ERROR_MISSED_3_SAMPLE_CLOCKS = (
    DAQmxErrors.WAIT_FOR_NEXT_SAMP_CLK_DETECTED_3_OR_MORE_SAMP_CLKS.value
)
#: The warning (positive) a late wait returns with late errors converted to warnings.
WARNING_MISSED_SAMPLE_CLOCK = -ERROR_MISSED_SAMPLE_CLOCK
#: DAQmx_RealTime_ConvLateErrorsToWarnings (RealTimeBoolAttribute 8942).
CONV_LATE_ERRORS_TO_WARNINGS = 0x22EE
ERROR_WAIT_NOT_SUPPORTED = DAQmxErrors.WAIT_FOR_NEXT_SAMP_CLK_NOT_SUPPORTED.value
ERROR_ROUTE_NOT_SUPPORTED = DAQmxErrors.ROUTE_NOT_SUPPORTED_BY_HW.value
ERROR_TASK_NOT_RUNNING = (
    DAQmxErrors.CANNOT_READ_WHEN_AUTO_START_FALSE_HW_TIMED_SINGLE_PT_AND_TASK_NOT_RUNNING.value
)

#: Texts GetErrorString returns (paraphrased; the library shows them in DaqError messages).
ERROR_TEXT = {
    ERROR_INVALID_TASK: "Task specified is invalid or does not exist.",
    ERROR_DUPLICATE_TASK: "A task with this name already exists.",
    ERROR_INVALID_DEVICE_ID: "Device identifier is invalid.",
    ERROR_PHYSICAL_CHAN_DOES_NOT_EXIST: "Physical channel does not exist on this device.",
    ERROR_INVALID_ATTRIBUTE_VALUE: "Requested value is not a supported value for this property.",
    ERROR_VOLTAGE_OUTSIDE_RANGE: "Voltage data outside the channel's minimum and maximum value.",
    ERROR_WRITE_NOT_RUNNING: "Cannot write when auto start is false and the task is not running.",
    ERROR_MISSED_SAMPLE_CLOCK: "Wait For Next Sample Clock detected one or more missed sample "
    "clocks since the last call.",
    ERROR_MISSED_3_SAMPLE_CLOCKS: "Wait For Next Sample Clock detected three or more missed "
    "sample clocks since the last call.",
    ERROR_WAIT_NOT_SUPPORTED: "Wait For Next Sample Clock is not supported for this task.",
    ERROR_ROUTE_NOT_SUPPORTED: "The requested sample clock source cannot be routed to this task.",
    ERROR_TASK_NOT_RUNNING: "The task is not running.",
}

#: DAQmx system attributes the library reads on connecting (driver major/minor/update version).
_DRIVER_VERSION = {0x1272: 24, 0x1923: 8, 0x2F22: 0}
_TASK_NAME, _TASK_CHANNELS = 0x1276, 0x1273

DEFAULT_DEVICE = "Dev1"
AI_COUNT, AO_COUNT = 32, 4
DEVICE_RANGE_V = 10.0

_CHANNEL = re.compile(r"^/?(?P<device>[^/]+)/(?P<kind>ai|ao)(?P<first>\d+)(?::(?P<last>\d+))?$")


CLOCKS = ("virtual", "wall")


class DaqmxFault(Exception):
    """A DAQmx error a call answers with (code, message)."""

    def __init__(self, code: int, message: str = "") -> None:
        self.code = code
        self.message = message or ERROR_TEXT.get(code, f"fake NI-DAQmx error {code}")
        super().__init__(self.message)

    def extended_info(self, task: str = "") -> str:
        """The text DAQmxGetExtendedErrorInfo gives: message, task name, status code."""
        where = f"\nTask Name: {task}\n" if task else ""
        return f"{self.message}\n{where}\nStatus Code: {self.code}"


@dataclasses.dataclass
class _Channel:
    physical: str  # "ai0"
    name: str  # virtual channel name
    min_v: float
    max_v: float


@dataclasses.dataclass
class _Task:
    name: str
    kind: str = ""  # "ai" or "ao" once it has channels
    channels: list[_Channel] = dataclasses.field(default_factory=list)
    timed: bool = False  # hardware-timed single point
    rate: float = 0.0
    source: str = ""
    running: bool = False
    late_as_warnings: bool = False  # DAQmx_RealTime_ConvLateErrorsToWarnings


@dataclasses.dataclass
class _Injection:
    after_samples: int
    call: str
    error_code: int = 0
    times: int = 1  # calls that fail; 0: every matching call from then on
    late: bool = False
    missed: int = 1
    as_error: bool = True
    kill: bool = False  # the server process dies in this call (SIGKILL)
    stall_s: float = 0.0  # the call reaches the card this much later (a network stall)


@dataclasses.dataclass(frozen=True)
class AoWrite:
    """One AO write as the server received it."""

    sample: int  # sample clock edges seen so far (the write is latched at edge `sample`)
    task: str
    timed: bool  # False: on-demand (the output changed at once)
    channels: tuple[str, ...]
    values: tuple[float, ...]

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self))


class FakeDaqServer(nidaqmx_pb2_grpc.NiDAQmxServicer):
    """The servicer: one simulated DAQ device wired to one simulated stage."""

    def __init__(
        self,
        model_file: str = "",
        seed: int = 0,
        sensor_v_per_m: Sequence[float] = (2.0e5, 2.0e5),
        sensor_offset_v: Sequence[float] = (0.0, 0.0),
        device: str = DEFAULT_DEVICE,
        ai_channels: Sequence[str] = ("ai0", "ai1"),
        ao_channels: Sequence[str] = ("ao0", "ao1"),
        record_writes: Optional[IO[str]] = None,
        clock: str = "virtual",
        call_latency_s: float = 0.0,
        call_jitter_s: float = 0.0,
    ) -> None:
        if clock not in CLOCKS:
            raise ValueError(f"clock {clock!r}: one of {', '.join(CLOCKS)}")
        if not (0.0 <= call_jitter_s <= call_latency_s <= 1.0):
            raise ValueError(
                f"call latency {call_latency_s} s, jitter {call_jitter_s} s: need "
                "0 <= jitter <= latency <= 1 s"
            )
        path = Path(model_file) if model_file else default_stage_yaml()
        self.params = StageParams.from_yaml(path)
        self.seed = seed
        self.scale = tuple(float(v) for v in sensor_v_per_m)
        self.offset = tuple(float(v) for v in sensor_offset_v)
        self.device = device
        self.ai_axis = {name: axis for axis, name in enumerate(ai_channels)}
        self.ao_axis = {name: axis for axis, name in enumerate(ao_channels)}
        self._record = record_writes
        self._lock = threading.RLock()
        self._tasks: dict[str, _Task] = {}
        self._unnamed = 0
        self._injections: list[_Injection] = []
        self.stage: Optional[PiezoStage] = None
        #: Sample clock edges so far of the running AI task (0 before the first).
        self.samples = 0
        self._unread = False
        self._reading = np.zeros(2)
        #: Amplifier input now (V, x/y): what the AO outputs (0 V at power-up).
        self.held = np.zeros(2)
        self._pending: Optional[np.ndarray] = None
        self.ao_writes: list[AoWrite] = []
        self.late_sample_clocks = 0
        self.calls: dict[str, int] = {}
        #: "virtual": one edge per wait; "wall": edges on the monotonic clock (module docstring).
        self.clock = clock
        self.call_latency_s = float(call_latency_s)
        self.call_jitter_s = float(call_jitter_s)
        self._jitter = random.Random(seed)
        self._clock_changed = threading.Condition(self._lock)
        self._start_ns = 0  # wall clock: monotonic time of the AI start (edge n at + n periods)
        self._period_ns = 0.0
        self._waited = 0  # wall clock: the edge the previous wait returned at
        self._read_edge = 0  # wall clock: the edge whose sample was read last
        self._current_task = ""  # the task of the call being served (for error details)
        self._arrived_ns = 0  # when the call being served reached the server (monotonic)

    # ---------------------------------------------------------------- control API (tests)

    def inject(
        self,
        error_code: int,
        after_samples: int = 0,
        call: str = "WaitForNextSampleClock",
        times: int = 1,
    ) -> None:
        """
        Fail ``call`` with DAQmx ``error_code`` once ``after_samples`` sample clocks have passed.

        ``call`` is an RPC name (``WaitForNextSampleClock``, ``ReadAnalogF64``,
        ``WriteAnalogF64``, ...) or ``"any"``; ``times`` calls fail (0: all from then on).
        """
        with self._lock:
            self._injections.append(_Injection(after_samples, call, error_code, times))

    def inject_late(self, after_samples: int = 0, missed: int = 1, as_error: bool = True) -> None:
        """
        Make the first wait after ``after_samples`` sample clocks late: ``missed`` edges were lost.

        The stage advances ``1 + missed`` periods (the clock ran on). ``as_error``: the call fails
        with -209802, as DAQmx does by default; else it succeeds with ``is_late`` set (DAQmx with
        late errors converted to warnings).
        """
        with self._lock:
            self._injections.append(
                _Injection(
                    after_samples,
                    "WaitForNextSampleClock",
                    late=True,
                    missed=missed,
                    as_error=as_error,
                )
            )

    def inject_stall(
        self, seconds: float, after_samples: int = 0, call: str = "WaitForNextSampleClock"
    ) -> None:
        """
        Hold the first ``call`` after ``after_samples`` clocks ``seconds`` on its way in.

        A network or scheduler stall: the call reaches the card that much later, while the
        card's clock runs on (a wait held past its edge is late, as on a card).
        """
        with self._lock:
            self._injections.append(_Injection(after_samples, call, stall_s=float(seconds)))

    def inject_kill(self, after_samples: int = 0, call: str = "WriteAnalogF64") -> None:
        """
        Kill this process (SIGKILL) inside ``call`` once ``after_samples`` clocks have passed.

        The client sees the server die in the middle of that call (UNAVAILABLE), as when the
        DAQ machine loses power or its server crashes. For ``--kill-after`` in a server process.
        """
        with self._lock:
            self._injections.append(_Injection(after_samples, call, kill=True))

    @property
    def last_ao_values(self) -> Optional[np.ndarray]:
        """The (x, y) values of the last AO write (V), None before any."""
        with self._lock:
            for write in reversed(self.ao_writes):
                axes = [self.ao_axis.get(channel) for channel in write.channels]
                if 0 in axes and 1 in axes:
                    return np.array([write.values[axes.index(0)], write.values[axes.index(1)]])
            return None

    def open_tasks(self) -> list[str]:
        with self._lock:
            return sorted(self._tasks)

    # ---------------------------------------------------------------- plumbing

    def _serve(
        self,
        name: str,
        context: grpc.ServicerContext,
        build: Callable[[], Any],
    ) -> Any:
        """
        Run one call under the lock; a DaqmxFault becomes the NI server's error reply.

        With a call latency, half of it passes before the call, half after (the network's
        two ways).
        """
        self._transit()
        self._stall(name)
        arrived_ns = time.monotonic_ns()
        try:
            with self._lock:
                self.calls[name] = self.calls.get(name, 0) + 1
                self._current_task = ""
                # on the wall clock a call is on time by when it reached the card, not by when
                # its thread got the lock (the calls of a period arrive together)
                self._arrived_ns = arrived_ns
                try:
                    self._fire(name)
                    return build()
                except DaqmxFault as fault:
                    # ni/grpc-device's ApiErrorAndDescriptionToStatus
                    context.set_trailing_metadata((("ni-error", str(fault.code)),))
                    context.abort(
                        grpc.StatusCode.UNKNOWN, fault.extended_info(self._current_task)
                    )
        finally:
            self._transit()

    def _stall(self, name: str) -> None:
        """An injected stall of this call on its way in (outside the lock: the clock runs on)."""
        with self._lock:
            stall = next(
                (i for i in self._injections if i.stall_s and i.call == name
                 and self.samples >= i.after_samples),
                None,
            )
            if stall is not None:
                self._injections.remove(stall)
        if stall is not None:
            time.sleep(stall.stall_s)

    def _transit(self) -> None:
        """One way of a call's latency: (latency +/- jitter) / 2."""
        if self.call_latency_s > 0.0:
            jitter = self._jitter.uniform(-self.call_jitter_s, self.call_jitter_s)
            time.sleep(max(0.0, self.call_latency_s + jitter) / 2.0)

    def _fire(self, name: str) -> None:
        for injection in list(self._injections):
            if injection.late or injection.stall_s or injection.call not in (name, "any"):
                continue
            if self.samples >= injection.after_samples:
                if injection.kill:
                    if self._record is not None:
                        self._record.flush()
                    os.kill(os.getpid(), signal.SIGKILL)
                if injection.times == 1:
                    self._injections.remove(injection)
                elif injection.times > 1:
                    injection.times -= 1
                raise DaqmxFault(injection.error_code)

    def _task(self, session: Any) -> _Task:
        self._current_task = session.name
        task = self._tasks.get(session.name)
        if task is None:
            raise DaqmxFault(ERROR_INVALID_TASK)
        return task

    def _physical(self, text: str, kind: str) -> list[str]:
        names = []
        for part in (p.strip() for p in text.split(",")):
            match = _CHANNEL.match(part)
            if not match or match.group("kind") != kind:
                raise DaqmxFault(
                    ERROR_PHYSICAL_CHAN_DOES_NOT_EXIST,
                    f"'{part}': not a {kind} physical channel name (expected Dev1/ai0 style)",
                )
            if match.group("device") != self.device:
                raise DaqmxFault(
                    ERROR_INVALID_DEVICE_ID,
                    f"Device identifier is invalid: "
                    f"'{match.group('device')}' (this server has {self.device})",
                )
            first = int(match.group("first"))
            last = int(match.group("last") or first)
            count = AI_COUNT if kind == "ai" else AO_COUNT
            for number in range(first, last + 1) if last >= first else range(first, last - 1, -1):
                if number >= count:
                    raise DaqmxFault(
                        ERROR_PHYSICAL_CHAN_DOES_NOT_EXIST,
                        f"{self.device}/{kind}{number} does not exist on this device",
                    )
                names.append(f"{kind}{number}")
        return names

    def _add_channels(self, request: Any, kind: str) -> None:
        task = self._task(request.task)
        if task.kind not in ("", kind) or task.running:
            raise DaqmxFault(
                ERROR_INVALID_ATTRIBUTE_VALUE, f"cannot add {kind} channels to this task"
            )
        if not (-DEVICE_RANGE_V <= request.min_val < request.max_val <= DEVICE_RANGE_V):
            raise DaqmxFault(
                ERROR_INVALID_ATTRIBUTE_VALUE,
                f"range {request.min_val} .. {request.max_val} V is outside the device's +/-10 V",
            )
        physical = self._physical(request.physical_channel, kind)
        base = request.name_to_assign_to_channel
        for index, channel in enumerate(physical):
            if not base:
                name = f"{self.device}/{channel}"
            else:
                name = base if len(physical) == 1 else f"{base}{index}"
            task.channels.append(_Channel(channel, name, request.min_val, request.max_val))
        task.kind = kind

    def _ai_task(self) -> Optional[_Task]:
        for task in self._tasks.values():
            if task.kind == "ai" and task.running and task.timed:
                return task
        return None

    def _ao_slaved(self) -> Optional[_Task]:
        for task in self._tasks.values():
            if task.kind == "ao" and task.running and task.timed:
                return task
        return None

    def _edge(self) -> None:
        """One sample clock edge: advance (except at sample 0), latch the AO, convert the AI."""
        if self.stage is None:
            raise DaqmxFault(ERROR_TASK_NOT_RUNNING)
        if self.samples:
            self.stage.step(self.held.reshape(1, 2))
        self.samples += 1
        if self._pending is not None and self._ao_slaved() is not None:
            self.held = self._pending
            self._pending = None

    def _convert(self) -> None:
        measured = np.asarray(self.stage.measure(), float).reshape(2)
        self._reading = np.array(
            [measured[axis] * self.scale[axis] + self.offset[axis] for axis in (0, 1)]
        )
        self._unread = True

    # ---------------------------------------------------------------- the wall clock

    def _edge_time_ns(self, edge: int) -> int:
        return self._start_ns + round(edge * self._period_ns)

    def _edges_until(self, now_ns: int) -> int:
        """Edges the running AI task's clock has made by ``now_ns`` (wall clock)."""
        if self._period_ns <= 0.0 or self._ai_task() is None:
            return self.samples  # no clock running: no new edges
        return max(0, int((now_ns - self._start_ns) // self._period_ns))

    def _catch_up(self, until_ns: Optional[int] = None) -> None:
        """
        Wall clock: take every edge that passed by ``until_ns`` (default now).

        Each edge steps the stage over the period before it, latches the AO and converts the AI.
        """
        if self.clock != "wall" or self.stage is None or self._ai_task() is None:
            return
        due = self._edges_until(time.monotonic_ns() if until_ns is None else until_ns)
        while self.samples < due:
            self._edge()
            self._convert()

    def _sleep_to_edge(self, edge: int) -> None:
        """Wall clock: block (the lock released) until edge ``edge`` has happened."""
        while True:
            remaining_ns = self._edge_time_ns(edge) - time.monotonic_ns()
            if remaining_ns <= 0:
                break
            self._clock_changed.wait(remaining_ns / 1e9)
            if self._ai_task() is None:
                raise DaqmxFault(ERROR_TASK_NOT_RUNNING)
        self._catch_up()

    def _wall_wait(self, task: _Task) -> Any:
        """
        Wall clock Wait For Next Sample Clock: the next edge, or at once when the loop was late.

        Late: an edge passed since the previous wait returned (nobody waited for it). DAQmx then
        reports the missed edges, -209802 (-209803 for three or more), or with late errors
        converted to warnings the warning +209802 and ``is_late``.
        """
        self._catch_up()
        for injection in self._injections:  # an injected late wait: the clock ran on
            if injection.late and self.samples >= injection.after_samples:
                self._injections.remove(injection)
                self._start_ns -= round(injection.missed * self._period_ns)
                self._catch_up()
                break
        passed = self._edges_until(self._arrived_ns)
        missed = passed - self._waited
        if missed <= 0:
            self._sleep_to_edge(self._waited + 1)
            self._waited += 1
            return nidaqmx_pb2.WaitForNextSampleClockResponse(is_late=False)
        self._waited = passed
        self.late_sample_clocks += 1
        if task.late_as_warnings:
            return nidaqmx_pb2.WaitForNextSampleClockResponse(
                status=WARNING_MISSED_SAMPLE_CLOCK, is_late=True
            )
        raise DaqmxFault(
            ERROR_MISSED_3_SAMPLE_CLOCKS if missed >= 3 else ERROR_MISSED_SAMPLE_CLOCK
        )

    def _record_write(self, task: _Task, values: Sequence[float]) -> None:
        write = AoWrite(
            self.samples,
            task.name,
            task.timed,
            tuple(c.physical for c in task.channels),
            tuple(float(v) for v in values),
        )
        self.ao_writes.append(write)
        if self._record is not None:
            self._record.write(write.to_json() + "\n")
            self._record.flush()

    def _write(self, task: _Task, values: Sequence[float], auto_start: bool) -> None:
        if task.kind != "ao" or len(values) != len(task.channels):
            raise DaqmxFault(
                ERROR_INVALID_ATTRIBUTE_VALUE,
                f"{len(values)} values for {len(task.channels)} AO channels",
            )
        for channel, value in zip(task.channels, values):
            if not channel.min_v <= value <= channel.max_v:
                raise DaqmxFault(
                    ERROR_VOLTAGE_OUTSIDE_RANGE,
                    f"{value} V on {channel.name} is outside {channel.min_v} .. {channel.max_v} V",
                )
        if task.timed and not task.running:
            raise DaqmxFault(ERROR_WRITE_NOT_RUNNING)
        self._catch_up(self._arrived_ns)  # the edges before it arrived went out without it
        output = self.held.copy()
        for channel, value in zip(task.channels, values):
            axis = self.ao_axis.get(channel.physical)
            if axis is not None:
                output[axis] = value
        self._record_write(task, values)
        if not task.timed:
            self.held = output  # on demand: the DAC updates now
        elif self.clock == "wall" and self.samples > self._edges_until(self._arrived_ns):
            # the first edge after its arrival was taken while this call waited for the lock:
            # it latched this value (the stage steps over that period at the next edge)
            self.held = output
        else:
            self._pending = output  # latched at the next sample clock edge

    # ---------------------------------------------------------------- the service

    def GetSystemInfoAttributeUInt32(self, request, context):  # noqa: N802
        return self._serve(
            "GetSystemInfoAttributeUInt32",
            context,
            lambda: nidaqmx_pb2.GetSystemInfoAttributeUInt32Response(
                value=_DRIVER_VERSION.get(request.attribute_raw, 0)
            ),
        )

    def GetErrorString(self, request, context):  # noqa: N802
        return nidaqmx_pb2.GetErrorStringResponse(
            error_string=ERROR_TEXT.get(
                request.error_code, f"fake NI-DAQmx error {request.error_code}"
            )
        )

    def CreateTask(self, request, context):  # noqa: N802
        def build() -> Any:
            name = request.session_name
            if not name:
                name = f"_unnamedTask<{self._unnamed}>"
                self._unnamed += 1
            elif name in self._tasks:
                raise DaqmxFault(ERROR_DUPLICATE_TASK)
            self._tasks[name] = _Task(name)
            response = nidaqmx_pb2.CreateTaskResponse(new_session_initialized=True)
            response.task.name = name
            return response

        return self._serve("CreateTask", context, build)

    def GetTaskAttributeString(self, request, context):  # noqa: N802
        def build() -> Any:
            task = self._task(request.task)
            value = {
                _TASK_NAME: task.name,
                _TASK_CHANNELS: ", ".join(c.name for c in task.channels),
            }.get(request.attribute_raw, "")
            return nidaqmx_pb2.GetTaskAttributeStringResponse(value=value)

        return self._serve("GetTaskAttributeString", context, build)

    def GetChanAttributeInt32(self, request, context):  # noqa: N802
        def build() -> Any:
            self._task(request.task)
            return nidaqmx_pb2.GetChanAttributeInt32Response(value_raw=VOLTS)

        return self._serve("GetChanAttributeInt32", context, build)

    def GetReadAttributeString(self, request, context):  # noqa: N802
        def build() -> Any:
            task = self._task(request.task)
            return nidaqmx_pb2.GetReadAttributeStringResponse(
                value=", ".join(c.name for c in task.channels)
            )

        return self._serve("GetReadAttributeString", context, build)

    def CreateAIVoltageChan(self, request, context):  # noqa: N802
        def build() -> Any:
            self._add_channels(request, "ai")
            return nidaqmx_pb2.CreateAIVoltageChanResponse()

        return self._serve("CreateAIVoltageChan", context, build)

    def CreateAOVoltageChan(self, request, context):  # noqa: N802
        def build() -> Any:
            self._add_channels(request, "ao")
            return nidaqmx_pb2.CreateAOVoltageChanResponse()

        return self._serve("CreateAOVoltageChan", context, build)

    def CfgSampClkTiming(self, request, context):  # noqa: N802
        def build() -> Any:
            task = self._task(request.task)
            mode = _raw(request, "sample_mode_enum")
            if mode != HW_TIMED_SINGLE_POINT:
                raise DaqmxFault(
                    ERROR_INVALID_ATTRIBUTE_VALUE,
                    f"sample mode {mode}: this fake "
                    "device supports hardware-timed single point only",
                )
            if not request.rate > 0.0:
                raise DaqmxFault(ERROR_INVALID_ATTRIBUTE_VALUE, f"rate {request.rate} Hz")
            source = request.source
            if task.kind == "ao":
                if source.strip("/").lower() != f"{self.device}/ai/sampleclock".lower():
                    raise DaqmxFault(
                        ERROR_ROUTE_NOT_SUPPORTED,
                        f"AO sample clock source "
                        f"'{source}': this fake times AO off "
                        f"/{self.device}/ai/SampleClock only",
                    )
            elif source not in ("", "OnboardClock"):
                raise DaqmxFault(
                    ERROR_ROUTE_NOT_SUPPORTED,
                    f"AI sample clock source '{source}': use the onboard clock",
                )
            task.timed, task.rate, task.source = True, request.rate, source
            return nidaqmx_pb2.CfgSampClkTimingResponse()

        return self._serve("CfgSampClkTiming", context, build)

    def StartTask(self, request, context):  # noqa: N802
        def build() -> Any:
            task = self._task(request.task)
            if task.running:
                return nidaqmx_pb2.StartTaskResponse()
            if task.kind == "ai" and task.timed:
                self.stage = PiezoStage(self.params, task.rate, batch=1, seed=self.seed)
                self.samples = 0
                self._unread = False
                self._start_ns = time.monotonic_ns()
                self._period_ns = 1e9 / task.rate
                self._waited = self._read_edge = 0
            task.running = True
            return nidaqmx_pb2.StartTaskResponse()

        return self._serve("StartTask", context, build)

    def StopTask(self, request, context):  # noqa: N802
        def build() -> Any:
            task = self._task(request.task)
            self._catch_up()  # the edges up to now happened
            task.running = False
            if task.kind == "ao" and task.timed:
                self._pending = None
            self._clock_changed.notify_all()
            return nidaqmx_pb2.StopTaskResponse()

        return self._serve("StopTask", context, build)

    def ClearTask(self, request, context):  # noqa: N802
        def build() -> Any:
            task = self._task(request.task)
            if task.kind == "ao" and task.timed:
                self._pending = None
            del self._tasks[task.name]
            self._clock_changed.notify_all()
            return nidaqmx_pb2.ClearTaskResponse()

        return self._serve("ClearTask", context, build)

    def WaitForNextSampleClock(self, request, context):  # noqa: N802
        def build() -> Any:
            task = self._task(request.task)
            if task.kind != "ai" or not task.timed:
                raise DaqmxFault(ERROR_WAIT_NOT_SUPPORTED)
            if not task.running:
                raise DaqmxFault(ERROR_TASK_NOT_RUNNING)
            if self.clock == "wall":
                return self._wall_wait(task)
            late = None
            for injection in self._injections:
                if injection.late and self.samples >= injection.after_samples:
                    late = injection
                    break
            if late is None:
                self._edge()
                self._convert()
                return nidaqmx_pb2.WaitForNextSampleClockResponse(is_late=False)
            self._injections.remove(late)
            for _ in range(1 + late.missed):
                self._edge()
            self._convert()
            self.late_sample_clocks += 1
            if late.as_error:
                raise DaqmxFault(ERROR_MISSED_SAMPLE_CLOCK)
            return nidaqmx_pb2.WaitForNextSampleClockResponse(is_late=True)

        return self._serve("WaitForNextSampleClock", context, build)

    def _read(self, request: Any) -> list[float]:
        task = self._task(request.task)
        if task.kind != "ai":
            raise DaqmxFault(ERROR_INVALID_ATTRIBUTE_VALUE, "not an AI task")
        if not task.running:
            raise DaqmxFault(ERROR_TASK_NOT_RUNNING)
        if self.clock == "wall":
            self._catch_up()
            if self._edges_until(self._arrived_ns) <= self._read_edge:  # read: the next one's
                self._sleep_to_edge(self._read_edge + 1)
            self._read_edge = self.samples
        elif not self._unread:  # hardware-timed single point: a read takes the next sample
            self._edge()
            self._convert()
        self._unread = False
        return [
            float(self._reading[self.ai_axis[c.physical]]) if c.physical in self.ai_axis else 0.0
            for c in task.channels
        ]

    def ReadAnalogF64(self, request, context):  # noqa: N802
        def build() -> Any:
            values = self._read(request)
            return nidaqmx_pb2.ReadAnalogF64Response(read_array=values, samps_per_chan_read=1)

        return self._serve("ReadAnalogF64", context, build)

    def ReadAnalogScalarF64(self, request, context):  # noqa: N802
        def build() -> Any:
            return nidaqmx_pb2.ReadAnalogScalarF64Response(value=self._read(request)[0])

        return self._serve("ReadAnalogScalarF64", context, build)

    def WriteAnalogF64(self, request, context):  # noqa: N802
        def build() -> Any:
            task = self._task(request.task)
            if request.num_samps_per_chan != 1:
                raise DaqmxFault(ERROR_INVALID_ATTRIBUTE_VALUE, "one sample per channel only")
            self._write(task, list(request.write_array), request.auto_start)
            return nidaqmx_pb2.WriteAnalogF64Response(samps_per_chan_written=1)

        return self._serve("WriteAnalogF64", context, build)

    def WriteAnalogScalarF64(self, request, context):  # noqa: N802
        def build() -> Any:
            self._write(self._task(request.task), [request.value], request.auto_start)
            return nidaqmx_pb2.WriteAnalogScalarF64Response()

        return self._serve("WriteAnalogScalarF64", context, build)

    def SetRealTimeAttributeBool(self, request, context):  # noqa: N802
        def build() -> Any:
            task = self._task(request.task)
            if _raw(request, "attribute_enum") != CONV_LATE_ERRORS_TO_WARNINGS:
                raise DaqmxFault(
                    ERROR_INVALID_ATTRIBUTE_VALUE,
                    "this fake device has one real-time property: convert late errors to "
                    "warnings (8942)",
                )
            task.late_as_warnings = bool(request.value)
            return nidaqmx_pb2.SetRealTimeAttributeBoolResponse()

        return self._serve("SetRealTimeAttributeBool", context, build)


def _raw(request: Any, oneof: str) -> int:
    field = request.WhichOneof(oneof)
    return int(getattr(request, field)) if field else 0


def start_server(
    port: int = 0, host: str = "127.0.0.1", workers: int = 4, **options: Any
) -> tuple[grpc.Server, str, FakeDaqServer]:
    """
    Serve a :class:`FakeDaqServer` (``options`` are its arguments) on ``host:port``.

    ``port=0`` picks a free port. Returns ``(server, "host:port", servicer)``; stop with
    ``server.stop(None)``.
    """
    servicer = FakeDaqServer(**options)
    server = grpc.server(started_thread_pool(workers, "fake daqmx"))  # as NI's, ready
    nidaqmx_pb2_grpc.add_NiDAQmxServicer_to_server(servicer, server)
    bound = server.add_insecure_port(f"{host}:{port}")
    if not bound:
        raise OSError(f"cannot bind {host}:{port}")
    server.start()
    return server, f"{host}:{bound}", servicer


def _pair(text: str) -> tuple[float, float]:
    parts = [float(p) for p in text.split(",")]
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"'{text}': give two comma-separated numbers (x,y)")
    return parts[0], parts[1]


def _names(text: str) -> tuple[str, str]:
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"'{text}': give two comma-separated channels (x,y)")
    return parts[0], parts[1]


_UNITS_S = {"s": 1.0, "ms": 1e-3, "us": 1e-6}


def _duration(text: str) -> float:
    """``0.7ms``, ``700us``, ``0.0007s`` or ``0.0007`` (s) -> seconds."""
    match = re.fullmatch(r"\s*([0-9.eE+-]+)\s*(s|ms|us)?\s*", text)
    try:
        value = float(match.group(1)) * _UNITS_S[match.group(2) or "s"] if match else -1.0
    except ValueError:
        value = -1.0
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"'{text}': a duration such as 0.7ms, 700us or 0.0007")
    return value


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(
        prog="daqmx_fake_server", description=__doc__.strip().split("\n\n")[0]
    )
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=0, help="port (0: a free one; printed)")
    parser.add_argument("--model-file", default="", help="stage model YAML (default: ccc_sim's)")
    parser.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default 0)")
    parser.add_argument("--device", default=DEFAULT_DEVICE, help="device name (default Dev1)")
    parser.add_argument(
        "--ai-channels",
        type=_names,
        default=("ai0", "ai1"),
        help="x,y sensor inputs (default ai0,ai1)",
    )
    parser.add_argument(
        "--ao-channels",
        type=_names,
        default=("ao0", "ao1"),
        help="x,y amplifier outputs (default ao0,ao1)",
    )
    parser.add_argument(
        "--sensor-v-per-m",
        type=_pair,
        default=(2.0e5, 2.0e5),
        help="x,y sensor scale (V/m, default 2e5,2e5 = 0.2 V/um)",
    )
    parser.add_argument(
        "--sensor-offset-v",
        type=_pair,
        default=(0.0, 0.0),
        help="x,y sensor offset (V, default 0,0)",
    )
    parser.add_argument(
        "--fail-after",
        type=int,
        default=None,
        metavar="N",
        help="fail the call --fail-call after N sample clocks with --error",
    )
    parser.add_argument(
        "--error",
        type=int,
        default=ERROR_INVALID_TASK,
        help="DAQmx error code for --fail-after (default -200088)",
    )
    parser.add_argument(
        "--fail-call",
        default="WaitForNextSampleClock",
        help="RPC --fail-after fails (or 'any'; default WaitForNextSampleClock)",
    )
    parser.add_argument(
        "--fail-times",
        type=int,
        default=1,
        help="calls that fail (0: all from then on; default 1)",
    )
    parser.add_argument(
        "--late-after",
        type=int,
        action="append",
        default=[],
        metavar="N",
        help="the wait after N sample clocks is late (-209802; repeatable)",
    )
    parser.add_argument(
        "--kill-after",
        type=int,
        default=None,
        metavar="N",
        help="die (SIGKILL) inside the call --kill-call after N sample clocks",
    )
    parser.add_argument(
        "--kill-call",
        default="WriteAnalogF64",
        help="RPC --kill-after dies in (default WriteAnalogF64)",
    )
    parser.add_argument(
        "--clock",
        choices=CLOCKS,
        default="virtual",
        help="virtual: one period per wait, deterministic (default); wall: the sample clock runs "
        "on the monotonic clock at the task's rate, as a card's",
    )
    parser.add_argument(
        "--call-latency",
        type=_duration,
        default=0.0,
        metavar="T",
        help="transport latency added to every call, half each way (e.g. 0.7ms; default 0)",
    )
    parser.add_argument(
        "--call-jitter",
        type=_duration,
        default=0.0,
        metavar="T",
        help="uniform jitter of the latency, either side (e.g. 0.2ms; default 0)",
    )
    parser.add_argument(
        "--record-writes",
        type=Path,
        default=None,
        metavar="PATH",
        help="append every AO write to PATH as one JSON line",
    )
    args = parser.parse_args(argv)

    record = args.record_writes.open("a", encoding="utf-8") if args.record_writes else None
    try:
        server, address, servicer = start_server(
            args.port,
            args.host,
            model_file=args.model_file,
            seed=args.seed,
            sensor_v_per_m=args.sensor_v_per_m,
            sensor_offset_v=args.sensor_offset_v,
            device=args.device,
            ai_channels=args.ai_channels,
            ao_channels=args.ao_channels,
            record_writes=record,
            clock=args.clock,
            call_latency_s=args.call_latency,
            call_jitter_s=args.call_jitter,
        )
    except (OSError, ValueError, RuntimeError) as exc:
        print(f"daqmx_fake_server: {exc}", file=sys.stderr)
        return 2
    if args.fail_after is not None:
        servicer.inject(args.error, args.fail_after, args.fail_call, args.fail_times)
    for after in args.late_after:
        servicer.inject_late(after)
    if args.kill_after is not None:
        servicer.inject_kill(args.kill_after, args.kill_call)
    stop = StopSignals()  # before the address: a client may stop it as soon as it reads that
    # NI's server is C++, with no collector to stop it mid-run: what exists after start-up (the
    # stage model, gRPC, protobuf) is never scanned again. A full collection of it took 24 ms
    # here, in the middle of a 200 Hz run (5 ms periods).
    gc.collect()
    gc.freeze()
    print(address, flush=True)
    stop.wait()
    server.stop(0.5).wait()
    last = servicer.last_ao_values
    print(
        json.dumps(
            {
                "samples": servicer.samples,
                "ao_writes": len(servicer.ao_writes),
                "last_ao_values": None if last is None else last.tolist(),
                "open_tasks": servicer.open_tasks(),
            }
        ),
        flush=True,
    )
    if record is not None:
        record.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
