# SPDX-License-Identifier: Apache-2.0
"""
``ccc_identify`` through the nodes: the stage driver alone in lockstep, the tool as a process.

The driver runs a stage variant the estimator was not tuned on (its model file is the only place
the true numbers live); the tool must identify it within issue #11's limits, and its record must
be the offline run's bit for bit (lockstep makes the node run the same experiment). The processes
are started as ``ccc_bringup.launcher`` starts them (own session, SIGINT to stop) without importing
ccc_bringup, which sits beside this package in the dependency graph.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from ccc_commission.excitation import build_plan, ExcitationConfig
from ccc_commission.identification import run_offline
from ccc_commission.report import relative_errors
from ccc_commission.stage_model_io import write_stage_yaml
from ccc_common.config import config_file
from ccc_sim.model import StageParams

pytestmark = pytest.mark.ros


def _command(package: str, executable: str, module: str) -> list[str]:
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        candidate = Path(prefix) / "lib" / package / executable
        if prefix and candidate.is_file() and os.access(candidate, os.X_OK):
            return [str(candidate)]
    return [sys.executable, "-m", module]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(random.randint(120, 230))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
    return env


def _stop(process: subprocess.Popen) -> None:
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if process.poll() is not None:
            return
        process.send_signal(sig)
        try:
            process.wait(5.0)
        except subprocess.TimeoutExpired:
            continue


@pytest.fixture
def lockstep_driver(tmp_path):
    """A lockstep stage driver on a private domain running an untuned stage variant."""
    truth = dataclasses.replace(
        StageParams.default(), resonance_hz=520.0, damping_ratio=0.02,
        stroke_m=0.9 * StageParams.default().stroke_m, coupling_x_to_y=0.02,
    )
    model = tmp_path / "true_stage.yaml"
    write_stage_yaml(truth, model)
    env = _env()
    driver = subprocess.Popen(
        _command("ccc_stage_driver", "stage_driver", "ccc_stage_driver.driver_node")
        + ["--ros-args",
           "--params-file", str(config_file("ccc_stage_driver", "stage_driver.yaml")),
           "-p", "mode:=lockstep", "-p", f"model_file:={model}", "-p", "seed:=5"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True,
    )
    yield env, truth, model
    _stop(driver)


def test_ccc_identify_identifies_the_driven_stage_in_lockstep(lockstep_driver, tmp_path):
    env, truth, model = lockstep_driver
    output = tmp_path / "identified"
    started = time.monotonic()
    run = subprocess.run(
        _command("ccc_commission", "ccc_identify", "ccc_commission.identify_node")
        + ["--output", str(output), "--true-model", str(model), "--no-plots", "--timeout", "20",
           "--periods", "2", "--hold", "2"],
        env=env, capture_output=True, text=True, timeout=170,
    )
    elapsed = time.monotonic() - started
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    # the node run is the offline experiment, sample for sample
    record = np.load(output / "record.npz")
    plan = build_plan(ExcitationConfig(periods=2, hold_s=2.0))
    assert np.array_equal(record["commands"], plan.commands)
    offline = run_offline(plan, truth, seed=5)
    assert np.array_equal(record["positions"], offline), (
        f"{int((record['positions'] != offline).any(axis=1).sum())} samples differ from offline"
    )
    identified = StageParams.from_yaml(output / "identified_stage.yaml")
    assert abs(identified.resonance_hz / truth.resonance_hz - 1.0) < 0.03, identified
    sidecar = yaml.safe_load((output / "identification.yaml").read_text())["identification"]
    relative = relative_errors(sidecar, truth)
    report = ", ".join(f"{k} {100 * v:+.3f} %" for k, v in relative.items())
    for key, limit in (("resonance_hz", 0.03), ("damping_ratio", 0.2),
                       ("static_gain_m_per_v", 0.03), ("hysteresis_width_fraction", 0.1)):
        assert abs(relative[key]) <= limit, f"{key}: {report} (run {elapsed:.1f} s)"
    assert "true" in (output / "summary.md").read_text()


def test_ccc_identify_ramps_to_zero_and_exits_on_ctrl_c(lockstep_driver, tmp_path):
    env, _, _ = lockstep_driver
    tool = subprocess.Popen(
        _command("ccc_commission", "ccc_identify", "ccc_commission.identify_node")
        + ["--output", str(tmp_path / "interrupted"), "--timeout", "20"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True,
    )
    try:
        time.sleep(6.0)  # into the ramp to the bias or beyond
        tool.send_signal(signal.SIGINT)
        out, _ = tool.communicate(timeout=30)
    finally:
        _stop(tool)
    assert tool.returncode == 2, out[-2000:]
    assert "ramping to 0 V" in out, out[-2000:]
    # the ramp ends at 0 V and took at least one sample per ramp step from wherever it was
    assert "last command (0.0000, 0.0000) V" in out, out[-2000:]
    ramp = int(out.split(" samples of ramp")[0].rsplit(" ", 1)[-1])
    assert ramp >= 1, out[-2000:]
    assert not (tmp_path / "interrupted" / "identified_stage.yaml").exists()


def test_a_record_with_late_commands_or_skipped_ticks_is_refused():
    from ccc_commission.identify_node import driver_problem

    clean = [{"late_commands": "7", "skipped_ticks": "0", "mode": "realtime"}] * 2
    assert driver_problem(clean, 24000) == ""
    late = [clean[0], {"late_commands": "40", "skipped_ticks": "0", "mode": "realtime"}]
    assert "33 late commands" in driver_problem(late, 24000)
    skipped = [clean[0], {"late_commands": "7", "skipped_ticks": "3", "mode": "realtime"}]
    assert "3 skipped ticks" in driver_problem(skipped, 24000)
    assert driver_problem(clean[:1], 24000) == ""  # nothing to compare: cannot be told
