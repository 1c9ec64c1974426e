"""``trajectory_publisher``: plans one of the paper's paths and publishes it (docs/interfaces.md).

- ``/ccc/path`` (nav_msgs/Path, latched): the whole path at the control rate, for RViz and reports;
- ``/ccc/path_description`` (std_msgs/String JSON, latched): exact geometry, preset and parameters;
- ``/ccc/reference`` (trajectory_msgs/MultiDOFJointTrajectory, latched chunks): what the controller tracks;
- ``/ccc/setpoint`` (geometry_msgs/PointStamped) at the control rate while the path runs.

The path starts at ``start`` (automatic: on start-up; ``service``: on ``~/start``). In real time its
start time is ``now + start_delay`` so the reference reaches the controller before it is needed; under
``use_sim_time`` (lockstep) it starts at the current simulated time, before the driver's first sample.
"""
from __future__ import annotations

import sys
import dataclasses
import json
import math
from typing import Any, Mapping, Optional

import numpy as np
from builtin_interfaces.msg import Duration as DurationMsg
from geometry_msgs.msg import PointStamped, PoseStamped, Transform, Twist
from nav_msgs.msg import Path as PathMsg
from rclpy.node import Node
from rclpy.time import Time
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from ccc_paths import ros_util
from ccc_paths.path import Path
from ccc_paths.presets import PRESETS, PresetParams, build_preset
from ccc_paths.reference import (NS_PER_S, Reference, encode_heading, encode_heading_rate, reference_from_path,
                                 sample_count, sample_times_ns)

JOINT_NAME = "stage_xy"

# (parameter name, PresetParams field, description, low, high)
_PRESET_FLOATS = (
    ("diameter", "diameter", "circle diameter (m)", 1e-9, 50e-6),
    ("frequency", "frequency", "circle revolutions per second (Hz)", 1e-3, 100.0),
    ("line_duration", "line_duration", "duration of the straight line (s)", 1e-3, 3600.0),
    ("line_angle", "line_angle", "direction of the straight line from the +x axis (rad)", -2 * math.pi, 2 * math.pi),
    ("line_length", "line_length", "length of the tangent line of tangent_circle (m; line_circle's line is radial, R long)", 1e-9, 50e-6),
    ("approach_duration", "approach_duration", "duration of the approach move from rest (s)", 1e-3, 3600.0),
    ("settle_duration", "settle_duration", "dwell before the scored path starts (s)", 1e-3, 3600.0),
)
_PRESET_PAIRS = (("bias", "circle centre, the bias point on the 0..50 um range (m)"),
                 ("rest", "where the stage rests at 0 V, the approach's start (m)"))


def preset_params_from_parameters(values: Mapping[str, Any]) -> PresetParams:
    """Build (and thereby validate) the preset parameters from the node's flat parameter names."""
    fields: dict[str, Any] = {field: float(values[name]) for name, field, *_ in _PRESET_FLOATS}
    for pair, _ in _PRESET_PAIRS:
        fields[pair] = (float(values[pair + "_x"]), float(values[pair + "_y"]))
    fields["turns"] = int(values["turns"])
    fields["direction"] = int(values["direction"])
    fields["profile"] = str(values["profile"])
    return PresetParams(**fields)


def validate_parameters(values: Mapping[str, Any]) -> Optional[str]:
    if values["preset"] not in PRESETS:
        return f"preset '{values['preset']}' is unknown; use one of {', '.join(PRESETS)}"
    if values["start_mode"] not in ("auto", "service"):
        return f"start_mode '{values['start_mode']}' is unknown; use auto or service"
    for name in ("start_delay",) + tuple(n for n, *_ in _PRESET_FLOATS) + tuple(
            p + s for p, _ in _PRESET_PAIRS for s in ("_x", "_y")):
        if not math.isfinite(float(values[name])):
            return f"{name} must be finite, got {values[name]}"
    try:
        preset_params_from_parameters(values)
    except (ValueError, TypeError) as exc:
        return str(exc)
    return None


def path_description(path: Path, t0_ns: int, preset: str, params: PresetParams, sample_rate: float) -> str:
    """``/ccc/path_description``: the exact geometry plus what produced it; ``t0_ns`` is the start time in
    integer ns (a float of epoch seconds cannot hold ns)."""
    description = path.to_dict()
    description.update(t0_ns=t0_ns, preset=preset, preset_params=dataclasses.asdict(params), sample_rate=sample_rate)
    return json.dumps(description)


def reference_chunk_message(t0_ns: int, ref: Reference, frame_id: str) -> MultiDOFJointTrajectory:
    """One chunk of ``/ccc/reference`` (see docs/interfaces.md for the field meanings)."""
    msg = MultiDOFJointTrajectory()
    msg.header.stamp = Time(nanoseconds=t0_ns).to_msg()
    msg.header.frame_id = frame_id
    msg.joint_names = [JOINT_NAME]
    heading = encode_heading(ref.tangent)
    heading_rate = encode_heading_rate(ref.curvature, ref.velocity)
    offsets = ref.t_ns - t0_ns
    points = []
    for i in range(len(ref)):
        transform = Transform()
        transform.translation.x, transform.translation.y = float(ref.position[i, 0]), float(ref.position[i, 1])
        transform.rotation.z, transform.rotation.w = float(heading[i, 0]), float(heading[i, 1])
        velocity = Twist()
        velocity.linear.x, velocity.linear.y = float(ref.velocity[i, 0]), float(ref.velocity[i, 1])
        velocity.angular.z = float(heading_rate[i])
        acceleration = Twist()
        acceleration.linear.x, acceleration.linear.y = float(ref.acceleration[i, 0]), float(ref.acceleration[i, 1])
        offset = int(offsets[i])
        points.append(MultiDOFJointTrajectoryPoint(
            transforms=[transform], velocities=[velocity], accelerations=[acceleration],
            time_from_start=DurationMsg(sec=offset // NS_PER_S, nanosec=offset % NS_PER_S)))
    msg.points = points
    return msg


def path_message(ref: Reference, frame_id: str) -> PathMsg:
    msg = PathMsg()
    msg.header.frame_id = frame_id
    msg.header.stamp = Time(nanoseconds=int(ref.t_ns[0])).to_msg()
    heading = encode_heading(ref.tangent)
    poses = []
    for i in range(len(ref)):
        pose = PoseStamped()
        pose.header.frame_id = frame_id
        pose.header.stamp = Time(nanoseconds=int(ref.t_ns[i])).to_msg()
        pose.pose.position.x, pose.pose.position.y = float(ref.position[i, 0]), float(ref.position[i, 1])
        pose.pose.orientation.z, pose.pose.orientation.w = float(heading[i, 0]), float(heading[i, 1])
        poses.append(pose)
    msg.poses = poses
    return msg


class TrajectoryPublisher(Node):
    def __init__(self) -> None:
        super().__init__("trajectory_publisher")
        defaults = PresetParams()
        ros_util.declare(self, "preset", "line_circle", "which of the paper's paths to run", choices=PRESETS)
        for name, field, description, low, high in _PRESET_FLOATS:
            ros_util.declare(self, name, float(getattr(defaults, field)), description, low=low, high=high)
        for pair, description in _PRESET_PAIRS:
            for axis, value in zip("xy", getattr(defaults, pair)):
                ros_util.declare(self, f"{pair}_{axis}", float(value), f"{description}, {axis}", low=-10e-6, high=60e-6)
        ros_util.declare(self, "turns", int(defaults.turns), "number of full circles", low=1, high=1000)
        ros_util.declare(self, "direction", int(defaults.direction), "circle direction: +1 counter-clockwise, -1 clockwise",
                         low=-1, high=1)
        ros_util.declare(self, "profile", defaults.profile, "speed profile of line and circle", choices=("constant", "smooth"))
        self.sample_rate = ros_util.declare(self, "sample_rate", 1000.0,
                                            "reference sample rate (Hz); must equal the stage driver's control_rate",
                                            low=100.0, high=50000.0, read_only=True)
        self.chunk_size = ros_util.declare(self, "chunk_size", 1000, "reference samples per /ccc/reference message",
                                           low=10, high=100000, read_only=True)
        self.frame_id = ros_util.declare(self, "frame_id", "stage", "frame of all published poses", read_only=True)
        ros_util.declare(self, "start_mode", "auto", "auto: start on start-up; service: wait for ~/start",
                         choices=("auto", "service"))
        ros_util.declare(self, "start_delay", 1.0, "real time: the path starts this long after it is published (s)",
                         low=0.0, high=60.0)
        self._names = ["preset", "start_mode", "start_delay", "turns", "direction", "profile"] + [
            n for n, *_ in _PRESET_FLOATS] + [p + s for p, _ in _PRESET_PAIRS for s in ("_x", "_y")]
        reason = validate_parameters(ros_util.parameter_values(self, self._names))
        if reason:
            raise ValueError(f"invalid trajectory_publisher parameters: {reason}")
        ros_util.install_validated_parameters(self, self._names, validate_parameters, lambda _: None)

        self._path_pub = self.create_publisher(PathMsg, "/ccc/path", ros_util.LATCHED)
        self._description_pub = self.create_publisher(String, "/ccc/path_description", ros_util.LATCHED)
        self._reference_pub = self.create_publisher(MultiDOFJointTrajectory, "/ccc/reference", ros_util.REFERENCE)
        self._setpoint_pub = self.create_publisher(PointStamped, "/ccc/setpoint", ros_util.STREAM)
        self._start_srv = self.create_service(Trigger, "~/start", self._on_start)
        self._reference: Optional[Reference] = None
        self._setpoint_timer = self.create_timer(1.0 / self.sample_rate, self._publish_setpoint)
        if self.get_parameter("start_mode").value == "auto":
            self.start()

    def start(self) -> str:
        values = ros_util.parameter_values(self, self._names)
        params = preset_params_from_parameters(values)
        now_ns = self.get_clock().now().nanoseconds
        lockstep = self.get_parameter("use_sim_time").value
        t0_ns = now_ns if lockstep else now_ns + int(values["start_delay"] * NS_PER_S)
        path = build_preset(values["preset"], params, t0=t0_ns / NS_PER_S)
        count = sample_count(path.duration, self.sample_rate)
        ref = reference_from_path(path, sample_times_ns(t0_ns, self.sample_rate, count))
        self._description_pub.publish(String(data=path_description(path, t0_ns, values["preset"], params, self.sample_rate)))
        for start in range(0, len(ref), self.chunk_size):
            rows = slice(start, start + self.chunk_size)
            chunk = Reference(ref.t_ns[rows], ref.position[rows], ref.velocity[rows], ref.acceleration[rows],
                              ref.tangent[rows], ref.curvature[rows])
            self._reference_pub.publish(reference_chunk_message(t0_ns, chunk, self.frame_id))
        self._path_pub.publish(path_message(ref, self.frame_id))
        self._reference = ref
        summary = (f"{values['preset']}: {len(ref)} samples at {self.sample_rate:g} Hz, "
                   f"{path.duration:.3f} s, starting at t={t0_ns / NS_PER_S:.3f} s")
        self.get_logger().info(f"published path {summary}")
        return summary

    def _on_start(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        try:
            response.message = self.start()
            response.success = True
        except ValueError as exc:
            response.success, response.message = False, f"cannot start: {exc}"
        return response

    def _publish_setpoint(self) -> None:
        """P at the current time, from the samples already computed (O(1) on the 1 kHz timer)."""
        if self._reference is None:
            return
        now = self.get_clock().now()
        t_ns = self._reference.t_ns
        k = int(np.searchsorted(t_ns, now.nanoseconds, side="right")) - 1
        if k < 0 or now.nanoseconds > t_ns[-1]:
            return
        msg = PointStamped()
        msg.header.stamp = Time(nanoseconds=int(t_ns[k])).to_msg()
        msg.header.frame_id = self.frame_id
        msg.point.x, msg.point.y = float(self._reference.position[k, 0]), float(self._reference.position[k, 1])
        self._setpoint_pub.publish(msg)


def main(args: Optional[list[str]] = None) -> int:
    return ros_util.run(TrajectoryPublisher, args, spin=ros_util.spin_events, name="trajectory_publisher")


if __name__ == "__main__":
    sys.exit(main())
