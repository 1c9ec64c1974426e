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

from ccc_common import qos, topics
from ccc_common.intra_process import (
    create_publisher,
    create_subscription,
    IntraProcessBus,
    subscription_count,
)
from ccc_common.messages import point_stamped, vector3_stamped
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
)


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
        self._pending: Optional[PointStamped] = None
        self._last_answer: Optional[tuple[int, Vector3Stamped]] = None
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
        }
        self.max_reference_jump = float(declared["max_reference_jump"])
        self._refused_paths: set[int] = set()
        self._new_path_chunks: dict[int, list[Any]] = {}
        self._last_measured: Optional[np.ndarray] = None
        self.position_limit = float(declared["position_limit"])
        self.watchdog = DivergenceWatchdog(
            declared["divergence_error"], round(declared["saturation_time"] * self.control_rate)
        )
        self.fault: Optional[str] = None
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.measurement_timeout = float(declared["measurement_timeout"])
        self._last_sample_wall = 0.0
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
        create_subscription(
            self,
            bus,
            PointStamped,
            topics.POSITION,
            self._on_position,
            qos.STREAM if self.lockstep else qos.LATEST,
        )
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_timer(
            1.0, self._publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self._publish_config(values)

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
        document = dict(
            values, control_rate=self.control_rate, stamp_ns=self.get_clock().now().nanoseconds
        )
        self._config_pub.publish(String(data=json.dumps(document)))

    # reference --------------------------------------------------------------------------------
    def _on_reference(self, data: bytes) -> None:
        """A chunk, taken serialized: read from its bytes (``reference_from_cdr``), 2 ms not 35."""
        try:
            decoded = reference_from_cdr(data)
            if decoded is None:  # a layout the byte reader does not take: rclpy's objects
                msg = deserialize_message(data, MultiDOFJointTrajectory)
                decoded = Time.from_msg(msg.header.stamp).nanoseconds, reference_from_message(msg)
            t0_ns, chunk = decoded
            if not len(chunk):
                return
            for accepted in self._screen_new_path(t0_ns, chunk):
                self.reference.insert(t0_ns, accepted)
        except (ValueError, OverflowError, RuntimeError) as exc:  # RuntimeError: rclpy's CDR
            self.counts["refused_reference_chunks"] += 1
            self.get_logger().error(
                f"ignored a /ccc/reference chunk: {exc}; the controller keeps the reference it "
                "has (check the trajectory publisher)"
            )
            return
        self._retry_pending()

    def _screen_new_path(self, t0_ns: int, chunk: Any) -> list[Any]:
        """
        Return the chunks to insert: a new path that starts away from the stage is refused.

        A trajectory publisher restarted mid-run publishes its path again from the rest point:
        following it would swing the stage tens of um at once. A new path (new start time) is
        judged by its first sample against the measured position; its other chunks wait for that.
        """
        measured = self._last_measured
        if t0_ns == self.reference.t0_ns or measured is None:
            return [chunk]
        if t0_ns in self._refused_paths:
            return []
        waiting = self._new_path_chunks.setdefault(t0_ns, [])
        waiting.append(chunk)
        first = next((c for c in waiting if c.t_ns[0] == t0_ns), None)
        if first is None:
            return []
        del self._new_path_chunks[t0_ns]
        jump = float(np.hypot(*(first.position[0] - measured)))
        if jump <= self.max_reference_jump:
            return waiting
        self._refused_paths.add(t0_ns)
        self.counts["refused_reference_jumps"] += 1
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
    def _on_position(self, msg: PointStamped) -> None:
        self._last_sample_wall = time.monotonic()
        t_ns = msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec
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
        ref = self.reference.lookup(t_ns)
        if ref is None:
            if self.lockstep:
                self._pending = msg
                return
            self.counts["held_no_reference"] += 1
            self._publish_command(msg, t_ns, self._hold_command)
            return
        point = msg.point
        x, y = point.x, point.y
        measured = np.array([x, y])
        if math.isfinite(x) and math.isfinite(y):  # a NaN is the law's to refuse, by name
            if abs(x) > self.position_limit or abs(y) > self.position_limit:
                self._refuse_sample(msg, t_ns, f"{[x, y]} m is beyond +/-"
                                    f"{self.position_limit} m (position_limit)")
                return
            self._last_measured = measured
        try:
            out = self.law.step(
                ref.position[0], ref.velocity[0], ref.tangent[0], ref.curvature[0], measured
            )
        except ValueError as exc:
            self._refuse_sample(msg, t_ns, str(exc))
            return
        self.counts["samples"] += 1
        self._hold_command = out.command  # (2,) float64, read-only: the law never rewrites it
        learned = self.learning.feedforward(t_ns, out, self.reference)
        if learned is not None:
            config = self.law.config
            self._hold_command = np.clip(out.command + learned, config.u_min, config.u_max)
        if self._diverging(out):
            return  # no command: the driver's guard ramps to its safe value
        self._publish_command(msg, t_ns, self._hold_command)
        stamp = msg.header.stamp
        if self._tracking_wanted():
            error_x, error_y = out.error.tolist()
            self._tracking_pub.publish(vector3_stamped(stamp, self.frame_id, error_x, error_y))
        if self._contour_wanted():
            contour_x, contour_y = out.contour.vector.tolist()
            signed = float(out.contour.signed)
            self._contour_pub.publish(
                vector3_stamped(stamp, self.frame_id, contour_x, contour_y, signed)
            )
        if self._setpoint_wanted():
            setpoint_x, setpoint_y = ref.position[0].tolist()
            self._setpoint_pub.publish(point_stamped(stamp, self.frame_id, setpoint_x, setpoint_y))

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

    def _on_reset(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self.fault:
            response.success, response.message = False, "no fault is latched"
            return response
        self.fault = None
        self.watchdog.reset()
        self.law.reset()
        response.success, response.message = True, "watchdog cleared, law state reset"
        return response

    def _refuse_sample(self, msg: PointStamped, t_ns: int, reason: str) -> None:
        """Count, log (throttled here: rclpy inspects the frame per call), hold the command."""
        self.counts["rejected_samples"] += 1
        if time.monotonic() - self._last_refusal_log > 1.0:
            self._last_refusal_log = time.monotonic()
            self.get_logger().warning(
                f"sample at t={t_ns / NS_PER_S:.6f} s refused, holding the last command: {reason}"
                f" ({self.counts['rejected_samples']} refused so far)"
            )
        self._publish_command(msg, t_ns, self._hold_command)

    def _publish_diagnostics(self) -> None:
        """1 Hz: samples answered, refused (non-finite) and held for want of a reference."""
        # /diagnostics is shared by every suite in the domain: the full node name tells them apart
        status = DiagnosticStatus(
            name=f"{self.get_fully_qualified_name()}: law", hardware_id="ccc_controller"
        )
        silent_s = time.monotonic() - self._last_sample_wall if self._last_sample_wall else 0.0
        if self.fault:
            status.level, status.message = DiagnosticStatus.ERROR, self.fault
        elif silent_s > self.measurement_timeout:
            status.level = DiagnosticStatus.WARN if self.lockstep else DiagnosticStatus.ERROR
            status.message = (
                f"no stage/position sample for {silent_s:.1f} s: is the stage driver running?"
            )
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

    def _publish_command(self, msg: PointStamped, t_ns: int, command: np.ndarray) -> None:
        command_x, command_y = command.tolist()
        answer = vector3_stamped(msg.header.stamp, self.frame_id, command_x, command_y)
        self._last_answer = (t_ns, answer)
        self._command_pub.publish(answer)


def main(args: Optional[list[str]] = None) -> int:
    return run(ControllerNode, args, name=NODE_NAME)


if __name__ == "__main__":
    sys.exit(main())
