# SPDX-License-Identifier: Apache-2.0
"""
Behaviour of the simulated piezo stage against its own specification (docs/stage_model.md).

Errors are in nm or as fractions, with the tolerance in each assertion.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np
import pytest
import scipy.linalg
import yaml

from ccc_common.amplifier import AMPLIFIER_INPUT_MAX_V, AMPLIFIER_INPUT_MIN_V
from ccc_sim.model import (
    coupling_matrix,
    dac_lsb_v,
    default_stage_yaml,
    flexure_discretisation,
    hysteresis_operators,
    input_for_position,
    measurement_lsb_m,
    nominal_gain_m_per_volt,
    PiezoStage,
    stage_output,
    stage_true_position,
    stage_update,
    StageParams,
    StageState,
)

NM = 1e-9
UM = 1e-6


@pytest.fixture(scope="module")
def params() -> StageParams:
    return StageParams.default()


def drive(stage: PiezoStage, commands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Step through ``commands`` (T, 2) or (T, B, 2).

    Return true positions and amplifier voltages.
    """
    positions, voltages = [], []
    for command in commands:
        stage.step(command)
        positions.append(stage.true_position)
        voltages.append(stage.amplifier_voltage)
    return np.array(positions), np.array(voltages)


def ramp(start: float, stop: float, samples: int) -> np.ndarray:
    """Build x-axis commands rising linearly, shape (samples, 2), y at 0 V."""
    commands = np.zeros((samples, 2))
    commands[:, 0] = np.linspace(start, stop, samples)
    return commands


def hold(u: tuple[float, float], samples: int) -> np.ndarray:
    return np.tile(np.asarray(u, dtype=float), (samples, 1))


def damped_mode(signal: np.ndarray, rate_hz: float) -> tuple[float, float]:
    """
    Frequency (Hz, folded into 0..rate/2) and decay rate (1/s) of a step response's ringing mode.

    Linear prediction of order 3 with a constant (the ringing pole pair plus one real pole for the
    fastest creep lag): x[k+1] = a1 x[k] + a2 x[k-1] + a3 x[k-2] + c; the complex root of
    z^3 - a1 z^2 - a2 z - a3 is the sampled flexure pole exp((-zeta w + i w_d) / rate).
    """
    design = np.column_stack([signal[2:-1], signal[1:-2], signal[:-3], np.ones(signal.size - 3)])
    coefficients, *_ = np.linalg.lstsq(design, signal[3:], rcond=None)
    poles = np.roots(np.concatenate([[1.0], -coefficients[:3]]))
    pole = poles[np.argmax(poles.imag)]
    return abs(np.angle(pole)) * rate_hz / (2.0 * math.pi), -math.log(abs(pole)) * rate_hz


# ----------------------------------------------------------------------------- piezo / amplifier


def test_nominal_gain_and_static_inverse(params: StageParams) -> None:
    assert nominal_gain_m_per_volt(params) == pytest.approx(6e-6, rel=1e-12)
    position = np.array([[20 * UM, 10 * UM], [1 * UM, 45 * UM]])
    u = input_for_position(params, position)
    np.testing.assert_allclose(
        u * nominal_gain_m_per_volt(params) @ coupling_matrix(params),
        position,
        rtol=0,
        atol=1e-6 * NM,
    )
    with pytest.raises(ValueError, match="non-finite"):
        input_for_position(params, [np.nan, 0.0])
    with pytest.raises(ValueError, match="shape"):
        input_for_position(params, [1e-6, 2e-6, 3e-6])


def test_hysteresis_calibration_equations(params: StageParams) -> None:
    operators = hysteresis_operators(params)
    r = operators.thresholds_v
    span = params.stroke_voltage_v
    stroke = operators.reversible_gain_m_per_v * span + operators.play_weight_m_per_v * np.sum(
        span - 2 * r
    )
    width = operators.play_weight_m_per_v * np.sum(np.minimum(2 * r, span - 2 * r))
    assert stroke == pytest.approx(params.stroke_m, rel=1e-12)
    assert width == pytest.approx(params.hysteresis_width_fraction * params.stroke_m, rel=1e-12)
    assert operators.reversible_gain_m_per_v > 0


def test_static_gain_slow_ramp_to_1000_v(params: StageParams) -> None:
    """
    Ramp to 10 V input (1000 V) in 0.2 s, hold 50 ms.

    60 um before creep (0.5 %), ~60 um with (5 %).
    """
    commands = np.concatenate([ramp(0.0, 10.0, 200), hold((10.0, 0.0), 50)])
    no_creep = PiezoStage(dataclasses.replace(params, creep_per_decade=0.0), 1000.0)
    positions, voltages = drive(no_creep, commands)
    assert voltages[-1, 0, 0] == pytest.approx(1000.0, abs=0.05)
    assert abs(positions[-1, 0, 0] - 60 * UM) < 0.005 * 60 * UM
    with_creep, _ = drive(PiezoStage(params, 1000.0), commands)
    assert abs(with_creep[-1, 0, 0] - 60 * UM) < 0.05 * 60 * UM
    # creep only adds: by 0.25 s after the start about 1.5 decades of 1.5 % (lags 0.01 s and 0.1 s)
    assert 0.01 < with_creep[-1, 0, 0] / positions[-1, 0, 0] - 1.0 < 0.04


def test_hysteresis_loop_width_of_full_cycle(params: StageParams) -> None:
    """
    0..1000..0 V in 2 s (creep off.

    The rate-independent element): width at 500 V = 12 % of stroke (5 %).
    """
    stage = PiezoStage(dataclasses.replace(params, creep_per_decade=0.0), 1000.0)
    positions, voltages = drive(
        stage, np.concatenate([ramp(0.0, 10.0, 1000), ramp(10.0, 0.0, 1000)])
    )
    x, v = positions[:, 0, 0], voltages[:, 0, 0]
    top = int(np.argmax(v))
    ascending = np.interp(500.0, v[: top + 1], x[: top + 1])
    descending = np.interp(500.0, v[top:][::-1], x[top:][::-1])
    width = (descending - ascending) / params.stroke_m
    assert abs(width - params.hysteresis_width_fraction) < 0.05 * params.hysteresis_width_fraction
    # the loop closes: back at 0 V the stack is back at 0 m (residual ringing of the DAC staircase)
    assert abs(x[-1]) < 0.1 * UM
    # without hysteresis the same cycle has no loop
    linear = PiezoStage(
        dataclasses.replace(params, creep_per_decade=0.0, hysteresis_width_fraction=0.0), 1000.0
    )
    positions, voltages = drive(
        linear, np.concatenate([ramp(0.0, 10.0, 1000), ramp(10.0, 0.0, 1000)])
    )
    x, v = positions[:, 0, 0], voltages[:, 0, 0]
    gap = np.interp(500.0, v[top:][::-1], x[top:][::-1]) - np.interp(
        500.0, v[: top + 1], x[: top + 1]
    )
    assert abs(gap) < 0.002 * params.stroke_m


def test_reversal_gain_is_the_reversible_part(params: StageParams) -> None:
    """After a reversal the small-signal gain is w0 (play operators rest for 2 r_1 of travel)."""
    no_creep = dataclasses.replace(params, creep_per_decade=0.0)
    stage = PiezoStage(no_creep, 1000.0)
    drive(stage, np.concatenate([ramp(0.0, 5.0, 500), hold((5.0, 0.0), 100)]))
    top = stage.true_position[0, 0]
    drive(stage, np.concatenate([ramp(5.0, 4.9, 50), hold((4.9, 0.0), 100)]))
    slope = (top - stage.true_position[0, 0]) / (0.1 * params.amplifier_gain)
    assert slope == pytest.approx(hysteresis_operators(params).reversible_gain_m_per_v, rel=0.01)


def test_creep_per_decade_from_a_step(params: StageParams) -> None:
    """5 V step: (x(10 s) - x(0.1 s)) / (2 decades * x(0.1 s)) = 1.5 % per decade (25 %)."""
    stage = PiezoStage(params, 1000.0)
    positions, _ = drive(stage, hold((5.0, 0.0), 10_000))
    at_100ms, at_10s = positions[99, 0, 0], positions[-1, 0, 0]
    per_decade = (at_10s - at_100ms) / (2.0 * at_100ms)
    assert abs(per_decade - params.creep_per_decade) < 0.25 * params.creep_per_decade
    no_creep = PiezoStage(dataclasses.replace(params, creep_per_decade=0.0), 1000.0)
    positions, _ = drive(no_creep, hold((5.0, 0.0), 1000))
    assert abs(positions[-1, 0, 0] - positions[499, 0, 0]) < 0.01 * NM  # rings down, then no drift


def test_amplifier_output_limits_and_slew_rate(params: StageParams) -> None:
    rng = np.random.default_rng(5)
    stage = PiezoStage(params, 1000.0, batch=16)
    _, voltages = drive(stage, rng.uniform(-30.0, 30.0, size=(300, 16, 2)))
    assert voltages.min() >= params.amplifier_output_min_v
    assert voltages.max() <= params.amplifier_output_max_v
    stage.reset()
    _, voltages = drive(stage, hold((30.0, -30.0), 30))
    assert voltages[-1, 0, 0] == pytest.approx(100.0 * (10.0 - dac_lsb_v(params)), abs=1e-6)
    assert voltages[-1, 0, 1] == pytest.approx(params.amplifier_output_min_v, abs=1e-9)
    # 0 -> 1000 V is slew limited at 1e5 V/s: 100 V per 1 ms sample, 10 ms in all
    rising = np.diff(np.concatenate([[0.0], voltages[:12, 0, 0]]))
    assert rising.max() <= params.amplifier_slew_rate_v_per_s * 1e-3 * (1 + 1e-12)
    assert rising[:9].min() >= 0.99 * params.amplifier_slew_rate_v_per_s * 1e-3


def test_dac_quantisation(params: StageParams) -> None:
    lsb = dac_lsb_v(params)
    base = 1.234567
    code_centre = round(base / lsb) * lsb  # the DAC rounds: +/-0.4 LSB stays in this code
    runs = []
    for u in (code_centre - 0.4 * lsb, code_centre + 0.4 * lsb, code_centre + lsb):
        positions, voltages = drive(PiezoStage(params, 1000.0), hold((u, u), 20))
        runs.append((positions, voltages))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    expected = params.amplifier_gain * round(code_centre / lsb) * lsb
    assert runs[0][1][-1, 0, 0] == pytest.approx(expected, abs=1e-9)
    assert runs[2][1][-1, 0, 0] - runs[0][1][-1, 0, 0] == pytest.approx(
        params.amplifier_gain * lsb, abs=1e-9
    )


def test_cross_coupling_ratio(params: StageParams) -> None:
    asymmetric = dataclasses.replace(params, coupling_x_to_y=0.01, coupling_y_to_x=-0.02)
    stage = PiezoStage(asymmetric, 1000.0)
    drive(stage, hold((3.0, 0.0), 200))
    x, y = stage.true_position[0]
    assert y / x == pytest.approx(0.01, rel=1e-9)
    stage.reset()
    drive(stage, hold((0.0, 3.0), 200))
    x, y = stage.true_position[0]
    assert x / y == pytest.approx(-0.02, rel=1e-9)


# ----------------------------------------------------------------------------- flexure


@pytest.mark.parametrize("rate_hz", [500.0, 1000.0, 20_000.0])
def test_resonance_from_small_step(params: StageParams, rate_hz: float) -> None:
    """
    0.05 V step (5 V, no slewing).

    Ringing at 400 Hz (2 %), decaying at zeta*omega (5 %), gone by 70 ms.
    """
    stage = PiezoStage(params, rate_hz)
    positions, _ = drive(stage, hold((0.05, 0.0), int(0.08 * rate_hz)))
    x = positions[:, 0, 0]
    settled = int(0.004 * rate_hz)
    apparent_hz, decay_per_s = damped_mode(x[settled:], rate_hz)
    # sampled at 500 Hz the 400 Hz ringing aliases to 100 Hz: the nearest alias of the true
    # frequency
    candidates = [k * rate_hz + sign * apparent_hz for k in range(3) for sign in (-1, 1)]
    nearest = min(candidates, key=lambda f: abs(f - params.resonance_hz))
    assert abs(nearest - params.resonance_hz) < 0.02 * params.resonance_hz
    expected_decay = params.damping_ratio * 2 * math.pi * params.resonance_hz
    assert abs(decay_per_s - expected_decay) < 0.05 * expected_decay
    ringing = np.abs(x - x[-1])
    tail = int(0.01 * rate_hz)
    assert ringing[-tail:].max() < 0.05 * ringing[:tail].max()


def test_flexure_discretisation_is_the_matrix_exponential(params: StageParams) -> None:
    omega = 2 * math.pi * params.resonance_hz
    tau = 1 / (2 * math.pi * params.amplifier_bandwidth_hz)
    a = np.array([[0.0, 1.0], [-(omega**2), -2 * params.damping_ratio * omega]])
    b = np.array([0.0, omega**2])
    for h in (5e-5, 2e-4, 2e-3):
        augmented = np.zeros((4, 4))  # x, x', constant input, exp(-t/tau) input
        augmented[:2, :2] = a
        augmented[:2, 2] = augmented[:2, 3] = b
        augmented[3, 3] = -1 / tau
        exact = scipy.linalg.expm(augmented * h)
        ramp_aug = np.zeros((4, 4))  # x, x', ramp input r = t/h, its constant slope
        ramp_aug[:2, :2] = a
        ramp_aug[:2, 2] = b
        ramp_aug[2, 3] = 1 / h
        exact_ramp = scipy.linalg.expm(ramp_aug * h)
        disc = flexure_discretisation(params, h)
        np.testing.assert_allclose(
            disc.phi, exact[:2, :2], rtol=1e-10, atol=1e-12 * np.abs(exact[:2, :2]).max()
        )
        np.testing.assert_allclose(disc.g_hold, exact[:2, 2], rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(disc.g_exp, exact[:2, 2] - exact[:2, 3], rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(disc.g_ramp, exact_ramp[:2, 3], rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("rate_hz", [500.0, 1000.0])
def test_small_signal_response_independent_of_substeps(
    params: StageParams, rate_hz: float
) -> None:
    """
    Without slewing or a play operator engaging, the sub-step solution is exact.

    1 vs 200 sub-steps.
    """
    commands = np.concatenate([hold((0.02, 0.03), 10), hold((0.05, 0.01), 20)])
    coarse = PiezoStage(dataclasses.replace(params, internal_rate_hz=1.0), rate_hz)
    fine = PiezoStage(dataclasses.replace(params, internal_rate_hz=200.0 * rate_hz), rate_hz)
    assert coarse.substeps == 1 and fine.substeps == 200
    coarse_x, _ = drive(coarse, commands)
    fine_x, _ = drive(fine, commands)
    assert np.abs(coarse_x - fine_x).max() < 1e-6 * NM


def test_large_signal_accuracy_of_default_substeps(params: StageParams) -> None:
    """
    5 V step (slewing, play operators engaging) at 1 kHz.

    Default sub-steps vs 400 kHz within 0.5 % of the move.
    """
    commands = hold((5.0, 2.0), 60)
    default_x, _ = drive(PiezoStage(params, 1000.0), commands)
    reference_x, _ = drive(
        PiezoStage(dataclasses.replace(params, internal_rate_hz=4e5), 1000.0), commands
    )
    assert np.abs(default_x - reference_x).max() < 0.005 * np.abs(reference_x[-1]).max()


# ----------------------------------------------------------------------------- sensor / ADC


@pytest.fixture(scope="module")
def stationary_readings(params: StageParams) -> tuple[np.ndarray, np.ndarray]:
    """20 000 readings of a stage parked near 20 um (not stepped while reading)."""
    stage = PiezoStage(params, 1000.0, seed=11)
    drive(stage, np.concatenate([np.linspace((0.0, 0.0), (4.0, 4.0), 200), hold((4.0, 4.0), 100)]))
    readings = np.array([stage.measure()[0] for _ in range(20_000)])
    return readings, stage.true_position[0]


def test_sensor_noise_rms(
    params: StageParams, stationary_readings: tuple[np.ndarray, np.ndarray]
) -> None:
    readings, true_position = stationary_readings
    expected = math.hypot(params.noise_rms, measurement_lsb_m(params) / math.sqrt(12.0))
    for axis in range(2):
        assert abs(readings[:, axis].std() - expected) < 0.1 * expected
        assert abs(readings[:, axis].mean() - true_position[axis]) < 0.05 * NM


def test_adc_lsb_visible(
    params: StageParams, stationary_readings: tuple[np.ndarray, np.ndarray]
) -> None:
    readings, _ = stationary_readings
    lsb = measurement_lsb_m(params)
    assert lsb == pytest.approx(1.52588e-9, rel=1e-5)
    counts = (readings - params.adc_min_v / params.sensor_gain_v_per_m) / lsb
    np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-6)
    assert np.unique(readings[:, 0]).size >= 4  # the noise spans several codes


def test_sensor_clips_at_0_and_50_um(params: StageParams) -> None:
    stage = PiezoStage(params, 1000.0)
    drive(stage, np.concatenate([ramp(0.0, 10.0, 100), hold((10.0, 0.0), 50)]))
    assert stage.true_position[0, 0] > 55 * UM
    top = (
        params.adc_min_v
        + (2.0**params.adc_bits - 1) * (params.adc_max_v - params.adc_min_v) / 2.0**params.adc_bits
    ) / params.sensor_gain_v_per_m
    readings = np.array([stage.measure()[0, 0] for _ in range(200)])
    assert np.all(readings == readings[0])  # the noise cannot pull a clipped reading off the end
    assert readings[0] == pytest.approx(top, rel=1e-12)
    assert abs(top - 50 * UM) < 2 * NM
    stage.reset()
    drive(stage, hold((-2.0, -2.0), 50))
    assert stage.true_position[0, 0] < -10 * UM
    readings = np.array([stage.measure()[0] for _ in range(200)])
    assert np.all(readings == 0.0)


def test_measure_draws_one_standard_normal_per_call(params: StageParams) -> None:
    stage = PiezoStage(params, 1000.0, batch=3, seed=42)
    drive(stage, hold((4.0, 4.0), 100))
    rng = np.random.Generator(np.random.PCG64(42))
    for _ in range(5):
        expected = stage_output(
            stage.state, rng.standard_normal((3, 2)) * params.noise_rms, params
        )
        np.testing.assert_array_equal(stage.measure(), expected)


# ---------------------------------------------------------------------- reproducibility / batching


def closed_loop_run(stage: PiezoStage, samples: int = 300) -> np.ndarray:
    """
    A simple integral loop to 20 um.

    Readings feed back into the commands, so any noise difference shows.
    """
    readings = []
    u = np.zeros((stage.batch, 2))
    for _ in range(samples):
        y = stage.measure()
        readings.append(y)
        u = u + 0.02 * (20 * UM - y) / nominal_gain_m_per_volt(stage.params)
        stage.step(u)
    return np.array(readings)


def test_same_seed_bit_identical_different_seed_differs(params: StageParams) -> None:
    first = closed_loop_run(PiezoStage(params, 1000.0, seed=7))
    second = closed_loop_run(PiezoStage(params, 1000.0, seed=7))
    other = closed_loop_run(PiezoStage(params, 1000.0, seed=8))
    np.testing.assert_array_equal(first, second)
    assert np.abs(first - other)[-100:].max() > 0.5 * NM
    restarted = PiezoStage(params, 1000.0, seed=7)
    closed_loop_run(restarted, 50)
    restarted.reset()
    assert restarted.time == 0.0
    np.testing.assert_array_equal(closed_loop_run(restarted), first)


def test_batch_of_one_equals_the_pure_functions(params: StageParams) -> None:
    stage = PiezoStage(params, 1000.0, batch=1, seed=3)
    rng = np.random.Generator(np.random.PCG64(3))
    state = StageState.initial(params, 1)
    commands = np.concatenate([np.linspace((0.0, 0.0), (5.0, 3.0), 40), hold((6.0, 2.0), 40)])
    for u in commands:
        measured = stage.measure()
        expected = stage_output(state, rng.standard_normal((1, 2)) * params.noise_rms, params)
        np.testing.assert_array_equal(measured, expected)
        stage.step(u)
        before = state.amplifier_voltage.copy()
        state = stage_update(state, u[None, :], params, 1e-3)
        np.testing.assert_array_equal(stage.true_position, stage_true_position(state, params))
        assert not np.shares_memory(before, state.amplifier_voltage)
    assert stage.time == pytest.approx(0.08, abs=1e-15)


def test_batched_rows_are_independent_and_equal_single_runs(params: StageParams) -> None:
    rng = np.random.default_rng(9)
    t = np.arange(120)[:, None, None] * 1e-3
    per_row = 4.0 + rng.uniform(-3.0, 3.0, size=(1, 5, 2)) * np.sin(
        2 * math.pi * 40 * t + rng.uniform(0, 6, (1, 5, 2))
    )
    batched, _ = drive(PiezoStage(params, 1000.0, batch=5), per_row)
    for row in range(5):
        column = slice(row, row + 1)
        single, _ = drive(PiezoStage(params, 1000.0, batch=1), per_row[:, column])
        np.testing.assert_array_equal(batched[:, row], single[:, 0])
    identical, _ = drive(PiezoStage(params, 1000.0, batch=8), np.repeat(per_row[:, :1], 8, axis=1))
    for row in range(1, 8):
        np.testing.assert_array_equal(identical[:, row], identical[:, 0])


# ----------------------------------------------------------------------------- bad input


def test_non_finite_command_leaves_state_unchanged(params: StageParams) -> None:
    stage = PiezoStage(params, 1000.0, batch=2)
    drive(stage, hold((3.0, 1.0), 20))
    before, time_before = stage.state, stage.time
    for bad in ([np.nan, 0.0], [[1.0, np.inf], [0.0, 0.0]]):
        with pytest.raises(ValueError, match="non-finite"):
            stage.step(bad)
    with pytest.raises(ValueError, match="shape"):
        stage.step(np.zeros((3, 2)))
    after = stage.state
    for field in dataclasses.fields(StageState):
        np.testing.assert_array_equal(getattr(after, field.name), getattr(before, field.name))
    assert stage.time == time_before
    with pytest.raises(ValueError, match="non-finite"):
        stage_update(before, np.full((2, 2), np.nan), params, 1e-3)


@pytest.mark.parametrize("dt", [0.0, -1e-3, math.inf, math.nan])
def test_bad_duration_rejected(params: StageParams, dt: float) -> None:
    with pytest.raises(ValueError, match="dt must be a finite positive"):
        stage_update(StageState.initial(params), [0.0, 0.0], params, dt)


def test_bad_constructor_arguments(params: StageParams) -> None:
    for rate in (0.0, -1000.0, math.nan):
        with pytest.raises(ValueError, match="control_rate_hz"):
            PiezoStage(params, rate)
    with pytest.raises(ValueError, match="batch"):
        PiezoStage(params, 1000.0, batch=0)
    with pytest.raises(ValueError, match="seed"):
        PiezoStage(params, 1000.0, seed=-1)
    with pytest.raises(ValueError, match="noise must have shape"):
        stage_output(StageState.initial(params, 2), np.zeros((1, 2)), params)


# ----------------------------------------------------------------------------- parameters


def test_yaml_round_trip(params: StageParams, tmp_path: pathlib.Path) -> None:
    path = tmp_path / "stage.yaml"
    params.to_yaml(path)
    assert StageParams.from_yaml(path) == params
    with open(default_stage_yaml(), encoding="utf-8") as stream:
        shipped = yaml.safe_load(stream)
    assert StageParams.from_dict(shipped) == params
    # every field but the amplifier's input range, which comes from ccc_common.amplifier (one
    # place)
    assert set(shipped) | {"amplifier_input_min_v", "amplifier_input_max_v"} == {
        field.name for field in dataclasses.fields(StageParams)
    }
    assert (params.amplifier_input_min_v, params.amplifier_input_max_v) == (
        AMPLIFIER_INPUT_MIN_V,
        AMPLIFIER_INPUT_MAX_V,
    )


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"resonanse_hz": 400.0}, "unknown stage parameter"),
        ({"resonance_hz": -400.0}, "resonance_hz must be > 0"),
        ({"resonance_hz": math.nan}, "resonance_hz must be finite"),
        ({"noise_rms": math.inf}, "noise_rms must be finite"),
        ({"damping_ratio": 1.5}, "damping_ratio must be in"),
        ({"amplifier_slew_rate_v_per_s": "1e5"}, "write 1.0e"),
        ({"dac_bits": 15.5}, "dac_bits must be an integer"),
        ({"adc_bits": True}, "adc_bits must be an integer"),
        ({"sensor_max_m": -1.0}, "sensor_min_m"),
        ({"hysteresis_width_fraction": 0.7}, "use at most"),
        ({"creep_tau_max_s": 500.0}, "power of ten"),
        ({"coupling_x_to_y": 0.6}, "coupling_x_to_y"),
    ],
)
def test_from_dict_validation(params: StageParams, change: dict, message: str) -> None:
    values = params.to_dict() | change
    with pytest.raises(ValueError, match=message):
        StageParams.from_dict(values)


def test_validation_on_replace_and_missing_keys(params: StageParams) -> None:
    with pytest.raises(ValueError, match="internal_rate_hz must be > 0"):
        dataclasses.replace(params, internal_rate_hz=0.0)
    values = params.to_dict()
    del values["noise_rms"]
    with pytest.raises(ValueError, match="missing stage parameter"):
        StageParams.from_dict(values)
    with pytest.raises(ValueError, match="mapping"):
        StageParams.from_dict([1, 2])


def test_the_shipped_stage_model_is_found_by_the_one_config_locator() -> None:
    from ccc_common.config import config_file

    assert default_stage_yaml() == config_file("ccc_sim", "stage.yaml")
    assert default_stage_yaml().parent.parent.name == "ccc_sim"
