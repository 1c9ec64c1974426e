# SPDX-License-Identifier: Apache-2.0
"""
``stage_driver``: the stage sampler, command guard and diagnostics as a managed ROS 2 node.

It samples the stage at a fixed rate, publishes ``/stage/position``, applies ``/stage/command``
through the safety guard and reports on ``/diagnostics`` (docs/interfaces.md, docs/hardware.md).

Lifecycle (``ros2 lifecycle get/set /stage_driver``; ``initial_state`` is where it takes itself
at start-up, ``active`` by default):
- configure: open the backend (one line and no traceback when it cannot: what is missing and how
  to fix it) and check that the sensors read plausibly; the output is the safe value;
- activate: start sampling; the output follows the commands from the present value, slew-limited;
- deactivate: ramp to the safe value at ``ramp_rate`` and stop sampling;
- cleanup: release the device; shutdown, SIGINT, SIGTERM: ramp to and write the safe value, then
  release; an error: the safe value, the device released.
Faults (soft position limits, an implausible sensor, a backend error, a missed sample clock of a
hardware-timed backend while active, ``~/stop``, a second commander or a second driver, a
transition that raised) latch: safe output, every command refused, ERROR on /diagnostics at once;
``~/reset`` clears them once the cause is gone. A transition not available from the present state
is refused (``success: false``), not raised out of the executor.

Modes (``mode``, read-only):
- ``realtime``: the driver samples on absolute deadlines ``t_0 + k / control_rate`` of the
  monotonic clock, not on an executor timer (whose period drifts and whose late ticks are lost):
  the spin loop (:func:`ccc_common.node_main.spin_nodes`) waits for commands until the next
  deadline and then calls :meth:`StageDriver.on_deadline`. A wake-up that is late still takes its
  tick, and a stall is caught up tick by tick (up to ``max_catch_up``; beyond it the schedule
  restarts and the ticks are counted skipped). The command answering sample k-1 is expected before
  tick k; one that has not arrived by then is counted late (reported on /diagnostics) and applied
  when it arrives. Tick lateness (p50/p99/max) and skipped ticks are on /diagnostics.
- ``lockstep``: the driver owns ``/clock`` (simulated time). It publishes sample k, waits for the
  command stamped t_k, then advances the stage one period: runs are deterministic and independent
  of CPU load. While it waits it re-sends the sample every ``retransmit_period`` (wall clock), so
  a sample sent before the controller was matched is not lost. ``/clock`` goes out every
  ``clock_period`` of simulated time, not per sample: the samples carry their own stamps, and the
  other nodes read the clock only for ``now()``.
"""

from __future__ import annotations

import functools
import sys
import time
from typing import Any, Callable, Mapping, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, Vector3Stamped
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ccc_common import guard_state, messages, qos, realtime, topics
from ccc_common.cdr import decode_stamped_xyz, StampedXyzCdr
from ccc_common.intra_process import (
    create_publisher,
    create_subscription,
    IntraProcessBus,
    subscription_count,
)
from ccc_common.node_main import run
from ccc_common.ros_parameters import declare_table, install_validated_parameters, parameter_values
from ccc_common.stamps import NS_PER_S
from ccc_stage_driver.backend import BackendFault, BackendUnavailable, make_backend, StageBackend
from ccc_stage_driver.endpoints import (
    CommandActivity,
    CommanderWatch,
    graph_endpoints,
    second_drivers,
)
from ccc_stage_driver.noise_shaping import dac_grid, DacGrid, NoiseShapedQuantizer
from ccc_stage_driver.parameters import (
    guard_config_from_parameters,
    GUARD_PARAMETERS,
    GUARD_TABLE,
    NODE_NAME,
    NOISE_SHAPING_PARAMETERS,
    NOISE_SHAPING_TABLE,
    sensor_limits_from_parameters,
    TABLE,
    validate_guard_parameters,
)
from ccc_stage_driver.recent_values import RecentValues
from ccc_stage_driver.safety import CommandGuard, float_pair, GuardState, SensorMonitor
from ccc_stage_driver.slack_work import SlackWork
from ccc_stage_driver.timing_budget import (
    assess,
    EdgeEstimate,
    measure_round_trips,
    TimingBudget,
    wake_early_ns,
)


#: How often the graph is searched for a second commander or a second driver.
GRAPH_CHECK_PERIOD_S = 0.2
#: A hardware-timed backend is waited on from this long before its next sample clock, unless
#: the timing budget measured at configure says otherwise (ccc_stage_driver.timing_budget).
HARDWARE_WAKE_EARLY_NS = 300_000
#: After a backend error the next tick waits a period, doubled per failure in a row up to this
#: (s): a card that answers again is back at once, a dead server costs no CPU.
BACKEND_RETRY_MAX_S = 1.0
#: Lockstep after a fault: the driver ramps to the safe value on its own clock once no command
#: came for this long (the controller's watchdog stops commanding a faulted driver).
LOCKSTEP_FAULT_HOLD_NS = 200_000_000
#: A ramp to the safe value ends after this many samples whatever (10 V at 1e-3 V/s would not).
MAX_RAMP_SAMPLES = 20000


def _one_line(exc: BaseException) -> str:
    text = next((line.strip() for line in str(exc).splitlines() if line.strip()), "")
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _reported(transition: Callable[..., TransitionCallbackReturn]) -> Callable[..., Any]:
    """
    A transition callback whose exception is said in one line and ends in ERROR (on_error).

    rclpy turns an exception of a transition callback into ERROR without a word.
    """

    @functools.wraps(transition)
    def callback(self: "StageDriver", state: LifecycleState) -> TransitionCallbackReturn:
        try:
            return transition(self, state)
        except Exception as exc:
            name = transition.__name__.removeprefix("on_")
            self._transition_problem = (
                f"{name} failed ({self.backend_name} backend): {_one_line(exc)}"
            )
            if name == "configure":
                self._configure_problem = self._transition_problem
            self.get_logger().error(self._transition_problem)
            return TransitionCallbackReturn.ERROR

    return callback


class StageDriver(LifecycleNode):
    """The ``stage_driver`` node: samples, guards and reports (see the module docstring)."""

    def __init__(
        self, intra_process: Optional[IntraProcessBus] = None, **node_options: Any
    ) -> None:
        """``intra_process``: the container's bus when composed; ``node_options`` go to Node."""
        super().__init__(NODE_NAME, **node_options)
        # rclpy raises out of the executor (the process dies, traceback) on a transition that is
        # not available from the present state; answer success=false instead, as rclcpp does
        self._service_change_state.callback = self._refuse_unavailable(
            self._service_change_state.callback
        )
        declared = declare_table(self, TABLE)
        self.backend_name = declared["backend"]
        self.mode = declared["mode"]
        self.control_rate = declared["control_rate"]
        self.duration = declared["duration"]
        self.frame_id = declared["frame_id"]
        # the per-sample messages go out as CDR bytes and commands are read from theirs: no
        # message objects on the hot path (ccc_common.cdr)
        self._cdr = StampedXyzCdr(self.frame_id)
        self.retransmit_period = declared["retransmit_period"]
        self.wait_for_subscribers = declared["wait_for_subscribers"]
        self.start_delay = declared["start_delay"]
        self._declared = declared
        self.clock_period_ns = round(declared["clock_period"] * NS_PER_S)
        self.max_catch_up_ns = round(declared["max_catch_up"] * NS_PER_S)
        guard_values = parameter_values(self, GUARD_PARAMETERS)
        reason = validate_guard_parameters(guard_values)
        if reason:
            raise ValueError(f"invalid stage_driver parameters: {reason}")
        config = guard_config_from_parameters(guard_values)
        self.guard = CommandGuard(config, output=np.asarray(config.safe_value))
        self.monitor = SensorMonitor(sensor_limits_from_parameters(guard_values))
        install_validated_parameters(
            self, GUARD_TABLE, validate_guard_parameters, self._apply_guard
        )
        # the DAC's code grid is known once the backend is configured; the shaper follows
        # dac_noise_shaping live (the ranges in the table are all it needs checked)
        self._dac_grid: Optional[DacGrid] = None
        self.shaper: Optional[NoiseShapedQuantizer] = None
        self._shaping_values = parameter_values(self, NOISE_SHAPING_PARAMETERS)
        install_validated_parameters(
            self, NOISE_SHAPING_TABLE, lambda _values: None, self._apply_shaping
        )
        self.backend: Optional[StageBackend] = None
        self.active = False
        self._configure_problem: Optional[str] = None
        self._last_refusal_log = 0.0
        self._configure_reading: Optional[np.ndarray] = None
        self._opening: Optional[StageBackend] = None  # connected by configure, not yet ours
        self._transition_problem: Optional[str] = None
        self._budget: Optional[TimingBudget] = None  # measured at configure (hardware-timed)
        self._wake_early_ns = HARDWARE_WAKE_EARLY_NS
        self._backend_failures = 0  # backend errors in a row (the retry backs off)
        self._retry_at_ns: Optional[int] = None
        self._ramping_alone = False  # lockstep: ramping to safe on the driver's own clock

        self.period_ns = NS_PER_S / self.control_rate
        self._edges = EdgeEstimate(self.period_ns)  # the card's sample clock (hardware-timed)
        self.k = 0
        self.sample_stamps: dict[
            int, int
        ] = {}  # k -> stamp (ns) of the recent samples, for lateness
        self._published_at: dict[int, float] = {}  # k -> monotonic wall time the sample went out
        self.latencies = RecentValues(5000)  # round trips sample -> command (s), the newest
        self.answered_k = -1
        # software-timed real time: the sample whose answer was written when it arrived
        self._applied_on_arrival_k = -2  # the first tick writes
        self.counts = {
            "samples": 0,
            "late_commands": 0,
            "skipped_ticks": 0,
            "unmatched_commands": 0,
            "repeated_answers": 0,
            "foreign_frame_commands": 0,
            "late_sample_clocks": 0,
            "undecodable_commands": 0,
        }
        self.tick_lateness_ns = RecentValues(5000)
        self.lateness_histogram = realtime.LatenessHistogram()  # since start, for any window
        self._next_clock_ns = 0
        self.finished = False
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._last_publish_wall = 0.0

        bus = intra_process
        self._position_pub = create_publisher(
            self, bus, PointStamped, topics.POSITION, qos.STREAM
        )
        self._true_pub = create_publisher(
            self, bus, PointStamped, topics.TRUE_POSITION, qos.STREAM
        )
        self._true_wanted = subscription_count(self._true_pub)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self._guard_state_pub = self.create_publisher(String, topics.GUARD_STATE, qos.LATCHED)
        self._announced_state: Optional[GuardState] = None
        create_subscription(
            self, bus, Vector3Stamped, topics.COMMAND, self._on_command, qos.STREAM, raw=True
        )
        # realtime schedule: sample k is due at monotonic time anchor + (k - anchor_k) * period
        self._next_k = 0
        self._anchor_k = 0
        self._anchor_mono_ns = time.monotonic_ns() + round(self.period_ns)
        self._first_stamp_ns = self.get_clock().now().nanoseconds + round(self.period_ns)
        if self.mode == "lockstep":
            self._clock_pub = self.create_publisher(ClockMsg, topics.CLOCK, qos.STREAM)
            self._matched_at: Optional[float] = None
            self.create_timer(0.05, self._lockstep_watch, clock=self._wall)
        self._diagnostics_period_s = 1.0
        self._samples_at_last_diagnostics = (time.monotonic(), 0)
        self._slack_work = SlackWork()
        self.create_timer(
            self._diagnostics_period_s,
            lambda: self._in_slack(self._publish_diagnostics),
            clock=self._wall,
        )
        self._command_activity = CommandActivity()
        self._commanders = CommanderWatch(self.resolve_topic_name(topics.COMMAND))
        self.create_timer(
            GRAPH_CHECK_PERIOD_S,
            lambda: self._in_slack(self._check_one_commander),
            clock=self._wall,
        )
        self.create_service(Trigger, "~/stop", self._on_stop)
        self.create_service(Trigger, "~/reset", self._on_reset)
        try:
            self._go_to_initial_state(declared["initial_state"])
        except BaseException:
            # Ctrl-C during start-up, or a backend that cannot start: the caller never gets this
            # node to destroy, so the device opened so far is left safe and released here
            if self.backend is None:
                self.backend, self._opening = self._opening, None
            self.destroy_node()
            raise

    # lifecycle ----------------------------------------------------------------------------------
    def _refuse_unavailable(self, change_state: Callable[..., Any]) -> Callable[..., Any]:
        """``~/change_state`` that refuses, in one line, a transition not available now."""

        def callback(request: Any, response: Any) -> Any:
            transition = request.transition
            available = {t[1]: t[0] for t in self._state_machine.available_transitions}
            if (
                transition.label not in available
                if transition.label
                else transition.id not in available.values()
            ):
                self.get_logger().error(
                    f"transition {transition.label or transition.id} is not available from "
                    f"{self._state_machine.current_state[1]} (available: "
                    f"{', '.join(sorted(available))}); nothing changed"
                )
                response.success = False
                return response
            return change_state(request, response)

        return callback

    def _go_to_initial_state(self, initial_state: str) -> None:
        """Configure (and activate) at start-up; a backend that cannot open ends the process."""
        if initial_state == "unconfigured":
            return
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            raise ValueError(self._configure_problem or "configure failed")
        if initial_state == "active" and (
            self.trigger_activate() != TransitionCallbackReturn.SUCCESS
        ):
            problem = self._transition_problem or "activate failed"
            self.trigger_cleanup()  # the card released, the safe value written last
            raise ValueError(problem)

    @_reported
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._configure_problem = None
        try:
            backend = make_backend(
                self.backend_name, self.control_rate, self._declared, self.guard.output
            )
            self._dac_grid = dac_grid(self.backend_name, self._declared)
            self._opening = backend
            backend.connect()
            backend.write(self.guard.output)
            self._budget = self._measure_budget(backend)
            first = backend.sample()
        except (BackendUnavailable, BackendFault, ValueError) as exc:
            opening, self._opening = self._opening, None
            if opening is not None:  # opened, then failed: leave it safe and released
                opening.close(np.asarray(self.guard.config.safe_value, float))
            self._configure_problem = f"cannot configure the {self.backend_name} backend: {exc}"
            self.get_logger().error(self._configure_problem)
            return TransitionCallbackReturn.FAILURE
        problem = self.monitor.check(first, self.guard.output, self.period_ns / NS_PER_S)
        if problem:
            self._opening = None
            backend.close(np.asarray(self.guard.config.safe_value, float))
            self._configure_problem = f"the sensors do not read plausibly: {problem}"
            self.get_logger().error(self._configure_problem)
            return TransitionCallbackReturn.FAILURE
        self.monitor.reset()
        self.backend, self._opening = backend, None
        self._build_shaper()
        # the simulated stage does not move between samples: this reading is its sample 0 (a
        # second read would advance it a period); a hardware-timed one waits for its clock
        self._configure_reading = (
            None if backend.hardware_timed and self.mode == "realtime" else first
        )
        self.get_logger().info(
            f"configured: {self.backend_name} backend, sensors read ({first[0]:.4g}, "
            f"{first[1]:.4g}) m, output {self.guard.output.tolist()} V"
            + (f"; timing: {self._budget.describe()}" if self._budget else "")
        )
        return TransitionCallbackReturn.SUCCESS

    def _measure_budget(self, backend: StageBackend) -> Optional[TimingBudget]:
        """
        Time a few dry periods of a hardware-timed backend: what its calls allow.

        Each writes the present (safe) output again, so nothing moves. On a card's clock the
        backend pipelines its calls where it can, and the wake-up is set from the measurement.
        """
        if not backend.hardware_timed:
            return None
        output = self.guard.output.copy()
        trips = measure_round_trips(
            backend.wait_for_sample_clock,
            backend.sample,
            lambda: backend.write(output),
            self.period_ns / NS_PER_S,
        )
        budget = assess(trips, self.control_rate)
        if budget.wall_clock and backend.pipeline_calls(True):
            budget = assess(trips, self.control_rate, pipelined=True)
        self._wake_early_ns = wake_early_ns(budget, HARDWARE_WAKE_EARLY_NS, self.period_ns)
        return budget

    @_reported
    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        refusal = self._budget.refusal(self._backend_where()) if self._budget else None
        if refusal:
            self._transition_problem = f"activate refused: {refusal}"
            self.get_logger().error(self._transition_problem)
            return TransitionCallbackReturn.FAILURE
        self._backend_failures, self._retry_at_ns = 0, None
        self._edges.reset()  # the card's clock ran on while inactive: found again by waiting
        # the realtime schedule and the stamps start now
        self._anchor_k = self._next_k
        self._anchor_mono_ns = time.monotonic_ns() + round(self.period_ns)
        self._first_stamp_ns = (
            self.get_clock().now().nanoseconds + round(self.period_ns)
            - self._stage_time_ns(self._next_k)
        )
        if self.backend is not None:
            # a missed sample clock is a fault from the second wait on (the first may find the
            # clock ran on while the driver was inactive)
            self.backend.arm_missed_clock_fault(True)
        self.active = True
        self._publish_diagnostics()
        return super().on_activate(state)

    @_reported
    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_sampling()
        self._ramp_to_safe()
        realtime.between_runs()
        self._publish_diagnostics()
        return super().on_deactivate(state)

    @_reported
    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    @_reported
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_sampling()
        self._ramp_to_safe()
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition failed with an error: safe value where reachable, device released."""
        if self.backend is None:  # a configure that failed half-way: its device is ours
            self.backend, self._opening = self._opening, None
        self._stop_sampling()
        self._fault(f"lifecycle error: {self._transition_problem or 'a transition failed'}")
        try:
            self._ramp_to_safe()
        except Exception as exc:  # a broken backend must not keep the device from release
            self.get_logger().error(f"ramp to the safe value failed: {_one_line(exc)}")
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _stop_sampling(self) -> None:
        """No more ticks; a missed sample clock is no longer a fault."""
        self.active = False
        if self.backend is not None:
            self.backend.arm_missed_clock_fault(False)

    def release_resources(self) -> None:
        """Ramp to and write the safe value, then release the device (idempotent)."""
        self._stop_sampling()
        self._ramp_to_safe()
        self._release()

    def destroy_node(self) -> None:
        """SIGINT, SIGTERM or the end of a run: the device safe and released, then the node."""
        self.release_resources()
        super().destroy_node()

    def _ramp_to_safe(self) -> None:
        """Ramp the output to the safe value at ``ramp_rate``, one sample per period."""
        backend = self.backend
        if backend is None:
            return
        dt = self.period_ns / NS_PER_S
        steps = 0
        if self.shaper is not None:  # the ramp ends exactly on the safe value: unshaped
            self.shaper.reset()
        try:
            while not self.guard.at_safe_value() and steps < MAX_RAMP_SAMPLES:
                backend.write(self.guard.ramp_to_safe(dt))
                if backend.hardware_timed:
                    backend.wait_for_sample_clock()
                elif self.mode == "realtime":
                    time.sleep(dt)
                backend.sample()
                steps += 1
        except BackendFault as exc:
            self.get_logger().error(f"ramp to the safe value interrupted: {exc}")

    def _backend_where(self) -> str:
        describe = getattr(self.backend, "where", None)
        return f"the {self.backend_name} backend" + (f" ({describe})" if describe else "")

    def _release(self) -> None:
        backend, self.backend = self.backend, None
        if backend is None:
            return
        problem = backend.close(np.asarray(self.guard.config.safe_value, float))
        if problem:
            # say what is known: the last value the card confirmed, not the guard's wish
            held = backend.acknowledged_output
            holds = (
                f"the card holds the last output it acknowledged, {float_pair(held)} V"
                if held is not None
                else "the card's output is unknown"
            )
            message = (
                f"released the {self.backend_name} backend, but the safe value "
                f"{self.guard.config.safe_value} V could not be written ({problem}): {holds}"
            )
        else:
            message = (
                f"released the {self.backend_name} backend, last output "
                f"{self.guard.config.safe_value} V"
            )
        if self.context.ok():
            self.get_logger().info(message)
        else:  # after SIGINT/SIGTERM the logger can no longer publish to /rosout
            print(f"[{NODE_NAME}] {message}", file=sys.stderr, flush=True)

    # faults -------------------------------------------------------------------------------------
    def _fault(self, reason: str) -> None:
        if self.guard.trip(reason):
            if self.backend is not None:  # latched: later missed clocks are counted only
                self.backend.arm_missed_clock_fault(False)
            self.get_logger().error(f"FAULT: {reason}; output ramping to the safe value, latched")
            self._announce_guard_state()
            self._publish_diagnostics()

    def _on_stop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._fault("emergency stop (~/stop)")
        response.success, response.message = True, "stopped: output ramping to the safe value"
        return response

    def _on_reset(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        problem = self.guard.reset()
        self.monitor.reset()
        if problem is None and self.active and self.backend is not None:
            self.backend.arm_missed_clock_fault(True)
        response.success = problem is None
        response.message = problem or "fault cleared: following commands from the present output"
        self._announce_guard_state()
        self._publish_diagnostics()
        return response

    def _check_one_commander(self) -> None:
        """A second publisher of commands, or a second driver of positions, is a fault."""
        now = time.monotonic()
        counts = self.counts
        self._command_activity.observe(
            now,
            self.answered_k + self.guard.refused + counts["unmatched_commands"]
            + counts["foreign_frame_commands"] + counts["repeated_answers"],
        )
        command_topic = self.resolve_topic_name(topics.COMMAND)
        fault, notes = self._commanders.update(
            graph_endpoints(self.get_publishers_info_by_topic(command_topic)),
            self._command_activity.quiet(now) if self.active else 0.0,
            counts["repeated_answers"] if self.mode == "realtime" else 0,
        )
        for note in notes:
            self.get_logger().warning(note)
        position_topic = self.resolve_topic_name(topics.POSITION)
        fault = fault or second_drivers(
            position_topic, graph_endpoints(self.get_publishers_info_by_topic(position_topic))
        )
        if fault:
            self._fault(fault)

    # helpers ------------------------------------------------------------------------------------
    def _apply_guard(self, values: Mapping[str, Any]) -> None:
        self.guard.config = guard_config_from_parameters(values)
        self.monitor.limits = sensor_limits_from_parameters(values)
        self._build_shaper()  # its output range is the guard's

    def _apply_shaping(self, values: Mapping[str, Any]) -> None:
        self._shaping_values = dict(values)
        self._build_shaper()

    def _build_shaper(self) -> None:
        """The noise-shaped DAC output, from zero error (None: off, or no DAC grid yet)."""
        values = self._shaping_values
        self.shaper = None
        if not values["dac_noise_shaping"] or self._dac_grid is None:
            return
        grid = self._dac_grid
        try:
            self.shaper = NoiseShapedQuantizer(
                grid.lsb_v,
                grid.low_v,
                grid.high_v,
                float(values["noise_shaping_frequency"]),
                float(values["noise_shaping_radius"]),
                self.period_ns / NS_PER_S,
                output_min=self.guard.config.u_min,
                output_max=self.guard.config.u_max,
            )
        except ValueError as exc:
            self.get_logger().error(f"DAC noise shaping off: {exc}")

    def _to_dac(self, volts: np.ndarray) -> np.ndarray:
        """
        The guarded output as written: noise-shaped while commands are followed.

        A ramp to the safe value (stale commands, a fault) is written unshaped, so that it ends
        exactly on the safe value; the shaper restarts from zero error afterwards.
        """
        shaper = self.shaper
        if shaper is None:
            return volts
        if self.guard.state in (GuardState.STALE, GuardState.FAULT):
            shaper.reset()
            return volts
        return shaper(volts)

    def _stage_time_ns(self, k: int) -> int:
        return round(k * self.period_ns)

    def _sample_and_publish(self, stamp_ns: Optional[int] = None) -> None:
        """Take sample k (the backend advances over the period just ended) and publish it."""
        backend = self.backend
        if backend is None or not self.active:
            return
        if self.duration and self._stage_time_ns(self.k) > self.duration * NS_PER_S + 1:
            if not self.finished:
                self.finished = True
                realtime.between_runs()
                self.get_logger().info(
                    f"finished: {self.counts['samples']} samples ({self.duration} s of stage time)"
                )
            return
        stamp_ns = self._stage_time_ns(self.k) if stamp_ns is None else stamp_ns
        try:
            if self._configure_reading is not None:
                measured, self._configure_reading = self._configure_reading, None
            else:
                if backend.hardware_timed:
                    if backend.wait_for_sample_clock():
                        self.counts["late_sample_clocks"] += 1
                        # a late wait returns at once, off the edges
                        self._edges.late(time.monotonic_ns())
                    else:
                        self._edges.on_time(time.monotonic_ns())
                    skipped = backend.take_skipped_edges()
                    if skipped and self.mode == "realtime":
                        stamp_ns = self._skip_edges(skipped, stamp_ns)
                measured = backend.sample()
        except BackendFault as exc:
            self._fault(f"{self.backend_name} backend: {exc}")
            self._backend_failed()
            return
        self._backend_failures, self._retry_at_ns = 0, None
        problem = self.monitor.check(measured, self.guard.output, self.period_ns / NS_PER_S)
        if problem:
            self._fault(problem)
        self.sample_stamps[self.k] = stamp_ns
        self.sample_stamps.pop(self.k - 64, None)
        self._published_at.pop(self.k - 64, None)
        self.counts["samples"] += 1
        # the sample first: it is on the critical path of the round trip, /clock and the true
        # position are not
        self._pending_stamp_ns = stamp_ns
        self._pending_msg = self._cdr.pack(stamp_ns, *float_pair(measured))
        self._position_pub.publish(self._pending_msg)
        self._last_publish_wall = time.monotonic()
        self._published_at.setdefault(self.k, self._last_publish_wall)
        if self.mode == "lockstep" and stamp_ns >= self._next_clock_ns:
            self._clock_pub.publish(messages.clock(messages.stamp(stamp_ns)))
            self._next_clock_ns = stamp_ns + self.clock_period_ns
        if self._true_wanted():
            true_position = backend.true_position()
            if true_position is not None:
                self._true_pub.publish(self._cdr.pack(stamp_ns, *float_pair(true_position)))

    def _skip_edges(self, skipped: int, stamp_ns: int) -> int:
        """
        The loop came back ``skipped`` edges late (their samples lost): on to the card's edge.

        The sample taken is the newest edge's, stamped on the card's clock, ``t_first + k T``
        with k counted on by the edges passed; the edges in between count as skipped ticks.
        """
        k = self.k + skipped
        stamp_ns += self._stage_time_ns(k) - self._stage_time_ns(self.k)
        self.k, self._next_k = k, k + 1
        self.counts["skipped_ticks"] += skipped
        return stamp_ns

    def _backend_failed(self) -> None:
        """Real time: the next tick a period away, doubled per failure in a row (no busy loop)."""
        self._backend_failures += 1
        delay_ns = min(
            self.period_ns * 2.0 ** min(self._backend_failures - 1, 30),
            BACKEND_RETRY_MAX_S * NS_PER_S,
        )
        self._retry_at_ns = time.monotonic_ns() + round(delay_ns)

    def _matching_sample(self, stamp_ns: int) -> Optional[int]:
        for k in range(self.k, max(self.k - 64, -1), -1):
            if self.sample_stamps.get(k) == stamp_ns:
                return k
        return None

    # commands -----------------------------------------------------------------------------------
    def _on_command(self, data: bytes) -> None:
        """A ``Vector3Stamped`` command, taken serialized (the hot path: no message object)."""
        try:
            stamp_ns, frame_id, command_x, command_y, _ = decode_stamped_xyz(data, Vector3Stamped)
        except ValueError as exc:
            self.counts["undecodable_commands"] += 1
            self._log_refusal(f"ignored an undecodable stage/command message: {exc}")
            return
        if frame_id != self.frame_id:
            self.counts["foreign_frame_commands"] += 1
            return  # for another stage: a mis-wired controller, not ours to apply
        k = self._matching_sample(stamp_ns)
        if k is None or k <= self.answered_k:
            self.counts["unmatched_commands" if k is None else "repeated_answers"] += 1
            return  # a duplicate answer to a retransmitted sample, or one for no sample of ours
        now_s = (
            self._stage_time_ns(k)
            if self.mode == "lockstep"
            else self.get_clock().now().nanoseconds
        ) / NS_PER_S
        reason = self.guard.offer((command_x, command_y), now_s)
        if reason:
            self._log_refusal(
                f"refused command for sample {k}: {reason}; holding the last output "
                f"({self.guard.refused} refused so far)"
            )
        if reason and self.guard.state is not GuardState.FAULT:
            # a bad command (NaN, out of range, from a second sender) uses up nothing: the
            # controller's own answer for this sample may still come
            return
        self.answered_k = k
        if k in self._published_at:
            self.latencies.append(time.monotonic() - self._published_at[k])
        if self.mode == "lockstep" and k == self.k and not self.finished and self.backend:
            self._ramping_alone = False
            self._lockstep_advance(now_s)
        elif self._applies_on_arrival() and k == self.k and not self.finished:
            # the answer in its own period drives the stage over that period, as in lockstep:
            # the simulated stage advances lazily, at the next tick, with what was written by then
            self._write_output()
            self._applied_on_arrival_k = k
        if self._slack_work:
            self._slack_work.after_answer()

    def _applies_on_arrival(self) -> bool:
        """
        Real time on a software-timed backend (the simulated stage): answers written on arrival.

        Written at the next tick instead, the answer to sample k would drive period k + 1: a loop
        delay of two periods where lockstep, the controller's model and its design have one
        (10 Hz circle, ILC 0.5, trial 0: 14.2 nm against 6.2 in lockstep, measured).
        """
        backend = self.backend
        return self.mode == "realtime" and self.active and not (
            backend is None or backend.hardware_timed
        )

    def _lockstep_advance(self, now_s: float) -> None:
        """Lockstep: write the guarded output for sample k, then take sample k + 1."""
        try:
            self.backend.write(self._to_dac(self.guard.update(now_s, 1.0 / self.control_rate)))
        except BackendFault as exc:  # latched; the next sample is taken (or retaken) anyway
            self._fault(f"{self.backend_name} backend: {exc}")
        self.k += 1
        self._sample_and_publish()

    def _lockstep_ramp_deadline_ns(self) -> Optional[int]:
        """
        Lockstep after a fault: when the next step of the ramp to safe is due (None: not alone).

        The ramp follows the commands while they come (each one, refused, still advances the
        lockstep); once none came for LOCKSTEP_FAULT_HOLD_NS it goes on at the control rate.
        """
        if (
            self.guard.state is not GuardState.FAULT
            or self.guard.at_safe_value()
            or self.answered_k >= self.k
            or self.k not in self._published_at
        ):
            return None
        hold_ns = self.period_ns if self._ramping_alone else LOCKSTEP_FAULT_HOLD_NS
        return round(self._published_at[self.k] * NS_PER_S + hold_ns)

    def _lockstep_ramp_step(self) -> None:
        """One period of the ramp to safe with no command: sample k answered by the driver."""
        self._ramping_alone = True
        self.answered_k = self.k
        self._lockstep_advance(self._stage_time_ns(self.k) / NS_PER_S)

    def _log_refusal(self, line: str) -> None:
        # throttled here: rclpy's own throttle inspects the caller's frame on every call
        # (~70 us), which a fault that refuses every sample would pay each period
        if time.monotonic() - self._last_refusal_log > 1.0:
            self._last_refusal_log = time.monotonic()
            self.get_logger().error(line)

    def _lockstep_watch(self) -> None:
        """Start once the subscribers are there, then re-send a sample whose answer is overdue."""
        if not self.active:
            return
        if not self.counts["samples"]:
            if self._position_pub.get_subscription_count() < self.wait_for_subscribers:
                return
            self._matched_at = self._matched_at or time.monotonic()
            if time.monotonic() - self._matched_at >= self.start_delay:
                self._sample_and_publish()
            return
        waiting = self.answered_k < self.k and not self.finished
        if waiting and self.guard.state is GuardState.FAULT and self.k not in self.sample_stamps:
            # a backend fault stopped sample k before it went out: take it again (the lockstep
            # goes on while the output ramps to the safe value; a dead device fails again)
            self._sample_and_publish()
            return
        if waiting and time.monotonic() - self._last_publish_wall >= self.retransmit_period:
            self._clock_pub.publish(messages.clock(messages.stamp(self._pending_stamp_ns)))
            self._position_pub.publish(self._pending_msg)
            self._last_publish_wall = time.monotonic()

    # real time ----------------------------------------------------------------------------------
    def next_deadline_ns(self) -> Optional[int]:
        """
        Monotonic time the next tick is due (None: nothing is, or finished).

        Real time: the next sample (a backend error puts it off, :meth:`_backend_failed`).
        Lockstep: only the ramp to safe after a fault once the commands stopped.
        """
        if self.finished or not self.active:
            return None
        if self.mode != "realtime":
            return self._lockstep_ramp_deadline_ns()
        if self._retry_at_ns is not None:
            return self._retry_at_ns
        next_edge_ns = self._edges.next_edge_ns()
        if self.backend is not None and self.backend.hardware_timed and next_edge_ns:
            # the card's sample clock paces the loop: the write goes out as soon as the command
            # for the last sample is there, at the latest the measured wake-up time before the
            # next edge, and the backend waits for the edge (the edges as estimated from the
            # waits' returns, EdgeEstimate: the monotonic clock and the card's drift apart). An
            # emulator on virtual time makes an edge per wait: the deadline alone paces it.
            deadline = next_edge_ns - self._wake_early_ns
            on_a_clock = self._budget is not None and self._budget.wall_clock
            if on_a_clock and self.answered_k >= self.k:
                return min(deadline, time.monotonic_ns())
            return deadline
        return self._anchor_mono_ns + round((self._next_k - self._anchor_k) * self.period_ns)

    def on_deadline(self, now_ns: int) -> None:
        """
        Take sample k at its deadline, stamped ``t_first + k / control_rate`` (ROS time).

        The simulated stage advances one period per sample, so its time is the stamp's time.
        After a stall longer than ``max_catch_up`` the schedule restarts at ``now`` and the ticks
        in between are counted skipped: stamps, stage and reference stay consistent and the run
        only takes longer (a hardware backend takes its stamps from the sample clock).
        """
        deadline = self.next_deadline_ns()
        if deadline is None:
            return
        if self.mode != "realtime":
            self._lockstep_ramp_step()
            return
        lateness = now_ns - deadline
        if lateness > self.max_catch_up_ns:
            self.counts["skipped_ticks"] += int(lateness // self.period_ns)
            self._anchor_mono_ns, self._anchor_k, lateness = now_ns, self._next_k, 0
        self.tick_lateness_ns.append(lateness)
        self.lateness_histogram.add(lateness)
        if self._next_k > 0 and self.answered_k < self._next_k - 1:
            # the answer to the previous sample missed its period
            self.counts["late_commands"] += 1
        self.k = self._next_k
        self._next_k += 1
        stamp_ns = self._first_stamp_ns + self._stage_time_ns(self.k)
        if self.backend is not None and self.backend.hardware_timed:
            # the card outputs a write at its next sample clock edge: the latest command goes
            # out before the wait for this tick's edge, so it drives the stage from this sample
            # on (one period later than over the sim backend, which takes answers on arrival);
            # written after the wait it would go out one edge later still
            self._write_output()
            self._sample_and_publish(stamp_ns)
        else:
            self._sample_and_publish(stamp_ns)
            if self._applied_on_arrival_k != self.k - 1:
                # the previous sample's answer did not come in its period: the guard's update
                # (hold, stale, ramp to safe) happens at the tick
                self._write_output()
        if self._slack_work:
            self._slack_work.at_tick(self.k)

    def _in_slack(self, work: Callable[[], None]) -> None:
        """A timer's ``work``: while ticking in real time, in the loop's slack (slack_work.py)."""
        self._slack_work.offer(work, self.k, ticking=self.mode == "realtime" and self.active)

    def _write_output(self) -> None:
        """The guarded output for the next period (safety on the wall clock: stale is real)."""
        if self.backend is None:
            return
        now_s = self.get_clock().now().nanoseconds / NS_PER_S
        try:
            self.backend.write(self._to_dac(self.guard.update(now_s, self.period_ns / NS_PER_S)))
        except BackendFault as exc:
            self._fault(f"{self.backend_name} backend: {exc}")
        if self.guard.state is not self._announced_state:
            self._announce_guard_state()

    def _announce_guard_state(self) -> None:
        """Send ``stage/guard_state``: the controller must know when commands are not followed."""
        guard = self.guard
        self._announced_state = guard.state
        self._guard_state_pub.publish(String(data=guard_state.encode(
            guard.state.value, float_pair(guard.output), guard.fault_reason or "",
            guard.stale_events + guard.faults,
        )))

    # diagnostics --------------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        self._slack_work.done(self._publish_diagnostics)  # a report now is the one due
        # /diagnostics is shared by every suite in the domain: the full node name tells them apart
        status = DiagnosticStatus(
            name=f"{self.get_fully_qualified_name()}: stage",
            hardware_id=f"{self.backend_name} backend",
        )
        if self.guard.state is GuardState.FAULT:
            status.level, status.message = (
                DiagnosticStatus.ERROR,
                f"FAULT (latched, output to the safe value): {self.guard.fault_reason}; "
                "~/reset once it is cleared",
            )
        elif self.guard.state is GuardState.STALE:
            status.level, status.message = (
                DiagnosticStatus.ERROR,
                (
                    f"no command for {self.guard.config.timeout} s: "
                    "output ramping to the safe value"
                ),
            )
        elif self.guard.state is GuardState.RECOVERING:
            status.level, status.message = (
                DiagnosticStatus.WARN,
                "commands resumed: output slewing back",
            )
        elif (
            self.mode == "lockstep"
            and self.answered_k < self.k
            and not self.finished
            and self.k > 0
            and time.monotonic() - self._last_publish_wall > 1.0
        ):
            status.level, status.message = (
                DiagnosticStatus.WARN,
                f"lockstep: waiting for the command of sample {self.k}",
            )
        elif not self.active:
            status.level, status.message = (
                DiagnosticStatus.OK,
                f"{self._state_machine.current_state[1]}: not sampling, output at "
                f"{self.guard.output.tolist()} V",
            )
        else:
            status.level, status.message = (
                DiagnosticStatus.OK,
                "finished" if self.finished else "sampling",
            )
        samples = self.counts["samples"]
        wall_then, samples_then = self._samples_at_last_diagnostics
        wall_now = time.monotonic()
        self._samples_at_last_diagnostics = (wall_now, samples)
        values = dict(
            self.counts,
            samples_per_s=round((samples - samples_then) / max(wall_now - wall_then, 1e-9), 1),
            refused_commands=self.guard.refused,
            mode=self.mode,
            state=self.guard.state.value,
            lifecycle=self._state_machine.current_state[1],
            faults=self.guard.faults,
            fault=self.guard.fault_reason or "",
            stale_events=self.guard.stale_events,
            late_fraction=self.counts["late_commands"] / samples if samples else 0.0,
            stage_time=self._stage_time_ns(self.k) / NS_PER_S,
            output_x=self.guard.output[0],
            output_y=self.guard.output[1],
            dac_noise_shaping=self.shaper is not None,
            leftover_commanders=len(self._commanders.leftovers),
            lost_samples=self.backend.lost_samples if self.backend is not None else 0,
            **realtime.diagnostics_values(),
        )
        if self.latencies:
            p50, p99 = self.latencies.percentiles([50, 99])
            values.update(
                latency_p50_ms=round(p50 * 1e3, 4),
                latency_p99_ms=round(p99 * 1e3, 4),
                latency_max_ms=round(self.latencies.largest() * 1e3, 4),
            )
        if self.tick_lateness_ns:
            p50, p99, p999 = self.tick_lateness_ns.percentiles([50, 99, 99.9])
            values.update(
                tick_lateness_p50_ms=round(p50 / 1e6, 4),
                tick_lateness_p99_ms=round(p99 / 1e6, 4),
                tick_lateness_p999_ms=round(p999 / 1e6, 4),
                tick_lateness_max_ms=round(self.tick_lateness_ns.largest() / 1e6, 4),
                tick_lateness_histogram_us=self.lateness_histogram.to_json(),
            )
        status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(array)


def main(args: Optional[list[str]] = None) -> int:
    return run(StageDriver, args, name=NODE_NAME, realtime_loop=True)


if __name__ == "__main__":
    sys.exit(main())
