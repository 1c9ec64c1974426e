# SPDX-License-Identifier: Apache-2.0
"""
The nidaqmx backend through the real ``nidaqmx`` library against the fake NI gRPC Device Server.

No ROS and no NI hardware: :mod:`ccc_stage_driver.daqmx_fake_server` serves NI-DAQmx's gRPC
service (nidaqmx's own stubs) in front of the ccc_sim stage on a virtual sample clock, and
:class:`ccc_stage_driver.nidaqmx_backend.NidaqmxBackend` reaches it through ``nidaqmx.Task`` with
``GrpcSessionOptions``, exactly as it reaches NI's server next to a real card. Checked: the open /
sample / write / close cycle, a closed loop of the project's controller equal to the same loop
over the sim backend, injected DAQmx errors and late sample clocks, a killed and a frozen server
(one line, no hang), the safe value as the last AO write, and the missing-driver message.

Skipped when nidaqmx or grpcio is not installed (``pip install "nidaqmx[grpc]"``).
"""

from __future__ import annotations

import ctypes.util
import dataclasses
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any, Iterator

import numpy as np
import pytest

pytest.importorskip("nidaqmx", reason='nidaqmx is not installed (pip install "nidaqmx[grpc]")')
pytest.importorskip("grpc", reason='grpcio is not installed (pip install "nidaqmx[grpc]")')

from ccc_stage_driver import backend as boundary  # noqa: E402
from ccc_stage_driver.daqmx_fake_server import start_server  # noqa: E402
from ccc_stage_driver.nidaqmx_backend import (  # noqa: E402
    BackendFault,
    BackendUnavailable,
    create,
    NIDAQMX_PARAMETER_DEFAULTS,
    NidaqmxBackend,
    NidaqmxSettings,
    settings_from_parameters,
    sync_waits,
    validate_nidaqmx_settings,
)
from ccc_stage_driver.sim_backend import SimBackend  # noqa: E402

RATE = 1000.0
SRC = Path(__file__).resolve().parents[2]
PYTHONPATH = os.pathsep.join(
    str(SRC / name) for name in ("ccc_common", "ccc_sim", "ccc_stage_driver")
)


@pytest.fixture
def fake() -> Iterator[tuple[str, Any]]:
    """An in-process fake server: (address, servicer)."""
    server, address, servicer = start_server(seed=0)
    yield address, servicer
    server.stop(None)


def backend(address: str, initial: Any = (0.0, 0.0), **kwargs: Any) -> NidaqmxBackend:
    return NidaqmxBackend(
        NidaqmxSettings(grpc_address=address), RATE, np.asarray(initial, float), **kwargs
    )


def one_line(text: str) -> bool:
    return bool(text) and "\n" not in text and "Traceback" not in text


@pytest.fixture
def fake_process(tmp_path: Path) -> Iterator[Any]:
    """``start(*flags) -> (process, address)``: ``python -m ...daqmx_fake_server --port 0``."""
    started: list[subprocess.Popen[str]] = []

    def start(*flags: str) -> tuple[subprocess.Popen[str], str]:
        paths = [PYTHONPATH, os.environ.get("PYTHONPATH", "")]
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in paths if p))
        proc = subprocess.Popen(
            [sys.executable, "-m", "ccc_stage_driver.daqmx_fake_server", "--port", "0", *flags],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        started.append(proc)
        address = proc.stdout.readline().strip()
        assert address.startswith("127.0.0.1:"), (address, proc.stderr.read())
        return proc, address

    yield start
    for proc in started:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGCONT)
            proc.kill()
        proc.wait(timeout=10)
        proc.stdout.close()
        proc.stderr.close()


# ----------------------------------------------------------------------------- settings


def test_the_defaults_are_valid_and_the_parameters_map_onto_the_settings() -> None:
    assert validate_nidaqmx_settings(NidaqmxSettings()) is None
    assert settings_from_parameters(NIDAQMX_PARAMETER_DEFAULTS) == NidaqmxSettings()
    assert settings_from_parameters({}) == NidaqmxSettings()
    settings = settings_from_parameters(
        {
            "daq_device": "PXI1Slot2",
            "daq_ai_channels": ["ai2", "ai3"],  # rclpy gives string arrays as lists
            "daq_terminal_config": "RSE",
            "sensor_v_per_m_y": 1.0e5,
            "daq_ao_min": -5,  # a YAML integer where a double is declared
            "daq_grpc_address": "10.0.0.2:31763",
            "unrelated": 1,
        }
    )
    assert settings.ai_channels == ("ai2", "ai3")
    assert settings.sensor_v_per_m == (2.0e5, 1.0e5)
    assert settings.ao_min_v == -5.0 and isinstance(settings.ao_min_v, float)
    assert validate_nidaqmx_settings(settings) is None
    with pytest.raises(ValueError, match="daq_ai_max"):
        settings_from_parameters({"daq_ai_max": "10"})


def test_the_driver_builds_it_by_name_with_the_shared_exceptions() -> None:
    assert BackendFault is boundary.BackendFault
    assert BackendUnavailable is boundary.BackendUnavailable
    values = {"daq_device": "Dev2", "daq_grpc_address": "127.0.0.1:1", "seed": 3}
    stage = boundary.make_backend("nidaqmx", RATE, values, np.array([0.5, 0.5]))
    assert isinstance(stage, NidaqmxBackend) and stage.hardware_timed is True
    assert stage.settings.device == "Dev2" and stage.initial_command.tolist() == [0.5, 0.5]
    assert create(RATE, {}, np.zeros(2)).settings == NidaqmxSettings()
    with pytest.raises(ValueError, match="daq_terminal_config"):
        create(RATE, {"daq_terminal_config": "SINGLE"}, np.zeros(2))


@pytest.mark.parametrize(
    "change, word",
    [
        ({"device": "Dev1/ai0"}, "device"),
        ({"ai_channels": ("ai0", "ai0")}, "ai_channels"),
        ({"ao_channels": ("Dev1/ao0", "ao1")}, "ao_channels"),
        ({"ao_channels": ("ai0", "ai1")}, "ao_channels"),
        ({"terminal_config": "SINGLE"}, "terminal_config"),
        ({"ai_min_v": 10.0}, "ai_min_v"),
        ({"ao_max_v": 12.0}, "ao_min_v/ao_max_v"),
        ({"sensor_v_per_m": (2e5, 0.0)}, "sensor_v_per_m"),
        ({"sensor_offset_v": (0.0, float("nan"))}, "sensor_offset_v"),
        ({"amplifier_gain": (100.0, -1.0)}, "amplifier_gain"),
        ({"grpc_address": "localhost"}, "grpc_address"),
        ({"grpc_address": "localhost:70000"}, "grpc_address"),
    ],
)
def test_bad_settings_are_named(change: dict[str, Any], word: str) -> None:
    reason = validate_nidaqmx_settings(dataclasses.replace(NidaqmxSettings(), **change))
    assert reason and word in reason and one_line(reason)
    with pytest.raises(ValueError, match="nidaqmx backend settings"):
        NidaqmxBackend(dataclasses.replace(NidaqmxSettings(), **change), RATE, np.zeros(2))


# ----------------------------------------------------------------------------- the cycle


def test_open_sample_write_close(fake: tuple[str, Any]) -> None:
    address, servicer = fake
    stage = backend(address, initial=(1.0, 2.0))
    stage.open()  # the alias of connect()
    assert "Dev1" in stage.describe() and address in stage.describe()
    # the initial command went out on demand at once, then again for the first sample clock
    first = servicer.ao_writes[:2]
    assert [w.timed for w in first] == [False, True]
    assert all(w.values == (1.0, 2.0) for w in first)
    assert stage.true_position() is None
    positions = []
    for _ in range(200):
        assert stage.wait_for_sample_clock() is False
        positions.append(stage.sample())
        stage.write(np.array([5.0, 2.5]))
    positions = np.array(positions)
    assert positions.shape == (200, 2) and positions.dtype == np.float64
    # 5 V of 10 V: about half of the 60 um stroke on x, a quarter on y (hysteresis aside)
    assert 20e-6 < positions[-1, 0] < 35e-6 and 8e-6 < positions[-1, 1] < 20e-6
    assert np.allclose(stage.piezo_volts(np.array([5.0, 2.5])), [500.0, 250.0])
    assert stage.samples == servicer.samples == 200 and stage.late_sample_clocks == 0
    assert servicer.calls["WaitForNextSampleClock"] == 200
    assert servicer.calls["ReadAnalogF64"] == 200

    assert stage.close(np.array([0.0, 0.0])) is None
    assert servicer.open_tasks() == []
    last = servicer.ao_writes[-1]
    assert last.timed is False and last.values == (0.0, 0.0)  # the safe value, last, on demand
    assert servicer.ao_writes[-2].timed and servicer.ao_writes[-2].values == (0.0, 0.0)
    np.testing.assert_array_equal(servicer.held, [0.0, 0.0])
    assert stage.close(np.array([1.0, 1.0])) is None  # idempotent: nothing more is written
    assert servicer.ao_writes[-1] is last
    with pytest.raises(BackendFault, match="not open"):
        stage.sample()


def test_a_write_drives_the_stage_from_the_next_sample_clock_on(fake: tuple[str, Any]) -> None:
    """HWTSP AO off the AI clock: a value written after sample k is output at edge k + 1."""
    address, servicer = fake
    stage = backend(address)
    stage.connect()
    stage.wait_for_sample_clock()  # edge 0
    stage.sample()
    stage.write(np.array([8.0, 8.0]))
    np.testing.assert_array_equal(servicer.held, [0.0, 0.0])  # not yet
    stage.wait_for_sample_clock()  # edge 1: the stage moved over [0, 1] with 0 V, latches 8 V
    np.testing.assert_array_equal(servicer.held, [8.0, 8.0])
    assert np.all(np.abs(stage.sample()) < 5e-9)  # still at rest (sensor noise ~1 nm)
    stage.write(np.array([8.0, 8.0]))
    stage.wait_for_sample_clock()  # edge 2: one period at 8 V
    assert np.all(stage.sample() > 1e-7)
    assert stage.close(np.zeros(2)) is None


# ----------------------------------------------------------------------------- the closed loop


def controller_and_reference(cycles: int) -> tuple[Any, Any]:
    """The offline experiment's pieces: pi+ccc law from the shipped file, line_circle reference."""
    pytest.importorskip("ccc_controller", reason="the controller package is not on the path")
    pytest.importorskip("ccc_paths", reason="the paths package is not on the path")
    from ccc_common.config import config_file, node_parameters
    from ccc_controller.law import CrossCouplingController
    from ccc_controller.parameters import (
        config_and_gains_from_parameters,
        validate_controller_parameters,
        with_defaults,
    )
    from ccc_paths.presets import build_preset
    from ccc_paths.reference import NS_PER_S, reference_from_path, sample_times_ns

    values = with_defaults(
        node_parameters(config_file("ccc_controller", "controller.yaml"), "ccc_controller")
    )
    values["cross_coupling"] = True
    assert validate_controller_parameters(values) is None
    config, gains = config_and_gains_from_parameters(values, 1.0 / RATE)
    path = build_preset("line_circle")
    reference = reference_from_path(
        path, sample_times_ns(round(path.segment_times[0] * NS_PER_S), RATE, cycles)
    )
    return CrossCouplingController(config, gains), reference


def closed_loop(stage: Any, cycles: int, hardware: bool) -> tuple[np.ndarray, np.ndarray]:
    """
    Measured positions and commands of ``cycles`` periods of the law over ``stage``.

    ``hardware``: the nidaqmx backend (wait, sample, compute, write; the card outputs the write at
    the next edge). Otherwise the sim backend with the same timing made explicit: after sample k
    it is given the command of sample k - 1 (the initial command at k = 0).
    """
    law, ref = controller_and_reference(cycles)
    measured, commands = np.empty((cycles, 2)), np.empty((cycles, 2))
    previous = np.zeros(2)
    for k in range(cycles):
        if hardware:
            assert stage.wait_for_sample_clock() is False
        measured[k] = stage.sample()
        out = law.step(
            ref.position[k], ref.velocity[k], ref.tangent[k], ref.curvature[k], measured[k]
        )
        commands[k] = np.reshape(out.command, 2)
        stage.write(commands[k] if hardware else previous)
        previous = commands[k]
    return measured, commands


def test_the_closed_loop_over_nidaqmx_equals_the_loop_over_the_sim_backend(
    fake: tuple[str, Any],
) -> None:
    """
    The whole line_circle preset (9001 periods at 1 kHz), pi+ccc, seed 0.

    Same stage model, seed and timing, so the only difference is the signal path: metres -> volts
    in the server (``m * 2e5``) -> float64 over gRPC (exact) -> metres in the backend (``/ 2e5``):
    two roundings, at most ~1 ulp of a position (7e-21 m at 50 um). Tolerance 1e-18 m; the
    command (V) must then agree to 1e-9 V relative, far below the DAC step (0.3 mV), so no
    quantisation step can differ and the runs stay identical.
    """
    address, servicer = fake
    cycles = 9001
    stage = backend(address)
    stage.connect()
    started = time.perf_counter()
    measured, commands = closed_loop(stage, cycles, hardware=True)
    elapsed = time.perf_counter() - started
    assert stage.close(np.zeros(2)) is None
    sim_measured, sim_commands = closed_loop(
        SimBackend(RATE, seed=0, initial_command=np.zeros(2)), cycles, hardware=False
    )
    difference = float(np.max(np.abs(measured - sim_measured)))
    print(
        f"\n{cycles} cycles through the fake server in {elapsed:.2f} s "
        f"({cycles / elapsed:.0f} cycles/s); max |nidaqmx - sim| = {difference:.3g} m"
    )
    assert difference <= 1e-18
    np.testing.assert_allclose(commands, sim_commands, rtol=1e-9, atol=1e-12)
    assert np.ptp(measured[:, 0]) > 1e-6  # it did move: approach, line and the circles
    assert servicer.samples == cycles + 1  # close() waited one more edge for the safe value


# ----------------------------------------------------------------------------- faults


def test_an_injected_daqmx_error_mid_run_is_a_backend_fault_with_its_code(
    fake: tuple[str, Any],
) -> None:
    address, servicer = fake
    stage = backend(address)
    stage.connect()
    servicer.inject(-200088, after_samples=50)
    for _ in range(50):
        stage.wait_for_sample_clock()
        stage.sample()
        stage.write(np.array([3.0, 3.0]))
    with pytest.raises(BackendFault) as caught:
        stage.wait_for_sample_clock()
    message = str(caught.value)
    assert "-200088" in message and "wait for the sample clock" in message and one_line(message)
    assert caught.value.__cause__ is None and caught.value.__suppress_context__
    assert stage.close(np.array([0.25, 0.25])) is None  # the card still answers: safe value out
    assert servicer.ao_writes[-1].values == (0.25, 0.25) and servicer.open_tasks() == []


@pytest.mark.parametrize(
    "call, code, operation",
    [("ReadAnalogF64", -200279, "read"), ("WriteAnalogF64", -200075, "write")],
)
def test_read_and_write_errors_are_faults(
    fake: tuple[str, Any], call: str, code: int, operation: str
) -> None:
    address, servicer = fake
    stage = backend(address)
    stage.connect()
    servicer.inject(code, after_samples=5, call=call)
    with pytest.raises(BackendFault) as caught:
        for _ in range(10):
            stage.wait_for_sample_clock()
            stage.sample()
            stage.write(np.array([1.0, 1.0]))
    assert str(code) in str(caught.value) and operation in str(caught.value)
    assert one_line(str(caught.value))
    assert stage.close(np.zeros(2)) is None


@pytest.mark.parametrize("as_error", [True, False], ids=["error-209802", "is_late"])
def test_a_late_sample_clock_is_reported_and_counted(
    fake: tuple[str, Any], as_error: bool
) -> None:
    address, servicer = fake
    stage = backend(address)
    stage.connect()
    servicer.inject_late(after_samples=10, missed=1, as_error=as_error)
    # the server counts edges: after the first late wait it is one ahead of the waits
    servicer.inject_late(after_samples=21, missed=2, as_error=as_error)
    late = []
    for _ in range(30):
        late.append(stage.wait_for_sample_clock())
        stage.sample()
        stage.write(np.array([1.0, 1.0]))
    assert [k for k, flag in enumerate(late) if flag] == [10, 20]
    assert stage.late_sample_clocks == 2 and stage.samples == 30
    assert servicer.samples == 30 + 1 + 2  # the clock ran on over the missed edges
    assert stage.close(np.zeros(2)) is None


def test_armed_a_missed_sample_clock_is_a_fault_once_after_the_forgiven_first_waits(
    fake: tuple[str, Any],
) -> None:
    address, servicer = fake
    stage = backend(address)
    stage.connect()
    servicer.inject_late(after_samples=0, missed=5)  # the clock ran on before the first wait
    servicer.inject_late(after_samples=6, missed=1)  # the next still late: forgiven too
    servicer.inject_late(after_samples=20, missed=1, as_error=False)
    servicer.inject_late(after_samples=40, missed=1)
    stage.arm_missed_clock_fault(True)
    late = []
    with pytest.raises(BackendFault) as caught:
        for _ in range(100):
            late.append(stage.wait_for_sample_clock())
            stage.sample()
            stage.write(np.array([1.0, 1.0]))
    # the first two waits are late but forgiven (not yet on the clock); the third is on time,
    # so the 15th, after 20 edges, raises
    assert late[:3] == [True, True, False] and not any(late[2:]) and len(late) == 14
    message = str(caught.value)
    assert "missed sample clock" in message and one_line(message)
    assert stage.late_sample_clocks == 3
    # one fault only: later missed clocks are counted while the driver ramps to safe
    late = [stage.wait_for_sample_clock() for _ in range(30)]
    assert sum(late) == 1 and stage.late_sample_clocks == 4
    stage.arm_missed_clock_fault(False)
    assert stage.close(np.zeros(2)) is None


def test_getting_on_the_clock_forgives_a_quarter_second_of_late_waits_and_no_more(
    fake: tuple[str, Any],
) -> None:
    """Over gRPC a late wait's successor is often late too: forgiven up to ``sync_waits``."""
    assert [sync_waits(rate) for rate in (1.0, 10.0, 100.0, 200.0, 1000.0)] == [3, 3, 25, 50, 250]
    address, servicer = fake
    stage = NidaqmxBackend(NidaqmxSettings(grpc_address=address), 40.0, np.zeros(2))
    stage.connect()
    for k in range(9):  # nine late waits in a row: forgiven (sync_waits(40) = 10)
        servicer.inject_late(after_samples=2 * k, missed=1)
    stage.arm_missed_clock_fault(True)
    late = [stage.wait_for_sample_clock() for _ in range(12)]
    assert late == [True] * 9 + [False] * 3
    stage.arm_missed_clock_fault(True)
    for k in range(11):  # one more than forgiven: the eleventh is the fault
        servicer.inject_late(after_samples=servicer.samples + 2 * k, missed=1)
    with pytest.raises(BackendFault, match="missed sample clock"):
        for _ in range(11):
            stage.wait_for_sample_clock()
    assert stage.late_sample_clocks == 9 + 11
    stage.arm_missed_clock_fault(False)
    assert stage.close(np.zeros(2)) is None


def test_a_write_that_missed_its_sample_clock_makes_the_next_wait_late(
    fake: tuple[str, Any],
) -> None:
    address, servicer = fake
    stage = backend(address)
    stage.connect()
    assert stage.wait_for_sample_clock() is False
    servicer.inject(-209801, call="WriteAnalogF64")  # write not complete before the clock
    stage.write(np.ones(2))  # not a fault
    assert stage.wait_for_sample_clock() is True and stage.late_sample_clocks == 1
    assert stage.wait_for_sample_clock() is False
    assert stage.close(np.zeros(2)) is None


def test_a_killed_server_is_one_line_without_a_hang(fake_process: Any) -> None:
    proc, address = fake_process()
    stage = backend(address, rpc_timeout_s=2.0)
    stage.connect()
    for _ in range(20):
        stage.wait_for_sample_clock()
        stage.sample()
        stage.write(np.array([2.0, 2.0]))
    proc.kill()
    proc.wait(timeout=10)
    started = time.monotonic()
    with pytest.raises(BackendFault) as caught:
        stage.wait_for_sample_clock()
    assert time.monotonic() - started < 3.0
    message = str(caught.value)
    assert one_line(message) and "UNAVAILABLE" in message and address in message
    started = time.monotonic()
    problem = stage.close(np.zeros(2))
    assert time.monotonic() - started < 3.0
    assert problem and one_line(problem) and "UNAVAILABLE" in problem and "skipped" in problem


def test_a_frozen_server_times_out_instead_of_hanging(fake_process: Any) -> None:
    proc, address = fake_process()
    stage = backend(address, rpc_timeout_s=1.0)
    stage.connect()
    stage.wait_for_sample_clock()
    os.kill(proc.pid, signal.SIGSTOP)
    try:
        started = time.monotonic()
        with pytest.raises(BackendFault) as caught:
            stage.sample()
        assert 0.9 < time.monotonic() - started < 3.0
        assert "DEADLINE_EXCEEDED" in str(caught.value) and one_line(str(caught.value))
        started = time.monotonic()
        problem = stage.close(np.zeros(2))
        assert time.monotonic() - started < 2.5  # one deadline, then the rest is skipped
        assert problem and "DEADLINE_EXCEEDED" in problem and one_line(problem)
    finally:
        os.kill(proc.pid, signal.SIGCONT)


def test_the_server_process_flags_and_the_recorded_writes(
    fake_process: Any, tmp_path: Path
) -> None:
    record = tmp_path / "ao.jsonl"
    proc, address = fake_process(
        "--fail-after",
        "30",
        "--error",
        "-200279",
        "--late-after",
        "5",
        "--record-writes",
        str(record),
    )
    stage = backend(address)
    stage.connect()
    late = []
    with pytest.raises(BackendFault, match="-200279"):
        for _ in range(100):
            late.append(stage.wait_for_sample_clock())
            stage.sample()
            stage.write(np.array([4.0, 4.0]))
    # the late wait skips one edge, so the 30th edge comes with the 29th wait, which fails
    assert len(late) == 29 and [k for k, flag in enumerate(late) if flag] == [5]
    assert stage.close(np.array([0.5, 0.5])) is None
    os.kill(proc.pid, signal.SIGTERM)
    out, _ = proc.communicate(timeout=10)
    assert proc.returncode == 0
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["last_ao_values"] == [0.5, 0.5] and summary["open_tasks"] == []
    writes = [json.loads(line) for line in record.read_text().splitlines()]
    assert writes[-1]["values"] == [0.5, 0.5] and writes[-1]["timed"] is False
    assert len(writes) == summary["ao_writes"] == 2 + 29 + 2  # open (2), loop, close (2)


def test_the_wait_through_the_c_library(monkeypatch: pytest.MonkeyPatch) -> None:
    """
    The local-driver path of Wait For Next Sample Clock, with a stand-in for libnidaqmx.

    A ctypes callback with DAQmxWaitForNextSampleClock's signature takes the place of the
    function nidaqmx would load; the backend must pass the task handle and its timeout, read the
    isLate flag and tell late codes (error or warning) from faults.
    """
    import threading

    import nidaqmx
    from nidaqmx import _lib
    from nidaqmx.errors import DaqError

    answers = iter([(0, False), (0, True), (-209802, True), (209802, False), (-200088, False)])
    calls = []

    def wait(handle: Any, timeout: float, is_late: Any) -> int:
        code, late = next(answers)
        calls.append((handle, timeout))
        is_late[0] = int(late)
        return code

    prototype = ctypes.CFUNCTYPE(
        ctypes.c_int32, ctypes.c_void_p, ctypes.c_double, ctypes.POINTER(_lib.c_bool32)
    )
    function = prototype(wait)
    function.arg_lock = threading.Lock()
    library = type("Library", (), {"DAQmxWaitForNextSampleClock": function})()
    monkeypatch.setattr(_lib.lib_importer, "_windll", library)

    class Interpreter:
        """The library interpreter's error check: a negative code raises DaqError."""

        def check_for_error(self, code: int) -> None:
            raise DaqError("stand-in error text", code)

    task = type("Task", (), {"_handle": ctypes.c_void_p(0x1234), "_interpreter": Interpreter()})
    stage = NidaqmxBackend(NidaqmxSettings(), RATE, np.zeros(2))
    # what connect() leaves behind with the local driver, without a driver
    stage._nidaqmx, stage._ai, stage._running = nidaqmx, task, True
    assert [stage.wait_for_sample_clock() for _ in range(4)] == [False, True, True, True]
    assert stage.late_sample_clocks == 3 and stage.samples == 4
    with pytest.raises(BackendFault, match="DAQmx error -200088 in wait for the sample clock"):
        stage.wait_for_sample_clock()
    assert calls == [(0x1234, stage.io_timeout_s)] * 5


# ----------------------------------------------------------------------------- unavailable


def test_no_ni_driver_here_is_one_line_naming_it() -> None:
    if ctypes.util.find_library("nidaqmx"):
        pytest.skip("this machine has the NI-DAQmx driver")
    stage = NidaqmxBackend(NidaqmxSettings(), RATE, np.zeros(2))
    with pytest.raises(BackendUnavailable) as caught:
        stage.connect()
    message = str(caught.value)
    assert one_line(message)
    assert "NI-DAQmx" in message and "driver" in message and "daq_grpc_address" in message
    assert stage.close(np.zeros(2)) is None


def test_nidaqmx_not_installed_says_how_to_install_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "nidaqmx", None)  # import nidaqmx raises ImportError
    with pytest.raises(BackendUnavailable, match="pip install") as caught:
        NidaqmxBackend(NidaqmxSettings(), RATE, np.zeros(2)).connect()
    assert one_line(str(caught.value))


def test_an_unreachable_server_is_one_line() -> None:
    free_port = start_server()  # bind, note the port, stop: nothing listens there now
    free_port[0].stop(None)
    started = time.monotonic()
    with pytest.raises(BackendUnavailable) as caught:
        backend(free_port[1], connect_timeout_s=1.0).connect()
    assert time.monotonic() - started < 3.0
    message = str(caught.value)
    assert one_line(message) and free_port[1] in message and "daq_grpc_address" in message


@pytest.mark.parametrize(
    "change, code",
    [({"device": "Dev9"}, "-200220"), ({"ai_channels": ("ai0", "ai40")}, "-200170")],
)
def test_a_wrong_device_or_channel_is_unavailable_and_leaves_no_task(
    fake: tuple[str, Any], change: dict[str, Any], code: str
) -> None:
    address, servicer = fake
    settings = dataclasses.replace(NidaqmxSettings(grpc_address=address), **change)
    with pytest.raises(BackendUnavailable) as caught:
        NidaqmxBackend(settings, RATE, np.zeros(2)).connect()
    assert code in str(caught.value) and one_line(str(caught.value))
    assert servicer.open_tasks() == []


# ----------------------------------------------------------------------------- NI's error form


def test_errors_come_as_ni_grpc_device_sends_them_and_the_library_parses_them(
    fake: tuple[str, Any],
) -> None:
    """
    Status UNKNOWN, DAQmx's extended error info as details, the code in the ``ni-error`` trailer.

    ni/grpc-device's ApiErrorAndDescriptionToStatus; nidaqmx 1.7's gRPC interpreter
    (``_handle_rpc_error``) turns it into a DaqError with that code, and the backend's fault says
    the code and the first line of the text.
    """
    import grpc
    from nidaqmx._stubs import nidaqmx_pb2
    from nidaqmx.errors import DaqError

    address, servicer = fake
    stage = backend(address)
    stage.connect()
    client = stage._ai._interpreter._client
    request = nidaqmx_pb2.WaitForNextSampleClockRequest(timeout=1.0)
    request.task.name = "no such task"
    with pytest.raises(grpc.RpcError) as caught:
        client.WaitForNextSampleClock(request)
    error = caught.value
    assert error.code() == grpc.StatusCode.UNKNOWN
    assert dict(error.trailing_metadata()) == {"ni-error": "-200088"}
    lines = error.details().splitlines()
    assert lines[0] == "Task specified is invalid or does not exist."
    assert "Task Name: no such task" in lines and lines[-1] == "Status Code: -200088"
    with pytest.raises(DaqError) as parsed:
        stage._ai._interpreter._handle_rpc_error(error)
    assert parsed.value.error_code == -200088
    servicer.inject(-200088, after_samples=0)
    with pytest.raises(BackendFault) as fault:
        stage.wait_for_sample_clock()
    message = str(fault.value)
    assert one_line(message) and "-200088" in message and "Status Code" not in message
    assert stage.close(np.zeros(2)) is None


# ----------------------------------------------------------------------------- the wall clock

SLOW = 10.0  # Hz: 100 ms periods, so a loaded machine keeps up and the late ones are ours


@pytest.fixture
def wall() -> Iterator[tuple[str, Any]]:
    """An in-process fake server on wall time: (address, servicer)."""
    server, address, servicer = start_server(seed=0, clock="wall")
    yield address, servicer
    server.stop(None)


def test_on_the_wall_clock_a_late_wait_reports_the_missed_edges_as_daqmx_does(
    wall: tuple[str, Any],
) -> None:
    import grpc
    from nidaqmx._stubs import nidaqmx_pb2

    address, servicer = wall
    stage = NidaqmxBackend(NidaqmxSettings(grpc_address=address), SLOW, np.zeros(2))
    stage.connect()
    client = stage._ai._interpreter._client
    wait = stage._wait_request

    def missed_code(idle_s: float) -> str:
        time.sleep(idle_s)
        with pytest.raises(grpc.RpcError) as caught:
            client.WaitForNextSampleClock(wait)
        return dict(caught.value.trailing_metadata())["ni-error"]

    for _ in range(5):  # onto the clock: a wait may find it ran on (a loaded machine)
        try:
            client.WaitForNextSampleClock(wait)
            break
        except grpc.RpcError:
            pass
    assert client.WaitForNextSampleClock(wait).is_late is False  # held to the next edge
    assert missed_code(1.2 / SLOW) == "-209802"  # one edge passed while nobody waited
    assert missed_code(3.2 / SLOW) == "-209803"  # three or more
    assert client.WaitForNextSampleClock(wait).is_late is False  # caught up: on time again
    # with DAQmx's real-time "convert late errors to warnings": is_late and +209802
    client.SetRealTimeAttributeBool(
        nidaqmx_pb2.SetRealTimeAttributeBoolRequest(
            task=stage._ai._handle, attribute_raw=0x22EE, value=True
        )
    )
    time.sleep(1.2 / SLOW)
    response = client.WaitForNextSampleClock(wait)
    assert response.is_late is True and response.status == 209802
    time.sleep(1.2 / SLOW)
    assert stage.wait_for_sample_clock() is True  # the backend reads the warning as late
    assert stage.late_sample_clocks == 1 and servicer.late_sample_clocks >= 4
    assert stage.close(np.zeros(2)) is None


@pytest.mark.parametrize("pipelined", [False, True], ids=["one by one", "pipelined"])
def test_on_the_wall_clock_a_write_is_latched_at_the_next_edge(
    wall: tuple[str, Any], pipelined: bool
) -> None:
    address, servicer = wall
    stage = NidaqmxBackend(NidaqmxSettings(grpc_address=address), SLOW, np.zeros(2))
    stage.connect()
    assert stage.pipeline_calls(pipelined) is pipelined
    for _ in range(3):  # onto the clock: a late wait returns at once, off the edges
        if not stage.wait_for_sample_clock():
            break
    stage.sample()
    on_clock, late = stage.late_sample_clocks, []
    for k in range(10):
        stage.write(np.array([0.5 * k, 0.25 * k]))
        late.append(stage.wait_for_sample_clock())
        stage.sample()
        # the edge this wait returned at latched the write: it drives the next period
        np.testing.assert_array_equal(servicer.held, [0.5 * k, 0.25 * k])
        np.testing.assert_array_equal(stage.acknowledged_output, [0.5 * k, 0.25 * k])
    assert not any(late) and stage.late_sample_clocks == on_clock
    assert stage.close(np.zeros(2)) is None
    np.testing.assert_array_equal(stage.acknowledged_output, [0.0, 0.0])


def test_pipelined_a_failed_write_is_a_write_fault_at_the_wait(wall: tuple[str, Any]) -> None:
    address, servicer = wall
    stage = NidaqmxBackend(NidaqmxSettings(grpc_address=address), SLOW, np.zeros(2))
    stage.connect()
    assert stage.pipeline_calls(True)
    stage.write(np.array([1.0, 1.0]))
    stage.wait_for_sample_clock()
    stage.sample()
    servicer.inject(-200088, call="WriteAnalogF64")
    stage.write(np.array([2.0, 2.0]))  # in flight: its answer comes with the wait's
    with pytest.raises(BackendFault, match="-200088 in write of the amplifier outputs"):
        stage.wait_for_sample_clock()
    np.testing.assert_array_equal(stage.acknowledged_output, [1.0, 1.0])  # what the card took
    assert stage.close(np.zeros(2)) is None


def armed_pipelined_stage(address: str) -> NidaqmxBackend:
    """The backend on the wall-clock fake, its calls pipelined, a missed clock a fault."""
    stage = NidaqmxBackend(NidaqmxSettings(grpc_address=address), SLOW, np.zeros(2))
    stage.connect()
    assert stage.pipeline_calls(True)
    stage.arm_missed_clock_fault(True)
    return stage


def test_pipelined_the_waits_go_on_without_the_loop_and_a_late_loop_skips_edges(
    wall: tuple[str, Any],
) -> None:
    """The next wait leaves as the last returns: a loop 2.5 periods late finds two edges."""
    address, servicer = wall
    stage = armed_pipelined_stage(address)
    for _ in range(3):  # onto the clock (the late ones after arming are forgiven)
        stage.write(np.zeros(2))
        stage.wait_for_sample_clock()
        stage.sample()
    assert stage.take_skipped_edges() == 0
    waited = servicer.samples
    time.sleep(2.5 / SLOW)  # the loop stalls for 2.5 periods: the chain waits on
    assert servicer.samples == waited + 2
    began = time.monotonic()
    assert stage.wait_for_sample_clock() is False  # no wait was late: nothing missed
    assert time.monotonic() - began < 0.4 / SLOW  # both were answered: no third wait
    stage.sample()  # the newer edge's; the older one's sample the loop came back too late for
    assert stage.take_skipped_edges() == 1 and stage.lost_samples == 0
    assert stage.close(np.zeros(2)) is None


def test_pipelined_a_late_wait_that_lost_no_sample_is_counted_a_lost_sample_is_the_fault(
    wall: tuple[str, Any],
) -> None:
    """
    A wait held on its way to the card past its edge: late; the fault only when a sample is lost.

    Held 1.3 periods, the wait is late but the read sent with the next wait still takes its
    edge's sample: counted in ``late_sample_clocks``, nothing lost, no fault. Held 2.4 periods,
    two edges passed: one edge's sample was never read, the missed-clock fault.
    """
    address, servicer = wall
    stage = armed_pipelined_stage(address)

    def periods(n: int) -> list[bool]:
        late = []
        for _ in range(n):
            stage.write(np.zeros(2))
            late.append(stage.wait_for_sample_clock())
            stage.sample()
        return late

    periods(4)
    on_clock = stage.late_sample_clocks
    # the next wait is at the card already (sent as the last returned): hold the one after it
    servicer.inject_stall(1.3 / SLOW, after_samples=servicer.samples + 1)
    assert periods(4).count(True) == 1
    assert stage.late_sample_clocks == on_clock + 1 and stage.lost_samples == 0
    servicer.inject_stall(2.4 / SLOW, after_samples=servicer.samples + 1)
    with pytest.raises(BackendFault, match="missed sample clock .* a sample was lost"):
        periods(4)
    assert stage.lost_samples >= 1
    assert stage.close(np.zeros(2)) is None


def test_the_dry_round_trips_tell_a_cards_clock_from_a_virtual_one(
    fake: tuple[str, Any], wall: tuple[str, Any]
) -> None:
    from ccc_stage_driver.timing_budget import assess, measure_round_trips

    for (address, _), on_wall_time in ((fake, False), (wall, True)):
        stage = NidaqmxBackend(NidaqmxSettings(grpc_address=address), 100.0, np.zeros(2))
        stage.connect()
        trips = measure_round_trips(
            stage.wait_for_sample_clock, stage.sample, lambda: stage.write(np.zeros(2)), 0.01
        )
        budget = assess(trips, 100.0)
        assert budget.wall_clock is on_wall_time, budget
        assert trips.probe_late is on_wall_time  # the clock ran on over the idle gap
        assert stage.close(np.zeros(2)) is None


class _WallClockLibrary:
    """
    A stand-in for libnidaqmx's HWTSP calls on a sample clock running on the monotonic clock.

    DAQmxWaitForNextSampleClock returns at the next edge, or at once with -209802 (isLate) when
    an edge passed since the previous call, as DAQmx does; reads and writes cost ``call_s``
    each (NI-DAQmx on a PCIe X Series card: ~10-30 us a single-point call; 50 us here).
    """

    def __init__(self, rate_hz: float, call_s: float = 50e-6) -> None:
        self.period_ns = 1e9 / rate_hz
        self.call_s = call_s
        self.start_ns = time.monotonic_ns()
        self.waited = 0
        self.late = 0
        self.latched: list[tuple[int, tuple[float, ...]]] = []

    def edges(self) -> int:
        return int((time.monotonic_ns() - self.start_ns) // self.period_ns)

    def cost(self) -> None:
        until = time.perf_counter() + self.call_s
        while time.perf_counter() < until:  # the driver's call is busy, not sleeping
            pass

    def wait(self, handle: Any, timeout: float, is_late: Any) -> int:
        passed = self.edges()
        if passed > self.waited:
            self.waited, self.late = passed, self.late + 1
            is_late[0] = 1
            return -209802
        edge_ns = self.start_ns + (self.waited + 1) * self.period_ns
        while (remaining := edge_ns - time.monotonic_ns()) > 0:
            if remaining > 200_000:  # then spin: sleep(0) would give the core away
                time.sleep((remaining - 150_000) / 1e9)
        self.waited += 1
        is_late[0] = 0
        return 0

    def read_one_sample(self, volts: Any, timeout: float = 0.0) -> None:
        self.cost()
        volts[:] = (1.0, 2.0)

    def write_one_sample(self, command: Any, timeout: float = 0.0) -> None:
        self.cost()
        self.latched.append((self.edges() + 1, tuple(command)))


def test_the_local_driver_path_at_1_khz_on_a_wall_clock_stand_in(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """
    The C-library path at 1 kHz on wall time: the budget fits, every missed edge is reported.

    The driver's real-time schedule (wake the measured time before the edge, write, wait, read)
    over the stand-in's clock for 1000 periods. Whether this machine keeps up is a timing figure
    (printed; docs/hardware.md); checked: the budget admits 1 kHz with 50 us calls, each late
    edge the card saw is one the backend reports, and each write went out at the next edge.
    """
    import threading

    import nidaqmx
    from nidaqmx import _lib

    from ccc_stage_driver.timing_budget import assess, measure_round_trips, wake_early_ns

    rate = 1000.0
    card = _WallClockLibrary(rate)
    prototype = ctypes.CFUNCTYPE(
        ctypes.c_int32, ctypes.c_void_p, ctypes.c_double, ctypes.POINTER(_lib.c_bool32)
    )
    function = prototype(card.wait)
    function.arg_lock = threading.Lock()
    library = type("Library", (), {"DAQmxWaitForNextSampleClock": function})()
    monkeypatch.setattr(_lib.lib_importer, "_windll", library)
    task = type("Task", (), {"_handle": ctypes.c_void_p(0x1234), "_interpreter": None})
    stage = NidaqmxBackend(NidaqmxSettings(), rate, np.zeros(2))
    stage._nidaqmx, stage._ai, stage._running = nidaqmx, task, True
    stage._reader = stage._writer = card  # what connect() leaves, without a driver
    assert stage.pipeline_calls(True) is False  # nothing to pipeline with the local driver

    trips = measure_round_trips(
        stage.wait_for_sample_clock, stage.sample, lambda: stage.write(np.zeros(2)), 1 / rate
    )
    budget = assess(trips, rate)
    assert budget.wall_clock and not budget.pipelined and budget.fits, budget.describe()
    wake_ns = wake_early_ns(budget, 300_000, 1e9 / rate)
    late = stage.wait_for_sample_clock()  # the clock ran on over the probe's gap
    # a late wait returns at once, off the edges: the driver's next tick is due at once
    edge_ns = time.monotonic_ns() - (round(1e9 / rate) if late else 0)
    card_late, backend_late, positions = card.late, stage.late_sample_clocks, []
    for k in range(1000):
        deadline = edge_ns + round(1e9 / rate) - wake_ns
        while (remaining := deadline - time.monotonic_ns()) > 0:
            if remaining > 200_000:  # then spin: sleep(0) would give the core away
                time.sleep((remaining - 150_000) / 1e9)
        stage.write(np.array([1e-3 * k, 0.0]))
        late = stage.wait_for_sample_clock()
        edge_ns = time.monotonic_ns() - (round(1e9 / rate) if late else 0)
        positions.append(stage.sample())  # checked after the loop: no slow call inside it
    missed = card.late - card_late
    print(f"\nlocal driver stand-in at 1 kHz: {budget.describe()}; {missed} of 1000 late here")
    assert stage.late_sample_clocks - backend_late == missed  # every one reported, none made up
    np.testing.assert_array_equal(positions, np.tile(np.array([1.0, 2.0]) / 2e5, (1000, 1)))
    edges = [edge for edge, _ in card.latched[-1000:]]
    # in order; two in one period only where the loop was late (the last one goes out)
    assert all(b >= a for a, b in zip(edges, edges[1:]))
    assert sum(b == a for a, b in zip(edges, edges[1:])) <= missed
