# SPDX-License-Identifier: Apache-2.0
"""
The stage on an NI-DAQmx card: capacitive-sensor conditioners on AI, piezo amplifiers on AO.

The paper's rig per axis: a 16-bit +/-10 V analog output into the piezo amplifier's input
(0..10 V, gain 100) and an analog input from the capacitive-sensor conditioner (0..10 V for
0..50 um: 0.2 V/um). Through NI's own Python API (``nidaqmx``), either on this machine's NI-DAQmx
driver (``grpc_address=""``) or on an NI gRPC Device Server (``grpc_address="host:port"``).

Timing (docs/hardware.md, "The nidaqmx backend"): the AI task runs hardware-timed single point
(HWTSP) on the card's sample clock at the control rate; it is the master. The AO task is HWTSP
too, clocked off the AI sample clock (``/<device>/ai/SampleClock``), so every AO update happens on
a sample clock edge. Per control period the driver calls ``wait_for_sample_clock()`` (blocks
until the next edge, reports a missed one), ``sample()`` (the AI conversion of that edge, in m)
and ``write(volts)`` (output at the next edge and held until the one after: a value written after
sample k drives the stage from sample k + 1 on, one period of transport delay, as the driver's
realtime mode has with the sim backend).

``nidaqmx`` is imported lazily in :meth:`NidaqmxBackend.connect`; nothing else in the package
imports it. The ``nidaqmx`` 1.7 Task API has no DAQmx Wait For Next Sample Clock; the backend
calls it underneath: the C function ``DAQmxWaitForNextSampleClock`` through the library's loaded
handle (local driver), or the gRPC call ``WaitForNextSampleClock`` through the task's stub (NI
gRPC Device Server). test_nidaqmx_backend.py checks the gRPC path against the real library and
the C path against a stand-in for the C library.

Over gRPC every call is a network round trip (~1-2 ms here), three per period. On a card's clock
(:meth:`NidaqmxBackend.pipeline_calls`, chosen by the driver from its timing budget,
:mod:`ccc_stage_driver.timing_budget`) the waits run on a thread of their own, each sent with an
HWTSP read as the last one returns (:mod:`ccc_stage_driver.sample_clock_chain`): the loop only
takes their answers, so its own wake-ups no longer decide whether a wait reaches the card before
its edge. The reads are matched to the edges by when they came back (``_read_of_edge``). The
write is in flight while the loop takes the next edge; it only has to reach the card before that
edge. A late wait of the chain that lost no sample is counted, not a fault (``_take_edges``).

ROS-free.
"""

from __future__ import annotations

import collections
from collections.abc import Mapping
from concurrent.futures import Future, ThreadPoolExecutor, wait as wait_for_futures
import ctypes
import dataclasses
import math
import re
import threading
import time
from typing import Any, Callable, Optional

import numpy as np
from numpy.typing import NDArray

from ccc_common.amplifier import AMPLIFIER_GAIN_V_PER_V
from ccc_stage_driver.backend import BackendFault, BackendUnavailable
from ccc_stage_driver.sample_clock_chain import chain_depth, EdgeAnswer, SampleClockChain
from ccc_stage_driver.timing_budget import EdgeEstimate

__all__ = [
    "BackendFault",
    "BackendUnavailable",
    "create",
    "LATE_ERROR_CODES",
    "NIDAQMX_PARAMETER_DEFAULTS",
    "NIDAQMX_PARAMETER_DESCRIPTIONS",
    "NidaqmxBackend",
    "NidaqmxSettings",
    "SETTING_PARAMETERS",
    "settings_from_parameters",
    "TERMINAL_CONFIGS",
    "validate_nidaqmx_settings",
]

TERMINAL_CONFIGS = ("RSE", "NRSE", "DIFF", "PSEUDO_DIFF", "DEFAULT")
#: The card's analog range (V): what the AI/AO channel limits may span.
DEVICE_RANGE_V = (-10.0, 10.0)
#: PI D-050 sensor + E-509 conditioner (paper section 2): 0.2 V/um.
SENSOR_V_PER_M_DEFAULT = 2.0e5

#: DAQmx codes that mean "the loop was late", not "the card failed" (nidaqmx.error_codes):
#: read/write not complete before the sample clock, wait detected a missed clock (one, three or
#: more), read/wait detected three or more missed clocks. DAQmx reports them as errors by
#: default (as warnings, positive, with late errors converted to warnings).
LATE_ERROR_CODES = frozenset({-209800, -209801, -209802, -209803, -200843, -201027})
#: Late waits forgiven after arming the missed-clock fault, until one is on time: the loop
#: getting onto a clock that ran on while it was inactive (arm_missed_clock_fault). At least
#: SYNC_WAITS, and as many as fit in SYNC_SECONDS of the clock (sync_waits): a late wait returns
#: at once, off the edges, and over gRPC the wait after it arrives 2-3 ms later, after the next
#: edge about half the time at 200 Hz (with 3 forgiven, most 5 s runs at 200 Hz faulted 0.1-0.6 s
#: after activation).
SYNC_WAITS = 3
SYNC_SECONDS = 0.25


def sync_waits(control_rate_hz: float) -> int:
    """``max(SYNC_WAITS, ceil(SYNC_SECONDS f_s))``: late waits forgiven getting on the clock."""
    return max(SYNC_WAITS, math.ceil(SYNC_SECONDS * control_rate_hz))


#: The driver's ROS parameters of this backend and their defaults (the parameter table is built
#: from these names; settings_from_parameters reads them).
NIDAQMX_PARAMETER_DEFAULTS: dict[str, Any] = {
    "daq_device": "Dev1",
    "daq_ai_channels": ("ai0", "ai1"),
    "daq_ao_channels": ("ao0", "ao1"),
    "daq_terminal_config": "DIFF",
    "daq_ai_min": 0.0,
    "daq_ai_max": 10.0,
    "daq_ao_min": -10.0,
    "daq_ao_max": 10.0,
    "sensor_v_per_m_x": SENSOR_V_PER_M_DEFAULT,
    "sensor_v_per_m_y": SENSOR_V_PER_M_DEFAULT,
    "sensor_offset_v_x": 0.0,
    "sensor_offset_v_y": 0.0,
    "amplifier_gain_x": AMPLIFIER_GAIN_V_PER_V,
    "amplifier_gain_y": AMPLIFIER_GAIN_V_PER_V,
    "daq_grpc_address": "",
}

#: (unit, description) of each parameter, for the parameter table's descriptors and docs.
NIDAQMX_PARAMETER_DESCRIPTIONS: dict[str, tuple[str, str]] = {
    "daq_device": ("", "nidaqmx backend: DAQmx device name (nilsdev / NI MAX), e.g. Dev1"),
    "daq_ai_channels": ("", "nidaqmx backend: x, y sensor inputs on the device, e.g. [ai0, ai1]"),
    "daq_ao_channels": ("", "nidaqmx backend: x, y amplifier outputs, e.g. [ao0, ao1]"),
    "daq_terminal_config": ("", "nidaqmx backend: AI terminal configuration"),
    "daq_ai_min": ("V", "nidaqmx backend: lowest expected sensor voltage (AI range)"),
    "daq_ai_max": ("V", "nidaqmx backend: highest expected sensor voltage (AI range)"),
    "daq_ao_min": (
        "V",
        "nidaqmx backend: AO channel minimum (device range; the guard limits the command)",
    ),
    "daq_ao_max": ("V", "nidaqmx backend: AO channel maximum (device range)"),
    "sensor_v_per_m_x": ("V/m", "nidaqmx backend: sensor conditioner scale, x"),
    "sensor_v_per_m_y": ("V/m", "nidaqmx backend: sensor conditioner scale, y"),
    "sensor_offset_v_x": ("V", "nidaqmx backend: conditioner output at 0 m, x"),
    "sensor_offset_v_y": ("V", "nidaqmx backend: conditioner output at 0 m, y"),
    "amplifier_gain_x": ("V/V", "nidaqmx backend: piezo amplifier gain, x (reporting)"),
    "amplifier_gain_y": ("V/V", "nidaqmx backend: piezo amplifier gain, y (reporting)"),
    "daq_grpc_address": (
        "",
        "nidaqmx backend: host:port of an NI gRPC Device Server; empty: "
        "this machine's NI-DAQmx driver",
    ),
}

_DEVICE = re.compile(r"^[A-Za-z][A-Za-z0-9_-]*$")
_ADDRESS = re.compile(r"^(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")


@dataclasses.dataclass(frozen=True)
class NidaqmxSettings:
    """
    The card, its channels and the signal scaling (V, m; x first).

    ``ai_channels``/``ao_channels`` are physical channel names on ``device`` ("ai0", not
    "Dev1/ai0"). ``ao_min_v``/``ao_max_v`` are the AO channels' range (the card's, -10..10 V);
    the driver's command guard limits the command to the amplifier's input range separately.
    ``sensor_v_per_m``/``sensor_offset_v``: conditioner output ``V = position * scale + offset``.
    ``amplifier_gain`` is for reporting (:meth:`NidaqmxBackend.piezo_volts`) and plausibility.
    ``grpc_address``: "" for this machine's NI-DAQmx driver, else ``host:port`` of an NI gRPC
    Device Server.
    """

    device: str = "Dev1"
    ai_channels: tuple[str, str] = ("ai0", "ai1")
    ao_channels: tuple[str, str] = ("ao0", "ao1")
    terminal_config: str = "DIFF"
    ai_min_v: float = 0.0
    ai_max_v: float = 10.0
    ao_min_v: float = -10.0
    ao_max_v: float = 10.0
    sensor_v_per_m: tuple[float, float] = (SENSOR_V_PER_M_DEFAULT, SENSOR_V_PER_M_DEFAULT)
    sensor_offset_v: tuple[float, float] = (0.0, 0.0)
    amplifier_gain: tuple[float, float] = (AMPLIFIER_GAIN_V_PER_V, AMPLIFIER_GAIN_V_PER_V)
    grpc_address: str = ""


def _finite(value: Any) -> bool:
    return (
        isinstance(value, (int, float, np.integer, np.floating))
        and not isinstance(value, bool)
        and math.isfinite(value)
    )


def _pair(value: Any) -> bool:
    return isinstance(value, (tuple, list)) and len(value) == 2


#: Settings field -> the driver parameter(s) it comes from (named in validation messages).
SETTING_PARAMETERS = {
    "device": "daq_device",
    "ai_channels": "daq_ai_channels",
    "ao_channels": "daq_ao_channels",
    "terminal_config": "daq_terminal_config",
    "ai_min_v/ai_max_v": "daq_ai_min/daq_ai_max",
    "ao_min_v/ao_max_v": "daq_ao_min/daq_ao_max",
    "sensor_v_per_m": "sensor_v_per_m_x/_y",
    "sensor_offset_v": "sensor_offset_v_x/_y",
    "amplifier_gain": "amplifier_gain_x/_y",
    "grpc_address": "daq_grpc_address",
}


def validate_nidaqmx_settings(settings: NidaqmxSettings) -> Optional[str]:
    """
    Everything wrong with ``settings`` as one line ("; "-separated), None when usable.

    Each problem names the field, the driver parameter it comes from and what is admissible.
    """
    problems = []

    def problem(field: str, value: Any, what: str) -> None:
        problems.append(f"{field} ({SETTING_PARAMETERS[field]}) {value!r}: {what}")

    if not isinstance(settings.device, str) or not _DEVICE.match(settings.device):
        problem("device", settings.device, "a DAQmx device name such as Dev1 (nilsdev lists them)")
    for field, kind in (("ai_channels", "ai"), ("ao_channels", "ao")):
        channels = getattr(settings, field)
        if (
            not _pair(channels)
            or not all(isinstance(c, str) and re.match(rf"^{kind}\d+$", c) for c in channels)
            or channels[0] == channels[1]
        ):
            problem(
                field,
                channels,
                f"two different {kind} channels of the device (x, y), e.g. ({kind}0, {kind}1), "
                "without the device prefix",
            )
    if settings.terminal_config not in TERMINAL_CONFIGS:
        problem(
            "terminal_config", settings.terminal_config, "one of " + ", ".join(TERMINAL_CONFIGS)
        )
    low, high = DEVICE_RANGE_V
    for prefix in ("ai", "ao"):
        lo, hi = getattr(settings, f"{prefix}_min_v"), getattr(settings, f"{prefix}_max_v")
        if not (_finite(lo) and _finite(hi) and low <= lo < hi <= high):
            problem(
                f"{prefix}_min_v/{prefix}_max_v",
                (lo, hi),
                f"need {low:g} <= min < max <= {high:g} V (the card's range)",
            )
    for field, check, what in (
        (
            "sensor_v_per_m",
            lambda v: _finite(v) and 1e3 <= v <= 1e9,
            "1e3..1e9 V/m (2e5: 0.2 V/um)",
        ),
        ("sensor_offset_v", lambda v: _finite(v) and low <= v <= high, "-10..10 V"),
        ("amplifier_gain", lambda v: _finite(v) and 0.0 < v <= 1000.0, "0 < gain <= 1000 V/V"),
    ):
        value = getattr(settings, field)
        if not _pair(value) or not all(check(v) for v in value):
            problem(field, value, f"two numbers (x, y) in {what}")
    address = settings.grpc_address
    if not isinstance(address, str):
        problem("grpc_address", address, "a string")
    elif address:
        match = _ADDRESS.match(address)
        if not match or not 1 <= int(match.group(2)) <= 65535:
            problem(
                "grpc_address",
                address,
                "host:port of an NI gRPC Device Server (e.g. 192.168.1.20:31763), or empty for "
                "this machine's NI-DAQmx",
            )
    return "; ".join(problems) if problems else None


def settings_from_parameters(values: Mapping[str, Any]) -> NidaqmxSettings:
    """
    The settings from the driver's parameters (names of NIDAQMX_PARAMETER_DEFAULTS).

    Missing names take their defaults; a value of the wrong type raises ValueError naming it.
    Check the result with :func:`validate_nidaqmx_settings`.
    """
    merged = {
        **NIDAQMX_PARAMETER_DEFAULTS,
        **{k: v for k, v in values.items() if k in NIDAQMX_PARAMETER_DEFAULTS},
    }

    def number(name: str) -> float:
        value = merged[name]
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ValueError(f"{name}={value!r}: must be a number")
        return float(value)

    def text(name: str) -> str:
        if not isinstance(merged[name], str):
            raise ValueError(f"{name}={merged[name]!r}: must be a string")
        return merged[name]

    def channels(name: str) -> tuple[str, str]:
        value = merged[name]
        if isinstance(value, str):
            value = [part.strip() for part in value.split(",")]
        if not _pair(value) or not all(isinstance(item, str) for item in value):
            raise ValueError(f"{name}={merged[name]!r}: must be two channel names (x, y)")
        return value[0], value[1]

    return NidaqmxSettings(
        device=text("daq_device"),
        ai_channels=channels("daq_ai_channels"),
        ao_channels=channels("daq_ao_channels"),
        terminal_config=text("daq_terminal_config"),
        ai_min_v=number("daq_ai_min"),
        ai_max_v=number("daq_ai_max"),
        ao_min_v=number("daq_ao_min"),
        ao_max_v=number("daq_ao_max"),
        sensor_v_per_m=(number("sensor_v_per_m_x"), number("sensor_v_per_m_y")),
        sensor_offset_v=(number("sensor_offset_v_x"), number("sensor_offset_v_y")),
        amplifier_gain=(number("amplifier_gain_x"), number("amplifier_gain_y")),
        grpc_address=text("daq_grpc_address"),
    )


def _first_line(text: Any) -> str:
    for line in str(text).splitlines():
        if line.strip():
            return line.strip()
    return ""


#: Pipelined: how far (periods) a read's answer may come back from its edge's wait's answer and
#: still be that edge's; the read of the edge before comes back a period earlier, the next one
#: a period later.
READ_MATCH_PERIODS = 0.75
#: Call threads of the pipelined gRPC calls: the write, and the read each chained wait sends
#: (it waits for the read before it), with one to spare (the waits have a thread of their own).
PIPELINED_CALLS = 3


def started_thread_pool(workers: int, name: str) -> ThreadPoolExecutor:
    """
    A pool of ``workers`` threads, all started now.

    A pool starts a thread when a task finds none idle: in a loop, a start of 0.1-6 ms (traced)
    at the first period that has as many calls in flight.
    """
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix=name)
    all_running = threading.Barrier(workers)
    for started in [pool.submit(all_running.wait, 10.0) for _ in range(workers)]:
        started.result()
    return pool


class NidaqmxBackend:
    """
    The stage through NI-DAQmx: HWTSP AI on the sample clock, AO clocked off it.

    ``connect()`` (or its alias ``open()``) before use, ``close(safe_volts)`` at the end (never
    raises). Per period: ``wait_for_sample_clock()``, ``sample()``, ``write(volts)``. Mid-run
    DAQmx errors raise :class:`~ccc_stage_driver.backend.BackendFault` (one line with the DAQmx
    code); a late/missed sample clock is not an error: ``wait_for_sample_clock`` returns True and
    counts it in ``late_sample_clocks``. Opening problems raise
    :class:`~ccc_stage_driver.backend.BackendUnavailable` (one line: what is missing, the fix).
    """

    #: The card's sample clock paces the loop (the driver calls wait_for_sample_clock).
    hardware_timed = True

    def __init__(
        self,
        settings: NidaqmxSettings,
        control_rate_hz: float,
        initial_command: NDArray[np.float64],
        *,
        rpc_timeout_s: float = 5.0,
        connect_timeout_s: float = 3.0,
    ) -> None:
        reason = validate_nidaqmx_settings(settings)
        if reason:
            raise ValueError(f"nidaqmx backend settings: {reason}")
        if not _finite(control_rate_hz) or control_rate_hz <= 0.0:
            raise ValueError(f"control_rate_hz must be a positive number, got {control_rate_hz!r}")
        command = np.asarray(initial_command, dtype=float).reshape(2)
        if not np.isfinite(command).all():
            raise ValueError(f"initial_command must be finite, got {command}")
        self.settings = settings
        self.control_rate_hz = float(control_rate_hz)
        self.initial_command = command.copy()
        #: Sample clocks the loop was late for (missed edges, late reads/writes) since connect().
        self.late_sample_clocks = 0
        #: Sample clocks waited for since connect().
        self.samples = 0
        #: Pipelined: edges whose samples nobody read (the chain's late waits, see _take_edges).
        self.lost_samples = 0
        #: How long one wait/read/write may take before DAQmx times out (s).
        self.io_timeout_s = max(1.0, 10.0 / self.control_rate_hz)
        self.rpc_timeout_s = float(rpc_timeout_s)
        self.connect_timeout_s = float(connect_timeout_s)
        self._scale = np.array(settings.sensor_v_per_m, dtype=float)
        self._offset = np.array(settings.sensor_offset_v, dtype=float)
        self._volts = np.zeros(2)
        self._command = np.zeros(2)
        self._nidaqmx: Any = None
        self._channel: Any = None  # raw grpc channel (closed at close())
        self._grpc_options: Any = None
        self._wait_request: Any = None
        self._ai: Any = None
        self._ao: Any = None
        self._reader: Any = None
        self._writer: Any = None
        self._running = False
        self._late_write = False
        self._opened = False
        self._closed = False
        self._late_is_fault = False
        self._forgive_late = 0  # late waits still forgiven after arming
        self._pipelined = False
        self._write_request: Any = None  # gRPC: the AO write and the AI read, built once
        self._read_request: Any = None
        self._write_future: Any = None  # pipelined: the calls in flight
        # pipelined: the reads in flight or answered, in order (bounded: stale ones are dropped)
        self._reads: collections.deque[Future] = collections.deque(maxlen=64)
        self._newest_wait_ns: Optional[int] = None  # pipelined: the edge sample() reads
        self._call_threads: Optional[ThreadPoolExecutor] = None  # pipelined: who makes them
        self._chain: Optional[SampleClockChain] = None  # pipelined: the waits and their reads
        self._skipped_edges = 0  # pipelined: edges whose samples the loop took too late
        self._edges = EdgeEstimate(1e9 / self.control_rate_hz)  # pipelined: the card's edges
        self._late_by_periods = 0.0  # pipelined: the last late answer, after the edge before
        self._in_flight = np.zeros(2)
        self._acknowledged: Optional[NDArray[np.float64]] = None

    @property
    def acknowledged_output(self) -> Optional[NDArray[np.float64]]:
        """The last amplifier command (V) a write of which DAQmx confirmed; None before any."""
        return None if self._acknowledged is None else self._acknowledged.copy()

    # ------------------------------------------------------------------ description

    @property
    def where(self) -> str:
        """``local NI-DAQmx`` or ``NI gRPC Device Server host:port``."""
        address = self.settings.grpc_address
        return f"NI gRPC Device Server {address}" if address else "local NI-DAQmx"

    def describe(self) -> str:
        """One line: device, channels, ranges, scaling, rate and where DAQmx runs."""
        s = self.settings
        return (
            f"nidaqmx {s.device}: {','.join(s.ai_channels)} ({s.terminal_config}, "
            f"{s.ai_min_v:g}..{s.ai_max_v:g} V, {s.sensor_v_per_m[0] * 1e-6:g}/"
            f"{s.sensor_v_per_m[1] * 1e-6:g} V/um) -> {','.join(s.ao_channels)} "
            f"({s.ao_min_v:g}..{s.ao_max_v:g} V, amplifier gain {s.amplifier_gain[0]:g}/"
            f"{s.amplifier_gain[1]:g}), HWTSP {self.control_rate_hz:g} Hz, {self.where}"
        )

    def piezo_volts(self, command: NDArray[np.float64]) -> NDArray[np.float64]:
        """The amplifier output (V on the piezo) a command (V) asks for: command * gain."""
        return np.asarray(command, dtype=float).reshape(2) * np.array(self.settings.amplifier_gain)

    def position_range_m(self) -> NDArray[np.float64]:
        """(2, 2) [[x_min, x_max], [y_min, y_max]] m the AI range can measure."""
        s = self.settings
        low = (s.ai_min_v - self._offset) / self._scale
        high = (s.ai_max_v - self._offset) / self._scale
        return np.stack([np.minimum(low, high), np.maximum(low, high)], axis=1)

    # ------------------------------------------------------------------ open

    def open(self) -> None:  # noqa: A003 (the name in issue #9's interface)
        """Same as :meth:`connect`."""
        self.connect()

    def connect(self) -> None:
        """
        Create and start the tasks; the output is ``initial_command`` from now on.

        AI: both channels, HWTSP at the control rate on the onboard clock. AO: both channels; the
        initial command is written on demand (the DAC takes it at once), then the task is timed
        HWTSP off ``/<device>/ai/SampleClock``, started, and the initial command written again for
        the first edge; then the AI starts. Raises :class:`BackendUnavailable` (one line) when
        anything is missing.
        """
        if self._opened:
            raise BackendUnavailable("nidaqmx backend: connect() was already called")
        self._opened = True
        try:
            import nidaqmx
            import nidaqmx.errors
            import nidaqmx.stream_readers
            import nidaqmx.stream_writers
        except ImportError as exc:
            raise BackendUnavailable(
                f"nidaqmx (NI's Python API) is not installed ({_first_line(exc)}): "
                "pip install 'nidaqmx[grpc]'"
            ) from None
        self._nidaqmx = nidaqmx
        try:
            if self.settings.grpc_address:
                self._connect()
            self._configure()
        except BackendUnavailable:
            self._teardown(None)
            raise
        except nidaqmx.errors.DaqNotFoundError:
            self._teardown(None)
            raise BackendUnavailable(
                "NI-DAQmx driver not found on this machine: install NI-DAQmx for Linux "
                "(Ubuntu 24.04) or set daq_grpc_address to an NI gRPC Device Server"
            ) from None
        except nidaqmx.errors.DaqNotSupportedError as exc:
            self._teardown(None)
            raise BackendUnavailable(
                f"NI-DAQmx does not support this platform ({_first_line(exc)}): set "
                "daq_grpc_address to an NI gRPC Device Server on a supported machine"
            ) from None
        except Exception as exc:
            self._teardown(None)
            raise BackendUnavailable(self._open_problem(exc)) from None

    def _connect(self) -> None:
        try:
            import grpc
        except ImportError:
            raise BackendUnavailable(
                "grpcio is missing for daq_grpc_address: pip install 'nidaqmx[grpc]'"
            ) from None
        address = self.settings.grpc_address
        self._channel = grpc.insecure_channel(address)
        try:
            grpc.channel_ready_future(self._channel).result(timeout=self.connect_timeout_s)
        except grpc.FutureTimeoutError:
            raise BackendUnavailable(
                f"NI gRPC Device Server at {address} is unreachable (no connection within "
                f"{self.connect_timeout_s:g} s): start it on the DAQ machine or fix "
                "daq_grpc_address"
            ) from None
        channel = grpc.intercept_channel(
            self._channel, _deadline_interceptor(grpc, self.rpc_timeout_s)
        )
        self._grpc_options = self._nidaqmx.GrpcSessionOptions(channel, "")

    def _new_task(self) -> Any:
        if self._grpc_options is not None:
            return self._nidaqmx.Task(grpc_options=self._grpc_options)
        return self._nidaqmx.Task()

    def _configure(self) -> None:
        nidaqmx = self._nidaqmx
        constants = nidaqmx.constants
        s = self.settings
        hwtsp = constants.AcquisitionType.HW_TIMED_SINGLE_POINT
        self._ai = self._new_task()
        for channel in s.ai_channels:
            self._ai.ai_channels.add_ai_voltage_chan(
                f"{s.device}/{channel}",
                terminal_config=constants.TerminalConfiguration[s.terminal_config],
                min_val=s.ai_min_v,
                max_val=s.ai_max_v,
            )
        self._ai.timing.cfg_samp_clk_timing(self.control_rate_hz, sample_mode=hwtsp)
        self._ao = self._new_task()
        for channel in s.ao_channels:
            self._ao.ao_channels.add_ao_voltage_chan(
                f"{s.device}/{channel}", min_val=s.ao_min_v, max_val=s.ao_max_v
            )
        self._writer = nidaqmx.stream_writers.AnalogMultiChannelWriter(
            self._ao.out_stream, auto_start=True
        )
        self._writer.verify_array_shape = False  # saves a channel-count query per write
        self._command[:] = self.initial_command
        self._writer.write_one_sample(self._command, timeout=self.io_timeout_s)  # on demand
        self._ao.stop()
        self._ao.timing.cfg_samp_clk_timing(
            self.control_rate_hz, source=f"/{s.device}/ai/SampleClock", sample_mode=hwtsp
        )
        self._writer.auto_start = False
        self._reader = nidaqmx.stream_readers.AnalogMultiChannelReader(self._ai.in_stream)
        self._reader.verify_array_shape = False
        self._acknowledged = self._command.copy()
        self._ao.start()
        self._writer.write_one_sample(self._command, timeout=self.io_timeout_s)  # first edge
        if self._grpc_options is not None:
            from nidaqmx._stubs import nidaqmx_pb2

            self._wait_request = nidaqmx_pb2.WaitForNextSampleClockRequest(
                task=self._ai._handle, timeout=self.io_timeout_s
            )
            group_by_channel = nidaqmx.constants.FillMode.GROUP_BY_CHANNEL.value
            self._read_request = nidaqmx_pb2.ReadAnalogF64Request(
                task=self._ai._handle,
                num_samps_per_chan=1,
                timeout=self.io_timeout_s,
                fill_mode_raw=group_by_channel,
                array_size_in_samps=2,
            )
            self._write_request = nidaqmx_pb2.WriteAnalogF64Request(
                task=self._ao._handle,
                num_samps_per_chan=1,
                auto_start=False,
                timeout=self.io_timeout_s,
                data_layout_raw=group_by_channel,
            )
        self._ai.start()
        self._running = True

    def _open_problem(self, exc: BaseException) -> str:
        """One line for an exception raised while opening: DAQmx code, text and the fix."""
        errors = self._nidaqmx.errors
        s = self.settings
        if isinstance(exc, errors.DaqError):
            hint = {
                -200220: f"device {s.device!r} not found: check daq_device (nilsdev lists the "
                "devices)",
                -201003: f"device {s.device!r} cannot be accessed: is it powered, connected and "
                "not reserved by another program?",
                -200170: f"a channel of {s.ai_channels}/{s.ao_channels} does not exist on "
                f"{s.device}: check daq_ai_channels/daq_ao_channels",
                -50103: f"{s.device} is in use by another task or program: stop it (or reset the "
                "device) and retry",
            }.get(exc.error_code, "")
            text = f"DAQmx error {exc.error_code} opening {s.device} ({self.where}): "
            return text + (f"{hint} ({_first_line(exc)})" if hint else _first_line(exc))
        if isinstance(exc, errors.RpcError):
            return (
                f"{self.where} did not answer ({_rpc_code(exc)}: {_first_line(exc.description)}):"
                " start it on the DAQ machine or fix daq_grpc_address"
            )
        return f"nidaqmx backend could not open {s.device} ({self.where}): " + _one_line(exc)

    # ------------------------------------------------------------------ the loop

    def _require_running(self) -> None:
        if not self._running:
            raise BackendFault(
                "nidaqmx backend is not open (connect() it; after close() or a failed connect "
                "it stays closed)"
            )

    def _fault(self, operation: str, exc: BaseException) -> BackendFault:
        errors = self._nidaqmx.errors
        if isinstance(exc, errors.DaqError):
            return BackendFault(
                f"DAQmx error {exc.error_code} in {operation} on {self.settings.device} "
                f"({self.where}): {_first_line(exc)}"
            )
        if isinstance(exc, errors.RpcError):
            return BackendFault(
                f"{self.where} failed in {operation}: {_rpc_code(exc)}: "
                f"{_first_line(exc.description)}"
            )
        return BackendFault(f"nidaqmx {operation} failed ({self.where}): {_one_line(exc)}")

    def _wait(self) -> bool:
        """One DAQmx Wait For Next Sample Clock on the AI task; True when late."""
        if self._wait_request is not None:  # gRPC: the call the NI server offers
            interpreter = self._ai._interpreter
            response = interpreter._invoke(
                interpreter._client.WaitForNextSampleClock, self._wait_request
            )
            return self._wait_answer(response)
        from nidaqmx._lib import c_bool32, lib_importer  # the C API through nidaqmx's handle

        function = lib_importer.windll.DAQmxWaitForNextSampleClock
        if function.argtypes is None:
            with function.arg_lock:
                if function.argtypes is None:
                    function.argtypes = [
                        lib_importer.task_handle,
                        ctypes.c_double,
                        ctypes.POINTER(c_bool32),
                    ]
        is_late = c_bool32()
        code = function(self._ai._handle, self.io_timeout_s, ctypes.byref(is_late))
        if code < 0 and code not in LATE_ERROR_CODES:
            self._ai._interpreter.check_for_error(code)
        return bool(is_late.value) or (code != 0 and -abs(code) in LATE_ERROR_CODES)

    def pipeline_calls(self, enabled: bool) -> bool:
        """
        ``enabled``: keep each period's write, wait and read in flight together (gRPC only).

        Only on a card's clock, which runs whoever waits: on an emulator's virtual clock the wait
        makes the edge, and a write that reached it after the wait would go out an edge late.
        Returns whether the calls are now pipelined (never with the local driver, whose calls
        take microseconds).
        """
        self._settle()
        self._pipelined = bool(enabled) and self._write_request is not None and self._running
        if self._pipelined and self._call_threads is None:
            self._call_threads = started_thread_pool(PIPELINED_CALLS, "daqmx call")
        if self._pipelined and self._chain is None:
            client = self._ai._interpreter._client
            self._chain = SampleClockChain(
                lambda: client.WaitForNextSampleClock(
                    self._wait_request, timeout=self.io_timeout_s
                ),
                lambda previous: self._call_threads.submit(self._read_after, previous),
                chain_depth(self.control_rate_hz),
                goes_on=_is_late_reply,
                name="daqmx sample clock",
            )
        return self._pipelined

    def _in_flight_call(self, method: Any, request: Any) -> Any:
        """
        ``method(request)`` made on a call thread: its future (``result()``, ``cancel()``).

        Not grpc's ``method.future``: its channel starts a Python thread whenever no call is in
        flight, so once a period here. That start took 0.1-1.5 ms, up to 6 ms (traced at
        200 Hz), and a slow one put the wait after its edge: a missed clock. The call threads
        are started once, before the loop (inheriting its real-time policy). A call nobody took
        (a read after an error) keeps its thread until it returns, within ``io_timeout_s``.
        """
        assert self._call_threads is not None
        return self._call_threads.submit(method, request, timeout=self.io_timeout_s)

    def _read_after(self, previous: Optional[Future]) -> tuple[Any, int]:
        """The HWTSP read once ``previous`` (the read before) is answered: (response, when)."""
        if previous is not None:
            wait_for_futures([previous], timeout=self.io_timeout_s)
        client = self._ai._interpreter._client
        response = client.ReadAnalogF64(self._read_request, timeout=self.io_timeout_s)
        return response, time.monotonic_ns()

    def _answer(self, future: Any) -> Any:
        """The response of a gRPC future; its error as nidaqmx raises it (DaqError, RpcError)."""
        try:
            return future.result()
        except Exception as exc:
            self._raise_as_nidaqmx(exc)

    def _raise_as_nidaqmx(self, exc: BaseException) -> Any:
        """Raise a call's error as nidaqmx would have (a gRPC error: DaqError or RpcError)."""
        import grpc

        if isinstance(exc, grpc.RpcError):
            self._ai._interpreter._handle_rpc_error(exc)
        raise exc

    def _settle(self) -> None:
        """Forget the pipelined calls in flight (after an error, before close or a new mode)."""
        if self._chain is not None:
            self._chain.stop()
        for future in (self._write_future, *self._reads):
            if future is not None:
                future.cancel()
        self._write_future, self._newest_wait_ns = None, None
        self._reads.clear()

    def _settle_write(self) -> None:
        """The answer of the pipelined write; its DAQmx error raised as a write fault."""
        future, self._write_future = self._write_future, None
        if future is None:
            return
        try:
            self._answer(future)
        except self._nidaqmx.errors.DaqError as exc:
            if exc.error_code not in LATE_ERROR_CODES:
                raise self._fault("write of the amplifier outputs", exc) from None
            self._late_write = True
            return
        except Exception as exc:
            raise self._fault("write of the amplifier outputs", exc) from None
        self._acknowledged = self._in_flight.copy()

    def _wait_answer(self, response: Any) -> bool:
        """
        Late, from a WaitForNextSampleClock response; its error raised.

        ni/grpc-device sends a DAQmx error as gRPC UNKNOWN with the code in ``ni-error``
        (raised by ``_answer``/``_invoke``); older servers put it in ``status`` of an OK reply,
        as they do a warning (+209802 with late errors converted to warnings).
        """
        if response.status < 0 and response.status not in LATE_ERROR_CODES:
            self._ai._interpreter._check_for_error_from_response(response.status)
        return bool(response.is_late) or -abs(response.status) in LATE_ERROR_CODES

    def _take_edges(self) -> tuple[int, bool, int]:
        """
        Pipelined: the edges the chain waited for since the last take; (how many, late, lost).

        The newest edge's read is the sample; the older edges' samples the loop came back too
        late for (counted in :meth:`take_skipped_edges`). A late wait of the chain (it reached
        the card after its edge: the transport, not the loop) loses nothing as long as it and
        its read arrived before the edge after: the read takes that edge's sample, and the
        output does not depend on the wait (a write is latched at the edge after it arrives).
        Lost: edges whose samples nobody read, from when the late answers came back against
        the edges estimated from the on-time ones (conservative: an answer 3/4 of a period or
        more after the edge it was sent for counts as one more edge,
        :class:`~ccc_stage_driver.timing_budget.EdgeEstimate`).
        """
        assert self._chain is not None
        answers = self._chain.take(self.io_timeout_s + self.rpc_timeout_s)
        newest = answers[-1]
        self._skipped_edges += len(answers) - 1
        self._reads.extend(answer.read for answer in answers if answer.read is not None)
        self._newest_wait_ns = newest.returned_ns
        late_any, lost = False, 0
        for answer in answers:
            late = self._late_answer(answer)
            if late:
                returned_ns = answer.returned_ns
                if self._edges.edge_ns is not None:
                    self._late_by_periods = (
                        returned_ns - self._edges.edge_ns
                    ) / self._edges.period_ns
                lost += self._edges.edges_since(returned_ns) - 1
                self._edges.late(returned_ns)
            else:
                self._edges.on_time(answer.returned_ns)
            late_any = late_any or late
        return len(answers), late_any, lost

    def _late_answer(self, answer: EdgeAnswer) -> bool:
        """Late, from one wait's answer; a DAQmx error other than "late" raised."""
        try:
            return bool(self._wait_answer(self._response(answer)))
        except self._nidaqmx.errors.DaqError as exc:
            if exc.error_code not in LATE_ERROR_CODES:
                raise
            return True

    def _response(self, answer: EdgeAnswer) -> Any:
        """An answer's response; its error as nidaqmx raises it (DaqError, RpcError)."""
        if answer.error is not None:
            self._raise_as_nidaqmx(answer.error)
        return answer.response

    def arm_missed_clock_fault(self, armed: bool) -> None:
        """
        ``armed``: a missed sample clock raises :class:`BackendFault` once (the driver's fault).

        The waits after arming are forgiven until one is on time, at most ``sync_waits`` of them:
        the card's clock ran on while nobody waited (configured but inactive, or after a ramp),
        so DAQmx reports missed edges for the first, and a late wait returns at once, off the
        edges, so over a slow transport the next may be late too. A fault disarms (the driver
        keeps sampling while it ramps to the safe value); so does ``armed=False`` (the driver's
        ramps: counted only). Unarmed, late waits are counted only. With the pipelined calls
        every miss in the first ``sync_waits`` edges is forgiven: the chain's reads and waits
        find each other there (a read sent before its edge whose sample was taken answers with
        the next one, :meth:`_read_of_edge`).
        """
        self._late_is_fault = bool(armed)
        self._forgive_late = sync_waits(self.control_rate_hz) if armed else 0
        if armed and self._chain is not None:  # a new run: no answer from before it
            self._chain.stop()
            self._skipped_edges = 0
            self._edges.reset()

    def take_skipped_edges(self) -> int:
        """
        Edges since the last call whose samples the loop took too late (lost; HWTSP has none).

        Only with pipelined calls: the waits then go on without the loop
        (:mod:`ccc_stage_driver.sample_clock_chain`), and a loop that came back late finds the
        edges it did not take. Otherwise the loop's own wait is late instead.
        """
        skipped, self._skipped_edges = self._skipped_edges, 0
        return skipped

    def wait_for_sample_clock(self) -> bool:
        """
        Block until the next sample clock edge; True when the loop was late for it.

        Late: DAQmx saw a sample clock edge pass since the previous wait (the loop missed a
        period), or the last write did not complete before its edge. Counted in
        ``late_sample_clocks``; when armed (:meth:`arm_missed_clock_fault`) it then raises
        :class:`BackendFault`. Any other DAQmx problem raises :class:`BackendFault`.
        """
        self._require_running()
        edges, lost = 1, None
        try:
            if self._pipelined:
                edges, late, lost = self._take_edges()
            else:
                late = self._wait()
        except self._nidaqmx.errors.DaqError as exc:
            if exc.error_code not in LATE_ERROR_CODES:
                self._settle()
                raise self._fault("wait for the sample clock", exc) from None
            late = True
        except Exception as exc:
            self._settle()
            raise self._fault("wait for the sample clock", exc) from None
        try:
            self._settle_write()
        except BackendFault:
            self._settle()
            raise
        self.samples += edges
        if self._late_write:
            late, self._late_write = True, False
        if late:
            self.late_sample_clocks += 1
        if lost is None:  # one call after the other: forgiven until a wait is on time
            forgiven = late and self._forgive_late > 0
            self._forgive_late = self._forgive_late - 1 if forgiven else 0
        else:  # pipelined: the first sync_waits edges after arming (reads and waits pair up)
            forgiven = self._forgive_late > 0
            self._forgive_late = max(0, self._forgive_late - edges)
            self.lost_samples += lost
        # a late wait of the chain that lost no sample changed nothing on the card: counted only
        missed = late if lost is None else lost > 0
        if missed and self._late_is_fault and not forgiven:
            self._late_is_fault = False
            what = (
                "the loop was late for edge {edge}; the output held one period longer"
                if lost is None
                else "the wait and the read for edge {edge} reached the card after the edge "
                f"after it: a sample was lost (their answers came {self._late_by_periods:.2f} "
                "periods after the edge before)"
            )
            raise BackendFault(
                f"missed sample clock on {self.settings.device} ({self.where}): "
                + what.format(edge=self.samples)
                + f" ({self.late_sample_clocks} late of {self.samples})"
            )
        return late

    def sample(self) -> NDArray[np.float64]:
        """The AI conversion of this sample clock edge: (x, y) position in m."""
        self._require_running()
        wait_ns, self._newest_wait_ns = self._newest_wait_ns, None
        response: Any = True
        try:
            if wait_ns is not None:  # pipelined: the read answered at this edge
                response = self._read_of_edge(wait_ns)
                if response is not None:
                    self._ai._interpreter._check_for_error_from_response(
                        response.status, samps_per_chan_read=response.samps_per_chan_read
                    )
                    self._volts[:] = response.read_array
            else:
                self._reader.read_one_sample(self._volts, timeout=self.io_timeout_s)
        except Exception as exc:
            self._settle()
            raise self._fault("read of the sensor inputs", exc) from None
        if response is None:
            self._lost_sample()
        return (self._volts - self._offset) / self._scale

    def _read_of_edge(self, wait_ns: int) -> Any:
        """
        Pipelined: the read answered at the edge whose wait returned at ``wait_ns``; None: lost.

        Reads are matched to edges by when they came back, within READ_MATCH_PERIODS of the
        wait: a read that reached the card after its edge's sample was taken waits for the next
        edge and answers with that one (seen: every read of a 200 Hz run one edge ahead of its
        wait, so each sample a period newer than its stamp). Earlier reads are dropped; a later
        one is kept for the next edge, and this edge's sample is lost (:meth:`_lost_sample`).
        The wait's and the read's answers of one edge come back up to a few ms apart here.
        """
        window_ns = READ_MATCH_PERIODS * self._edges.period_ns
        while self._reads:
            head = self._reads[0]
            remaining_ns = wait_ns + window_ns - time.monotonic_ns()
            wait_for_futures([head], timeout=max(0.0, remaining_ns / 1e9))
            if not head.done():
                return None  # it waits for the next edge: that edge's sample
            self._reads.popleft()
            response, answered_ns = self._answer(head)
            if answered_ns >= wait_ns - window_ns:
                return response
        return None

    def _lost_sample(self) -> None:
        """No read took this edge's sample: the last one again, counted; a fault when armed."""
        self.lost_samples += 1
        if self._late_is_fault and not self._forgive_late:
            self._late_is_fault = False
            raise BackendFault(
                f"missed sample clock on {self.settings.device} ({self.where}): no read took "
                f"the sample of edge {self.samples} (it reached the card after the edge after "
                "it); the last sample was used again"
            )

    def write(self, volts: NDArray[np.float64]) -> None:
        """Amplifier input (x, y) in V: output at the next sample clock edge, held to the next."""
        command = np.asarray(volts, dtype=float).reshape(2)
        if not np.isfinite(command).all():
            raise ValueError(f"amplifier command must be finite, got {command}")
        self._require_running()
        self._command[:] = command
        if self._pipelined:  # answered while the wait runs (wait_for_sample_clock settles it)
            self._settle_write()
            del self._write_request.write_array[:]
            self._write_request.write_array.extend(self._command)
            self._in_flight[:] = self._command
            client = self._ao._interpreter._client
            self._write_future = self._in_flight_call(client.WriteAnalogF64, self._write_request)
            return
        try:
            self._writer.write_one_sample(self._command, timeout=self.io_timeout_s)
        except self._nidaqmx.errors.DaqError as exc:
            if exc.error_code not in LATE_ERROR_CODES:
                raise self._fault("write of the amplifier outputs", exc) from None
            self._late_write = True  # written, but it goes out one edge later
        except Exception as exc:
            raise self._fault("write of the amplifier outputs", exc) from None
        self._acknowledged = self._command.copy()

    def true_position(self) -> None:
        """Unknown on hardware."""
        return None

    # ------------------------------------------------------------------ close

    def close(self, safe_volts: NDArray[np.float64]) -> Optional[str]:
        """
        Leave the amplifier inputs at ``safe_volts``, stop and clear the tasks; never raises.

        The safe value is written to the running AO task and one sample clock waited for (so it is
        output), then both tasks are stopped and cleared, and finally the safe value is written
        once more on demand through a fresh AO task (so it is the last value the DAC took even if
        the clock had stopped). Idempotent. Returns None, or one line naming what failed.
        """
        if self._closed:
            return None
        self._closed = True
        try:
            safe = np.asarray(safe_volts, dtype=float).reshape(2)
            if not np.isfinite(safe).all():
                raise ValueError(f"safe value must be finite, got {safe}")
        except (TypeError, ValueError) as exc:
            problem = f"bad safe value ({_one_line(exc)}); the outputs were left as they were"
            rest = self._teardown(None)
            return problem + (f"; {rest}" if rest else "")
        return self._teardown(safe)

    def _teardown(self, safe: Optional[NDArray[np.float64]]) -> Optional[str]:
        problems: list[str] = []
        unreachable = False

        def step(what: str, action: Callable[[], Any]) -> None:
            nonlocal unreachable
            if unreachable:
                return
            try:
                action()
            except Exception as exc:
                problems.append(f"{what}: {self._close_problem(exc)}")
                unreachable = self._is_unreachable(exc)

        self._running = False
        if self._pipelined:  # a write still in flight may have gone out: take its answer
            try:
                self._settle_write()
            except BackendFault:
                pass
        self._settle()
        self._pipelined = False
        if self._chain is not None:  # its wait back first: the safe value's wait is the only one
            self._chain.close(settle_s=min(1.0, 2.0 / self.control_rate_hz))
            self._chain = None
        if self._call_threads is not None:
            self._call_threads.shutdown(wait=False, cancel_futures=True)
            self._call_threads = None
        if safe is not None and self._writer is not None and self._ai is not None:
            self._command[:] = safe

            def latch() -> None:
                self._writer.write_one_sample(self._command, timeout=self.io_timeout_s)
                self._acknowledged = self._command.copy()
                try:
                    self._wait()
                except self._nidaqmx.errors.DaqError as exc:
                    if exc.error_code not in LATE_ERROR_CODES:
                        raise

            step("write the safe value", latch)
        for name, task in (("AI", self._ai), ("AO", self._ao)):
            if task is not None:
                step(f"stop the {name} task", task.stop)
        for name, task in (("AI", self._ai), ("AO", self._ao)):
            if task is not None:
                step(f"clear the {name} task", task.close)
        had_tasks = self._ao is not None
        self._ai = self._ao = self._reader = self._writer = None
        self._wait_request = self._read_request = self._write_request = None
        if safe is not None and had_tasks:
            step("write the safe value on demand", lambda: self._static_write(safe))
        if self._channel is not None:
            try:
                self._channel.close()
            except Exception as exc:
                problems.append(f"close the gRPC channel: {_one_line(exc)}")
            self._channel = None
        self._grpc_options = None
        if unreachable:
            problems.append("the remaining steps were skipped (DAQmx unreachable)")
        return "; ".join(problems) if problems else None

    def _static_write(self, safe: NDArray[np.float64]) -> None:
        s = self.settings
        task = self._new_task()
        try:
            for channel in s.ao_channels:
                task.ao_channels.add_ao_voltage_chan(
                    f"{s.device}/{channel}", min_val=s.ao_min_v, max_val=s.ao_max_v
                )
            writer = self._nidaqmx.stream_writers.AnalogMultiChannelWriter(
                task.out_stream, auto_start=True
            )
            writer.verify_array_shape = False
            writer.write_one_sample(np.array(safe, dtype=float), timeout=self.io_timeout_s)
            self._acknowledged = np.array(safe, dtype=float)
        finally:
            task.close()

    def _close_problem(self, exc: BaseException) -> str:
        errors = self._nidaqmx.errors if self._nidaqmx is not None else None
        if errors is not None and isinstance(exc, errors.DaqError):
            return f"DAQmx error {exc.error_code}: {_first_line(exc)}"
        if errors is not None and isinstance(exc, errors.RpcError):
            return f"{self.where}: {_rpc_code(exc)}: {_first_line(exc.description)}"
        return _one_line(exc)

    def _is_unreachable(self, exc: BaseException) -> bool:
        errors = self._nidaqmx.errors if self._nidaqmx is not None else None
        return (
            errors is not None
            and isinstance(exc, errors.RpcError)
            and _rpc_code(exc) in ("UNAVAILABLE", "DEADLINE_EXCEEDED")
        )


def create(
    control_rate_hz: float, parameters: Mapping[str, Any], initial_command: NDArray[np.float64]
) -> NidaqmxBackend:
    """
    The driver's factory (:data:`ccc_stage_driver.backend.BACKEND_CLASSES`).

    ``parameters``: the driver's parameter values (the names of NIDAQMX_PARAMETER_DEFAULTS; missing
    ones take their defaults). Bad values raise ValueError naming them. Nothing is opened yet.
    """
    return NidaqmxBackend(settings_from_parameters(parameters), control_rate_hz, initial_command)


def _is_late_reply(exc: BaseException) -> bool:
    """A gRPC error with a DAQmx "late" code (``ni-error`` trailer, as ni/grpc-device sends)."""
    metadata = getattr(exc, "trailing_metadata", None)
    try:
        entries = metadata() if callable(metadata) else ()
        codes = [int(entry.value) for entry in entries or () if entry.key == "ni-error"]
    except (TypeError, ValueError, AttributeError):
        return False
    return any(code in LATE_ERROR_CODES for code in codes)


def _rpc_code(exc: Any) -> str:
    code = getattr(exc, "rpc_code", None)
    return getattr(code, "name", str(code))


def _one_line(exc: BaseException) -> str:
    text = _first_line(exc)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class _CallDetails(
    collections.namedtuple(
        "_CallDetails",
        ("method", "timeout", "metadata", "credentials", "wait_for_ready", "compression"),
    )
):
    """The fields of grpc.ClientCallDetails, with the deadline filled in."""


def _deadline_interceptor(grpc: Any, timeout_s: float) -> Any:
    """A grpc client interceptor giving every call that has none a deadline of ``timeout_s``."""

    class Deadline(grpc.UnaryUnaryClientInterceptor):
        """Fills in the deadline of a unary call."""

        def intercept_unary_unary(self, continuation: Any, details: Any, request: Any) -> Any:
            if details.timeout is None:
                details = _CallDetails(
                    details.method,
                    timeout_s,
                    details.metadata,
                    details.credentials,
                    getattr(details, "wait_for_ready", None),
                    getattr(details, "compression", None),
                )
            return continuation(details, request)

    return Deadline()
