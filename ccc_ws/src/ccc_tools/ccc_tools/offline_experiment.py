# SPDX-License-Identifier: Apache-2.0
"""
The paper's experiment offline: both presets through the controller core and the stage model.

No ROS graph: the same cores the nodes call, in one loop, with the timing of docs/architecture.md
(sample, compute, hold). ``python -m ccc_tools.offline_experiment`` prints one table row per run
(PI alone and PI + cross-coupling on ``line_circle`` and ``tangent_circle``); ``--json`` prints the
same as JSON; ``--out DIR`` writes one CSV per run with every control sample.

The gains come from the controller node's own parameter file
(``ccc_controller/config/controller.yaml``); ``pi`` is that file with ``cross_coupling: false``.
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass
import json
from pathlib import Path
import sys
from typing import Any, Mapping, Optional, Sequence

import numpy as np
from numpy.typing import NDArray

from ccc_common.config import config_file, node_parameters
from ccc_controller.law import CrossCouplingController
from ccc_controller.parameters import (
    config_and_gains_from_parameters,
    validate_controller_parameters,
    with_defaults,
)
from ccc_paths.path import ContourPath, SCORED_LABELS
from ccc_paths.presets import build_preset, PresetParams, PRESETS
from ccc_paths.reference import NS_PER_S, Reference, reference_from_path, sample_times_ns
from ccc_paths.reference import sample_count as samples_covering
from ccc_sim.model import default_stage_yaml, PiezoStage, StageParams
from ccc_tools.analysis import align_run, segment_metrics

CONTROLLERS = ("pi", "pi+ccc")


def controller_parameters(kind: str, params_file: Optional[Path] = None) -> dict[str, Any]:
    """The controller node's parameters for ``kind`` ('pi' or 'pi+ccc') from its parameter file."""
    if kind not in CONTROLLERS:
        raise ValueError(f"controller '{kind}' is unknown; use one of {', '.join(CONTROLLERS)}")
    path = params_file or config_file("ccc_controller", "controller.yaml")
    values = with_defaults(node_parameters(path, "ccc_controller"))
    values["cross_coupling"] = kind == "pi+ccc"
    reason = validate_controller_parameters(values)
    if reason:
        raise ValueError(f"{path}: {reason}")
    return values


def sample_count(path: ContourPath, rate: float) -> int:
    """Samples k = 0..N-1 at t_k = t0 + k / rate over the path (the last at or before its end)."""
    return samples_covering(path.duration, rate)


@dataclass(frozen=True)
class RunRecord:
    """Every control sample of one run (SI units)."""

    preset: str
    controller: str
    rate: float
    path: ContourPath
    reference: Reference
    labels: NDArray[np.str_]
    measured: NDArray[np.float64]
    true: NDArray[np.float64]
    command: NDArray[np.float64]
    contour_estimate: NDArray[np.float64]

    @property
    def t(self) -> NDArray[np.float64]:
        return (self.reference.t_ns - self.reference.t_ns[0]) / NS_PER_S


def run(
    preset: str,
    controller: str,
    rate: float = 1000.0,
    seed: int = 0,
    preset_params: PresetParams = PresetParams(),
    stage_params: Optional[StageParams] = None,
    controller_values: Optional[Mapping[str, Any]] = None,
) -> RunRecord:
    """One closed-loop run: y_k = measure(); u_k = law(ref(t_k), y_k); stage.step(u_k)."""
    path = build_preset(preset, preset_params)
    values = (
        dict(controller_values)
        if controller_values is not None
        else controller_parameters(controller)
    )
    config, gains = config_and_gains_from_parameters(values, 1.0 / rate)
    law = CrossCouplingController(config, gains)
    stage = PiezoStage(
        stage_params or StageParams.from_yaml(default_stage_yaml()), rate, batch=1, seed=seed
    )
    n = sample_count(path, rate)
    ref = reference_from_path(
        path, sample_times_ns(round(path.segment_times[0] * NS_PER_S), rate, n)
    )
    measured, true, command = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    contour = np.empty(n)
    for k in range(n):
        true[k] = np.reshape(stage.true_position, 2)
        measured[k] = np.reshape(stage.measure(), 2)
        out = law.step(
            ref.position[k], ref.velocity[k], ref.tangent[k], ref.curvature[k], measured[k]
        )
        command[k] = np.reshape(out.command, 2)
        contour[k] = float(np.reshape(out.contour.signed, -1)[0])
        stage.step(command[k])
    return RunRecord(
        preset,
        controller,
        rate,
        path,
        ref,
        path.label_at(ref.t_ns / NS_PER_S),
        measured,
        true,
        command,
        contour,
    )


def score(record: RunRecord) -> dict[str, Any]:
    """
    Max/RMS contour error and max axial errors on the scored segments, in nm.

    The same definition as ``ccc_report`` (:mod:`ccc_tools.analysis`): the contour error of a
    sample is its exact distance to the path segment the reference is on at its time, so a report
    recomputed from a recorded bag equals these figures.
    """
    result: dict[str, Any] = {
        "preset": record.preset,
        "controller": record.controller,
        "rate_hz": record.rate,
    }
    for prefix, positions in (("", record.measured), ("true_", record.true)):
        overall = segment_metrics(
            align_run(record.path, record.reference.t_ns, positions), SCORED_LABELS
        )[-1]
        result["samples_scored"] = overall.samples
        result[f"{prefix}max_contour_error_nm"] = overall.contour_max * 1e9
        result[f"{prefix}rms_contour_error_nm"] = overall.contour_rms * 1e9
        result[f"{prefix}max_axial_error_x_nm"] = overall.axial_x_max * 1e9
        result[f"{prefix}max_axial_error_y_nm"] = overall.axial_y_max * 1e9
    return result


CSV_COLUMNS = (
    "t",
    "segment",
    "ref_x",
    "ref_y",
    "meas_x",
    "meas_y",
    "true_x",
    "true_y",
    "u_x",
    "u_y",
)


def write_csv(record: RunRecord, directory: Path) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    target = directory / f"{record.preset}_{record.controller.replace('+', '_')}.csv"
    with target.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        for k in range(len(record.labels)):
            writer.writerow(
                [
                    f"{record.t[k]:.9f}",
                    record.labels[k],
                    *(
                        f"{v:.12e}"
                        for v in (
                            *record.reference.position[k],
                            *record.measured[k],
                            *record.true[k],
                            *record.command[k],
                        )
                    ),
                ]
            )
    return target


def format_table(rows: Sequence[Mapping[str, Any]]) -> str:
    header = (
        f"{'preset':<16}{'controller':<12}{'max contour':>13}{'rms contour':>13}"
        f"{'max e_x':>10}{'max e_y':>10}{'true max':>11}{'true rms':>10}"
    )
    units = f"{'':<28}{'(nm)':>13}{'(nm)':>13}{'(nm)':>10}{'(nm)':>10}{'(nm)':>11}{'(nm)':>10}"
    lines = [header, units, "-" * len(header)]
    for r in rows:
        lines.append(
            f"{r['preset']:<16}{r['controller']:<12}{r['max_contour_error_nm']:>13.2f}"
            f"{r['rms_contour_error_nm']:>13.2f}{r['max_axial_error_x_nm']:>10.2f}"
            f"{r['max_axial_error_y_nm']:>10.2f}{r['true_max_contour_error_nm']:>11.2f}"
            f"{r['true_rms_contour_error_nm']:>10.2f}"
        )
    return "\n".join(lines)


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="ccc_experiment", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--rate", type=float, default=1000.0, help="control rate (Hz), default 1000"
    )
    parser.add_argument(
        "--preset", choices=PRESETS, action="append", help="run only this preset (repeatable)"
    )
    parser.add_argument(
        "--controller", choices=CONTROLLERS, action="append", help="run only this controller"
    )
    parser.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default 0)")
    parser.add_argument(
        "--params", type=Path, help="controller parameter file (default: the shipped one)"
    )
    parser.add_argument(
        "--stage", type=Path, help="stage model YAML (default: ccc_sim's config/stage.yaml)"
    )
    parser.add_argument("--json", action="store_true", help="print the results as a JSON list")
    parser.add_argument("--out", type=Path, help="write one CSV per run into this folder")
    args = parser.parse_args(argv)
    if not 500.0 <= args.rate <= 20000.0:
        parser.error(f"--rate {args.rate} Hz is outside the model's validated range 500..20000 Hz")
    try:
        stage_params = StageParams.from_yaml(args.stage or default_stage_yaml())
        rows = []
        for preset in args.preset or PRESETS:
            for controller in args.controller or CONTROLLERS:
                record = run(
                    preset,
                    controller,
                    args.rate,
                    args.seed,
                    stage_params=stage_params,
                    controller_values=controller_parameters(controller, args.params),
                )
                rows.append(score(record))
                if args.out:
                    write_csv(record, args.out)
    except (ValueError, FileNotFoundError) as exc:
        print(f"ccc_experiment: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(rows, indent=2) if args.json else format_table(rows))
    if args.out and not args.json:
        print(f"\nCSV per run written to {args.out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
