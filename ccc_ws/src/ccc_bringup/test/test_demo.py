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
