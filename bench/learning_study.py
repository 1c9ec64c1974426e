# SPDX-License-Identifier: Apache-2.0
"""
Offline study of iterative learning control (ccc_controller.learning), ROS-free, for tuning.

``ccc_tools.learning_experiment.run_trials`` (sample, compute, hold: the law with the design's
parameter file, the stage driver's noise-shaped DAC output, the stage model), on a path repeated
``--trials`` times (ccc_paths.repetition), with the learned feed-forward added to the law's command
exactly as the controller node adds it:

    u_k = clip(law.step(...) + u_j[m]),   u_{j+1} = Q[u_j + g_a L_a e_j + g_c L_n eps_j]

Prints per trial the max / RMS exact contour error of the measured position on the scored segments
(nm), worst over seeds, and a JSON line per configuration.

    python bench/learning_study.py --frequency 10 --trials 10 --seeds 5 --gain 0.5
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
import json
import math
from pathlib import Path
import sys
from typing import Any

import numpy as np

from ccc_common.config import config_file, node_parameters
from ccc_common.parameter_table import defaults
from ccc_controller.learning import convergence_bound, LearningGains
from ccc_controller.learning_setup import LEARNING_TABLE, loops_from_parameters
from ccc_controller.parameters import with_defaults
from ccc_paths.presets import build_path, PresetParams
from ccc_paths.scan import RasterParams
from ccc_sim.model import default_stage_yaml, StageParams
from ccc_stage_driver.noise_shaping import DacGrid, NoiseShapedQuantizer
from ccc_stage_driver.safety import GuardConfig
from ccc_tools.learning_experiment import run_trials

DESIGNED = config_file("ccc_commission", "designed_controller.yaml")


def build(args: argparse.Namespace) -> Any:
    if args.raster:
        # 21 lines of 20 um, 1 um apart, at `--raster` lines per second on the lines; arc
        # turnarounds need v^2 / R allowed (R = 0.5 um), smooth ones take the bound as their peak
        params = RasterParams(
            lines=21, line_length=20e-6, line_spacing=1e-6, speed=20e-6 * args.raster,
            max_acceleration=args.raster_acceleration, overscan=args.overscan,
            turnaround=args.turnaround,
        )
        return build_path("raster", params)
    return build_path(
        "line_circle",
        PresetParams(diameter=args.diameter, frequency=args.frequency, turns=args.turns,
                     line_duration=args.line_duration, profile=args.profile),
    )


def driver_output(stage: StageParams, frequency_hz: float, dt: float) -> NoiseShapedQuantizer:
    """The stage driver's noise-shaped DAC output (its defaults: radius 0.5, guard range)."""
    grid = DacGrid.from_bits(stage.dac_bits, stage.dac_min_v, stage.dac_max_v)
    guard = GuardConfig()
    return NoiseShapedQuantizer(
        grid.lsb_v, grid.low_v, grid.high_v, frequency_hz, 0.5, dt,
        output_min=guard.u_min, output_max=guard.u_max,
    )


def run_one(args: argparse.Namespace, seed: int) -> list[dict[str, float]]:
    rate = args.rate
    values = with_defaults(node_parameters(Path(args.design), "ccc_controller"))
    values["cross_coupling"] = not args.pi
    values["control_rate"] = rate
    model_values = None
    if args.model_error:
        gain_factor, resonance_factor = args.model_error
        model_values = dict(values)
        for axis in "xy":
            model_values[f"plant_gain_{axis}"] *= gain_factor
            model_values[f"plant_resonance_{axis}"] *= resonance_factor
    learning = {
        **defaults(LEARNING_TABLE),
        "ilc_enabled": args.gain + args.contour_gain > 0.0,
        "ilc_gain": args.gain,
        "ilc_contour_gain": args.contour_gain,
        "ilc_q_cutoff": args.q_cutoff,
        "model_inverse_feedforward": args.model_inverse,
    }
    stage = StageParams.from_yaml(args.stage or default_stage_yaml())
    output = driver_output(stage, args.shaping_frequency or stage.resonance_hz, 1.0 / rate)
    rows = run_trials(
        build(args), args.trials, values, learning, stage, rate, seed, output, model_values,
        args.true_position,
    )
    return [{"max": r.contour_max * 1e9, "rms": r.contour_rms * 1e9,
             "axial": max(r.axial_x_max, r.axial_y_max) * 1e9} for r in rows]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frequency", type=float, default=10.0)
    parser.add_argument("--diameter", type=float, default=800e-9)
    parser.add_argument("--turns", type=int, default=4)
    parser.add_argument("--line-duration", type=float, default=2.0)
    parser.add_argument("--profile", default="constant", choices=("constant", "smooth"),
                        help="speed profile of line and circle (smooth: no velocity step)")
    parser.add_argument("--raster", type=float, help="lines per second of a 20 x 20 um raster")
    parser.add_argument("--overscan", type=float, default=1e-6, help="raster overscan (m)")
    parser.add_argument("--turnaround", default="arc", choices=("arc", "smooth"),
                        help="raster turnarounds: arcs, or smooth curvature (ccc_paths.scan)")
    parser.add_argument("--raster-acceleration", type=float, default=10.0,
                        help="raster max_acceleration (m/s^2): smooth turnarounds peak at it")
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--gain", type=float, default=0.5)
    parser.add_argument("--contour-gain", type=float, default=0.0)
    parser.add_argument("--q-cutoff", type=float, default=150.0)
    parser.add_argument("--model-inverse", action="store_true")
    parser.add_argument("--pi", action="store_true", help="feedback without cross-coupling")
    parser.add_argument("--design", default=str(DESIGNED))
    parser.add_argument("--stage", type=Path)
    parser.add_argument("--shaping-frequency", type=float)
    parser.add_argument("--model-error", type=float, nargs=2, metavar=("GAIN", "RESONANCE"),
                        help="the learning model's plant_* times these (the stage is unchanged)")
    parser.add_argument("--true-position", action="store_true",
                        help="score the noise-free simulated position (the sensor's share)")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args(argv)
    dt = 1.0 / args.rate
    values = with_defaults(node_parameters(Path(args.design), "ccc_controller"))
    values["cross_coupling"] = not args.pi
    bound = convergence_bound(
        loops_from_parameters(values, dt), dt,
        LearningGains(args.gain, args.contour_gain, args.q_cutoff),
    )
    print(f"bound: x{bound.scale:.3f} at {bound.frequency_hz:.1f} Hz ({bound.stage})")
    with ProcessPoolExecutor(args.jobs) as pool:
        runs = list(pool.map(run_one, [args] * args.seeds, range(args.seeds)))
    trials = min(len(r) for r in runs)
    print("trial  max worst  max mean  rms worst  axial worst (nm)")
    for j in range(trials):
        maxes = [r[j]["max"] for r in runs]
        print(f"{j:5d} {max(maxes):10.2f} {np.mean(maxes):9.2f} "
              f"{max(r[j]['rms'] for r in runs):10.2f} {max(r[j]['axial'] for r in runs):11.2f}")
    summary = {k: v for k, v in vars(args).items() if k != "stage"}
    summary["per_trial_worst_max_nm"] = [max(r[j]["max"] for r in runs) for j in range(trials)]
    summary["per_trial_worst_rms_nm"] = [max(r[j]["rms"] for r in runs) for j in range(trials)]
    print(json.dumps(summary, default=str))
    return 0 if all(math.isfinite(x) for x in summary["per_trial_worst_max_nm"]) else 1


if __name__ == "__main__":
    sys.exit(main())
