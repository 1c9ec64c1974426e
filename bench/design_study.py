# SPDX-License-Identifier: Apache-2.0
"""
Offline study of ccc_commission.design: which design elements reach issue #11's goals (ROS-free).

The closed loop is ccc_tools.offline_experiment's (sample, compute, hold; the same law, with
the design's notch and feed-forward, and the same stage model; one scalar run per seed), with one
element the controller does not have, a noise-shaped DAC output, optionally between the law and
the stage, and optionally the inverse hysteresis outside the law, started at the stage's own reset
state (``--hysteresis-outside``; SI units, per sample k):

    u   = law.step(P_k, dP_k, t_k, kappa_k, y_k).command      (design parameters, ccc_controller)
    u  += PI^-1[P_k + T_lag dP_k]                             (--hysteresis-outside only)
    u_q = Q(u + F(z) e),  e = u_q - (u + F(z) e)              noise-shaped DAC (--shaping):
                                                              u_q = u + NTF(z) e, NTF = 1 + F
    stage.step(u_q)

The noise transfer function has a zero pair on the resonance, poles at radius ``rho`` behind it:
``NTF(z) = (1 - 2 cos(w_r T) z^-1 + z^-2) / (1 - 2 rho cos(w_r T) z^-1 + rho^2 z^-2)``, so the
DAC's quantisation error is moved out of the resonance (where the flexure amplifies it Q = 17
times) to frequencies the loop or the flexure attenuate. The pre-quantised command lies on the
DAC grid, so the stage's own DAC passes it unchanged.

Run: ``python bench/design_study.py --help``; prints a Markdown table, worst and mean over seeds.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
import dataclasses
import json
import math
import sys
from typing import Any

import numpy as np

from ccc_commission.design import Design, design
from ccc_controller.law import CrossCouplingController
from ccc_controller.parameters import config_and_gains_from_parameters, with_defaults
from ccc_paths.presets import build_preset, PresetParams, PRESETS
from ccc_paths.reference import NS_PER_S, reference_from_path, sample_times_ns
from ccc_sim.model import dac_lsb_v, PiezoStage, StageParams
from ccc_stage_driver.noise_shaping import DacGrid, NoiseShapedQuantizer
from ccc_stage_driver.safety import GuardConfig
from ccc_tools.offline_experiment import RunRecord, sample_count, score

PATHS = {
    "paper": PresetParams(),
    "800nm_10Hz": PresetParams(diameter=800e-9, frequency=10.0),
    "10um_1Hz": PresetParams(diameter=10e-6, frequency=1.0),
}


@dataclasses.dataclass(frozen=True)
class Variant:
    """One configuration of the study."""

    rate_hz: float = 1000.0
    notch: bool = True
    position_ff: bool = True
    velocity_ff: bool = True
    hysteresis_ff: bool = True
    noise_shaping: bool = False
    shaping_radius: float = 0.7
    driver_shaper: bool = False  # the stage driver's NoiseShapedQuantizer, not ShapedQuantiser
    hysteresis_outside: bool = False
    dac_bits: int = 16
    axial_share: float = 0.5
    gain_margin_db: float = 6.0


class InversePI:
    """
    Inverse of the stage's ``y = w_0 u + sum_j w_j (F_{r_j}[u] - r_j)`` (V -> m), one axis, exact.

    Started at the stage's reset state ``z_j = r_j`` (``ccc_sim``: after a full 0..V..0 cycle),
    unlike ``ccc_controller.hysteresis`` (operators at rest at 0, no offset). With the states
    fixed, ``y(u)`` is piecewise linear and increasing: the segment holding the target is found
    walking over the breakpoints ``z_j -/+ r_j`` from the last input, then ``u`` by interpolation.
    """

    def __init__(self, thresholds: tuple[float, ...], weights: tuple[float, ...]) -> None:
        self.w0 = float(weights[0])
        self.r = [float(r) for r in thresholds[1:]]
        self.w = [float(w) for w in weights[1:]]
        self.z = list(self.r)
        self.u = 0.0

    def _output(self, u: float) -> float:
        total = self.w0 * u
        for z, r, w in zip(self.z, self.r, self.w):
            total += w * (min(max(z, u - r), u + r) - r)
        return total

    def __call__(self, target: float) -> float:
        u0 = self.u
        y0 = self._output(u0)
        breakpoints = [p for z, r in zip(self.z, self.r) for p in (z - r, z + r)]
        if target >= y0:
            points = sorted(p for p in breakpoints if p > u0)
        else:
            points = sorted((p for p in breakpoints if p < u0), reverse=True)
        for p in points:
            yp = self._output(p)
            if (yp - target) * (y0 - target) <= 0.0 and yp != y0:
                u = u0 + (target - y0) / (yp - y0) * (p - u0)
                break
            u0, y0 = p, yp
        else:  # past every breakpoint every play operator slides with u
            u = u0 + (target - y0) / (self.w0 + sum(self.w))
        self.z = [min(max(z, u - r), u + r) for z, r in zip(self.z, self.r)]
        self.u = u
        return u


class Biquad:
    """Direct form II transposed; per axis."""

    def __init__(self, b: tuple[float, float, float], a: tuple[float, float]) -> None:
        self.b, self.a = b, a
        self.s1 = np.zeros(2)
        self.s2 = np.zeros(2)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        b0, b1, b2 = self.b
        a1, a2 = self.a
        y = b0 * x + self.s1
        self.s1 = b1 * x - a1 * y + self.s2
        self.s2 = b2 * x - a2 * y
        return y


class ShapedQuantiser:
    """Error-feedback DAC quantiser with the notch-shaped NTF of the module docstring."""

    def __init__(self, stage: StageParams, rate_hz: float, frequency_hz: float, rho: float):
        self.lsb = dac_lsb_v(stage)
        self.low = stage.dac_min_v
        c = math.cos(2.0 * math.pi * frequency_hz / rate_hz)
        # F = NTF - 1 = ((B - A) / A), B = 1 - 2c z^-1 + z^-2, A = 1 - 2 rho c z^-1 + rho^2 z^-2
        self.filter = Biquad(
            (0.0, -2.0 * c + 2.0 * rho * c, 1.0 - rho * rho), (-2.0 * rho * c, rho * rho)
        )

    def __call__(self, u: np.ndarray) -> np.ndarray:
        f = self.filter.b[0] * 0.0 + self.filter.s1  # strictly causal: F's output from the past
        v = u + f
        code = np.rint((v - self.low) / self.lsb)
        quantised = self.low + code * self.lsb
        self.filter(quantised - v)
        return quantised


def design_for(variant: Variant, stage: StageParams) -> Design:
    """The design the variant runs (on the stage with the variant's DAC)."""
    return design(
        dataclasses.replace(stage, dac_bits=variant.dac_bits),
        variant.rate_hz,
        notch=variant.notch,
        axial_share=variant.axial_share,
        velocity_feedforward=variant.velocity_ff,
        hysteresis_feedforward=variant.hysteresis_ff and variant.position_ff,
        gain_margin_db=variant.gain_margin_db,
    )


def run_one(
    preset: str,
    path_name: str,
    controller: str,
    seed: int,
    variant: Variant,
    stage: StageParams,
    result: Design,
) -> dict[str, Any]:
    """One closed loop; the offline experiment's score (nm) plus the run's identity."""
    stage = dataclasses.replace(stage, dac_bits=variant.dac_bits)
    values = with_defaults(result.parameters())
    values["cross_coupling"] = controller == "pi+ccc"
    if not variant.position_ff:
        for axis in "xy":
            values[f"ff_position_gain_{axis}"] = 0.0
    inverse = None
    if variant.hysteresis_outside:
        values["hysteresis_feedforward"] = False
        for axis in "xy":  # the law holds the feedback part only: let it go negative
            values[f"u_min_{axis}"] = -2.0
            values[f"ff_position_gain_{axis}"] = 0.0
            values[f"ff_velocity_gain_{axis}"] = 0.0
        inverse = [
            InversePI(result.hysteresis_thresholds_v, result.hysteresis_weights_m_per_v)
            for _ in "xy"
        ]
        lag = result.ff_velocity_gain * result.model.gain_m_per_v
    rate = variant.rate_hz
    config, gains = config_and_gains_from_parameters(values, 1.0 / rate)
    law = CrossCouplingController(config, gains)
    plant = PiezoStage(stage, rate, batch=1, seed=seed)
    path = build_preset(preset, PATHS[path_name])
    n = sample_count(path, rate)
    ref = reference_from_path(
        path, sample_times_ns(round(path.segment_times[0] * NS_PER_S), rate, n)
    )
    shaper = (
        ShapedQuantiser(stage, rate, result.notch.frequency_hz or stage.resonance_hz,
                        variant.shaping_radius)
        if variant.noise_shaping
        else None
    )
    if variant.noise_shaping and variant.driver_shaper:
        grid = DacGrid.from_bits(stage.dac_bits, stage.dac_min_v, stage.dac_max_v)
        guard = GuardConfig()  # the driver's default output range: the shaper clips to it
        shaper = NoiseShapedQuantizer(
            grid.lsb_v, grid.low_v, grid.high_v,
            result.notch.frequency_hz or stage.resonance_hz, variant.shaping_radius, 1.0 / rate,
            output_min=guard.u_min, output_max=guard.u_max,
        )
    measured, true, command = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    contour = np.empty(n)
    for k in range(n):
        true[k] = plant.true_position[0]
        measured[k] = plant.measure()[0]
        out = law.step(
            ref.position[k], ref.velocity[k], ref.tangent[k], ref.curvature[k], measured[k]
        )
        u = np.array(out.command)
        if inverse is not None:
            target = ref.position[k] + lag * ref.velocity[k]
            u = np.clip(u + np.array([inverse[i](float(target[i])) for i in range(2)]), 0.0, 10.0)
        if shaper is not None:
            u = shaper(u)
        command[k] = u
        contour[k] = float(np.reshape(out.contour.signed, -1)[0])
        plant.step(u)
    record = RunRecord(
        preset, controller, rate, path, ref, path.label_at(ref.t_ns / NS_PER_S), measured, true,
        command, contour,
    )
    row = score(record)
    row.update(path=path_name, seed=seed, variant=dataclasses.asdict(variant))
    row["max_axial_error_nm"] = max(row["max_axial_error_x_nm"], row["max_axial_error_y_nm"])
    return row


def _job(args: tuple) -> dict[str, Any]:
    return run_one(*args)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--paths", nargs="+", default=["paper"], choices=sorted(PATHS))
    parser.add_argument("--no-notch", action="store_true")
    parser.add_argument("--no-hysteresis-ff", action="store_true")
    parser.add_argument("--no-velocity-ff", action="store_true")
    parser.add_argument("--no-position-ff", action="store_true")
    parser.add_argument("--shaping", action="store_true", help="noise-shaped DAC output")
    parser.add_argument(
        "--noise-shaping", action="store_true",
        help="noise-shaped DAC output by the stage driver's ccc_stage_driver.noise_shaping",
    )
    parser.add_argument(
        "--hysteresis-outside", action="store_true",
        help="inverse hysteresis started at the stage's reset state, outside the law",
    )
    parser.add_argument("--rho", type=float, default=0.7, help="NTF pole radius")
    parser.add_argument("--dac-bits", type=int, default=16)
    parser.add_argument("--axial-share", type=float, default=0.5)
    parser.add_argument("--gain-margin", type=float, default=6.0, help="dB, normal loop")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", help="write every run's row to this file")
    args = parser.parse_args(argv)
    variant = Variant(
        rate_hz=args.rate,
        notch=not args.no_notch,
        position_ff=not args.no_position_ff,
        velocity_ff=not args.no_velocity_ff,
        hysteresis_ff=not args.no_hysteresis_ff,
        noise_shaping=args.shaping or args.noise_shaping,
        driver_shaper=args.noise_shaping,
        shaping_radius=args.rho,
        hysteresis_outside=args.hysteresis_outside,
        dac_bits=args.dac_bits,
        axial_share=args.axial_share,
        gain_margin_db=args.gain_margin,
    )
    stage = StageParams.default()
    result = design_for(variant, stage)
    print("\n".join(result.notes))
    jobs = [
        (preset, path, controller, seed, variant, stage, result)
        for path in args.paths
        for preset in PRESETS
        for controller in ("pi", "pi+ccc")
        for seed in range(args.seeds)
    ]
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(_job, jobs))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as stream:
            json.dump(rows, stream, indent=1)
    print(f"variant: {dataclasses.asdict(variant)}")
    print(
        "| path | preset | controller | max contour worst / mean (nm) | RMS contour worst / mean "
        "| axial max worst / mean | true max worst / mean | true RMS worst / mean |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    keys = ("max_contour_error_nm", "rms_contour_error_nm", "max_axial_error_nm",
            "true_max_contour_error_nm", "true_rms_contour_error_nm")
    for path in args.paths:
        for preset in PRESETS:
            for controller in ("pi", "pi+ccc"):
                group = [
                    r for r in rows
                    if (r["path"], r["preset"], r["controller"]) == (path, preset, controller)
                ]
                cells = [
                    f"{max(r[k] for r in group):.2f} / {np.mean([r[k] for r in group]):.2f}"
                    for k in keys
                ]
                print(f"| {path} | {preset} | {controller} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
