# SPDX-License-Identifier: Apache-2.0
"""
The identification's outputs: stage YAML, sidecar YAML, Bode and loop PNGs, Markdown summary.

``write_results(identification, directory, true_params=None)`` writes:
- ``identified_stage.yaml``: the digital twin in ccc_sim's format (``StageParams.from_yaml``);
- ``identification.yaml``: per-axis numbers ccc_sim's format cannot hold (per-axis gains, the
  PI thresholds and weights for the controller's feed-forward, delay, coherence) and the
  controller's plant parameters (``plant_gain_x``, ``plant_resonance_x``, ``plant_damping_x``,
  ``plant_delay``, ``hysteresis_thresholds_x``, ``hysteresis_weights_x``);
- ``bode.png`` (measured FRF and fitted model: both direct terms, magnitude and phase, and the
  cross terms), ``hysteresis.png`` (the measured cycle, the twin and the PI fit), ``summary.md``
  (with how far the twin, run through the same plan, is from the record).
"""

from __future__ import annotations

import math
import os
import pathlib
from typing import Any

import numpy as np
import yaml

from ccc_commission.identification import (
    axis_model_response,
    creep_response,
    Identification,
    pi_prediction,
    quasi_static_prediction,
    run_offline,
)
from ccc_commission.stage_model_io import write_stage_yaml
from ccc_sim.model import (
    creep_time_constants_s,
    hysteresis_operators,
    nominal_gain_m_per_volt,
    StageParams,
)


def plant_parameters(identification: Identification) -> dict[str, Any]:
    """The controller's plant parameters and PI feed-forward, named as its parameter table."""
    values: dict[str, Any] = {}
    for index, name in enumerate("xy"):
        fit, quasi = identification.axes[index], identification.quasi_static[index]
        pi = identification.prandtl_ishlinskii[index]
        values[f"plant_gain_{name}"] = quasi.static_gain_m_per_v
        values[f"plant_resonance_{name}"] = fit.resonance_hz
        values[f"plant_damping_{name}"] = fit.damping
        values[f"hysteresis_thresholds_{name}"] = [float(v) for v in pi.thresholds_v]
        values[f"hysteresis_weights_{name}"] = [float(v) for v in pi.weights_m_per_v]
    values["plant_delay"] = identification.plant_delay_s
    return values


def true_values(params: StageParams) -> dict[str, float]:
    """What the identification estimates, from a known stage (for the comparison)."""
    operators = hysteresis_operators(params)
    return {
        "static_gain_m_per_v": nominal_gain_m_per_volt(params),
        "small_signal_gain_m_per_v": operators.reversible_gain_m_per_v * params.amplifier_gain,
        "resonance_hz": params.resonance_hz,
        "damping_ratio": params.damping_ratio,
        "delay_s": 1.0 / (2.0 * math.pi * params.amplifier_bandwidth_hz),
        "hysteresis_width_fraction": params.hysteresis_width_fraction,
        "creep_per_decade": params.creep_per_decade,
        "coupling_x_to_y": params.coupling_x_to_y,
        "coupling_y_to_x": params.coupling_y_to_x,
        "noise_rms_m": params.noise_rms,
    }


def relative_errors(summary: dict[str, Any], params: StageParams) -> dict[str, float]:
    """
    Relative error (identified / true - 1) of each estimate, worst axis, for the tests.

    ``summary``: ``Identification.summary_dict()`` (also the ``identification`` section of the
    written ``identification.yaml``).
    """
    truth = true_values(params)
    result = {}
    for key in ("static_gain_m_per_v", "small_signal_gain_m_per_v", "resonance_hz",
                "damping_ratio", "hysteresis_width_fraction", "creep_per_decade"):
        worst = max(
            (summary["axes"][axis][key] / truth[key] - 1.0 for axis in "xy"), key=abs
        )
        result[key] = float(worst)
    for key in ("coupling_x_to_y", "coupling_y_to_x"):
        result[key] = float(summary[key] / truth[key] - 1.0) if truth[key] else float(
            summary[key])
    return result


def errors(identification: Identification, params: StageParams) -> dict[str, float]:
    """:func:`relative_errors` of an ``Identification``."""
    return relative_errors(identification.summary_dict(), params)


def plot_bode(identification: Identification, path: pathlib.Path) -> None:
    """Measured FRF (dots) and the fitted model (lines): direct terms and cross terms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frf = identification.frf
    f = frf.frequencies_hz
    fs = identification.plan.config.sample_rate_hz
    taus = creep_time_constants_s(identification.template)
    figure, axes = plt.subplots(3, 2, figsize=(11, 9), sharex=True)
    for j, name in enumerate("xy"):
        fit = identification.axes[j]
        creep = creep_response(f, identification.quasi_static[j].creep_per_decade, taus)
        model = axis_model_response(fit, f, fs, creep)
        measured = frf.response[:, j, j]
        axes[0, j].loglog(f, np.abs(measured) * 1e6, ".", ms=3, label="measured")
        axes[0, j].loglog(f, np.abs(model) * 1e6, "-", label=(
            f"fit: {fit.resonance_hz:.1f} Hz, zeta {fit.damping:.4f}, "
            f"K {fit.gain_m_per_v * 1e6:.3f} um/V"))
        axes[0, j].set_title(f"{name} -> {name}")
        axes[0, j].set_ylabel("|H| (um/V)")
        axes[0, j].legend(fontsize=8)
        axes[1, j].semilogx(f, np.degrees(np.unwrap(np.angle(measured))), ".", ms=3)
        axes[1, j].semilogx(f, np.degrees(np.unwrap(np.angle(model))), "-")
        axes[1, j].set_ylabel("phase (deg)")
        other = 1 - j
        coupling = identification.coupling[j]
        cross = frf.response[:, other, j]
        axes[2, j].loglog(f, np.abs(cross) * 1e6, ".", ms=3, label="measured")
        axes[2, j].loglog(f, np.abs(coupling * model) * 1e6, "-",
                          label=f"coupling {coupling:.4f} x direct fit")
        axes[2, j].set_title(f"{name} -> {'yx'[j]} (cross term)")
        axes[2, j].set_ylabel("|H| (um/V)")
        axes[2, j].set_xlabel("frequency (Hz)")
        axes[2, j].legend(fontsize=8)
        for row in range(3):
            axes[row, j].grid(True, which="both", alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def plot_hysteresis(identification: Identification, path: pathlib.Path) -> None:
    """Each axis's slow cycle: measured position (flexure coordinate) against the command."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ccc_commission.identification import decouple

    plan = identification.plan
    q = decouple(identification.positions, identification.coupling)
    figure, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for j, name in enumerate("xy"):
        segment = plan.segment("cycle", j)
        window = slice(segment.start + 1, segment.stop)
        u = plan.commands[segment.start:segment.stop - 1, j]
        twin = quasi_static_prediction(plan, j, identification.quasi_static[j],
                                       identification.template)
        pi = pi_prediction(plan, j, identification.prandtl_ishlinskii[j],
                           identification.quasi_static[j].creep_per_decade,
                           identification.template)
        axes[j].plot(u, q[window, j] * 1e6, "-", lw=2.5, alpha=0.5, label="measured")
        axes[j].plot(u, twin[window] * 1e6, "--", lw=1,
                     label=f"twin (width {identification.quasi_static[j].width_fraction:.3f})")
        axes[j].plot(u, pi[window] * 1e6, ":", lw=1, label="PI fit (feed-forward)")
        axes[j].set_title(
            f"{name}: loop width {identification.loop_width[j]:.3f} of the span (last cycle)")
        axes[j].set_xlabel("command (V)")
        axes[j].set_ylabel("position (um)")
        axes[j].legend(fontsize=8)
        axes[j].grid(True, alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def twin_errors(identification: Identification, params: StageParams) -> dict[str, float]:
    """
    RMS difference (m) of the twin ``params`` run through the plan from the record, per segment.

    The twin's own sensor noise (another seed) is in it: ~1.2 nm of the difference is noise.
    """
    plan = identification.plan
    twin = run_offline(plan, params, seed=12345)
    difference = twin - identification.positions
    result = {}
    for kind in ("step", "multisine", "cycle"):
        rows = np.concatenate([
            np.arange(segment.start, segment.stop)
            for segment in plan.segments if segment.kind == kind
        ])
        result[kind] = float(np.sqrt(np.mean(difference[rows] ** 2)))
    return result


def summary_markdown(identification: Identification, params: StageParams,
                     true_params: StageParams | None = None,
                     twin: dict[str, float] | None = None) -> str:
    """The Markdown summary: identified values per axis, the twin, the true values if known."""
    summary = identification.summary_dict()
    truth = true_values(true_params) if true_params is not None else None
    rows = [
        ("static gain (um/V)", "static_gain_m_per_v", 1e6, "{:.4f}"),
        ("small-signal gain (um/V)", "small_signal_gain_m_per_v", 1e6, "{:.4f}"),
        ("resonance (Hz)", "resonance_hz", 1.0, "{:.2f}"),
        ("damping ratio", "damping_ratio", 1.0, "{:.4f}"),
        ("delay beyond the ZOH sample (us)", "delay_s", 1e6, "{:.1f}"),
        ("hysteresis width fraction (full 0..V cycle)", "hysteresis_width_fraction", 1.0,
         "{:.4f}"),
        ("creep per decade", "creep_per_decade", 1.0, "{:.5f}"),
    ]
    lines = [
        "# Stage identification",
        "",
        f"Plan: {identification.plan.duration_s:.1f} s at "
        f"{identification.plan.config.sample_rate_hz:.0f} Hz; multisine "
        f"{identification.plan.config.f_min_hz:g}-{identification.plan.config.f_max_hz:g} Hz, "
        f"peak {np.abs(identification.plan.multisine.samples).max() * 1e3:.1f} mV around "
        f"{identification.plan.config.bias_v:g} V; cycle "
        f"{identification.plan.config.cycle_low_v:g}..{identification.plan.config.cycle_high_v:g}"
        f" V. Lowest coherence of the direct terms: {summary['min_coherence']:.5f}.",
        "",
        "| quantity | x | y | " + ("true | " if truth else "") + "in the twin |",
        "| --- | --- | --- | " + ("--- | " if truth else "") + "--- |",
    ]
    in_twin = {
        "static_gain_m_per_v": nominal_gain_m_per_volt(params),
        "small_signal_gain_m_per_v": hysteresis_operators(params).reversible_gain_m_per_v
        * params.amplifier_gain,
        "resonance_hz": params.resonance_hz,
        "damping_ratio": params.damping_ratio,
        "delay_s": 1.0 / (2.0 * math.pi * params.amplifier_bandwidth_hz),
        "hysteresis_width_fraction": params.hysteresis_width_fraction,
        "creep_per_decade": params.creep_per_decade,
    }
    for label, key, scale, fmt in rows:
        cells = [fmt.format(summary["axes"][axis][key] * scale) for axis in "xy"]
        if truth:
            cells.append(fmt.format(truth[key] * scale))
        cells.append(fmt.format(in_twin[key] * scale))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    coupling = [f"{summary['coupling_x_to_y']:.5f}", f"{summary['coupling_y_to_x']:.5f}"]
    lines += [
        "",
        f"Coupling: x -> y {coupling[0]}, y -> x {coupling[1]}"
        + (f" (true {true_params.coupling_x_to_y:.5f}, {true_params.coupling_y_to_x:.5f})"
           if true_params is not None else "")
        + f". Sensor noise {summary['noise_rms_m'] * 1e9:.3f} nm rms per sample (incl. the "
        "ADC step).",
        f"Measured loop width of the last cycle: x {summary['axes']['x']['measured_loop_width_fraction']:.4f}, "  # noqa: E501
        f"y {summary['axes']['y']['measured_loop_width_fraction']:.4f} of the output span.",
        "Quasi-static fit rms error: "
        + ", ".join(f"{axis} {summary['axes'][axis]['quasi_static_rms_error_m'] * 1e9:.1f} nm"
                    for axis in "xy")
        + "; FRF fit relative error: "
        + ", ".join(f"{axis} {summary['axes'][axis]['frf_relative_error'] * 100:.2f} %"
                    for axis in "xy") + ".",
    ]
    if twin:
        lines.append(
            "The twin (`identified_stage.yaml` run through the same plan in ccc_sim) differs from "
            "the record by "
            + ", ".join(f"{kind} {value * 1e9:.1f} nm" for kind, value in twin.items())
            + " rms (its own sensor noise included)."
        )
    lines += [
        "",
        "Files: `identified_stage.yaml` (ccc_sim format), `identification.yaml` (per axis, the PI "
        "feed-forward and the controller's plant parameters), `bode.png`, `hysteresis.png`.",
    ]
    return "\n".join(lines) + "\n"


def write_results(
    identification: Identification,
    directory: str | os.PathLike[str],
    true_params: StageParams | None = None,
    plots: bool = True,
    twin_check: bool = True,
) -> dict[str, pathlib.Path]:
    """
    Write every output file into ``directory`` (created); their paths by name.

    ``twin_check``: run the written twin through the plan and state how far it is from the record.
    """
    out = pathlib.Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "stage": out / "identified_stage.yaml",
        "sidecar": out / "identification.yaml",
        "summary": out / "summary.md",
    }
    params = write_stage_yaml(
        identification.stage_params(),
        paths["stage"],
        header=(
            "Identified stage model (ccc_commission.identification), ccc_sim format.\n"
            "Both axes averaged; per-axis values in identification.yaml."
        ),
    )
    sidecar = {
        "identification": identification.summary_dict(),
        "controller_plant_parameters": plant_parameters(identification),
    }
    twin = twin_errors(identification, params) if twin_check else None
    if twin:
        sidecar["twin_rms_error_m"] = twin
    paths["sidecar"].write_text(yaml.safe_dump(sidecar, sort_keys=False), encoding="utf-8")
    paths["summary"].write_text(summary_markdown(identification, params, true_params, twin),
                                encoding="utf-8")
    if plots:
        paths["bode"] = out / "bode.png"
        paths["hysteresis"] = out / "hysteresis.png"
        plot_bode(identification, paths["bode"])
        plot_hysteresis(identification, paths["hysteresis"])
    return paths
