# SPDX-License-Identifier: Apache-2.0
"""
``stage_driver``: the stage sampler, command guard and diagnostics as a ROS 2 node.

It samples the stage at a fixed rate, publishes ``/stage/position``, applies ``/stage/command``
through the safety guard and reports on ``/diagnostics`` (docs/interfaces.md).

Modes (``mode``, read-only):
- ``realtime``: a wall-clock timer samples every ``1/control_rate``; the command answering sample
  k-1 is expected before tick k and is held during the period after it. A command that has not
  arrived by then is counted late (reported on /diagnostics, never dropped from the statistics)
  and applied when it arrives.
- ``lockstep``: the driver owns ``/clock`` (simulated time). It publishes sample k, waits for the
  command stamped t_k, then advances the stage one period: runs are deterministic and independent
  of CPU load. While it waits it re-sends the sample every ``retransmit_period`` (wall clock), so
  a sample sent before the controller was matched is not lost.
"""

from __future__ import annotations

from collections import deque
import sys
import time
from typing import Any, Mapping, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, Vector3Stamped
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg

from ccc_common import qos, topics
from ccc_common.node_main import run
from ccc_common.ros_parameters import declare_table, install_validated_parameters, parameter_values
from ccc_common.stamps import NS_PER_S
from ccc_stage_driver.backend import make_backend
from ccc_stage_driver.parameters import (
    guard_config_from_parameters,
    GUARD_PARAMETERS,
    GUARD_TABLE,
    NODE_NAME,
    TABLE,
    validate_guard_parameters,
)
from ccc_stage_driver.safety import CommandGuard, GuardState


def point_message(stamp: Any, frame_id: str, xy: np.ndarray) -> PointStamped:
    msg = PointStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.point.x, msg.point.y = float(xy[0]), float(xy[1])
    return msg


class StageDriver(Node):
    """The ``stage_driver`` node: samples, guards and reports (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        declared = declare_table(self, TABLE)
        self.backend_name = declared["backend"]
        self.mode = declared["mode"]
        self.control_rate = declared["control_rate"]
        self.duration = declared["duration"]
        self.frame_id = declared["frame_id"]
        self.retransmit_period = declared["retransmit_period"]
        self.wait_for_subscribers = declared["wait_for_subscribers"]
        self.start_delay = declared["start_delay"]
        guard_values = parameter_values(self, GUARD_PARAMETERS)
        reason = validate_guard_parameters(guard_values)
        if reason:
            raise ValueError(f"invalid stage_driver parameters: {reason}")
        config = guard_config_from_parameters(guard_values)
        self.guard = CommandGuard(config, output=np.asarray(config.safe_value))
        install_validated_parameters(
            self, GUARD_TABLE, validate_guard_parameters, self._apply_guard
        )
        self.backend = make_backend(
            self.backend_name,
            self.control_rate,
            declared["model_file"],
            declared["seed"],
            self.guard.output,
        )
        self.backend.write(self.guard.output)

        self.period_ns = NS_PER_S / self.control_rate
        self.k = 0
        self.sample_stamps: dict[
            int, int
        ] = {}  # k -> stamp (ns) of the recent samples, for lateness
        self._published_at: dict[int, float] = {}  # k -> monotonic wall time the sample went out
        self.latencies = deque(maxlen=5000)  # round trips sample -> command (s), the newest
        self.answered_k = -1
        self.counts = {
            "samples": 0,
            "late_commands": 0,
            "missed_ticks": 0,
            "unmatched_commands": 0,
        }
        self._first_tick_ns: Optional[int] = None
        self.finished = False
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._last_publish_wall = 0.0

        self._position_pub = self.create_publisher(PointStamped, topics.POSITION, qos.STREAM)
        self._true_pub = self.create_publisher(PointStamped, topics.TRUE_POSITION, qos.STREAM)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_subscription(Vector3Stamped, topics.COMMAND, self._on_command, qos.STREAM)
        if self.mode == "lockstep":
            self._clock_pub = self.create_publisher(ClockMsg, topics.CLOCK, qos.STREAM)
            self._matched_at: Optional[float] = None
            self.create_timer(0.05, self._lockstep_watch, clock=self._wall)
        else:
            self.create_timer(1.0 / self.control_rate, self._tick)
        self.create_timer(1.0, self._publish_diagnostics, clock=self._wall)

    # helpers ------------------------------------------------------------------------------------
    def _apply_guard(self, values: Mapping[str, Any]) -> None:
        self.guard.config = guard_config_from_parameters(values)

    def _stage_time_ns(self, k: int) -> int:
        return round(k * self.period_ns)

    def _sample_and_publish(self, stamp_ns: Optional[int] = None) -> None:
        """Take sample k (the backend advances over the period just ended) and publish it."""
        if self.duration and self._stage_time_ns(self.k) > self.duration * NS_PER_S + 1:
            if not self.finished:
                self.finished = True
                self.get_logger().info(
                    f"finished: {self.counts['samples']} samples ({self.duration} s of stage time)"
                )
            return
        stamp_ns = self._stage_time_ns(self.k) if stamp_ns is None else stamp_ns
        measured = self.backend.sample()
        self.sample_stamps[self.k] = stamp_ns
        self.sample_stamps.pop(self.k - 64, None)
        self._published_at.pop(self.k - 64, None)
        self.counts["samples"] += 1
        stamp = Time(nanoseconds=stamp_ns).to_msg()
        # the sample first: it is on the critical path of the round trip, /clock and the true
        # position are not
        self._pending_msg = point_message(stamp, self.frame_id, measured)
        self._position_pub.publish(self._pending_msg)
        self._last_publish_wall = time.monotonic()
        self._published_at.setdefault(self.k, self._last_publish_wall)
        if self.mode == "lockstep":
            self._clock_pub.publish(ClockMsg(clock=stamp))
        true_position = self.backend.true_position()
        if true_position is not None:
            self._true_pub.publish(point_message(stamp, self.frame_id, true_position))

    def _matching_sample(self, stamp_ns: int) -> Optional[int]:
        for k in range(self.k, max(self.k - 64, -1), -1):
            if self.sample_stamps.get(k) == stamp_ns:
                return k
        return None

    # commands -----------------------------------------------------------------------------------
    def _on_command(self, msg: Vector3Stamped) -> None:
        k = self._matching_sample(Time.from_msg(msg.header.stamp).nanoseconds)
        if k is None or k <= self.answered_k:
            if k is None:
                self.counts["unmatched_commands"] += 1
            return  # a duplicate answer to a retransmitted sample, or one for no sample of ours
        self.answered_k = k
        if k in self._published_at:
            self.latencies.append(time.monotonic() - self._published_at[k])
        now_s = (
            self._stage_time_ns(k)
            if self.mode == "lockstep"
            else self.get_clock().now().nanoseconds
        ) / NS_PER_S
        reason = self.guard.offer((msg.vector.x, msg.vector.y), now_s)
        if reason:
            self.get_logger().error(
                f"refused command for sample {k}: {reason}; holding the last output",
                throttle_duration_sec=1.0,
            )
        if self.mode == "lockstep" and k == self.k and not self.finished:
            self.backend.write(self.guard.update(now_s, 1.0 / self.control_rate))
            self.k += 1
            self._sample_and_publish()

    def _lockstep_watch(self) -> None:
        """Start once the subscribers are there, then re-send a sample whose answer is overdue."""
        if not self.counts["samples"]:
            if self._position_pub.get_subscription_count() < self.wait_for_subscribers:
                return
            self._matched_at = self._matched_at or time.monotonic()
            if time.monotonic() - self._matched_at >= self.start_delay:
                self._sample_and_publish()
            return
        waiting = self.answered_k < self.k and not self.finished
        if waiting and time.monotonic() - self._last_publish_wall >= self.retransmit_period:
            self._clock_pub.publish(ClockMsg(clock=self._pending_msg.header.stamp))
            self._position_pub.publish(self._pending_msg)
            self._last_publish_wall = time.monotonic()

    # real time ----------------------------------------------------------------------------------
    def _tick(self) -> None:
        """
        Sample k on the wall-clock timer, stamped t_first + k / control_rate.

        The simulated stage advances one period per tick, so its time is the stamp's time: when the
        VM stalls and the timer skips ticks (counted in ``missed_ticks``), stage, stamps and
        reference stay consistent and the run only takes longer (a hardware backend would stamp
        wall time).
        """
        if self.finished:
            return
        now_ns = self.get_clock().now().nanoseconds
        if self._first_tick_ns is None:
            self._first_tick_ns = now_ns
        else:
            if self.answered_k < self.k:
                self.counts["late_commands"] += (
                    1  # the answer to the previous sample missed its period
                )
            self.k += 1
            behind = (now_ns - self._first_tick_ns) / self.period_ns - self.k
            self.counts["missed_ticks"] = max(self.counts["missed_ticks"], int(behind))
        self._sample_and_publish(self._first_tick_ns + self._stage_time_ns(self.k))
        # safety runs on the wall clock: a stale controller is stale in real time
        self.backend.write(self.guard.update(now_ns / NS_PER_S, 1.0 / self.control_rate))

    # diagnostics --------------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        # /diagnostics is shared by every suite in the domain: the full node name tells them apart
        status = DiagnosticStatus(
            name=f"{self.get_fully_qualified_name()}: stage",
            hardware_id=f"{self.backend_name} backend",
        )
        if self.guard.state is GuardState.STALE:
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
        else:
            status.level, status.message = (
                DiagnosticStatus.OK,
                "finished" if self.finished else "sampling",
            )
        samples = self.counts["samples"]
        values = dict(
            self.counts,
            refused_commands=self.guard.refused,
            mode=self.mode,
            state=self.guard.state.value,
            stale_events=self.guard.stale_events,
            late_fraction=self.counts["late_commands"] / samples if samples else 0.0,
            stage_time=self._stage_time_ns(self.k) / NS_PER_S,
            output_x=self.guard.output[0],
            output_y=self.guard.output[1],
        )
        if self.latencies:
            p50, p99 = np.percentile(np.fromiter(self.latencies, float), [50, 99]) * 1e3
            values.update(
                latency_p50_ms=round(p50, 4),
                latency_p99_ms=round(p99, 4),
                latency_max_ms=round(max(self.latencies) * 1e3, 4),
            )
        status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(array)


def main(args: Optional[list[str]] = None) -> int:
    return run(StageDriver, args, name=NODE_NAME)


if __name__ == "__main__":
    sys.exit(main())
