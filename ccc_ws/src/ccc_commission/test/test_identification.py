# SPDX-License-Identifier: Apache-2.0
"""
Identification accuracy on the simulated stage (offline: ccc_sim.model run as the lockstep driver).

The estimator was developed on the shipped stage; the variants (resonance 250, 550 and 700 Hz,
damping 0.01 and 0.05, gain -20 % and +20 %, each with its own noise seed) were not tuned on.
Limits of issue #11: resonance 3 %, damping 20 %, static gain 3 %, loop width 10 %.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml

from ccc_commission.excitation import build_plan, ExcitationConfig
from ccc_commission.identification import (
    identify,
    run_offline,
    zoh_response,
)
from ccc_commission.report import errors, write_results
from ccc_commission.stage_model_io import write_stage_yaml
from ccc_sim.model import PiezoStage, StageParams

SHIPPED = StageParams.default()
VARIANTS = {
    "shipped": {},
    "resonance_250": {"resonance_hz": 250.0},
    "resonance_550": {"resonance_hz": 550.0},  # above the 500 Hz Nyquist limit: aliased
    "resonance_700": {"resonance_hz": 700.0},
    "damping_0.01": {"damping_ratio": 0.01},
    "damping_0.05": {"damping_ratio": 0.05},
    "gain_-20%": {"stroke_m": 0.8 * SHIPPED.stroke_m},
    "gain_+20%": {"stroke_m": 1.2 * SHIPPED.stroke_m},
}
LIMITS = {
    "resonance_hz": 0.03,
    "damping_ratio": 0.20,
    "static_gain_m_per_v": 0.03,
    "hysteresis_width_fraction": 0.10,
    # beyond the list, looser: they feed the design's loop gain and the twin
    "small_signal_gain_m_per_v": 0.03,
    "creep_per_decade": 0.05,
    "coupling_x_to_y": 0.10,
    "coupling_y_to_x": 0.10,
}
PLAN = build_plan()


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_identification_is_accurate_on_stage_variants(variant: str) -> None:
    params = dataclasses.replace(SHIPPED, **VARIANTS[variant])
    seed = list(VARIANTS).index(variant)
    identification = identify(PLAN, run_offline(PLAN, params, seed=seed))
    relative = errors(identification, params)
    report = ", ".join(f"{key} {100 * value:+.3f} %" for key, value in relative.items())
    for key, limit in LIMITS.items():
        assert abs(relative[key]) <= limit, f"{variant}: {key} off by more than {limit:.0%}: " \
            f"{report}"
    # the twin it writes is a valid ccc_sim stage with these numbers
    twin = identification.stage_params()
    assert abs(twin.resonance_hz / params.resonance_hz - 1.0) <= LIMITS["resonance_hz"], report
    assert identification.summary_dict()["min_coherence"] > 0.99, report


def test_the_zoh_model_matches_the_simulated_flexure_over_a_broad_band() -> None:
    """The sampled model of the fit is the simulator's own: one noise-free run, error < 1 %."""
    params = dataclasses.replace(SHIPPED, noise_rms=0.0, hysteresis_width_fraction=0.0,
                                 creep_per_decade=0.0, coupling_x_to_y=0.0,
                                 coupling_y_to_x=0.0, adc_bits=24, dac_bits=24)
    stage = PiezoStage(params, 1000.0)
    samples = 4000
    rng = np.random.default_rng(1)
    u = 5.0 + 0.02 * rng.standard_normal(samples)
    y = np.empty(samples)
    for k in range(samples):
        y[k] = stage.measure()[0, 0]
        stage.step([u[k], 5.0])
    # steady part: the response to the random input's last 2000 samples, by the model's own
    # impulse response against the measurement
    frequencies = np.fft.rfftfreq(2000, 1e-3)[1:]
    measured = np.fft.rfft(y[2000:] - y[2000:].mean())[1:]
    inputs = np.fft.rfft(u[2000:] - u[2000:].mean())[1:]
    model = 6.0e-6 * zoh_response(frequencies, 1000.0, 400.0, 0.03,
                                  1.0 / (2 * np.pi * params.amplifier_bandwidth_hz))
    # not periodic: compare where leakage is small against the line (a wide band below 300 Hz)
    band = (frequencies > 20.0) & (frequencies < 300.0)
    ratio = np.median(np.abs(measured[band] / inputs[band]) / np.abs(model[band]))
    assert abs(ratio - 1.0) < 0.01, f"model / measured magnitude {ratio:.4f}"


def test_the_plan_is_safe_and_periodic() -> None:
    config = PLAN.config
    steps = np.abs(np.diff(PLAN.commands, axis=0, prepend=0.0)).max()
    assert steps <= config.max_slew_v_per_s * config.dt + 1e-12, steps
    assert PLAN.commands[0].tolist() == [0.0, 0.0] and PLAN.commands[-1].tolist() == [0.0, 0.0]
    for axis in (0, 1):
        segment = PLAN.segment("multisine", axis)
        deviation = PLAN.commands[segment.start:segment.stop, axis] - config.bias_v
        assert np.abs(deviation).max() <= config.amplitude_v + 1e-12
        # the other axis holds the bias
        assert np.all(PLAN.commands[segment.start:segment.stop, 1 - axis] == config.bias_v)
    with pytest.raises(ValueError, match="amplifier input range"):
        ExcitationConfig(bias_v=9.99, amplitude_v=0.5)
    with pytest.raises(ValueError, match="max_slew_v_per_s"):
        ExcitationConfig(cycle_period_s=0.1)


def test_results_are_written_and_the_stage_yaml_loads(tmp_path) -> None:
    params = dataclasses.replace(SHIPPED, resonance_hz=330.0, damping_ratio=0.02)
    identification = identify(PLAN, run_offline(PLAN, params, seed=11))
    paths = write_results(identification, tmp_path, true_params=params)
    loaded = StageParams.from_yaml(paths["stage"])
    assert abs(loaded.resonance_hz / 330.0 - 1.0) < 0.03
    assert paths["bode"].stat().st_size > 20_000 and paths["hysteresis"].stat().st_size > 20_000
    text = paths["summary"].read_text()
    assert "| resonance (Hz) |" in text and "true" in text
    # the twin reproduces the record to 0.3 % of the ~30 um motion (noise of both runs included)
    twin = yaml.safe_load(paths["sidecar"].read_text())["twin_rms_error_m"]
    assert max(twin.values()) < 100e-9, twin
    with pytest.raises(ValueError, match="damping_ratio"):
        write_stage_yaml({**SHIPPED.to_dict(), "damping_ratio": 1.5}, tmp_path / "bad.yaml")
    assert not (tmp_path / "bad.yaml").exists()


def test_a_short_record_is_refused() -> None:
    positions = np.zeros((PLAN.commands.shape[0] - 10, 2))
    with pytest.raises(ValueError, match="cut short"):
        identify(PLAN, positions)
