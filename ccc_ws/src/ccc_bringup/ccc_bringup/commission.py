# SPDX-License-Identifier: Apache-2.0
"""
Commission a stage end to end: identify it through the driver, design from the model, run.

1. **Identify** (``ccc_identify``, :mod:`ccc_commission.identify_node`): with the stage driver
   active and no controller, a multisine per axis around a bias, a quasi-static cycle and a step,
   through ``stage/command`` and ``stage/position``; the fitted model is written as a ccc_sim
   stage YAML (the digital twin), with Bode and hysteresis figures and a summary.
2. **Design** (:mod:`ccc_commission.design`): notch at the identified resonance, integral gains for
   >= 6 dB gain and >= 45 deg phase margin over the hysteresis slopes and one extra sample of
   delay, position/velocity/inverse-hysteresis feed-forward; a ``--params-file`` for the
   controller.
3. **Run** the paper's experiment through the nodes (lockstep, :mod:`ccc_bringup.demo`) with the
   shipped gains and with the design (plus the driver's noise-shaped DAC output), on the same
   stage, and report both.

On the simulated stage (``make commission``) the driver is started here with ``--stage-model`` as
its stage (by default ``examples/stage_variant.yaml``, a stage the design never sees: only the
identification reads it, through the driver). On a real stage, start the driver yourself
(``ros2 run ccc_stage_driver stage_driver --ros-args --params-file card.yaml``, lockstep or real
time) and pass ``--driver-running``: identification and design are the same; step 3 is skipped
(run the suite with ``--params-file OUT/controller.yaml``).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import random
import subprocess
import sys
from typing import Optional, Sequence

from ccc_bringup.launcher import start_suite, stop_all
from ccc_bringup.suite import find_executable, SUITE

DEFAULT_STAGE = Path("examples/stage_variant.yaml")


def identify(output: Path, true_model: Optional[Path], timeout_s: float) -> None:
    """Run ``ccc_identify`` against the driver on the graph; RuntimeError when it fails."""
    executable = find_executable("ccc_commission", "ccc_identify")
    module = [sys.executable, "-m", "ccc_commission.identify_node"]
    command = [executable] if executable else module
    command += ["--output", str(output), "--timeout", str(timeout_s)]
    if true_model is not None:
        command += ["--true-model", str(true_model)]
    result = subprocess.run(command, check=False)
    if result.returncode != 0:
        raise RuntimeError(f"identification failed (ccc_identify exit code {result.returncode})")


def design_from(identified: Path, out: Path, rate: float) -> tuple[list[str], float]:
    """
    Write the controller parameter file designed on ``identified``.

    Returns the design notes and the identified resonance (Hz), which the shaped DAC noise avoids.
    """
    from ccc_commission.design import design, write_params_yaml
    from ccc_sim.model import StageParams

    stage = StageParams.from_yaml(identified)
    result = design(stage, rate)
    write_params_yaml(result, out)
    return list(result.notes), stage.resonance_hz


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="ccc_commission", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("out/commission"), help="output folder")
    parser.add_argument(
        "--stage-model",
        type=Path,
        default=DEFAULT_STAGE,
        help="the simulated stage the driver runs (ccc_sim YAML), default "
        "examples/stage_variant.yaml",
    )
    parser.add_argument(
        "--driver-running",
        action="store_true",
        help="identify through a stage driver that is already running (a real stage); no run",
    )
    parser.add_argument("--rate", type=float, default=1000.0, help="control rate (Hz)")
    parser.add_argument("--timeout", type=float, default=60.0, help="identification timeout (s)")
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(100, 199)))
    args.out.mkdir(parents=True, exist_ok=True)
    identified_dir = args.out / "identification"
    controller_file = args.out / "controller.yaml"
    stage = None if args.driver_running else args.stage_model.resolve()
    if stage is not None and not stage.is_file():
        print(f"ccc_commission: no stage model {stage}", file=sys.stderr)
        return 1
    try:
        print(f"1. identification -> {identified_dir}", flush=True)
        if stage is None:
            identify(identified_dir, None, args.timeout)
        else:
            driver = [spec for spec in SUITE if spec.executable == "stage_driver"]
            overrides = {"stage_driver": {"model_file": str(stage), "control_rate": args.rate}}
            processes = start_suite(lockstep=True, overrides=overrides, specs=driver, echo=False)
            try:
                identify(identified_dir, stage, args.timeout)
            finally:
                stop_all(processes)
        print(f"2. design -> {controller_file}", flush=True)
        notes, resonance_hz = design_from(
            identified_dir / "identified_stage.yaml", controller_file, args.rate
        )
        for note in notes:
            print(f"   {note}")
        if stage is None:
            print(f"run the suite with --params-file {controller_file}")
            return 0
        from ccc_bringup import demo

        common = ["--rate", str(args.rate), "--stage-model", str(stage)]
        print("3. the paper's experiment on this stage, shipped gains", flush=True)
        code = demo.main([*common, "--out", str(args.out / "shipped")])
        print("   ... and designed from the identified model, DAC output noise-shaped", flush=True)
        code = code or demo.main(
            [*common, "--out", str(args.out / "designed"), "--controller-params",
             str(controller_file), "--noise-shaping-frequency", str(resonance_hz)]
        )
    except RuntimeError as error:
        print(f"ccc_commission: {error}", file=sys.stderr)
        return 1
    print(f"\nmodel: {identified_dir / 'summary.md'}\ncontroller: {controller_file}")
    return code


if __name__ == "__main__":
    sys.exit(main())
