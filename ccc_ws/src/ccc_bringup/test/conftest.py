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
