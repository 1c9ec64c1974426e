# SPDX-License-Identifier: Apache-2.0
"""The /ccc/reference and /ccc/path encoders: equal to rosidl-constructed messages, decodable."""

from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import PoseStamped, Transform, Twist
from nav_msgs.msg import Path as PathMsg
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from ccc_paths.presets import build_preset, PresetParams
from ccc_paths.reference import (
    encode_heading,
    encode_heading_rate,
    NS_PER_S,
    reference_from_path,
    sample_times_ns,
)
from ccc_paths.reference_codec import (
    path_message,
    reference_chunk_message,
    reference_from_cdr,
    reference_from_message,
    reference_head_from_cdr,
)

T0_NS = 1_700_000_000_123_456_789


def _reference():
    path = build_preset("tangent_circle", PresetParams())
    return reference_from_path(path, sample_times_ns(T0_NS, 1000.0, 1500))


def _constructed_chunk(t0_ns, ref, frame_id):
    """The encoder as it was written with rosidl's constructors (the specification)."""
    msg = MultiDOFJointTrajectory()
    msg.header.stamp = Time(sec=t0_ns // NS_PER_S, nanosec=t0_ns % NS_PER_S)
    msg.header.frame_id = frame_id
    msg.joint_names = ["stage_xy"]
    heading = encode_heading(ref.tangent)
    rate = encode_heading_rate(ref.curvature, ref.velocity)
    for i in range(len(ref)):
        transform = Transform()
        transform.translation.x, transform.translation.y = map(float, ref.position[i])
        transform.rotation.z, transform.rotation.w = map(float, heading[i])
        velocity = Twist()
        velocity.linear.x, velocity.linear.y = map(float, ref.velocity[i])
        velocity.angular.z = float(rate[i])
        acceleration = Twist()
        acceleration.linear.x, acceleration.linear.y = map(float, ref.acceleration[i])
        offset = int(ref.t_ns[i]) - t0_ns
        msg.points.append(
            MultiDOFJointTrajectoryPoint(
                transforms=[transform],
                velocities=[velocity],
                accelerations=[acceleration],
                time_from_start=Duration(sec=offset // NS_PER_S, nanosec=offset % NS_PER_S),
            )
        )
    return msg


def test_chunk_equals_the_constructed_message_also_through_cdr():
    ref = _reference()
    built = reference_chunk_message(T0_NS, ref, "stage")
    expected = _constructed_chunk(T0_NS, ref, "stage")
    assert len(built.points) == 1500
    assert built == expected
    assert deserialize_message(serialize_message(built), type(expected)) == expected


def test_chunk_decodes_to_the_reference_it_encodes():
    ref = _reference()
    decoded = reference_from_message(reference_chunk_message(T0_NS, ref, "stage"))
    assert decoded.t_ns.tolist() == ref.t_ns.tolist()
    np.testing.assert_array_equal(decoded.position, ref.position)
    np.testing.assert_array_equal(decoded.velocity, ref.velocity)
    np.testing.assert_allclose(decoded.tangent, ref.tangent, atol=1e-15)


def test_path_equals_the_constructed_message():
    ref = _reference()
    built = path_message(ref, "stage")
    expected = PathMsg()
    expected.header.frame_id = "stage"
    expected.header.stamp = Time(sec=T0_NS // NS_PER_S, nanosec=T0_NS % NS_PER_S)
    for i, (z, w) in enumerate(encode_heading(ref.tangent)):
        pose = PoseStamped()
        pose.header.frame_id = "stage"
        t_ns = int(ref.t_ns[i])
        pose.header.stamp = Time(sec=t_ns // NS_PER_S, nanosec=t_ns % NS_PER_S)
        pose.pose.position.x, pose.pose.position.y = map(float, ref.position[i])
        pose.pose.orientation.z, pose.pose.orientation.w = float(z), float(w)
        expected.poses.append(pose)
    assert built == expected
    assert deserialize_message(serialize_message(built), type(expected)) == expected


FIELDS = ("t_ns", "position", "velocity", "acceleration", "tangent", "curvature")


@pytest.mark.parametrize(
    "frame_id, joints", [("stage", ["stage_xy"]), ("", []), ("s/2", ["a", "bc"])]
)
def test_the_byte_reader_equals_rclpys_objects_decoded(frame_id, joints):
    ref = _reference()
    msg = reference_chunk_message(T0_NS, ref, frame_id)
    msg.joint_names = joints  # every alignment of the strings before the points
    t0_ns, fast = reference_from_cdr(serialize_message(msg))
    slow = reference_from_message(deserialize_message(serialize_message(msg), type(msg)))
    assert t0_ns == T0_NS
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))


def test_the_byte_reader_leaves_other_layouts_to_rclpy_and_refuses_what_rclpy_would():
    ref = _reference()
    msg = reference_chunk_message(T0_NS, ref, "stage")
    msg.points[7].velocities = []  # no velocity: the object decoder names it
    assert reference_from_cdr(serialize_message(msg)) is None
    with pytest.raises(ValueError, match="point 7 has 1 transforms, 0 velocities"):
        reference_from_message(msg)
    data = serialize_message(reference_chunk_message(T0_NS, ref, "stage"))
    assert reference_from_cdr(b"\x00\x00" + data[2:]) is None  # big-endian: not ours
    with pytest.raises(ValueError, match="ends inside its points"):
        reference_from_cdr(data[: len(data) // 2])
    bad = reference_chunk_message(T0_NS, ref, "stage")
    bad.points[3].transforms[0].translation.x = float("nan")
    with pytest.raises(ValueError, match="point 3 has a value that is not finite"):
        reference_from_cdr(serialize_message(bad))
    empty = reference_chunk_message(T0_NS, ref, "stage")
    empty.points = []
    t0_ns, chunk = reference_from_cdr(serialize_message(empty))
    assert t0_ns == T0_NS and len(chunk) == 0


@pytest.mark.parametrize("frame_id, joints", [("stage", ["stage_xy"]), ("s/2", ["a", "bc"])])
def test_the_head_reader_gives_the_start_time_and_first_point_of_the_whole_reader(
    frame_id, joints
):
    ref = _reference()
    later = ref.__class__(*(getattr(ref, name)[700:] for name in FIELDS))  # a later chunk
    for chunk in (ref, later):
        msg = reference_chunk_message(T0_NS, chunk, frame_id)
        msg.joint_names = joints
        data = serialize_message(msg)
        t0_ns, full = reference_from_cdr(data)
        assert reference_head_from_cdr(data) == (
            t0_ns, (int(full.t_ns[0]), float(full.position[0, 0]), float(full.position[0, 1]))
        )
    empty = reference_chunk_message(T0_NS, ref, "stage")
    empty.points = []
    assert reference_head_from_cdr(serialize_message(empty)) == (T0_NS, None)
    odd = reference_chunk_message(T0_NS, ref, "stage")
    odd.points[0].velocities = []
    assert reference_head_from_cdr(serialize_message(odd)) is None  # left to the full reader
    with pytest.raises(ValueError, match="ends inside its points"):
        reference_head_from_cdr(serialize_message(msg)[:40])
