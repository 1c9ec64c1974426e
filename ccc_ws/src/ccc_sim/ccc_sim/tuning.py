"""Batched closed-loop simulation and the gain search behind the shipped controller.yaml (ROS-free).

:func:`simulate_batch` runs B gain sets at once (one controller and one stage model, both
vectorised over the batch), which is what makes a search over thousands of gain sets take seconds.
``python -m ccc_sim.tuning`` searches PI gains (shared by ``pi`` and ``pi+ccc``, as the paper
compares them) and then the cross-coupling gain, scores each on both presets by the max true contour
error (the noise-free position, so the search does not chase sensor noise), and prints the best
parameter set as a ready ``controller.yaml`` section.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from typing import Any, Mapping, Optional, Sequence

import numpy as np
from numpy.typing import NDArray

from ccc_controller.law import CrossCouplingController, Gains
from ccc_controller.parameters import with_defaults
from ccc_controller.validation import config_and_gains_from_parameters
from ccc_paths.path import SCORED_LABELS
from ccc_paths.presets import PRESETS, PresetParams, build_preset
from ccc_paths.reference import NS_PER_S, reference_from_path, sample_times_ns
from ccc_sim.model import PiezoStage, StageParams, default_stage_yaml, nominal_gain_m_per_volt

GAIN_NAMES = ("kp", "ki", "kd")


@dataclass(frozen=True)
class BatchResult:
    """Per batch member: max and RMS contour error on the scored segments (m), measured and true."""

    max_contour: NDArray[np.float64]
    rms_contour: NDArray[np.float64]
    true_max_contour: NDArray[np.float64]
    true_rms_contour: NDArray[np.float64]


def simulate_batch(preset: str, base: Mapping[str, Any], gains: Gains, rate: float = 1000.0, seed: int = 0,
                   stage_params: Optional[StageParams] = None,
                   preset_params: PresetParams = PresetParams()) -> BatchResult:
    """Run B = len(gains.kp) closed loops of ``preset`` with the controller settings ``base`` and
    per-member gains; the loop is the offline experiment's (sample, compute, hold)."""
    batch = int(np.asarray(gains.kp).shape[0])
    path = build_preset(preset, preset_params)
    config, _ = config_and_gains_from_parameters(with_defaults(base), 1.0 / rate)
    law = CrossCouplingController(config, gains, batch=batch)
    stage = PiezoStage(stage_params or StageParams.from_yaml(default_stage_yaml()), rate, batch=batch, seed=seed)
    n = int(np.floor(path.duration * rate + 1e-9)) + 1
    ref = reference_from_path(path, sample_times_ns(0, rate, n))
    scored = np.isin(path.label_at(ref.t_ns / NS_PER_S), SCORED_LABELS)
    measured_scored = np.empty((int(scored.sum()), batch, 2))
    true_scored = np.empty_like(measured_scored)
    j = 0
    for k in range(n):
        if scored[k]:
            true_scored[j] = stage.true_position
        measured = stage.measure()
        if scored[k]:
            measured_scored[j] = measured
            j += 1
        out = law.step(ref.position[k], ref.velocity[k], ref.tangent[k], ref.curvature[k], measured)
        stage.step(out.command)

    def stats(points: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        d = path.distance(points.reshape(-1, 2), SCORED_LABELS).reshape(points.shape[:2])
        d = np.where(np.isfinite(d), d, np.inf)
        return d.max(axis=0), np.sqrt(np.mean(d ** 2, axis=0))

    return BatchResult(*stats(measured_scored), *stats(true_scored))


def gains_from_columns(kp: NDArray[np.float64], ki: NDArray[np.float64], kd: NDArray[np.float64]) -> Gains:
    """Equal gains on x and y per batch member ((B,) columns -> (B,2))."""
    return Gains(kp=np.repeat(kp[:, None], 2, 1), ki=np.repeat(ki[:, None], 2, 1), kd=np.repeat(kd[:, None], 2, 1))


def worst_over_presets(base: Mapping[str, Any], gains: Gains, rate: float, seed: int,
                       stage_params: StageParams) -> NDArray[np.float64]:
    """Score per member: the worse of the two presets' max true contour error (m)."""
    return np.max([simulate_batch(p, base, gains, rate, seed, stage_params).true_max_contour for p in PRESETS], axis=0)


def search(base: Mapping[str, Any], rate: float, seed: int, stage_params: StageParams, samples: int,
           rng: np.random.Generator) -> tuple[dict[str, float], dict[str, float]]:
    """Log-uniform random search: PI gains with cross-coupling off, then kd with those PI gains."""
    g0 = 1.0 / nominal_gain_m_per_volt(stage_params)  # V/m that move the stage by 1 m
    kp = g0 * 10 ** rng.uniform(-3, 0, samples)
    ki = g0 * 10 ** rng.uniform(0, 3, samples)
    pi_base = dict(base, cross_coupling=False)
    score = worst_over_presets(pi_base, gains_from_columns(kp, ki, np.zeros(samples)), rate, seed, stage_params)
    best = int(np.argmin(score))
    pi = {"kp": float(kp[best]), "ki": float(ki[best]), "score_nm": float(score[best] * 1e9)}
    kd = g0 * 10 ** rng.uniform(-3, 0.5, samples)
    ccc_base = dict(base, cross_coupling=True)
    score = worst_over_presets(ccc_base, gains_from_columns(np.full(samples, pi["kp"]), np.full(samples, pi["ki"]), kd),
                               rate, seed, stage_params)
    best = int(np.argmin(score))
    return pi, {"kd": float(kd[best]), "score_nm": float(score[best] * 1e9)}


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="ccc_tuning", description=__doc__.split("\n\n")[0])
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--samples", type=int, default=512, help="gain sets per stage of the search")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--feedforward", action="store_true",
                        help="static position + velocity feed-forward from the model's nominal gain")
    args = parser.parse_args(argv)
    stage_params = StageParams.from_yaml(default_stage_yaml())
    base: dict[str, Any] = {}
    if args.feedforward:
        g0 = 1.0 / nominal_gain_m_per_volt(stage_params)
        base.update(ff_position_gain_x=g0, ff_position_gain_y=g0)
    pi, ccc = search(base, args.rate, args.seed, stage_params, args.samples, np.random.default_rng(args.seed))
    print(f"PI alone: kp={pi['kp']:.4g} V/m ki={pi['ki']:.4g} V/(m s): worst max contour {pi['score_nm']:.2f} nm")
    print(f"PI + CCC: kd={ccc['kd']:.4g} V/m: worst max contour {ccc['score_nm']:.2f} nm")
    for axis in "xy":
        print(f"    kp_{axis}: {pi['kp']:.6g}\n    ki_{axis}: {pi['ki']:.6g}\n    kd_{axis}: {ccc['kd']:.6g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
