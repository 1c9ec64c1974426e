# SPDX-License-Identifier: Apache-2.0
"""
Launch the ccc suite: ``ros2 launch ccc_bringup ccc_suite.launch.py``.

Arguments: ``lockstep:=true``, ``record:=out/bag``, ``namespace:=stage2``, ``composition:=true``,
``driver_state:=inactive`` (the managed stage driver configured but not sampling, for
``ros2 lifecycle set /stage_driver activate``; default active).

Starts the nodes of ccc_bringup.suite.SUITE (the same list and parameter files ccc_bringup uses on
pip-only machines), each as its own process, or with composition:=true all in one
``ccc_container`` process (one executor, intra-process delivery: docs/performance.md). With
record:=DIR it also runs the project's ``bag_recorder`` (a rosbag2 MCAP bag that ``ccc_report``
scores; rosbag2 itself is not needed) on the ccc topics. With namespace:=NS
every node (and the recorder) runs under /NS with /clock remapped to /NS/clock, so a second suite
runs beside the first in one ROS domain.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from ccc_bringup.suite import lockstep_overrides, namespaced_params_file, SUITE
from ccc_common import topics


def _nodes(context):
    lockstep = LaunchConfiguration("lockstep").perform(context).lower() in ("1", "true", "yes")
    record = LaunchConfiguration("record").perform(context)
    given = LaunchConfiguration("namespace").perform(context)
    problem = topics.namespace_problem(given)
    if problem:  # launch says it in one line, before any node starts
        raise ValueError(f"namespace:={given!r}: {problem}")
    namespace = topics.normalize_namespace(given)
    # /clock is absolute (rclpy's time source): each suite gets its own, as in ccc_bringup
    remappings = [(topics.CLOCK, f"{namespace}{topics.CLOCK}")] if namespace else []
    if LaunchConfiguration("composition").perform(context).lower() in ("1", "true", "yes"):
        arguments = (["--lockstep"] if lockstep else []) + (
            ["--namespace", namespace] if namespace else []
        )
        state = LaunchConfiguration("driver_state").perform(context)
        arguments += ["--set", f"stage_driver:initial_state:={state}"]
        # the recorder composed with the nodes, as `ccc_container --record` runs it
        arguments += ["--record", record] if record else []
        return [
            Node(
                package="ccc_bringup",
                executable="ccc_container",
                name="ccc_container",
                arguments=arguments,
                output="screen",
            )
        ]
    actions = []
    if record:
        # the project's recorder (rosbag2's format, MCAP), first, so nothing sampled is missed;
        # in the suite's namespace, its relative topic names and /clock remap as the nodes' are
        actions.append(
            Node(
                package="ccc_tools",
                executable="bag_recorder",
                name="bag_recorder",
                namespace=namespace or None,
                remappings=remappings,
                parameters=[{"output": record}],
                output="screen",
            )
        )
    driver_state = LaunchConfiguration("driver_state").perform(context)
    for spec in SUITE:
        overrides = dict(spec.overrides)
        if lockstep:
            overrides.update(lockstep_overrides(spec))
            if record and spec.executable == "stage_driver":
                # the first sample only once the recorder has matched too: the processes start
                # together, and a bag must hold the run from its first sample
                overrides["wait_for_subscribers"] = 2
        if spec.executable == "stage_driver":
            overrides["initial_state"] = driver_state
        # the file as rcl reads it (launch_ros cannot type an empty list such as `[]` in a
        # dict), re-keyed by the node's full name under a namespace (a file's `ccc_controller:`
        # section matches only /ccc_controller)
        parameters = str(namespaced_params_file(spec, namespace))
        actions.append(
            Node(
                package=spec.package,
                executable=spec.executable,
                name=spec.executable,
                namespace=namespace or None,
                remappings=remappings,
                parameters=[parameters, overrides],
                output="screen",
            )
        )
    return actions


def generate_launch_description():
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "lockstep",
                default_value="false",
                description="true: the stage driver owns /clock and advances on each command",
            ),
            DeclareLaunchArgument(
                "record", default_value="", description="bag folder to record the ccc topics into"
            ),
            DeclareLaunchArgument(
                "namespace",
                default_value="",
                description="run the suite under this namespace (e.g. stage2), beside another",
            ),
            DeclareLaunchArgument(
                "driver_state",
                default_value="active",
                description="lifecycle state the stage driver takes itself to: active, "
                "inactive (configured, not sampling) or unconfigured",
            ),
            DeclareLaunchArgument(
                "composition",
                default_value="false",
                description="true: all nodes in one ccc_container process",
            ),
            OpaqueFunction(function=_nodes),
        ]
    )
