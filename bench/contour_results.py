# SPDX-License-Identifier: Apache-2.0
"""
Issue #11's results table through the nodes: worst and mean over seeds, lockstep, composed.

For each configuration (gains file, stage, driver options) and path, every seed runs the real nodes
(trajectory publisher, controller, stage driver, recorder: ``ccc_bringup.demo``'s composed lockstep
run) and ``ccc_report``'s analysis scores the bag: max and RMS contour error and max axial error of
the measured position over the scored segments.

    python bench/contour_results.py --seeds 10 --out out/results   # results.json, results.md
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import shutil
import sys
from typing import Any

import numpy as np

from ccc_bringup.demo import controller_file_values, run_all_composed, RunSettings, shaping_values
from ccc_common.config import config_file
from ccc_tools.report import load_run

DESIGNED = config_file("ccc_commission", "designed_controller.yaml")
#: (name, trajectory publisher values, presets): the issue's paths
PATHS = (
    ("paper (line_circle, tangent_circle)", {}, ("line_circle", "tangent_circle")),
    ("800 nm circle at 10 Hz", {"diameter": 8e-7, "frequency": 10.0}, ("line_circle",)),
    ("10 um circle at 1 Hz", {"diameter": 1e-5, "frequency": 1.0}, ("line_circle",)),
)


def configurations(
    noise_shaping: bool, design_file: Path, frequency_hz: float | None
) -> dict[str, dict[str, Any]]:
    designed = controller_file_values(design_file)
    driver = shaping_values(noise_shaping, frequency_hz)
    return {
        "shipped gains": {"ccc_controller": {}},
        "designed": {"ccc_controller": designed, "stage_driver": driver},
    }


def score(bag: Path) -> dict[str, float]:
    run = load_run(bag)
    overall = next(m for m in run.metrics if m.label == "all")
    return {
        "contour_max_nm": overall.contour_max * 1e9,
        "contour_rms_nm": overall.contour_rms * 1e9,
        "axial_max_nm": max(overall.axial_x_max, overall.axial_y_max) * 1e9,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--out", type=Path, default=Path("out/results"))
    parser.add_argument("--stage-model", type=Path, help="the stage the driver runs")
    parser.add_argument("--noise-shaping", action="store_true", help="designed: shaped DAC output")
    parser.add_argument("--only", help="run only configurations whose name contains this")
    parser.add_argument("--frequency", type=float, help="Hz the shaped DAC noise avoids")
    parser.add_argument(
        "--design", type=Path, default=Path(DESIGNED), help="the designed controller file"
    )
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    chosen = configurations(args.noise_shaping, args.design, args.frequency)
    for config, node_values in chosen.items():
        if args.only and args.only not in config:
            continue
        for path_name, path_values, presets in PATHS:
            for controller in ("pi", "pi+ccc"):
                results = []
                for seed in range(args.seeds):
                    values = {**node_values, "trajectory_publisher": path_values}
                    settings = RunSettings(1000.0, seed, args.stage_model, values)
                    folder = args.out / "bags"
                    bags = run_all_composed(folder, settings, presets, (controller,), False)
                    results += [score(bag) for bag in bags]
                    for bag in bags:
                        shutil.rmtree(bag)
                row = {"configuration": config, "path": path_name, "controller": controller}
                for key in results[0]:
                    values_nm = np.array([r[key] for r in results])
                    row[key] = {"worst": float(values_nm.max()), "mean": float(values_nm.mean())}
                rows.append(row)
                print(json.dumps(row), flush=True)
    (args.out / "results.json").write_text(json.dumps(rows, indent=1))
    lines = [
        "| configuration | path | controller | max contour (nm) worst / mean | RMS contour (nm) "
        "worst / mean | max axial (nm) worst / mean |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for row in rows:
        cells = [
            f"{row[k]['worst']:.2f} / {row[k]['mean']:.2f}"
            for k in ("contour_max_nm", "contour_rms_nm", "axial_max_nm")
        ]
        lines.append(
            f"| {row['configuration']} | {row['path']} | {row['controller']} | "
            + " | ".join(cells) + " |"
        )
    (args.out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
