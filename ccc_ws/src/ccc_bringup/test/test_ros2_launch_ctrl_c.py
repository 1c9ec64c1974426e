# SPDX-License-Identifier: Apache-2.0
"""
Ctrl-C of ``ros2 launch ccc_bringup ccc_suite.launch.py``, 20 times in a row per configuration.

Each launch argument the README and the launch file name, with the real ``ros2 launch``: once
the suite is up (the driver configured, the path published), Ctrl-C (SIGINT to the launch PID,
as a terminal sends it) at a different phase each run. Every run must exit 0 with every process
"finished cleanly", no traceback, FATAL or died process in any node's output, and the stage
driver saying it left the stage at its safe value (0 V, config/stage_driver.yaml).
"""

from __future__ import annotations

import time

import pytest

from ccc_bringup.cli_testing import launch_problems, released_output

pytestmark = pytest.mark.ros
RUNS = 20
LAUNCH = "ros2 launch ccc_bringup ccc_suite.launch.py"
NODES = ("trajectory_publisher", "ccc_controller", "stage_driver")
SAFE_OUTPUT = (0.0, 0.0)  # V: safe_value_x/_y of config/stage_driver.yaml
PHASES = 5  # Ctrl-C 0, 0.1, ... 0.4 s after the suite is up
CONFIGURATIONS = {
    "": NODES,
    "lockstep:=true": NODES,
    "composition:=true": ("ccc_container",),
    "namespace:=stage2": NODES,
    "driver_state:=inactive": NODES,
    "record:={bag}": ("bag_recorder", *NODES),
}


@pytest.mark.parametrize("arguments", list(CONFIGURATIONS), ids=lambda a: a or "default")
def test_ctrl_c_of_ros2_launch_ends_every_node_cleanly_20_times_in_a_row(cli, tmp_path, arguments):
    problems = []
    for run in range(RUNS):
        bag = tmp_path / f"bag{run}"
        line = f"{LAUNCH} {arguments.format(bag=bag)}".strip()
        launch = cli.start(line)
        launch.wait_for(r"stage_driver\]: configured: ")
        launch.wait_for(r"trajectory_publisher\]: published path ")
        if "record" in arguments:
            launch.wait_for(r"bag_recorder\]: subscribed .*/stage/position ")
        time.sleep(0.1 * (run % PHASES))
        code = launch.interrupt()
        output = launch.text()
        found = launch_problems(output, CONFIGURATIONS[arguments])
        if code != 0:
            found.append(f"ros2 launch exited {code}")
        if released_output(output) != [SAFE_OUTPUT]:
            found.append(f"stage released at {released_output(output)} V, not {SAFE_OUTPUT}")
        if "record" in arguments and not (bag / "metadata.yaml").is_file():
            found.append(f"no {bag}/metadata.yaml")
        if found:
            problems.append(f"run {run}: " + "; ".join(found) + f"\n{output[-3000:]}")
    assert not problems, f"{len(problems)} of {RUNS} runs of {line!r}:\n" + "\n".join(problems)
