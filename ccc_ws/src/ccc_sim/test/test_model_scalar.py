# SPDX-License-Identifier: Apache-2.0
"""
The scalar fast path of ``PiezoStage`` (B = 1) against the numpy kernel, bit for bit.

Every comparison is of the raw bytes (``tobytes``), so a differing sign of zero or NaN payload
fails too; ``fast_path=False`` runs the numpy kernel at B = 1. The paper's closed-loop runs are in
ccc_controller/test/test_law_scalar.py (they need the law as well).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ccc_sim.model import (
    _NOISE_BLOCK_SAMPLES,
    _rint,
    PiezoStage,
    stage_output,
    stage_update,
    StageParams,
    StageState,
)

UM = 1e-6


@pytest.fixture(scope="module")
def params() -> StageParams:
    return StageParams.default()


def assert_same_bits(actual: object, expected: object) -> None:
    actual_array, expected_array = np.asarray(actual), np.asarray(expected)
    assert actual_array.shape == expected_array.shape
    assert actual_array.dtype == expected_array.dtype
    assert actual_array.tobytes() == expected_array.tobytes()


def assert_same_state(fast: PiezoStage, numpy_path: PiezoStage) -> None:
    for field in dataclasses.fields(StageState):
        assert_same_bits(getattr(fast.state, field.name), getattr(numpy_path.state, field.name))


def twins(params: StageParams, rate_hz: float = 1000.0, seed: int = 0) -> tuple[PiezoStage, ...]:
    fast = PiezoStage(params, rate_hz, seed=seed)
    numpy_path = PiezoStage(params, rate_hz, seed=seed, fast_path=False)
    assert fast._scalar is not None and numpy_path._scalar is None  # the paths under test
    return fast, numpy_path


def run_twins(
    params: StageParams, commands: np.ndarray, rate_hz: float = 1000.0, seed: int = 0
) -> None:
    """Closed-loop order (measure, step) through both paths; every output and state compared."""
    fast, numpy_path = twins(params, rate_hz, seed)
    for command in commands:
        assert_same_bits(fast.measure(), numpy_path.measure())
        fast.step(command)
        numpy_path.step(command)
        assert_same_bits(fast.true_position, numpy_path.true_position)
        assert_same_bits(fast.amplifier_voltage, numpy_path.amplifier_voltage)
    assert_same_state(fast, numpy_path)
    assert fast.time == numpy_path.time


def random_commands(rng: np.random.Generator, samples: int, scenario: str) -> np.ndarray:
    """
    Commands (samples, 2) V that exercise one feature of the model each.

    tracking: small moves about 4 V (reversals of the play operators, creep); slewing: jumps of
    several volts (the amplifier's slew limit and the ramp sub-step); saturation: beyond the DAC,
    the amplifier input range and the sensor range on both ends; mixed: all of it.
    """
    if scenario == "tracking":
        return 4.0 + np.cumsum(rng.normal(0.0, 0.02, (samples, 2)), axis=0)
    if scenario == "slewing":
        return np.repeat(rng.uniform(0.0, 9.0, (samples // 20, 2)), 20, axis=0)
    if scenario == "saturation":
        levels = rng.choice([-12.0, -2.5, 0.0, 9.5, 10.5, 12.0], (samples // 25, 2))
        return np.repeat(levels, 25, axis=0)
    walk = np.clip(np.cumsum(rng.normal(0.0, 0.3, (samples, 2)), axis=0), -3.0, 11.0)
    jumps = rng.random((samples, 1)) < 0.03
    return np.where(jumps, rng.uniform(-3.0, 11.0, (samples, 2)), walk)


@pytest.mark.parametrize("scenario", ["tracking", "slewing", "saturation", "mixed"])
@pytest.mark.parametrize("seed", [0, 1])
def test_random_commands_give_the_numpy_kernels_numbers(
    params: StageParams, scenario: str, seed: int
) -> None:
    rng = np.random.default_rng(100 + seed)
    run_twins(params, random_commands(rng, 600, scenario), seed=seed)


@pytest.mark.parametrize(
    "change",
    [
        {"hysteresis_operators": 0, "hysteresis_width_fraction": 0.0},
        {"hysteresis_operators": 1, "hysteresis_width_fraction": 0.05},
        {"hysteresis_operators": 7},
        {"creep_per_decade": 0.0},
        {"creep_tau_max_s": 0.01},  # one creep lag
        {"coupling_x_to_y": -0.2, "coupling_y_to_x": 0.3},
        {"noise_rms": 0.0},
        {"noise_rms": 2e-8, "adc_bits": 10},  # coarse ADC, codes flip with the noise
        {"amplifier_slew_rate_v_per_s": 2e4, "amplifier_bandwidth_hz": 20000.0},
        {"dac_bits": 8, "dac_min_v": -2.0, "dac_max_v": 3.0},
    ],
    ids=lambda change: ",".join(f"{key}={value}" for key, value in change.items()),
)
def test_other_parameters_give_the_numpy_kernels_numbers(
    params: StageParams, change: dict
) -> None:
    rng = np.random.default_rng(7)
    run_twins(dataclasses.replace(params, **change), random_commands(rng, 400, "mixed"))


@pytest.mark.parametrize("rate_hz", [500.0, 1000.0, 3000.0, 20000.0])  # 10, 5, 2, 1 sub-steps
def test_every_sub_step_count_gives_the_numpy_kernels_numbers(
    params: StageParams, rate_hz: float
) -> None:
    rng = np.random.default_rng(int(rate_hz))
    run_twins(params, random_commands(rng, 300, "mixed"), rate_hz=rate_hz)


def test_the_noise_stream_crosses_block_boundaries_unchanged(params: StageParams) -> None:
    """Several noise blocks, a reset inside one, and the readings still equal numpy's."""
    fast, numpy_path = twins(params, seed=5)
    u = np.array([4.0, 3.0])
    for sample in range(2 * _NOISE_BLOCK_SAMPLES + 37):
        if sample == _NOISE_BLOCK_SAMPLES + 11:
            fast.reset()
            numpy_path.reset()
        assert_same_bits(fast.measure(), numpy_path.measure())
        fast.step(u)
        numpy_path.step(u)


def test_block_draws_are_the_per_call_draws_of_the_generator() -> None:
    """The premise of the block draws: one ``(2n,)`` draw is n ``(1, 2)`` draws, in order."""
    for seed in (0, 1, 12345):
        per_call = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))
        blocks = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))
        expected = np.concatenate([per_call.standard_normal((1, 2)).ravel() for _ in range(3000)])
        drawn = np.concatenate([blocks.standard_normal(2 * 1000) for _ in range(3)])
        assert_same_bits(drawn, expected)


def test_the_fast_path_equals_the_pure_functions(params: StageParams) -> None:
    stage = PiezoStage(params, 1000.0, seed=3)
    rng = np.random.Generator(np.random.PCG64(3))
    state = StageState.initial(params, 1)
    for u in random_commands(np.random.default_rng(3), 200, "mixed"):
        expected = stage_output(state, rng.standard_normal((1, 2)) * params.noise_rms, params)
        assert_same_bits(stage.measure(), expected)
        stage.step(u)
        state = stage_update(state, u, params, 1e-3)
        for field in dataclasses.fields(StageState):
            assert_same_bits(getattr(stage.state, field.name), getattr(state, field.name))


@pytest.mark.parametrize(
    "command",
    [
        [4.0, 3.0],
        (4.0, 3.0),
        [[4.0, 3.0]],
        np.array([[4.0, 3.0]]),
        np.array([4.0, 3.0], dtype=np.float32),
        np.array([4, 3]),
        np.array([4.0, 3.0])[::-1][::-1],
        np.array([3.0, 9.0, 4.0, 7.0])[::2],  # a strided view
    ],
    ids=["list", "tuple", "nested list", "(1, 2)", "float32", "int", "view", "strided"],
)
def test_every_accepted_command_form_gives_the_same_numbers(
    params: StageParams, command: object
) -> None:
    fast, numpy_path = twins(params)
    for _ in range(30):
        assert_same_bits(fast.measure(), numpy_path.measure())
        fast.step(command)
        numpy_path.step(command)
    assert_same_state(fast, numpy_path)


@pytest.mark.parametrize(
    "command",
    [
        np.array([np.nan, 1.0]),
        np.array([1.0, np.inf]),
        np.array([[-np.inf, 1.0]]),
        [1.0, float("nan")],
        np.zeros(3),
        np.zeros((2, 2)),
        np.zeros((1, 1, 2)),
        5.0,
    ],
    ids=["nan", "inf", "-inf (1, 2)", "nan list", "(3,)", "(2, 2)", "(1, 1, 2)", "scalar"],
)
def test_a_bad_command_raises_the_numpy_message_and_changes_nothing(
    params: StageParams, command: object
) -> None:
    fast, numpy_path = twins(params)
    for stage in (fast, numpy_path):
        stage.step([4.0, 3.0])
    messages = []
    for stage in (fast, numpy_path):
        with pytest.raises(ValueError) as raised:
            stage.step(command)
        messages.append(str(raised.value))
    assert messages[0] == messages[1]
    assert_same_state(fast, numpy_path)
    assert fast.time == numpy_path.time == 1e-3


def test_the_fast_path_runs_for_one_stage_only_and_can_be_refused(params: StageParams) -> None:
    assert PiezoStage(params, 1000.0)._scalar is not None
    assert PiezoStage(params, 1000.0, batch=2)._scalar is None
    assert PiezoStage(params, 1000.0, fast_path=False)._scalar is None
    with pytest.raises(ValueError, match="fast_path must be a bool"):
        PiezoStage(params, 1000.0, fast_path=1)  # type: ignore[arg-type]


def test_the_outputs_are_fresh_arrays_of_the_numpy_paths_types(params: StageParams) -> None:
    fast, numpy_path = twins(params)
    fast.step([4.0, 3.0])
    numpy_path.step([4.0, 3.0])
    for name in ("measure", "true_position", "amplifier_voltage"):
        first = getattr(fast, name)
        first = first() if callable(first) else first
        expected = getattr(numpy_path, name)
        expected = expected() if callable(expected) else expected
        assert first.shape == expected.shape == (1, 2) and first.dtype == expected.dtype
        assert first.flags.writeable and first.flags.c_contiguous
        first[...] = 0.0  # a caller writing into a result does not touch the stage
    assert_same_state(fast, numpy_path)
    assert fast.state.play.shape == (params.hysteresis_operators, 1, 2)
    assert fast.state.creep.flags.c_contiguous and fast.state.play.flags.c_contiguous


def test_rint_is_numpys_rint_ties_zeros_and_huge_values_included() -> None:
    rng = np.random.default_rng(11)
    values = np.concatenate(
        [
            rng.uniform(-5.0, 5.0, 2000),
            rng.integers(-(2**20), 2**20, 2000) + 0.5,  # ties to even
            rng.uniform(-1.0, 1.0, 2000) * 10.0 ** rng.uniform(-20, 18, 2000),
            [0.0, -0.0, 0.5, -0.5, 1.5, -1.5, 0.49999999999999994, -0.49999999999999994],
            [2.0**51 - 0.5, -(2.0**51) + 0.5, 2.0**51 + 0.5, -(2.0**51) - 0.5, 2.0**52 - 0.5],
            [2.0**52, 2.0**52 + 1.0, 2.0**53 + 2.0, 1e300, -1e300, math.inf, -math.inf],
        ]
    )
    assert_same_bits(np.array([_rint(value) for value in values.tolist()]), np.rint(values))
    assert math.isnan(_rint(math.nan))


def test_sensor_clipping_and_the_ends_of_the_adc_agree(params: StageParams) -> None:
    """Readings pinned at 0 and 50 um and an ADC clipped at both codes, through both paths."""
    narrow = dataclasses.replace(params, adc_min_v=1.0, adc_max_v=4.0)  # 5..20 um of range
    commands = np.concatenate(
        [np.full((60, 2), -2.0), np.full((60, 2), 10.0), np.tile([[0.5, 3.5]], (60, 1))]
    )
    run_twins(params, commands)
    run_twins(narrow, commands)
    fast = PiezoStage(narrow, 1000.0)
    for command in commands[:120]:
        fast.step(command)
        if command[0] < 0.0:  # below the sensor's range: clipped to 0 um, then to ADC code 0
            assert fast.true_position[0, 0] < 0.0
            assert fast.measure()[0, 0] == pytest.approx(5 * UM, abs=1e-15)
    assert fast.true_position[0, 0] > 50 * UM  # above the sensor's range and the ADC's top code
    assert fast.measure()[0, 0] == pytest.approx(20 * UM, abs=0.01 * UM)
