# SPDX-License-Identifier: Apache-2.0
"""
``ccc_controller``: the cross-coupling contour controller as a ROS 2 node (docs/interfaces.md).

Per measurement on ``/stage/position`` it looks up the reference at the measurement's stamp (the
path at time t for a sample taken at time t), runs one step of the ROS-free law
(:class:`ccc_controller.law.CrossCouplingController`, eq. 15) and publishes ``/stage/command``
stamped with the measurement's stamp, plus ``/ccc/tracking_error``, ``/ccc/contour_error`` and
``/ccc/setpoint`` (the reference position it used, at the sample's stamp). Those three are built
only while someone subscribes to them: per sample, each message costs more CPU than the law.

Every gain is a parameter; a change is validated as a whole (x and y set atomically are checked
together), rejected with a reason when invalid, and applied bumplessly at the next sample. Under
``use_sim_time`` (lockstep) a measurement whose reference has not arrived yet is held until it has,
so a run never depends on message timing; in real time the last command is held instead.
"""

from __future__ import annotations

import json
import math
import sys
import time
from typing import Any, Mapping, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, Vector3Stamped
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.time import Time
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ccc_common import guard_state, qos, topics
from ccc_common.cdr import decode_stamped_xyz, StampedXyzCdr
from ccc_common.intra_process import (
    create_publisher,
    create_subscription,
    IntraProcessBus,
    subscription_count,
)
from ccc_common.node_main import run
from ccc_common.ros_parameters import declare_table, install_validated_parameters, parameter_values
from ccc_controller.law import CrossCouplingController
from ccc_controller.learning_node import NodeLearning
from ccc_controller.parameters import (
    config_and_gains_from_parameters,
    LAW_PARAMETERS,
    NODE_NAME,
    plants_from_parameters,
    TABLE,
    table_for_plant,
    validate_controller_parameters,
)
from ccc_controller.watchdog import DivergenceWatchdog
from ccc_paths.reference import NS_PER_S, ReferenceBuffer, sample_count, sample_times_ns
from ccc_paths.reference_codec import (
    path_span_from_description,
    reference_from_cdr,
    reference_from_message,
    reference_head_from_cdr,
)


#: After the stage driver held its output safe, the stage has this long (s) to come back within
#: divergence_error of the path before the watchdog says it did not (watchdog module docstring).
REACQUIRE_TIME_S = 2.0


def _plain(values: Mapping[str, Any]) -> dict[str, Any]:
    """Parameter values with rclpy's double arrays (``array.array``) as tuples (JSON, checks)."""
    return {
        name: tuple(value) if not isinstance(value, (str, bool, int, float)) else value
        for name, value in values.items()
    }


class ControllerNode(Node):
    """The ``ccc_controller`` node: one law step per measurement (see the module docstring)."""

    def __init__(
        self, intra_process: Optional[IntraProcessBus] = None, **node_options: Any
    ) -> None:
        """``intra_process``: the container's bus when composed; ``node_options`` go to Node."""
        super().__init__(NODE_NAME, **node_options)
        # the read-only parameters first: the gains' ranges are the stability bounds of the
        # configured plant at the configured rate (parameters.table_for_plant)
        declared = declare_table(self, [spec for spec in TABLE if spec.read_only])
        self.control_rate = declared["control_rate"]
        self.frame_id = declared["frame_id"]
        # the per-sample messages go out as CDR bytes and samples are read from theirs: no
        # message objects on the hot path (ccc_common.cdr)
        self._cdr = StampedXyzCdr(self.frame_id)
        dt = 1.0 / self.control_rate
        self.plant_values = {name: value for name, value in declared.items() if "plant_" in name}
        # read-only values the law is built with, besides the plant
        self.fixed_values = {
            **self.plant_values,
            "hysteresis_initial_state": declared["hysteresis_initial_state"],
        }
        table = table_for_plant(plants_from_parameters(self.plant_values), dt)
        law_table = [spec for spec in table if not spec.read_only]
        declare_table(self, law_table)
        self.lockstep = bool(self.get_parameter("use_sim_time").value)
        values = self._law_values()
        # checked against dt too (tracking_time_constant >= dt): a change that passed without it
        # would be accepted by ros2 param set and then make config_and_gains_from_parameters raise
        # in the post-set callback
        reason = validate_controller_parameters(values, dt)
        if reason:
            raise ValueError(f"invalid ccc_controller parameters: {reason}")
        config, gains = config_and_gains_from_parameters(values, dt)
        self.law = CrossCouplingController(config, gains)
        install_validated_parameters(
            self,
            law_table,
            self._validate,
            lambda merged: self._apply_parameters(_plain(merged)),
        )
        # iterative learning / model-inverse feed-forward (ccc_controller.learning_node)
        self.learning = NodeLearning(self, self._law_values, dt, self.lockstep)

        self.reference = ReferenceBuffer()
        self._pending: Optional[bytes] = None  # a sample waiting for its reference (lockstep)
        self._last_answer: Optional[tuple[int, bytes]] = None
        self._hold_command = np.asarray(config.u_initial, dtype=float).reshape(2)
        self.counts = {
            "samples": 0,
            "rejected_samples": 0,
            "held_no_reference": 0,
            "out_of_order_samples": 0,
            "refused_reference_chunks": 0,
            "refused_path_descriptions": 0,
            "divergence_faults": 0,
            "refused_reference_jumps": 0,
            "driver_holds": 0,
            "unread_refused_chunks": 0,
            "undecodable_samples": 0,
        }
        self.max_reference_jump = float(declared["max_reference_jump"])
        self._refused_paths: set[int] = set()
        self._new_path_chunks: dict[int, list[Any]] = {}
        self._last_measured: Optional[tuple[float, float]] = None
        self.position_limit = float(declared["position_limit"])
        self.watchdog = DivergenceWatchdog(
            declared["divergence_error"],
            round(declared["saturation_time"] * self.control_rate),
            round(REACQUIRE_TIME_S * self.control_rate),
        )
        # started (or restarted) while a path runs, the stage is wherever it was left
        self.watchdog.reacquire("this controller started")
        self.fault: Optional[str] = None
        self._driver_holds_seen: Optional[int] = None
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.measurement_timeout = float(declared["measurement_timeout"])
        self._last_sample_wall = 0.0
        self._driver_lost_logged = False
        self._last_refusal_log = 0.0

        bus = intra_process
        self._command_pub = create_publisher(
            self, bus, Vector3Stamped, topics.COMMAND, qos.STREAM
        )
        self._tracking_pub = create_publisher(
            self, bus, Vector3Stamped, topics.TRACKING_ERROR, qos.STREAM
        )
        self._contour_pub = create_publisher(
            self, bus, Vector3Stamped, topics.CONTOUR_ERROR, qos.STREAM
        )
        self._setpoint_pub = create_publisher(self, bus, PointStamped, topics.SETPOINT, qos.STREAM)
        self._tracking_wanted = subscription_count(self._tracking_pub)
        self._contour_wanted = subscription_count(self._contour_pub)
        self._setpoint_wanted = subscription_count(self._setpoint_pub)
        self._config_pub = self.create_publisher(String, topics.CONTROLLER_CONFIG, qos.LATCHED)
        self.create_subscription(
            MultiDOFJointTrajectory, topics.REFERENCE, self._on_reference, qos.REFERENCE, raw=True
        )
        self.create_subscription(
            String, topics.PATH_DESCRIPTION, self._on_description, qos.LATCHED
        )
        self.create_subscription(String, topics.GUARD_STATE, self._on_guard_state, qos.LATCHED)
        create_subscription(
            self,
            bus,
            PointStamped,
            topics.POSITION,
            self._on_position,
            qos.STREAM if self.lockstep else qos.LATEST,
            raw=True,
        )
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_timer(
            1.0, self._publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self._publish_config(values)
        # the first log line of a process costs ~18 ms (rclpy looks its caller up through every
        # module): paid here, not by the first warning in the middle of a run
        self.get_logger().info(
            f"ready at {self.control_rate:g} Hz ({'lockstep' if self.lockstep else 'real time'}):"
            " waiting for ccc/reference and stage/position"
        )

    # parameters -------------------------------------------------------------------------------
    def _validate(self, merged: Mapping[str, Any]) -> Optional[str]:
        """``validate_controller_parameters`` of a request, naming the changed gains first."""
        values = _plain(merged)
        current = self._law_values()
        changed = [name for name in values if current.get(name) != values[name]]
        return validate_controller_parameters(
            {**self.fixed_values, **values}, 1.0 / self.control_rate, changed
        ) or self.learning.law_problem({**self.fixed_values, **values})

    def _law_values(self) -> dict[str, Any]:
        """The law parameters as plain Python values, with the plant for the stability check."""
        return {**self.fixed_values, **_plain(parameter_values(self, LAW_PARAMETERS))}

    def _apply_parameters(self, values: Mapping[str, Any]) -> None:
        values = {**self.fixed_values, **values}
        config, gains = config_and_gains_from_parameters(values, 1.0 / self.control_rate)
        self.law.set_config(config)
        self.law.set_gains(gains)
        self._publish_config(values)
        self.get_logger().info(
            "parameters applied: " + ", ".join(f"{k}={values[k]}" for k in LAW_PARAMETERS)
        )

    def _publish_config(self, values: Mapping[str, Any]) -> None:
        """
        The configuration in force, stamped: it applies to every sample stamped after ``stamp_ns``.

        The stamp is the later of the node's clock and the last sample answered. In lockstep the
        clock is ``/clock``, sent every ``clock_period`` (10 ms) and best effort: on its own it may
        lag the samples, and a gain change would seem to act before it was made.
        """
        now_ns = self.get_clock().now().nanoseconds
        answered_ns = self._last_answer[0] if self._last_answer is not None else 0
        document = dict(values, control_rate=self.control_rate, stamp_ns=max(now_ns, answered_ns))
        self._config_pub.publish(String(data=json.dumps(document)))

    # reference --------------------------------------------------------------------------------
    def _on_reference(self, data: bytes) -> None:
        """
        A chunk, taken serialized: read from its bytes (``reference_from_cdr``), 2 ms not 35.

        Its head (start time, first point: a few us) is read first: the chunks of a new path wait
        unread until the path is judged by where it starts, and a refused path's are dropped
        unread, so a restarted trajectory publisher costs the loop nothing.
        """
        try:
            head = reference_head_from_cdr(data)
            if head is None:  # a layout the byte reader does not take: decoded whole, screened
                t0_ns, chunk = self._decoded(data)
                head, data = (t0_ns, (int(chunk.t_ns[0]), *chunk.position[0].tolist())
                              if len(chunk) else None), chunk
            t0_ns, start = head
            if start is None:
                return
            for accepted in self._screen_new_path(t0_ns, start, data):
                chunk = self._decoded(accepted)[1] if isinstance(accepted, bytes) else accepted
                self.reference.insert(t0_ns, chunk)
        except (ValueError, OverflowError, RuntimeError) as exc:  # RuntimeError: rclpy's CDR
            self.counts["refused_reference_chunks"] += 1
            self.get_logger().error(
                f"ignored a /ccc/reference chunk: {exc}; the controller keeps the reference it "
                "has (check the trajectory publisher)"
            )
            return
        self._retry_pending()

    @staticmethod
    def _decoded(data: bytes) -> tuple[int, Any]:
        decoded = reference_from_cdr(data)
        if decoded is None:  # a layout the byte reader does not take: rclpy's objects
            msg = deserialize_message(data, MultiDOFJointTrajectory)
            decoded = Time.from_msg(msg.header.stamp).nanoseconds, reference_from_message(msg)
        return decoded

    def _screen_new_path(
        self, t0_ns: int, start: tuple[int, float, float], chunk: Any
    ) -> list[Any]:
        """
        Return the chunks to insert: a new path that starts away from the stage is refused.

        A trajectory publisher restarted mid-run publishes its path again from the rest point:
        following it would swing the stage tens of um at once. A new path (new start time) is
        judged by its first sample (``start``: t ns, x m, y m, from the chunk that holds it)
        against the measured position; its other chunks wait for that, unread.
        """
        measured = self._last_measured
        if t0_ns == self.reference.t0_ns or measured is None:
            return [chunk]
        if t0_ns in self._refused_paths:
            self.counts["unread_refused_chunks"] += 1
            return []
        waiting = self._new_path_chunks.setdefault(t0_ns, [])
        waiting.append(chunk)
        if start[0] != t0_ns:
            return []
        del self._new_path_chunks[t0_ns]
        jump = float(math.hypot(start[1] - measured[0], start[2] - measured[1]))
        if jump <= self.max_reference_jump:
            return waiting
        self._refused_paths.add(t0_ns)
        self.counts["refused_reference_jumps"] += 1
        self.counts["unread_refused_chunks"] += len(waiting)
        self.get_logger().warning(
            f"refused a new path starting {jump * 1e6:.2f} um from the measured position (more "
            f"than max_reference_jump {self.max_reference_jump * 1e6:g} um): bring the stage to "
            "its start first, or start the path where the stage is"
        )
        return []

    def _on_description(self, msg: String) -> None:
        try:
            t0_ns, rate, duration = path_span_from_description(msg.data)
            end_ns = int(sample_times_ns(t0_ns, rate, sample_count(duration, rate))[-1])
        except (ValueError, OverflowError, ArithmeticError, IndexError) as exc:
            self.counts["refused_path_descriptions"] += 1
            self.get_logger().error(
                f"ignored /ccc/path_description: {exc}; the path's end is unknown, so the "
                "controller holds the last reference it received"
            )
            return
        self.reference.set_end(t0_ns, end_ns)
        self.learning.on_description(msg.data, t0_ns, rate)
        self._retry_pending()

    def _retry_pending(self) -> None:
        if self._pending is not None:
            pending, self._pending = self._pending, None
            self._on_position(pending)

    # the control step -------------------------------------------------------------------------
    def _on_position(self, data: bytes) -> None:
        """A ``PointStamped`` sample, taken serialized (the hot path: no message object)."""
        self._last_sample_wall = time.monotonic()
        try:
            t_ns, _frame, x, y, _ = decode_stamped_xyz(data, PointStamped)
        except ValueError as exc:
            self.counts["undecodable_samples"] += 1
            if time.monotonic() - self._last_refusal_log > 1.0:
                self._last_refusal_log = time.monotonic()
                self.get_logger().warning(f"ignored an undecodable stage/position message: {exc}")
            return
        if self._last_answer is not None and self._last_answer[0] == t_ns:
            self._command_pub.publish(
                self._last_answer[1]
            )  # a retransmitted sample: answer again, step once
            return
        if self._last_answer is not None and t_ns < self._last_answer[0]:
            # an old sample arriving late (a second sender, a replayed bag): stepping the law on
            # it would integrate the past again
            self.counts["out_of_order_samples"] += 1
            if time.monotonic() - self._last_refusal_log > 1.0:
                self._last_refusal_log = time.monotonic()
                self.get_logger().warning(
                    f"ignored a sample stamped {t_ns / NS_PER_S:.6f} s, older than the last one "
                    f"answered ({self._last_answer[0] / NS_PER_S:.6f} s): is a second driver "
                    "publishing on stage/position?"
                )
            return
        ref = self.reference.point(t_ns)
        if ref is None:
            if self.lockstep:
                self._pending = data
                return
            self.counts["held_no_reference"] += 1
            self._publish_command(t_ns, self._hold_command)
            return
        if math.isfinite(x) and math.isfinite(y):  # a NaN is the law's to refuse, by name
            if abs(x) > self.position_limit or abs(y) > self.position_limit:
                self._refuse_sample(t_ns, f"{[x, y]} m is beyond +/-"
                                    f"{self.position_limit} m (position_limit)")
                return
            self._last_measured = (x, y)
        try:
            out = self.law.step_floats(
                ref.x, ref.y, ref.vx, ref.vy, ref.tx, ref.ty, ref.curvature, x, y
            )
        except ValueError as exc:
            self._refuse_sample(t_ns, str(exc))
            return
        self.counts["samples"] += 1
        self._hold_command = out.command  # (2,) float64, read-only: the law never rewrites it
        learned = self.learning.feedforward(t_ns, out, self.reference)
        if learned is not None:
            config = self.law.config
            self._hold_command = np.clip(out.command + learned, config.u_min, config.u_max)
        if self._diverging(out):
            return  # no command: the driver's guard ramps to its safe value
        self._publish_command(t_ns, self._hold_command)
        pack = self._cdr.pack
        if self._tracking_wanted():
            self._tracking_pub.publish(pack(t_ns, *out.error.tolist()))
        if self._contour_wanted():
            contour_x, contour_y = out.contour.vector.tolist()
            self._contour_pub.publish(pack(t_ns, contour_x, contour_y, float(out.contour.signed)))
        if self._setpoint_wanted():
            self._setpoint_pub.publish(pack(t_ns, ref.x, ref.y))

    def _diverging(self, out: Any) -> bool:
        """True while the watchdog's fault is latched (:mod:`ccc_controller.watchdog`)."""
        if self.fault:
            return True
        reason = self.watchdog.update(out, self.law.config.u_min, self.law.config.u_max)
        if reason is None:
            return False
        self.fault = reason
        self.counts["divergence_faults"] += 1
        self.get_logger().error(self.fault)
        self._publish_diagnostics()
        return True

    def _on_guard_state(self, msg: String) -> None:
        """The driver's guard changed: a safe hold suspends the watchdog, resumed bumplessly."""
        try:
            guard = guard_state.decode(msg.data)
        except ValueError as exc:
            self.get_logger().error(f"ignored stage/guard_state: {exc}")
            return
        cause = guard.state + (f": {guard.reason}" if guard.reason else "")
        missed = self._driver_holds_seen is not None and guard.holds > self._driver_holds_seen
        self._driver_holds_seen = guard.holds
        if guard.holding:
            if self.watchdog.held is None:
                self.get_logger().warning(
                    f"the stage driver holds its output safe ({cause}): the stage does not follow"
                    " the commands, the divergence watchdog waits; "
                    + ("~/reset the stage driver once the cause is gone (the controller needs "
                       "no reset)" if guard.state == "fault" else "it resumes when commands do")
                )
            self.watchdog.driver_held(cause)
        elif self.watchdog.held is not None or missed:
            if self.watchdog.held is None:  # the hold began and ended while this was not listening
                self.watchdog.driver_held("a hold this controller did not see begin")
            # bumpless: the law goes on from the output the driver slews from
            self.law.reset(np.clip(guard.output, self.law.config.u_min, self.law.config.u_max))
            self.watchdog.driver_follows()
            self.counts["driver_holds"] += 1
            self.get_logger().info(
                f"the stage driver follows again ({guard.state}) from {list(guard.output)} V: the "
                "law restarts from that output"
            )

    def _on_reset(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self.fault:
            response.success, response.message = False, "no fault is latched"
            return response
        self.fault = None
        self.watchdog.reset()
        self.law.reset()
        response.success, response.message = True, "watchdog cleared, law state reset"
        return response

    def _refuse_sample(self, t_ns: int, reason: str) -> None:
        """Count, log (throttled here: rclpy inspects the frame per call), hold the command."""
        self.counts["rejected_samples"] += 1
        if time.monotonic() - self._last_refusal_log > 1.0:
            self._last_refusal_log = time.monotonic()
            self.get_logger().warning(
                f"sample at t={t_ns / NS_PER_S:.6f} s refused, holding the last command: {reason}"
                f" ({self.counts['rejected_samples']} refused so far)"
            )
        self._publish_command(t_ns, self._hold_command)

    def _publish_diagnostics(self) -> None:
        """1 Hz: samples answered, refused (non-finite) and held for want of a reference."""
        # /diagnostics is shared by every suite in the domain: the full node name tells them apart
        status = DiagnosticStatus(
            name=f"{self.get_fully_qualified_name()}: law", hardware_id="ccc_controller"
        )
        silent_s = time.monotonic() - self._last_sample_wall if self._last_sample_wall else 0.0
        if self._driver_lost_logged and silent_s <= self.measurement_timeout:
            self._driver_lost_logged = False
            self.get_logger().info("stage/position samples arrive again")
        if self.fault:
            status.level, status.message = DiagnosticStatus.ERROR, self.fault
        elif self.watchdog.held is not None:
            status.level = DiagnosticStatus.WARN
            status.message = f"the stage driver holds its output safe ({self.watchdog.held})"
        elif silent_s > self.measurement_timeout:
            status.level = DiagnosticStatus.WARN if self.lockstep else DiagnosticStatus.ERROR
            status.message = (
                f"no stage/position sample for {silent_s:.1f} s: is the stage driver running?"
            )
            if not self._driver_lost_logged:  # once per loss, in the log too
                self._driver_lost_logged = True
                log = self.get_logger().warning if self.lockstep else self.get_logger().error
                log(status.message)
        elif self.counts["refused_reference_jumps"]:
            status.level = DiagnosticStatus.WARN
            status.message = "refused a new path that does not start where the stage is"
        elif self.counts["rejected_samples"]:
            status.level = DiagnosticStatus.WARN
            status.message = (
                "non-finite samples were refused (last command held); check the sensor chain"
            )
        elif self.reference.samples is None:
            status.level, status.message = DiagnosticStatus.OK, "waiting for /ccc/reference"
        else:
            status.level, status.message = DiagnosticStatus.OK, "controlling"
        status.values = [KeyValue(key=k, value=str(v)) for k, v in self.counts.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(array)

    def _publish_command(self, t_ns: int, command: np.ndarray) -> None:
        answer = self._cdr.pack(t_ns, *command.tolist())
        self._last_answer = (t_ns, answer)
        self._command_pub.publish(answer)


def main(args: Optional[list[str]] = None) -> int:
    return run(ControllerNode, args, name=NODE_NAME, realtime_loop=True)


if __name__ == "__main__":
    sys.exit(main())
