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

Time is virtual, one control period per sample clock, so a run is deterministic and independent
of the gRPC cost (~0.4 ms per call):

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

Fault injection, in-process (:meth:`FakeDaqServer.inject`, :meth:`FakeDaqServer.inject_late`) or
from the command line (``--fail-after N --error CODE``, ``--late-after N``): a DAQmx error goes
out as the NI server sends it, trailing metadata ``ni-error: <code>`` (the library raises
``nidaqmx.errors.DaqError`` with that code). Every AO write is recorded
(:attr:`FakeDaqServer.ao_writes`, ``--record-writes PATH``: one JSON line per write).

Run as a process (prints its bound address ``host:port`` as the first line, then serves until
SIGINT/SIGTERM)::

    python -m ccc_stage_driver.daqmx_fake_server --port 0 --seed 0 --record-writes /tmp/ao.jsonl

ROS-free; needs ``nidaqmx[grpc]`` (grpcio, protobuf).
"""

from __future__ import annotations

import argparse
from concurrent import futures
import dataclasses
import json
from pathlib import Path
import re
import signal
import sys
import threading
from typing import Any, Callable, IO, Optional, Sequence

import grpc
from nidaqmx._stubs import nidaqmx_pb2, nidaqmx_pb2_grpc
from nidaqmx.error_codes import DAQmxErrors
import numpy as np

from ccc_sim.model import default_stage_yaml, PiezoStage, StageParams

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


class DaqmxFault(Exception):
    """A DAQmx error a call answers with (code, message)."""

    def __init__(self, code: int, message: str = "") -> None:
        self.code = code
        self.message = message or ERROR_TEXT.get(code, f"fake NI-DAQmx error {code}")
        super().__init__(self.message)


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


@dataclasses.dataclass
class _Injection:
    after_samples: int
    call: str
    error_code: int = 0
    times: int = 1  # calls that fail; 0: every matching call from then on
    late: bool = False
    missed: int = 1
    as_error: bool = True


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
    ) -> None:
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
        task: str = "",
    ) -> Any:
        """Run one call under the lock; a DaqmxFault becomes the NI server's error reply."""
        with self._lock:
            self.calls[name] = self.calls.get(name, 0) + 1
            try:
                self._fire(name)
                return build()
            except DaqmxFault as fault:
                context.set_trailing_metadata((("ni-error", str(fault.code)),))
                context.abort(grpc.StatusCode.UNKNOWN, fault.message)

    def _fire(self, name: str) -> None:
        for injection in list(self._injections):
            if injection.late or injection.call not in (name, "any"):
                continue
            if self.samples >= injection.after_samples:
                if injection.times == 1:
                    self._injections.remove(injection)
                elif injection.times > 1:
                    injection.times -= 1
                raise DaqmxFault(injection.error_code)

    def _task(self, session: Any) -> _Task:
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
        output = self.held.copy()
        for channel, value in zip(task.channels, values):
            axis = self.ao_axis.get(channel.physical)
            if axis is not None:
                output[axis] = value
        self._record_write(task, values)
        if task.timed:
            self._pending = output  # latched at the next sample clock edge
        else:
            self.held = output  # on demand: the DAC updates now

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
            task.running = True
            return nidaqmx_pb2.StartTaskResponse()

        return self._serve("StartTask", context, build)

    def StopTask(self, request, context):  # noqa: N802
        def build() -> Any:
            task = self._task(request.task)
            task.running = False
            if task.kind == "ao" and task.timed:
                self._pending = None
            return nidaqmx_pb2.StopTaskResponse()

        return self._serve("StopTask", context, build)

    def ClearTask(self, request, context):  # noqa: N802
        def build() -> Any:
            task = self._task(request.task)
            if task.kind == "ao" and task.timed:
                self._pending = None
            del self._tasks[task.name]
            return nidaqmx_pb2.ClearTaskResponse()

        return self._serve("ClearTask", context, build)

    def WaitForNextSampleClock(self, request, context):  # noqa: N802
        def build() -> Any:
            task = self._task(request.task)
            if task.kind != "ai" or not task.timed:
                raise DaqmxFault(ERROR_WAIT_NOT_SUPPORTED)
            if not task.running:
                raise DaqmxFault(ERROR_TASK_NOT_RUNNING)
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
        if not self._unread:  # hardware-timed single point: a read takes the next sample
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
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=workers))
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
        )
    except (OSError, ValueError, RuntimeError) as exc:
        print(f"daqmx_fake_server: {exc}", file=sys.stderr)
        return 2
    if args.fail_after is not None:
        servicer.inject(args.error, args.fail_after, args.fail_call, args.fail_times)
    for after in args.late_after:
        servicer.inject_late(after)
    print(address, flush=True)

    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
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
