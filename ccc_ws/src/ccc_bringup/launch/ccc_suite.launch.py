"""ros2 launch ccc_sim ccc_suite.launch.py [lockstep:=true] [record:=out/bag]

Starts the nodes of ccc_bringup.suite.SUITE (the same list and parameter files ccc_bringup uses on
pip-only machines), each as its own process. With record:=DIR it also runs `ros2 bag record`
(rosbag2, MCAP) on the ccc topics.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from ccc_tools.bagio import CCC_TOPICS
from ccc_bringup.suite import SUITE, lockstep_overrides


def _nodes(context):
    lockstep = LaunchConfiguration("lockstep").perform(context).lower() in ("1", "true", "yes")
    record = LaunchConfiguration("record").perform(context)
    actions = []
    if record:
        actions.append(ExecuteProcess(cmd=["ros2", "bag", "record", "-s", "mcap", "-o", record, *CCC_TOPICS],
                                      output="screen"))
    for spec in SUITE:
        overrides = dict(spec.overrides)
        if lockstep:
            overrides.update(lockstep_overrides(spec))
        actions.append(Node(package=spec.package, executable=spec.executable, name=spec.executable,
                            parameters=[str(spec.params_path()), overrides], output="screen"))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("lockstep", default_value="false",
                              description="true: the stage driver owns /clock and advances on each command"),
        DeclareLaunchArgument("record", default_value="", description="bag folder to record the ccc topics into"),
        OpaqueFunction(function=_nodes),
    ])
