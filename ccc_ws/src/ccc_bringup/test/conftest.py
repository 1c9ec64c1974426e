# SPDX-License-Identifier: Apache-2.0
"""Fixtures the multi-node tests share."""

import pytest

from ccc_bringup.testing import GraphClient, private_ros_env, stop_all


@pytest.fixture
def ros():
    """(env, a GraphClient in that private domain, a list the test appends its processes to)."""
    env = private_ros_env()
    client = GraphClient(env)
    processes = []
    yield env, client, processes
    stop_all(processes)
    client.close()


@pytest.fixture(scope="session")
def ros2_workspace(tmp_path_factory):
    """
    The README's ``cd ccc_ws && colcon build``, once per session, in a copy of the repository.

    For the tests that run the README's ``ros2 ...`` lines; they skip, with how to get the ros2
    command line, on a machine that has none.
    """
    from pathlib import Path

    from ccc_bringup.cli_testing import build_workspace, NO_CLI, ros_setup

    setup = ros_setup()
    if setup is None:
        pytest.skip(NO_CLI)
    repo = Path(__file__).resolve().parents[4]
    workspace = build_workspace(repo, tmp_path_factory.mktemp("readme_install"), setup)
    print(f"\ncolcon build of the README's workspace: {workspace.build_seconds:.1f} s")
    return workspace


@pytest.fixture
def cli(ros2_workspace):
    """A :class:`ccc_bringup.cli_testing.Cli` in a private ROS domain, its daemon stopped after."""
    from ccc_bringup.cli_testing import Cli

    commands = Cli(ros2_workspace)
    yield commands
    commands.close()
