# SPDX-License-Identifier: Apache-2.0
"""Iterative learning through the nodes (lockstep, composed) equals the offline core, per trial."""

import numpy as np
import pytest

from ccc_common.config import config_file
from ccc_common.parameter_table import defaults
from ccc_controller.learning_setup import LEARNING_TABLE
from ccc_controller.parameters import with_defaults
from ccc_paths.presets import build_path, PresetParams
from ccc_sim.model import default_stage_yaml, StageParams
from ccc_stage_driver.noise_shaping import DacGrid, NoiseShapedQuantizer
from ccc_stage_driver.safety import GuardConfig
from ccc_tools.learning_experiment import run_trials

pytestmark = pytest.mark.ros

#: a short 800 nm circle at 10 Hz: trials of 0.8 s (settle 0.2, line 0.2, one turn, return, dwell)
PATH = {"frequency": 10.0, "turns": 1, "line_duration": 0.2, "approach_duration": 0.5}
TRIALS = 3
LEARNING = {"ilc_enabled": True, "ilc_gain": 0.7, "ilc_q_cutoff": 150.0}


def test_learning_through_the_nodes_equals_the_core_and_lowers_the_error(tmp_path):
    from ccc_bringup import demo
    from ccc_tools import report

    design = config_file("ccc_commission", "designed_controller.yaml")
    designed = demo.controller_file_values(design)
    # as a user types it: every value through --set, as ccc_bringup takes it
    sets = [f"trajectory_publisher:{name}:={value}" for name, value in PATH.items()]
    sets += [
        "trajectory_publisher:settle_duration:=0.2",
        f"trajectory_publisher:repetitions:={TRIALS}",
    ]
    sets += [f"ccc_controller:{name}:={str(value).lower()}" for name, value in LEARNING.items()]
    arguments = ["--out", str(tmp_path), "--preset", "line_circle", "--controller", "pi+ccc",
                 "--controller-params", str(design), "--noise-shaping"]
    assert demo.main(arguments + [item for value in sets for item in ("--set", value)]) == 0
    bag = tmp_path / "line_circle_pi_ccc"
    assert "convergence" in (tmp_path / "report.md").read_text()
    through_nodes = report.load_run(bag).trials
    assert len(through_nodes) == TRIALS

    stage = StageParams.from_yaml(default_stage_yaml())
    grid = DacGrid.from_bits(stage.dac_bits, stage.dac_min_v, stage.dac_max_v)
    guard = GuardConfig()
    shaper = NoiseShapedQuantizer(
        grid.lsb_v, grid.low_v, grid.high_v, 400.0, 0.5, 1e-3,
        output_min=guard.u_min, output_max=guard.u_max,
    )
    law = with_defaults({**designed, "cross_coupling": True})
    path = build_path("line_circle", PresetParams(**PATH, settle_duration=0.2))
    learning = {**defaults(LEARNING_TABLE), **LEARNING}
    offline = run_trials(path, TRIALS, law, learning, stage, 1000.0, 0, shaper)
    for node_trial, core_trial in zip(through_nodes, offline):
        np.testing.assert_allclose(
            node_trial.contour_max * 1e9, core_trial.contour_max * 1e9, atol=0.01
        )
        np.testing.assert_allclose(
            node_trial.contour_rms * 1e9, core_trial.contour_rms * 1e9, atol=0.01
        )
    # the first trial is feedback alone; the learned feed-forward takes the RMS error down
    rms_nm = [trial.contour_rms * 1e9 for trial in through_nodes]
    assert rms_nm[-1] < 0.9 * rms_nm[0], rms_nm


def test_demo_set_refuses_what_it_cannot_pass_on(capsys):
    from ccc_bringup import demo

    assert demo.main(["--set", "ccc_controler:ilc_gain:=0.5"]) == 1
    assert "unknown node(s) ['ccc_controler']" in capsys.readouterr().err
    assert demo.main(["--set", "ccc_controller:ilc_gain=0.5"]) == 1
    assert "expected NODE:PARAMETER:=VALUE" in capsys.readouterr().err
