# SPDX-License-Identifier: Apache-2.0
"""
The managed driver's states on both backends and in both modes, in this process, step by step.

The driver node runs in the test process (no executor): each tick is called as the spin loop
calls it (:meth:`StageDriver.on_deadline` in real time; the first sample and then each command in
lockstep), and this test answers each sample as a controller would. The nidaqmx backend runs the
real ``nidaqmx`` library against the fake NI gRPC device server, so the AO values the card would
output are read off the server. Checked with numbers: configure opens and checks the sensors,
activate follows from the present output slew-limited, deactivate ramps to the safe value and
stops sampling, cleanup releases the device, shutdown writes the safe value last, an error in a
transition ends with a safe and released device, a missed sample clock and a DAQmx error are
faults published at once, and a command reaches the stage one period after its sample on both
backends in real time.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Any, Iterator, Optional

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Vector3Stamped
import numpy as np
import pytest
from rclpy.serialization import serialize_message

from ccc_bringup.suite import SUITE
from ccc_bringup.testing import private_ros_env

pytestmark = pytest.mark.ros
DRIVER = [spec for spec in SUITE if spec.executable == "stage_driver"]
DT = 1e-3  # the driver's default 1 kHz
SLEW = 100.0 * DT  # default slew_rate (V/s) per sample
RAMP = 20.0 * DT  # default ramp_rate (V/s) per sample
COMBINATIONS = [
    ("sim", "realtime"),
    ("sim", "lockstep"),
    ("nidaqmx", "realtime"),
    ("nidaqmx", "lockstep"),
]


class Harness:
    """One driver node in this process; every value it writes and every diagnostics it sends."""

    def __init__(self, driver: Any, servicer: Optional[Any]) -> None:
        self.driver = driver
        self.servicer = servicer
        self.written: list[np.ndarray] = []
        self.diagnostics: list[Any] = []
        publish = driver._diagnostics_pub.publish
        driver._diagnostics_pub.publish = lambda msg: (
            self.diagnostics.append(msg.status[0]),
            publish(msg),
        )

    @property
    def state(self) -> str:
        return self.driver._state_machine.current_state[1]

    def record_writes(self) -> None:
        """Wrap the backend's write (after configure: the backend exists from then on)."""
        backend = self.driver.backend
        original = backend.write
        backend.write = lambda volts: (
            self.written.append(np.array(volts, float)),
            original(volts),
        )

    def start(self) -> None:
        """Lockstep: the first sample, as the driver's start-up watch takes it."""
        if self.driver.mode == "lockstep":
            self.driver._sample_and_publish()

    def tick(self, command: tuple[float, float], frame_id: str = "stage") -> None:
        """One period: real time takes its tick, then the sample just published is answered."""
        driver = self.driver
        if driver.mode == "realtime":
            driver.on_deadline(driver.next_deadline_ns())
        stamp_ns = driver.sample_stamps.get(driver.k)
        if stamp_ns is None:
            return  # a backend fault stopped the sample: nothing went out to answer
        msg = Vector3Stamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.header.frame_id = frame_id
        msg.vector.x, msg.vector.y = command
        # the driver takes stage/command serialized (the raw hot path), as DDS hands it over
        driver._on_command(serialize_message(msg))  # lockstep: applies it, takes the next sample

    def driving(self) -> np.ndarray:
        """The amplifier input that drives the stage over the coming period (V)."""
        if self.servicer is not None:
            return self.servicer.held.copy()
        return self.driver.backend.last_written


@contextmanager
def driver_context(backend: str, **parameters: Any) -> Iterator[tuple[dict, Any, Any]]:
    """(the driver's overrides, the fake NI server's servicer or None, a fresh rclpy context)."""
    import rclpy

    servicer = server = None
    overrides = {
        "initial_state": "unconfigured",
        "wait_for_subscribers": 0,
        "start_delay": 0.0,
        "command_timeout": 2.0,  # the test's ticks are not paced
        **parameters,
    }
    if backend == "nidaqmx":
        pytest.importorskip("nidaqmx", reason="nidaqmx (pip install 'nidaqmx[grpc]') is missing")
        pytest.importorskip("grpc", reason="grpcio (pip install 'nidaqmx[grpc]') is missing")
        from ccc_stage_driver.daqmx_fake_server import start_server

        server, address, servicer = start_server(seed=0)
        overrides.update(backend="nidaqmx", daq_grpc_address=address)
    env = private_ros_env()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    try:
        yield overrides, servicer, context
    finally:
        if server is not None:
            server.stop(None)
        rclpy.try_shutdown(context=context)


def compose_driver(overrides: dict, mode: str, context: Any) -> Any:
    from ccc_bringup.container import compose

    nodes, _ = compose(
        specs=DRIVER,
        lockstep=mode == "lockstep",
        overrides={"stage_driver": overrides},
        intra_process=False,
        context=context,
    )
    return nodes[0]


@contextmanager
def managed_driver(backend: str, mode: str, **parameters: Any) -> Iterator[Harness]:
    with driver_context(backend, **parameters) as (overrides, servicer, context):
        driver = compose_driver(overrides, mode, context)
        try:
            yield Harness(driver, servicer)
        finally:
            driver.destroy_node()


def run_to(h: Harness, command: tuple[float, float], ticks: int) -> np.ndarray:
    """``ticks`` periods answered with ``command``: the values written, one per period."""
    start = len(h.written)
    for _ in range(ticks):
        h.tick(command)
    return np.array(h.written[start:])


@pytest.mark.parametrize("backend, mode", COMBINATIONS)
def test_every_transition_on_each_backend_and_mode(backend, mode):
    from rclpy.lifecycle import TransitionCallbackReturn as Result

    with managed_driver(backend, mode) as h:
        driver = h.driver
        assert h.state == "unconfigured" and driver.backend is None
        if h.servicer is not None:
            assert h.servicer.open_tasks() == []

        # configure: the backend opens, the sensors are read, the output is the safe value
        assert driver.trigger_configure() == Result.SUCCESS and h.state == "inactive"
        assert driver.backend is not None and driver.guard.at_safe_value()
        if h.servicer is not None:
            assert len(h.servicer.open_tasks()) == 2  # AI and AO
            np.testing.assert_array_equal(h.servicer.held, [0.0, 0.0])
        h.record_writes()

        # activate: from the present output (0 V) to the commands at the slew limit, no step
        assert driver.trigger_activate() == Result.SUCCESS and h.state == "active"
        h.start()
        outputs = run_to(h, (3.0, 2.0), 60)
        steps = np.abs(np.diff(np.vstack([[0.0, 0.0], outputs]), axis=0))
        assert steps.max() <= SLEW + 1e-12
        np.testing.assert_array_equal(outputs[-1], [3.0, 2.0])  # 30 samples at 0.1 V
        assert driver.counts["samples"] >= 60
        np.testing.assert_array_equal(h.driving(), [3.0, 2.0])

        # deactivate: 3 V at 20 V/s is 150 samples of 0.02 V, ending exactly on 0 V
        start = len(h.written)
        assert driver.trigger_deactivate() == Result.SUCCESS and h.state == "inactive"
        ramp = np.array(h.written[start:])
        assert 150 <= len(ramp) <= 151
        assert np.abs(np.diff(ramp, axis=0)).max() <= RAMP + 1e-12
        np.testing.assert_array_equal(ramp[-1], [0.0, 0.0])
        samples = driver.counts["samples"]
        driver._sample_and_publish()
        if mode == "realtime":
            assert driver.next_deadline_ns() is None
        assert driver.counts["samples"] == samples, "an inactive driver must not sample"

        # cleanup: the device is released with the safe value last
        assert driver.trigger_cleanup() == Result.SUCCESS and h.state == "unconfigured"
        assert driver.backend is None
        if h.servicer is not None:
            assert h.servicer.open_tasks() == []
            last = h.servicer.ao_writes[-1]
            assert last.timed is False and last.values == (0.0, 0.0)
        else:
            np.testing.assert_array_equal(h.written[-1], [0.0, 0.0])

        # again, then shutdown from active: ramp, the safe value last, released
        assert driver.trigger_configure() == Result.SUCCESS
        h.record_writes()
        assert driver.trigger_activate() == Result.SUCCESS
        h.start()
        run_to(h, (2.0, 1.0), 40)
        np.testing.assert_array_equal(h.written[-1], [2.0, 1.0])
        start = len(h.written)
        assert driver.trigger_shutdown() == Result.SUCCESS and h.state == "finalized"
        ramp = np.array(h.written[start:])
        assert len(ramp) >= 100 and np.abs(np.diff(ramp, axis=0)).max() <= RAMP + 1e-12
        assert driver.backend is None
        if h.servicer is not None:
            assert h.servicer.open_tasks() == []
            assert h.servicer.ao_writes[-1].values == (0.0, 0.0)
            np.testing.assert_array_equal(h.servicer.held, [0.0, 0.0])
        else:
            np.testing.assert_array_equal(h.written[-1], [0.0, 0.0])


@pytest.mark.parametrize("backend, periods_late", [("sim", 0), ("nidaqmx", 1)])
def test_in_real_time_an_answer_drives_the_stage_from_its_period_on_the_sim_the_next_on_a_card(
    backend, periods_late
):
    """
    The sim (a software-timed output) takes the answer to sample k for period k, as lockstep.

    A card outputs a write at its next sample clock edge, so there the answer to sample k drives
    the stage from sample k + 1 on: the driver writes it before it waits for that edge (after
    the wait it would go out one period later still). Commands rise 10 mV per sample (below the
    slew limit), so each is recognisable.
    """
    from rclpy.lifecycle import TransitionCallbackReturn as Result

    with managed_driver(backend, "realtime") as h:
        assert h.driver.trigger_configure() == Result.SUCCESS
        assert h.driver.trigger_activate() == Result.SUCCESS
        driving = []
        for k in range(40):
            h.tick((0.01 * (k + 1), 0.02 * (k + 1)))
            driving.append(h.driving())
        # after tick k (sample k taken and answered) the stage is driven over the coming period
        # by the answer to sample k - periods_late (nothing before the first)
        answered = [k + 1 - periods_late for k in range(40)]
        expected = [[0.01 * n, 0.02 * n] for n in answered]
        np.testing.assert_allclose(driving, expected, atol=1e-12)
        assert h.driver.counts["late_commands"] == 0


def test_a_missed_sample_clock_is_a_fault_published_at_once_and_the_output_ramps_to_safe():
    with managed_driver("nidaqmx", "realtime") as h:
        driver, servicer = h.driver, h.servicer
        driver.trigger_configure()
        h.record_writes()
        # the clock ran on while the driver was inactive: the first wait is late, not a fault
        servicer.inject_late(after_samples=servicer.samples, missed=3)
        driver.trigger_activate()
        run_to(h, (3.0, 2.0), 40)
        assert driver.counts["late_sample_clocks"] == 1
        assert driver.guard.state.value == "ok"
        servicer.inject_late(after_samples=servicer.samples, missed=1)
        reports = len(h.diagnostics)
        h.tick((3.0, 2.0))
        assert driver.guard.state.value == "fault"
        assert "missed sample clock" in driver.guard.fault_reason
        # published inside the tick that found it, not at the next 1 Hz report
        fresh = h.diagnostics[reports:]
        assert fresh and fresh[0].level == DiagnosticStatus.ERROR
        assert "missed sample clock" in fresh[0].message and "\n" not in fresh[0].message
        outputs = run_to(h, (3.0, 2.0), 160)  # refused and counted; 3 V at 20 V/s: 150 samples
        assert np.abs(np.diff(outputs, axis=0)).max() <= RAMP + 1e-12
        np.testing.assert_array_equal(outputs[-1], [0.0, 0.0])
        np.testing.assert_array_equal(servicer.held, [0.0, 0.0])
        assert driver.guard.refused >= 160


def test_a_daqmx_error_in_lockstep_is_a_fault_and_the_lockstep_goes_on_to_the_safe_value():
    with managed_driver("nidaqmx", "lockstep") as h:
        driver, servicer = h.driver, h.servicer
        driver.trigger_configure()
        h.record_writes()
        driver.trigger_activate()
        h.start()
        run_to(h, (3.0, 2.0), 50)
        servicer.inject(-200088, after_samples=servicer.samples)  # the next wait fails, once
        reports = len(h.diagnostics)
        h.tick((3.0, 2.0))
        assert driver.guard.state.value == "fault" and "-200088" in driver.guard.fault_reason
        assert h.diagnostics[reports].level == DiagnosticStatus.ERROR
        stalled_at = driver.k
        assert stalled_at not in driver.sample_stamps  # the sample that failed never went out
        driver._lockstep_watch()  # its watch takes it again
        assert stalled_at in driver.sample_stamps
        outputs = run_to(h, (3.0, 2.0), 160)
        assert np.abs(np.diff(outputs, axis=0)).max() <= RAMP + 1e-12
        np.testing.assert_array_equal(outputs[-1], [0.0, 0.0])
        np.testing.assert_array_equal(servicer.held, [0.0, 0.0])


@pytest.mark.parametrize("backend", ["sim", "nidaqmx"])
def test_configure_refuses_implausible_sensors_and_leaves_no_device_open(backend):
    from rclpy.lifecycle import TransitionCallbackReturn as Result

    # the stage rests at 0 m: a soft limit above it reads as a sensor outside its range
    with managed_driver(backend, "realtime", position_min_x=1e-6) as h:
        assert h.driver.trigger_configure() == Result.FAILURE and h.state == "unconfigured"
        assert "do not read plausibly" in h.driver._configure_problem
        assert "soft limits" in h.driver._configure_problem
        assert h.driver.backend is None
        if h.servicer is not None:
            assert h.servicer.open_tasks() == []
            assert h.servicer.ao_writes[-1].values == (0.0, 0.0)


@pytest.mark.parametrize("backend", ["sim", "nidaqmx"])
def test_an_error_in_a_transition_ends_safe_and_released(backend):
    """A backend that raises something unforeseen while deactivating: ERROR, on_error, safe."""
    from rclpy.lifecycle import TransitionCallbackReturn as Result

    with managed_driver(backend, "realtime") as h:
        driver = h.driver
        driver.trigger_configure()
        h.record_writes()
        driver.trigger_activate()
        run_to(h, (3.0, 2.0), 40)
        np.testing.assert_array_equal(h.written[-1], [3.0, 2.0])
        backend_object = driver.backend
        calls = {"n": 0}
        original = backend_object.sample

        def failing_sample():
            calls["n"] += 1
            if calls["n"] == 10:
                raise RuntimeError("sensor bus gone\nsecond line")
            return original()

        backend_object.sample = failing_sample
        assert driver.trigger_deactivate() == Result.ERROR
        assert h.state == "unconfigured" and driver.backend is None
        assert driver.guard.state.value == "fault"
        assert "deactivate failed" in driver.guard.fault_reason
        assert "RuntimeError: sensor bus gone" in driver.guard.fault_reason
        assert "\n" not in driver.guard.fault_reason
        errors = [d for d in h.diagnostics if d.level == DiagnosticStatus.ERROR]
        assert errors and "sensor bus gone" in errors[0].message
        # the ramp went on in on_error and ended on the safe value, written last at release
        ramp = np.array(h.written[-160:])
        assert np.abs(np.diff(ramp, axis=0)).max() <= RAMP + 1e-12
        np.testing.assert_array_equal(h.written[-1], [0.0, 0.0])
        if h.servicer is not None:
            assert h.servicer.open_tasks() == []
            assert h.servicer.ao_writes[-1].values == (0.0, 0.0)


@pytest.mark.parametrize("backend", ["sim", "nidaqmx"])
@pytest.mark.parametrize("interrupted_in", ["on_activate", "_build_shaper"])
def test_ctrl_c_in_the_drivers_start_up_leaves_the_device_safe_and_released(
    backend, interrupted_in, monkeypatch
):
    """
    SIGINT while the driver starts (run_nodes raises KeyboardInterrupt there) after configure.

    The container never gets the half-made node to destroy, so the node itself must release what
    it opened: found by Ctrl-C 1 ms after "configured" (#19), where the device was left open.
    """
    from ccc_stage_driver.driver_node import StageDriver
    from ccc_stage_driver.sim_backend import SimBackend

    def ctrl_c(*_args):
        raise KeyboardInterrupt

    monkeypatch.setattr(StageDriver, interrupted_in, ctrl_c)
    closed = []
    close = SimBackend.close
    monkeypatch.setattr(
        SimBackend, "close", lambda self, safe: closed.append(np.array(safe)) or close(self, safe)
    )
    with driver_context(backend, initial_state="active") as (overrides, servicer, context):
        with pytest.raises(KeyboardInterrupt):
            compose_driver(overrides, "realtime", context)
        if servicer is None:
            assert len(closed) == 1
            np.testing.assert_array_equal(closed[0], [0.0, 0.0])
        else:
            assert servicer.open_tasks() == []
            assert servicer.ao_writes[-1].values == (0.0, 0.0)


def test_an_emergency_stop_is_on_diagnostics_at_once():
    from std_srvs.srv import Trigger

    with managed_driver("sim", "realtime") as h:
        h.driver.trigger_configure()
        h.driver.trigger_activate()
        run_to(h, (3.0, 2.0), 40)
        reports = len(h.diagnostics)
        response = h.driver._on_stop(Trigger.Request(), Trigger.Response())
        assert response.success
        fresh = h.diagnostics[reports:]
        assert len(fresh) == 1 and fresh[0].level == DiagnosticStatus.ERROR
        assert "emergency stop" in fresh[0].message
