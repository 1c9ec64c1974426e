# SPDX-License-Identifier: Apache-2.0
"""
The ``ccc/reference`` wire format.

Encoder and decoder in one place (needs message types, not rclpy).

A chunk is a ``trajectory_msgs/MultiDOFJointTrajectory`` with one joint (``stage_xy``); per point:
``transforms[0].translation`` = P (m), ``transforms[0].rotation`` (z, w) = the unit tangent's
heading as a quaternion about z, ``velocities[0].linear`` = dP/dt (m/s),
``velocities[0].angular.z`` = the heading rate kappa |v| (rad/s), ``accelerations[0].linear`` =
d2P/dt2 (m/s^2); ``header.stamp + time_from_start`` = the sample's time. docs/interfaces.md has the
table. ``ccc/path`` (nav_msgs/Path) is the same samples as poses, for RViz.
"""

from __future__ import annotations

from builtin_interfaces.msg import Duration as DurationMsg
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import PoseStamped, Transform, Twist
from nav_msgs.msg import Path as PathMsg
import numpy as np
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from ccc_paths.reference import (
    decode_curvature,
    decode_heading,
    encode_heading,
    encode_heading_rate,
    NS_PER_S,
    Reference,
)

JOINT_NAME = "stage_xy"


def time_message(t_ns: int) -> TimeMsg:
    """Integer ns as builtin_interfaces/Time (as ``Time(nanoseconds=...).to_msg()`` gives)."""
    return TimeMsg(sec=int(t_ns) // NS_PER_S, nanosec=int(t_ns) % NS_PER_S)


def time_ns(stamp: TimeMsg) -> int:
    return stamp.sec * NS_PER_S + stamp.nanosec


def reference_chunk_message(t0_ns: int, ref: Reference, frame_id: str) -> MultiDOFJointTrajectory:
    """One chunk of ``/ccc/reference`` (see docs/interfaces.md for the field meanings)."""
    msg = MultiDOFJointTrajectory()
    msg.header.stamp = time_message(t0_ns)
    msg.header.frame_id = frame_id
    msg.joint_names = [JOINT_NAME]
    heading = encode_heading(ref.tangent)
    heading_rate = encode_heading_rate(ref.curvature, ref.velocity)
    offsets = ref.t_ns - t0_ns
    points = []
    for i in range(len(ref)):
        transform = Transform()
        transform.translation.x, transform.translation.y = (
            float(ref.position[i, 0]),
            float(ref.position[i, 1]),
        )
        transform.rotation.z, transform.rotation.w = float(heading[i, 0]), float(heading[i, 1])
        velocity = Twist()
        velocity.linear.x, velocity.linear.y = float(ref.velocity[i, 0]), float(ref.velocity[i, 1])
        velocity.angular.z = float(heading_rate[i])
        acceleration = Twist()
        acceleration.linear.x, acceleration.linear.y = (
            float(ref.acceleration[i, 0]),
            float(ref.acceleration[i, 1]),
        )
        offset = int(offsets[i])
        points.append(
            MultiDOFJointTrajectoryPoint(
                transforms=[transform],
                velocities=[velocity],
                accelerations=[acceleration],
                time_from_start=DurationMsg(sec=offset // NS_PER_S, nanosec=offset % NS_PER_S),
            )
        )
    msg.points = points
    return msg


def path_message(ref: Reference, frame_id: str) -> PathMsg:
    msg = PathMsg()
    msg.header.frame_id = frame_id
    msg.header.stamp = time_message(int(ref.t_ns[0]))
    heading = encode_heading(ref.tangent)
    poses = []
    for i in range(len(ref)):
        pose = PoseStamped()
        pose.header.frame_id = frame_id
        pose.header.stamp = time_message(int(ref.t_ns[i]))
        pose.pose.position.x, pose.pose.position.y = (
            float(ref.position[i, 0]),
            float(ref.position[i, 1]),
        )
        pose.pose.orientation.z, pose.pose.orientation.w = (
            float(heading[i, 0]),
            float(heading[i, 1]),
        )
        poses.append(pose)
    msg.poses = poses
    return msg


def reference_from_message(msg: MultiDOFJointTrajectory) -> Reference:
    """Decode one ``/ccc/reference`` chunk (inverse of the trajectory publisher's encoding)."""
    t0_ns = time_ns(msg.header.stamp)
    n = len(msg.points)
    t_ns = np.empty(n, np.int64)
    values = np.empty((n, 9))
    for i, point in enumerate(msg.points):
        tr, vel, acc = point.transforms[0], point.velocities[0], point.accelerations[0]
        t_ns[i] = t0_ns + point.time_from_start.sec * NS_PER_S + point.time_from_start.nanosec
        values[i] = (
            tr.translation.x,
            tr.translation.y,
            tr.rotation.z,
            tr.rotation.w,
            vel.linear.x,
            vel.linear.y,
            vel.angular.z,
            acc.linear.x,
            acc.linear.y,
        )
    velocity = values[:, 4:6]
    return Reference(
        t_ns,
        values[:, 0:2],
        velocity,
        values[:, 7:9],
        decode_heading(values[:, 2:4]),
        decode_curvature(values[:, 6], velocity),
    )
