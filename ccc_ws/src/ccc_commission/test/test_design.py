# SPDX-License-Identifier: Apache-2.0
"""
ccc_commission.design: margins checked independently, the parameter file, the feed-forward.

The margins are recomputed here without python-control: the stage's linear model (amplifier lag
and flexure) is sampled with a zero-order hold by a matrix exponential (scipy), the loop's
frequency response ``L = C N G z^-n`` is evaluated with numpy on a dense grid, and closed-loop
stability is the spectral radius of the sampled loop built state by state.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import yaml

from ccc_commission.design import Design, design, write_params_yaml
from ccc_controller.notch import notch_coefficients
from ccc_controller.parameters import (
    config_and_gains_from_parameters,
    TABLE,
    validate_controller_parameters,
    with_defaults,
)
from ccc_sim.model import nominal_gain_m_per_volt, PiezoStage, StageParams

SHIPPED = StageParams.default()
VARIANTS = {
    "shipped": {},
    "resonance_250": {"resonance_hz": 250.0},
    "resonance_550": {"resonance_hz": 550.0},
    "resonance_700": {"resonance_hz": 700.0},
    "damping_0.01": {"damping_ratio": 0.01},
    "damping_0.05": {"damping_ratio": 0.05},
    "gain_-20%": {"stroke_m": 0.8 * SHIPPED.stroke_m},
    "gain_+20%": {"stroke_m": 1.2 * SHIPPED.stroke_m},
}
GAIN_SCALES = (0.8, 1.0, 1.2)  # the shipped piezo's small-signal slopes relative to g
DELAYS = (0, 1)  # extra samples: lockstep / offline, and the driver's realtime mode


def sampled_plant(stage: StageParams, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    ``(Phi, Gamma, H)`` of ``u -> amplifier lag -> flexure -> position`` with the input held.

    States ``[a, x, x']``: ``a' = (g u - a) / tau``, ``x'' = w^2 (a - x) - 2 zeta w x'``.
    """
    w = 2.0 * math.pi * stage.resonance_hz
    tau = 1.0 / (2.0 * math.pi * stage.amplifier_bandwidth_hz)
    g = nominal_gain_m_per_volt(stage)
    a = np.array(
        [[-1.0 / tau, 0.0, 0.0], [0.0, 0.0, 1.0], [w * w, -w * w, -2.0 * stage.damping_ratio * w]]
    )
    b = np.array([g / tau, 0.0, 0.0])
    block = np.zeros((4, 4))
    block[:3, :3] = a
    block[:3, 3] = b
    exponential = scipy.linalg.expm(block * dt)
    return exponential[:3, :3], exponential[:3, 3], np.array([0.0, 1.0, 0.0])


def loop_response(
    stage: StageParams, result: Design, kp: float, ki: float, delay: int, f: np.ndarray
) -> np.ndarray:
    """``L(e^{j 2 pi f dt})`` for ``C(z) = kp + ki dt z / (z - 1)`` and the design's notch."""
    dt = 1.0 / result.rate_hz
    phi, gamma, h = sampled_plant(stage, dt)
    z = np.exp(2j * np.pi * f * dt)
    # H (zI - Phi)^-1 Gamma = sum_i (H V)_i (V^-1 Gamma)_i / (z - lambda_i), Phi = V Lambda V^-1
    poles, vectors = np.linalg.eig(phi)
    residues = (h @ vectors) * np.linalg.solve(vectors, gamma)
    plant = (residues[None, :] / (z[:, None] - poles[None, :])).sum(axis=1)
    controller = kp + ki * dt * z / (z - 1.0)
    b0, b1, b2, a1, a2 = notch_coefficients(
        result.notch.frequency_hz, result.notch.bandwidth_hz, result.notch.depth, dt
    )
    notch = (b0 + b1 / z + b2 / z**2) / (1.0 + a1 / z + a2 / z**2)
    return controller * notch * plant * z ** (-delay)


def margins(response: np.ndarray) -> tuple[float, float]:
    """Smallest gain margin (dB) at a -180 deg crossing, smallest phase margin (deg)."""
    phase = np.unwrap(np.angle(response))
    turns = np.floor((phase + np.pi) / (2.0 * np.pi))
    gain_margins = [
        -20.0 * np.log10(0.5 * (abs(response[i]) + abs(response[i + 1])))
        for i in np.nonzero(turns[:-1] != turns[1:])[0]
    ]
    if response[-1].real < 0.0:  # L is real at Nyquist
        gain_margins.append(-20.0 * np.log10(abs(response[-1])))
    above = np.abs(response) > 1.0
    phase_margins = [
        math.degrees((phase[i] + np.pi + np.pi) % (2.0 * np.pi) - np.pi)
        for i in np.nonzero(above[:-1] != above[1:])[0]
    ]
    return min(gain_margins, default=math.inf), min(phase_margins, default=math.inf)


def spectral_radius(
    stage: StageParams, result: Design, kp: float, ki: float, scale: float, delay: int
) -> float:
    """Spectral radius of the sampled closed loop (plant, integrator, notch, delay line)."""
    dt = 1.0 / result.rate_hz
    phi, gamma, h = sampled_plant(stage, dt)
    b0, b1, b2, a1, a2 = notch_coefficients(
        result.notch.frequency_hz, result.notch.bandwidth_hz, result.notch.depth, dt
    )
    size = 3 + 3 + delay

    def step(state: np.ndarray) -> np.ndarray:
        x, integral, s1, s2, line = state[:3], state[3], state[4], state[5], state[6:]
        error = -scale * (h @ x)
        integral = integral + dt * ki * error
        command = kp * error + integral
        out = b0 * command + s1
        s1, s2 = b1 * command - a1 * out + s2, b2 * command - a2 * out
        line = np.concatenate([[out], line])
        x = phi @ x + gamma * line[-1]
        return np.concatenate([x, [integral, s1, s2], line[:-1]])

    matrix = np.column_stack([step(column) for column in np.eye(size)])
    return float(np.max(np.abs(np.linalg.eigvals(matrix))))


@pytest.fixture(scope="module", params=sorted(VARIANTS))
def designed(request: pytest.FixtureRequest) -> tuple[str, StageParams, Design]:
    stage = dataclasses.replace(SHIPPED, **VARIANTS[request.param])
    return request.param, stage, design(stage, 1000.0)


def test_margins_of_both_loops_meet_the_stated_minimums(designed) -> None:
    name, stage, result = designed
    f = np.append(np.geomspace(0.01, 499.99, 30000), 500.0)
    for label, kp, ki, minimum_gm in (
        ("axial", result.kp, result.ki, result.gain_margin_db),
        ("normal", result.kp + result.kd, result.ki + result.kci, result.gain_margin_db),
    ):
        for delay in DELAYS:
            for scale in GAIN_SCALES:
                gm, pm = margins(scale * loop_response(stage, result, kp, ki, delay, f))
                assert gm >= minimum_gm - 0.05, (name, label, delay, scale, gm)
                assert pm >= result.phase_margin_deg - 0.05, (name, label, delay, scale, pm)
                assert spectral_radius(stage, result, kp, ki, scale, delay) < 1.0
    # the stated margins are the worst case, and the design uses them up (not a timid design)
    assert result.normal.gain_margin_db == pytest.approx(result.gain_margin_db, abs=0.5)
    assert result.axial.gain_margin_db >= result.gain_margin_db + 5.0
    assert result.ki * nominal_gain_m_per_volt(stage) > 50.0  # above the shipped 30 1/s


def test_the_notch_sits_on_the_resonance_or_its_alias(designed) -> None:
    _, stage, result = designed
    expected = stage.resonance_hz if stage.resonance_hz < 500.0 else 1000.0 - stage.resonance_hz
    assert result.notch.frequency_hz == pytest.approx(expected, rel=1e-9)
    assert 0.0 < result.notch.bandwidth_hz < 500.0


def test_without_the_notch_the_same_gains_are_unstable_on_the_shipped_stage() -> None:
    result = design(SHIPPED, 1000.0)
    bare = dataclasses.replace(result, notch=dataclasses.replace(result.notch, depth=0.999999))
    radius = spectral_radius(SHIPPED, bare, result.kp + result.kd, result.ki + result.kci, 1.0, 0)
    assert radius > 1.0
    # a design without a notch is limited by the resonance to a much lower integral gain
    plain = design(SHIPPED, 1000.0, notch=False)
    assert plain.ki + plain.kci < 0.5 * (result.ki + result.kci)


def test_parameter_file_round_trips_and_the_controller_accepts_it(tmp_path) -> None:
    result = design(SHIPPED, 1000.0)
    path = tmp_path / "designed.yaml"
    write_params_yaml(result, path)
    text = path.read_text()
    assert "gain" in text and "dB" in text and "deg" in text  # the margins are stated
    loaded = yaml.safe_load(text)["ccc_controller"]["ros__parameters"]
    assert loaded == result.parameters()
    known = {spec.name for spec in TABLE}
    assert set(loaded) <= known, sorted(set(loaded) - known)
    values = with_defaults(loaded)
    assert validate_controller_parameters(values, 1e-3) is None
    config, gains = config_and_gains_from_parameters(values, 1e-3)
    assert np.allclose(gains.ki, result.ki) and np.allclose(gains.kci, result.kci)
    assert config.hysteresis_feedforward
    assert np.allclose(config.notch_frequency, result.notch.frequency_hz)
    assert loaded["ff_position_gain_x"] == 0.0  # the inverse PI model replaces it
    pi_only = design(SHIPPED, 1000.0, hysteresis_feedforward=False).parameters()
    assert pi_only["ff_position_gain_x"] == pytest.approx(1.0 / 6e-6)


def test_the_shipped_design_file_is_the_design_of_the_shipped_stage() -> None:
    shipped = Path(__file__).resolve().parents[1] / "config" / "designed_controller.yaml"
    loaded = yaml.safe_load(shipped.read_text())["ccc_controller"]["ros__parameters"]
    expected = design(SHIPPED, 1000.0).parameters()
    assert set(loaded) == set(expected)
    for name, value in expected.items():
        assert loaded[name] == pytest.approx(value, rel=1e-9), name


def test_hysteresis_model_reproduces_the_stage_slopes() -> None:
    result = design(SHIPPED, 1000.0)
    weights = np.array(result.hysteresis_weights_m_per_v)
    g = nominal_gain_m_per_volt(SHIPPED)
    assert weights[0] == pytest.approx(0.8 * g)  # just after a reversal
    assert weights.sum() == pytest.approx(1.2 * g)  # every play operator sliding
    assert result.hysteresis_thresholds_v[0] == 0.0
    assert np.all(np.diff(result.hysteresis_thresholds_v) > 0.0)


def test_velocity_feedforward_removes_the_lag_of_the_open_loop() -> None:
    """Open loop on the linear stage (no hysteresis, creep, coupling or quantisation), 10 Hz."""
    stage = dataclasses.replace(
        SHIPPED,
        hysteresis_operators=0,
        hysteresis_width_fraction=0.0,
        creep_per_decade=0.0,
        coupling_x_to_y=0.0,
        coupling_y_to_x=0.0,
        dac_bits=32,
    )
    result = design(stage, 1000.0)
    t = np.arange(1000) / 1000.0
    reference = 20e-6 + 0.4e-6 * np.sin(2.0 * np.pi * 10.0 * t)
    velocity = 0.4e-6 * 2.0 * np.pi * 10.0 * np.cos(2.0 * np.pi * 10.0 * t)
    errors = []
    for kvel in (0.0, result.ff_velocity_gain):
        plant = PiezoStage(stage, 1000.0, seed=0)
        error = []
        for k in range(t.size - 1):
            u = result.ff_position_gain * reference[k] + kvel * velocity[k]
            plant.step(np.array([u, u]))
            if k > 300:
                error.append(abs(reference[k + 1] - plant.true_position[0, 0]))
        errors.append(max(error))
    assert errors[0] > 10e-9  # a 0.6 ms lag on 25 um/s
    assert errors[1] < 0.1 * errors[0]


def test_bad_input_is_refused_with_the_reason() -> None:
    with pytest.raises(ValueError, match="axial_share"):
        design(SHIPPED, 1000.0, axial_share=0.0)
    with pytest.raises(ValueError, match="crossover"):
        design(SHIPPED, 1000.0, crossover_hz=200.0)
    with pytest.raises(ValueError, match="rate_hz"):
        design(SHIPPED, -1.0)
    with pytest.raises(ValueError, match="Nyquist"):
        design(dataclasses.replace(SHIPPED, resonance_hz=995.0), 1000.0)
