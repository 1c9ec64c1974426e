# SPDX-License-Identifier: Apache-2.0
"""
Issue #20's results through the nodes: learning per trial, worst over seeds, lockstep, composed.

Each configuration runs the real nodes (``ccc_bringup.demo``'s composed lockstep run: trajectory
publisher with ``repetitions``, controller with the designed parameters and the ``ilc_*`` ones,
stage driver with the noise-shaped DAC output, recorder) per seed; ``ccc_report`` scores each
trial of the bag (``Run.trials``). Prints and writes per trial the worst and mean max / RMS
contour error.

    python bench/learning_results.py --seeds 5 --out out/learning   # results.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import shutil
import sys
from typing import Any

import numpy as np

from ccc_bringup.demo import controller_file_values, run_all_composed, RunSettings
from ccc_common.config import config_file
from ccc_paths.scan import SCANS
from ccc_tools.report import load_run

DESIGNED = config_file("ccc_commission", "designed_controller.yaml")
CIRCLE_10 = {"diameter": 8e-7, "frequency": 10.0}
CIRCLE_50 = {"diameter": 8e-7, "frequency": 50.0}
#: the same circle with its speed ramped in and out (profile smooth): no velocity step at the
#: corner, which no feed-forward band-limited below the resonance can follow
SMOOTH_50 = {**CIRCLE_50, "profile": "smooth"}
SMOOTH_100 = {"diameter": 8e-7, "frequency": 100.0, "profile": "smooth"}
#: a 20 x 20 um raster at 20 lines/s (21 lines, 1 um apart, 400 um/s) with smooth turnarounds
#: peaking at 0.32 m/s^2 (a semicircle's v^2 / R) and S-curve lead-ins; 3 um overscan
RASTER_20 = {
    "raster_speed": 400e-6, "raster_turnaround": "smooth",
    "raster_max_acceleration": 0.32, "raster_overscan": 3e-6,
}
#: name -> (trajectory publisher values, controller values, trials); the path is line_circle
#: unless the name starts with one of SCANS. A learning model off the stage runs offline only
#: (`learning_study.py --model-error`): through the nodes the controller's stability check reads
#: the same plant_* and refuses the designed gains on a model 10 % off.
CONFIGURATIONS: dict[str, tuple[dict[str, Any], dict[str, Any], int]] = {
    "10 Hz, ILC 0.5": (CIRCLE_10, {"ilc_enabled": True, "ilc_gain": 0.5}, 10),
    "10 Hz, model inverse": (CIRCLE_10, {"model_inverse_feedforward": True}, 2),
    "50 Hz, model inverse": (CIRCLE_50, {"model_inverse_feedforward": True}, 2),
    "50 Hz, ILC 0.5 + model inverse": (
        CIRCLE_50, {"ilc_enabled": True, "ilc_gain": 0.5, "model_inverse_feedforward": True}, 12
    ),
    "10 Hz, CCILC 0.25 + 0.25": (
        CIRCLE_10, {"ilc_enabled": True, "ilc_gain": 0.25, "ilc_contour_gain": 0.25}, 10
    ),
    "50 Hz smooth, model inverse": (SMOOTH_50, {"model_inverse_feedforward": True}, 2),
    "50 Hz smooth, ILC 0.5 + model inverse": (
        SMOOTH_50, {"ilc_enabled": True, "ilc_gain": 0.5, "model_inverse_feedforward": True}, 10
    ),
    "50 Hz smooth, CCILC 0.25 + 0.25 + model inverse": (
        SMOOTH_50,
        {"ilc_enabled": True, "ilc_gain": 0.25, "ilc_contour_gain": 0.25,
         "model_inverse_feedforward": True},
        15,
    ),
    "100 Hz smooth, ILC 0.5 + model inverse, Q 250 Hz": (
        SMOOTH_100,
        {"ilc_enabled": True, "ilc_gain": 0.5, "model_inverse_feedforward": True,
         "ilc_q_cutoff": 250.0},
        10,
    ),
    "100 Hz smooth, CCILC 0.25 + 0.25 + model inverse, Q 250 Hz": (
        SMOOTH_100,
        {"ilc_enabled": True, "ilc_gain": 0.25, "ilc_contour_gain": 0.25,
         "model_inverse_feedforward": True, "ilc_q_cutoff": 250.0},
        10,
    ),
    "raster 20 lines/s smooth, ILC 0.5 + model inverse": (
        RASTER_20, {"ilc_enabled": True, "ilc_gain": 0.5, "model_inverse_feedforward": True}, 10
    ),
    "raster 20 lines/s smooth, CCILC 0.25 + 0.25 + model inverse": (
        RASTER_20,
        {"ilc_enabled": True, "ilc_gain": 0.25, "ilc_contour_gain": 0.25,
         "model_inverse_feedforward": True},
        10,
    ),
    "50 Hz, CCILC 0.25 + 0.25 + model inverse": (
        CIRCLE_50,
        {"ilc_enabled": True, "ilc_gain": 0.25, "ilc_contour_gain": 0.25,
         "model_inverse_feedforward": True},
        12,
    ),
}


def plot(rows: list[dict[str, Any]], target: Path) -> None:
    """Worst (solid) and mean (dashed) max contour error per trial, one line per configuration."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(11, 4))
    for row in rows:
        if len(row["max_worst_nm"]) < 3:
            continue
        name = row["configuration"]
        panel = axes[0] if name.startswith("10 Hz") else axes[1] if name.startswith("50") else None
        if panel is None:
            continue
        trials = np.arange(len(row["max_worst_nm"]))
        (line,) = panel.plot(trials, row["max_worst_nm"], "o-", label=row["configuration"])
        panel.plot(trials, row["max_mean_nm"], "--", color=line.get_color())
    for panel, title, goal in ((axes[0], "800 nm circle, 10 Hz", 5.0),
                               (axes[1], "800 nm circle, 50 Hz", 10.0)):
        panel.axhline(goal, color="k", lw=0.8, ls=":", label=f"goal {goal:g} nm")
        panel.set_title(f"{title}: worst (solid) / mean (dashed) of the seeds", fontsize=9)
        panel.set_xlabel("trial")
        panel.set_ylabel("max contour error (nm)")
        panel.set_ylim(bottom=0.0)
        panel.grid(True, alpha=0.3)
        panel.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(target, dpi=90)
    plt.close(figure)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--out", type=Path, default=Path("out/learning"))
    parser.add_argument("--only", help="run only configurations whose name contains this")
    parser.add_argument("--stage-model", type=Path, help="the stage the driver runs")
    parser.add_argument("--design", type=Path, default=Path(DESIGNED))
    parser.add_argument("--plot", type=Path, help="only draw the figure from OUT/results.json")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.plot:
        plot(json.loads((args.out / "results.json").read_text()), args.plot)
        return 0
    designed = controller_file_values(args.design)
    rows = []
    for name, (path_values, learning, trials) in CONFIGURATIONS.items():
        if args.only and args.only not in name:
            continue
        per_seed = []
        for seed in range(args.seeds):
            values = {
                "ccc_controller": {**designed, **learning},
                "trajectory_publisher": {**path_values, "repetitions": trials},
                "stage_driver": {"dac_noise_shaping": True},
            }
            settings = RunSettings(1000.0, seed, args.stage_model, values)
            preset = next((scan for scan in SCANS if name.startswith(scan)), "line_circle")
            (bag,) = run_all_composed(args.out / "bags", settings, (preset,), ("pi+ccc",), False)
            per_seed.append([(t.contour_max * 1e9, t.contour_rms * 1e9)
                             for t in load_run(bag).trials])
            shutil.rmtree(bag)
        maxes = np.array([[m for m, _ in seed] for seed in per_seed])
        rmss = np.array([[r for _, r in seed] for seed in per_seed])
        row = {
            "configuration": name,
            "max_worst_nm": maxes.max(axis=0).round(2).tolist(),
            "max_mean_nm": maxes.mean(axis=0).round(2).tolist(),
            "rms_worst_nm": rmss.max(axis=0).round(3).tolist(),
            "rms_mean_nm": rmss.mean(axis=0).round(3).tolist(),
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
        (args.out / "results.json").write_text(json.dumps(rows, indent=1))
    plot(rows, args.out / "convergence.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
