# SPDX-License-Identifier: Apache-2.0
"""
Batched closed-loop simulation and the gain search behind the shipped controller.yaml (ROS-free).

:func:`simulate_batch` runs B gain sets at once (one controller and one stage model, both
vectorised over the batch), which is what makes a search over thousands of gain sets take seconds.
``python -m ccc_tools.tuning`` commissions the axial loops with a gain margin, then searches the
cross-coupling gains (see :func:`search`), scoring each gain set on both presets by the max true
contour error (the noise-free position, so the search does not chase sensor noise), and prints the
result as ready ``controller.yaml`` lines.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import sys
from typing import Any, Mapping, Optional, Sequence

import numpy as np
from numpy.typing import NDArray

from ccc_controller.law import CrossCouplingController, Gains
from ccc_controller.parameters import config_and_gains_from_parameters, with_defaults
from ccc_paths.path import SCORED_LABELS
from ccc_paths.presets import build_preset, PresetParams, PRESETS
from ccc_paths.reference import NS_PER_S, reference_from_path, sample_count, sample_times_ns
from ccc_sim.model import default_stage_yaml, nominal_gain_m_per_volt, PiezoStage, StageParams


@dataclass(frozen=True)
class BatchResult:
    """
    Per batch member.

    Max and RMS contour error on the scored segments (m), measured and true.
    """

    max_contour: NDArray[np.float64]
    rms_contour: NDArray[np.float64]
    true_max_contour: NDArray[np.float64]
    true_rms_contour: NDArray[np.float64]


def simulate_batch(
    preset: str,
    base: Mapping[str, Any],
    gains: Gains,
    rate: float = 1000.0,
    seed: int = 0,
    stage_params: Optional[StageParams] = None,
    preset_params: PresetParams = PresetParams(),
) -> BatchResult:
    """
    Run B = len(gains.kp) closed loops of ``preset``, one per member of ``gains``.

    Controller settings from ``base``, per-member gains; the loop is the offline experiment's
    (sample, compute, hold).
    """
    batch = int(np.asarray(gains.kp).shape[0])
    path = build_preset(preset, preset_params)
    config, _ = config_and_gains_from_parameters(with_defaults(base), 1.0 / rate)
    law = CrossCouplingController(config, gains, batch=batch)
    stage = PiezoStage(
        stage_params or StageParams.from_yaml(default_stage_yaml()), rate, batch=batch, seed=seed
    )
    n = sample_count(path.duration, rate)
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
        out = law.step(
            ref.position[k], ref.velocity[k], ref.tangent[k], ref.curvature[k], measured
        )
        stage.step(out.command)

    def stats(points: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        d = path.distance(points.reshape(-1, 2), SCORED_LABELS).reshape(points.shape[:2])
        d = np.where(np.isfinite(d), d, np.inf)
        return d.max(axis=0), np.sqrt(np.mean(d**2, axis=0))

    return BatchResult(*stats(measured_scored), *stats(true_scored))


def gains_from_columns(
    kp: NDArray[np.float64],
    ki: NDArray[np.float64],
    kd: NDArray[np.float64],
    kci: Optional[NDArray[np.float64]] = None,
) -> Gains:
    """Equal gains on x and y per batch member ((B,) columns -> (B,2))."""
    both = lambda column: np.repeat(np.asarray(column, float)[:, None], 2, 1)  # noqa: E731
    return Gains(
        kp=both(kp), ki=both(ki), kd=both(kd), kci=both(np.zeros_like(kp) if kci is None else kci)
    )


def worst_over_presets(
    base: Mapping[str, Any], gains: Gains, rate: float, seed: int, stage_params: StageParams
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per member: the worse of the two presets' max and RMS true contour error (m)."""
    results = [simulate_batch(p, base, gains, rate, seed, stage_params) for p in PRESETS]
    return (
        np.max([r.true_max_contour for r in results], axis=0),
        np.max([r.true_rms_contour for r in results], axis=0),
    )


def integral_stability_limit(
    base: Mapping[str, Any], rate: float, seed: int, stage_params: StageParams, g0: float
) -> float:
    """The smallest axial ki*g (1/s) at which the PI-alone loop diverges (contour error > 1 um)."""
    kig = np.arange(20.0, 400.0, 10.0)
    zeros = np.zeros_like(kig)
    worst, _ = worst_over_presets(
        dict(base, cross_coupling=False),
        gains_from_columns(zeros, kig * g0, zeros),
        rate,
        seed,
        stage_params,
    )
    unstable = np.nonzero(~(worst < 1e-6))[0]
    return float(kig[unstable[0]]) if len(unstable) else float(kig[-1])


def search(
    base: Mapping[str, Any],
    rate: float,
    seed: int,
    stage_params: StageParams,
    gain_margin: float = 6.0,
) -> dict[str, Any]:
    """
    The method behind controller.yaml.

    1. the axial loops are commissioned as a lab would, independently of the contour: integral
       action at 1/``gain_margin`` of its stability limit (6 -> 15.6 dB gain margin);
    2. with those axial gains fixed ("the same axial gains" of the paper's comparison) a grid over
       the proportional gain kp, the static cross-coupling gain kd (eq. 15) and the cross-coupling
       integral gain kci picks the lowest worst-case max true contour error over both presets.
    All gains are expressed as multiples of g0 = 1/(plant gain), i.e. as loop gains.
    """
    g0 = 1.0 / nominal_gain_m_per_volt(stage_params)
    limit = integral_stability_limit(base, rate, seed, stage_params, g0)
    kig = 5.0 * np.floor(limit / gain_margin / 5.0)
    grid = np.array(
        [
            (kp, kd, kci)
            for kp in (0.0, 0.01, 0.02)
            for kd in (0.0, 0.01, 0.03)
            for kci in (0.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0)
        ]
    )
    worst, rms = worst_over_presets(
        dict(base, cross_coupling=True),
        gains_from_columns(
            grid[:, 0] * g0, np.full(len(grid), kig * g0), grid[:, 1] * g0, grid[:, 2] * g0
        ),
        rate,
        seed,
        stage_params,
    )
    best = int(np.argmin(worst))
    pi_alone = int(np.nonzero((grid == 0.0).all(axis=1))[0][0])
    kp, kd, kci = grid[best] * g0
    return {
        "g0": g0,
        "ki_stability_limit": limit,
        "ki": kig * g0,
        "kp": kp,
        "kd": kd,
        "kci": kci,
        "pi_max_nm": worst[pi_alone] * 1e9,
        "pi_rms_nm": rms[pi_alone] * 1e9,
        "ccc_max_nm": worst[best] * 1e9,
        "ccc_rms_nm": rms[best] * 1e9,
    }


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="ccc_tuning", description=__doc__.split("\n\n")[0])
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--gain-margin",
        type=float,
        default=6.0,
        help="axial integral gain = stability limit / this (default 6, i.e. 15.6 dB)",
    )
    args = parser.parse_args(argv)
    stage_params = StageParams.from_yaml(default_stage_yaml())
    r = search({}, args.rate, args.seed, stage_params, args.gain_margin)
    g0 = r["g0"]
    print(
        f"axial integral stability limit ki*g = {r['ki_stability_limit']:.0f} 1/s; "
        f"axial ki*g = {r['ki'] / g0:.0f} 1/s"
    )
    print(
        f"PI alone : worst max contour {r['pi_max_nm']:.2f} nm, worst RMS {r['pi_rms_nm']:.2f} nm "
        "(true position)"
    )
    print(
        f"PI + CCC : worst max contour {r['ccc_max_nm']:.2f} nm, worst RMS {r['ccc_rms_nm']:.2f} "
        "nm "
        f"with kp*g={r['kp'] / g0:.3g}, kd*g={r['kd'] / g0:.3g}, kci*g={r['kci'] / g0:.3g} 1/s"
    )
    print("controller.yaml:")
    for name in ("kp", "ki", "kd", "kci"):
        for axis in "xy":
            print(f"    {name}_{axis}: {r[name]:.6g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
