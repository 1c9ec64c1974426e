# SPDX-License-Identifier: Apache-2.0
"""The noise-shaped DAC output: notch depth, noise power, code grid, repeatability, clipping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ccc_sim.model import _discretise, default_stage_yaml, StageParams
from ccc_stage_driver.noise_shaping import dac_grid, DacGrid, NoiseShapedQuantizer

DT = 1e-3
GRID = dac_grid("sim", {"model_file": ""})


def _commands(n: int, seed: int = 3) -> np.ndarray:
    """A slow circle-like command with a busy fraction of an LSB on it (V), shape (n, 2)."""
    t = np.arange(n) * DT
    rng = np.random.default_rng(seed)
    circle = np.stack([np.cos(2 * np.pi * t), np.sin(2 * np.pi * t)], axis=1)
    return 5.0 + 0.5 * circle + rng.normal(0.0, 0.01, (n, 2))


def _run(quantizer: NoiseShapedQuantizer, commands: np.ndarray) -> np.ndarray:
    return np.array([quantizer(u) for u in commands])


def _plain(commands: np.ndarray) -> np.ndarray:
    return GRID.low_v + np.rint((commands - GRID.low_v) / GRID.lsb_v) * GRID.lsb_v


def _welch(error: np.ndarray, segment: int = 4096) -> np.ndarray:
    """Averaged periodogram, Hann window, half overlap (V^2 per bin, unnormalised)."""
    window = np.hanning(segment)
    total = np.zeros(segment // 2 + 1)
    for start in range(0, len(error) - segment + 1, segment // 2):
        total += np.abs(np.fft.rfft(window * error[start:start + segment])) ** 2
    return total


def _quantizer(**kwargs: object) -> NoiseShapedQuantizer:
    options: dict[str, object] = {"frequency_hz": 400.0, "radius": 0.5, "dt": DT}
    options.update(kwargs)
    return NoiseShapedQuantizer(GRID.lsb_v, GRID.low_v, GRID.high_v, **options)


@pytest.mark.parametrize("frequency", [400.0, 1300.0])  # 1300 Hz aliases to 300 Hz at 1 kHz
def test_notch_at_the_resonance_at_least_20_db_below_plain_rounding(frequency: float) -> None:
    commands = _commands(2**16)
    shaped = _run(_quantizer(frequency_hz=frequency), commands) - commands
    plain = _plain(commands) - commands
    bins = np.fft.rfftfreq(4096, DT)
    notch = abs(math.remainder(frequency, 1.0 / DT))
    k = int(np.argmin(np.abs(bins - notch)))
    for axis in range(2):
        depth_db = 10 * np.log10(
            _welch(plain[:, axis])[k - 1:k + 2].sum() / _welch(shaped[:, axis])[k - 1:k + 2].sum()
        )
        assert depth_db >= 20.0, f"axis {axis}: notch only {depth_db:.1f} dB at {notch} Hz"
        # away from the notch the noise is pushed up, not removed (the NTF's 0..500 Hz RMS 1.34)
        far = int(np.argmin(np.abs(bins - (notch + 250.0 if notch < 250 else notch - 250.0))))
        assert _welch(shaped[:, axis])[far] > 0.3 * _welch(plain[:, axis])[far]


def test_total_noise_power_is_bounded_by_the_ntf() -> None:
    commands = _commands(2**15)
    quantizer = _quantizer()
    shaped = _run(quantizer, commands) - commands
    plain = _plain(commands) - commands
    grid = np.linspace(0.0, 0.5 / DT, 20001)
    ntf_rms = float(np.sqrt(np.mean(np.abs(quantizer.ntf(grid)) ** 2)))
    ratio = shaped.std(axis=0) / plain.std(axis=0)
    assert np.all(np.abs(ratio - ntf_rms) < 0.05 * ntf_rms), (ratio, ntf_rms)
    # and bounded sample by sample: |u_q - u| <= (1 + ||F||_1) lsb / 2 < 4 lsb
    assert np.max(np.abs(shaped)) < 4.0 * GRID.lsb_v
    assert abs(quantizer.ntf(400.0)) < 1e-12


def test_outputs_pass_the_stage_models_dac_unchanged() -> None:
    params = StageParams.from_yaml(default_stage_yaml())
    disc = _discretise(params, DT)  # the very constants the model's DAC uses (A0)
    commands = _commands(5000)
    outputs = _run(_quantizer(), commands).reshape(-1)
    every_code = GRID.low_v + np.arange(2**params.dac_bits) * GRID.lsb_v
    for volts in (outputs, every_code):
        codes = np.rint(volts * disc.dac_inv_lsb + disc.dac_code_offset)
        assert np.array_equal(GRID.low_v + codes * GRID.lsb_v, volts)  # exactly on the grid
        target = codes * disc.target_per_code + disc.target_offset
        np.testing.assert_allclose(target, params.amplifier_gain * volts, rtol=0, atol=1e-9)


def test_bit_exact_repeatability_and_reset() -> None:
    commands = _commands(3000)
    first = _quantizer()
    a = _run(first, commands)
    b = _run(_quantizer(), commands)
    assert np.array_equal(a, b)
    first.reset(commands[0])
    assert np.array_equal(_run(first, commands), a)
    # scalar axes, the (2,) float path and the (1, 2) array path give the same bits
    x = _quantizer()
    assert np.array_equal(np.array([x(u) for u in commands[:, 0]]), a[:, 0])
    batch = _quantizer(output_min=(0.0, 0.0), output_max=(10.0, 5.001))
    pair = _quantizer(output_min=(0.0, 0.0), output_max=(10.0, 5.001))
    clipped = commands + [0.0, 0.2]  # y runs into its 5 V limit part of the time
    rows = np.array([batch(u[None, :])[0] for u in clipped])
    assert np.array_equal(rows, _run(pair, clipped))
    assert np.any(rows[:, 1] == rows[:, 1].max()) and rows[:, 1].max() <= 5.001


def test_clipping_does_not_wind_up_the_error_feedback() -> None:
    quantizer = _quantizer(output_min=(0.0, 0.0), output_max=(10.0, 3.0))
    assert float(quantizer.code_max[0]) == 2**16 - 1  # 10 V is above the top code
    high = np.tile([20.0, 5.0], (500, 1))  # far beyond both limits for 0.5 s
    out = _run(quantizer, high)
    three = GRID.low_v + math.floor((3.0 - GRID.low_v) / GRID.lsb_v) * GRID.lsb_v  # inward
    assert 3.0 - GRID.lsb_v < three <= 3.0
    assert np.all(out[:, 1] == three) and np.all(out[:, 0] == GRID.high_v)
    # back in range: no burst from a stored error, the first samples are within a few lsb
    back = _run(quantizer, np.tile([5.0, 1.0], (50, 1)))
    assert np.max(np.abs(back - [5.0, 1.0])) < 4.0 * GRID.lsb_v
    low = _run(quantizer, np.tile([-1.0, 0.0], (200, 1)))
    assert np.all(low >= 0.0) and np.array_equal(low[-1], [0.0, 0.0])


def test_grid_of_the_nidaqmx_backend_and_bad_input() -> None:
    grid = dac_grid("nidaqmx", {"daq_ao_min": -5.0, "daq_ao_max": 5.0})
    assert grid == DacGrid(10.0 / 2**16, -5.0, -5.0 + (2**16 - 1) * 10.0 / 2**16)
    with pytest.raises(ValueError, match="backend 'other'"):
        dac_grid("other", {})
    with pytest.raises(ValueError, match="radius"):
        _quantizer(radius=0.99)
    with pytest.raises(ValueError, match="no DAC code"):
        _quantizer(output_min=1.0, output_max=1.0 + 0.1 * GRID.lsb_v)  # between codes
    for bad in (float("nan"), np.array([1.0, np.inf])):  # the array and the float path
        with pytest.raises(ValueError, match="finite"):
            _quantizer()(bad)
