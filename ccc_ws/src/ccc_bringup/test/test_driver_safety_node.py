# SPDX-License-Identifier: Apache-2.0
"""
The stage driver's safety with the simulated stage, in real time, as a separate process.

The test process answers each /stage/position sample with a command of its choosing (a stand-in
controller) and reads the driver's /diagnostics.
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticStatus
import pytest

from ccc_bringup.suite import SUITE
from ccc_bringup.testing import (
    driver_output as out,
    DriverResponder as Responder,
    GraphClient,
    private_ros_env,
    start_suite,
    stop_all,
)

pytestmark = pytest.mark.ros
DRIVER = [spec for spec in SUITE if spec.executable == "stage_driver"]


@pytest.fixture
def driver():
    env = private_ros_env()
    client = GraphClient(env)
    responder = Responder(client)
    processes = start_suite(
        env=env,
        echo=False,
        specs=DRIVER,
        # the upper limit at 6 V: 10 V would drive x past the sensor's 50 um full scale, which
        # the sensor check rightly faults on (test_stage_driver_faults_on_an_implausible_sensor)
        overrides={
            "stage_driver": {
                "command_timeout": 1.5,
                "ramp_rate": 20.0,
                "u_max_x": 6.0,
                "u_max_y": 6.0,
            }
        },
    )
    yield responder
    stop_all(processes)
    client.close()


def test_commands_are_clamped_refused_and_stale_commands_ramp_to_safe(driver):
    driver.command = (3.0, 2.0)
    d = driver.wait_for(lambda d: out(d) == (3.0, 2.0), 15.0, "the driver to apply 3 V / 2 V")
    assert d["level"] == DiagnosticStatus.OK

    driver.command = (6.3, 2.0)  # beyond the 6 V limit, within the 0.5 V margin: clamped
    driver.wait_for(lambda d: out(d) == (6.0, 2.0), 5.0, "a clamped 6 V output")

    for bad in (
        (float("nan"), 2.0),
        (50.0, 2.0),
    ):  # not finite; far out of range (refused, not clamped)
        driver.command = (6.0, 2.0)
        refused = int(
            driver.wait_for(lambda d: out(d) == (6.0, 2.0), 5.0, "a valid command")[
                "refused_commands"
            ]
        )
        driver.command = bad
        d = driver.wait_for(
            lambda d: int(d["refused_commands"]) > refused + 100, 5.0, f"{bad} refused"
        )
        assert out(d) == (6.0, 2.0), "a refused command must not change the output"
        assert d["level"] == DiagnosticStatus.OK

    # nothing but refused commands for longer than the timeout counts as no command at all
    d = driver.wait_for(
        lambda d: d["level"] == DiagnosticStatus.ERROR, 5.0, "ERROR under refused commands"
    )
    assert d["state"] == "stale"

    driver.command = (4.0, 2.0)
    driver.wait_for(lambda d: out(d) == (4.0, 2.0), 5.0, "normal commands again")
    driver.answering = False  # the controller dies
    d = driver.wait_for(
        lambda d: d["level"] == DiagnosticStatus.ERROR, 5.0, "ERROR when commands stop"
    )
    assert d["state"] == "stale"
    d = driver.wait_for(lambda d: out(d) == (0.0, 0.0), 5.0, "the output ramped to the safe value")
    assert int(d["stale_events"]) == 2

    driver.command = (1.0, 0.5)
    driver.answering = True  # it comes back: slews back, then follows
    d = driver.wait_for(
        lambda d: d["level"] == DiagnosticStatus.OK and out(d) == (1.0, 0.5), 10.0, "recovery"
    )
    assert d["state"] == "ok" and int(d["stale_events"]) == 2
