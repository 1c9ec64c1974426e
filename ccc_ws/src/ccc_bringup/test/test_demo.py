# SPDX-License-Identifier: Apache-2.0
"""The main job through the nodes (recorded, then reported) equals the offline core."""

import numpy as np
import pytest

from ccc_tools import offline_experiment as experiment


@pytest.mark.ros
def test_a_recorded_run_through_the_nodes_reports_the_offline_figures(tmp_path):
    from rosbags.highlevel import AnyReader

    from ccc_bringup import demo
    from ccc_tools import report

    arguments = ["--out", str(tmp_path), "--preset", "tangent_circle", "--controller", "pi+ccc"]
    assert demo.main(arguments) == 0
    bag = tmp_path / "tangent_circle_pi_ccc"
    assert (tmp_path / "report.md").is_file()
    with AnyReader([bag]) as reader:  # rosbags on its own opens the bag
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/stage/position"] >= 9001 and counts["/ccc/path_description"] == 1
    recorded = report.load_run(bag).overall
    offline = experiment.score(experiment.run("tangent_circle", "pi+ccc"))
    assert recorded.samples == offline["samples_scored"]
    np.testing.assert_allclose(
        recorded.contour_max * 1e9, offline["max_contour_error_nm"], atol=0.01
    )
    np.testing.assert_allclose(
        recorded.contour_rms * 1e9, offline["rms_contour_error_nm"], atol=0.01
    )
    np.testing.assert_allclose(
        recorded.axial_x_max * 1e9, offline["max_axial_error_x_nm"], atol=0.01
    )


@pytest.mark.ros
def test_a_real_time_demo_takes_the_drivers_policy_and_keeps_its_own_arguments_from_rcl(tmp_path):
    """
    ``--set stage_driver:realtime_priority:=10`` holds for the composed real-time process.

    As in ``ccc_container`` (it was accepted and ignored). And rcl no longer reads the demo's own
    command line (each ``--set a:b:=c`` was a deprecated remap rule to it, one WARN each).
    """
    import resource
    import subprocess
    import sys

    from ccc_bringup.testing import private_ros_env
    from ccc_common.realtime import CAP_SYS_NICE, OS

    if not (OS.capabilities() >> CAP_SYS_NICE & 1
            or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= 10):
        pytest.skip("no CAP_SYS_NICE and an rtprio limit below 10 here")

    sets = ("trajectory_publisher:line_duration:=0.5", "trajectory_publisher:turns:=1",
            "stage_driver:realtime_priority:=10")
    command = [sys.executable, "-m", "ccc_bringup.demo", "--realtime", "--verbose",
               "--out", str(tmp_path), "--preset", "line_circle", "--controller", "pi+ccc"]
    command += [item for value in sets for item in ("--set", value)]
    done = subprocess.run(command, env=private_ros_env(), capture_output=True, text=True,
                          timeout=120)
    output = done.stdout + done.stderr
    assert done.returncode == 0, output[-3000:]
    assert "real-time policy: SCHED_FIFO 10" in output, output[-3000:]
    assert "remap rule" not in output
    assert (tmp_path / "report.md").is_file()
