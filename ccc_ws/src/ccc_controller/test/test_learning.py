# SPDX-License-Identifier: Apache-2.0
"""ccc_controller.learning: ILC on the sampled loop, its bound, the model inverse, the file."""

import math

import numpy as np
import pytest

from ccc_controller.learning import (
    AxisLoop,
    convergence_bound,
    gains_problem,
    LearningFilter,
    LearningGains,
    load_table,
    model_inverse_feedforward,
    save_table,
    TrialClock,
    TrialLearning,
)
from ccc_controller.notch import notch_coefficients
from ccc_controller.stability import discretise, Plant

DT = 1e-3
MODEL = Plant(6e-6, 400.0, 0.03, 0.0)
KI = 2.6e7  # V/(m s): the designed loop's axial integral gain (ki g = 156 1/s)
LOOP = AxisLoop(MODEL, 0.0, KI, 0.0, 0.0, notch_coefficients(400.0, 100.0, 0.0, DT), False)
M = 1500


def _reference(frequency: float) -> np.ndarray:
    t = np.arange(M) * DT
    burst = (t > 0.3) & (t < 1.2)
    return np.where(burst, 400e-9 * np.sin(2 * np.pi * frequency * (t - 0.3)) ** 2, 0.0)


def _run_trials(true_plant: Plant, gains: LearningGains, trials: int, frequency=20.0,
                first_table=None):
    """Back-to-back trials of the integral loop with the notch on ``true_plant`` (one axis)."""
    phi, gamma_0, gamma_1, _ = discretise(true_plant, DT)
    b0, b1, b2, a1, a2 = LOOP.notch
    reference = _reference(frequency)
    learning_filter = LearningFilter((LOOP, LOOP), DT, gains, M)
    table = np.zeros((M, 2)) if first_table is None else first_table
    x, integral, s1, s2, previous = np.zeros(2), 0.0, 0.0, 0.0, 0.0
    rms = []
    for _ in range(trials):
        error = np.zeros(M)
        for k in range(M):
            error[k] = reference[k] - x[0]
            integral += DT * KI * error[k]
            out = b0 * integral + s1
            s1 = b1 * integral - a1 * out + s2
            s2 = b2 * integral - a2 * out
            u = out + table[k, 0]
            x = phi @ x + gamma_0 * u + gamma_1 * previous
            previous = u
        rms.append(float(np.sqrt(np.mean(error**2))))
        both = np.stack([error, error], axis=1)
        table = learning_filter.update(table, both, np.zeros_like(both))
    return np.array(rms)


def test_learning_on_the_model_removes_the_error_in_a_few_trials() -> None:
    rms = _run_trials(MODEL, LearningGains(1.0, 0.0, 150.0), 4)
    # 20 Hz burst of 400 nm: 95 nm RMS from the loop alone; 2.8 nm left after 3 trials (what Q
    # and its 2 Hz high-pass do not pass)
    assert rms[0] > 20e-9
    assert rms[-1] < 0.04 * rms[0]


@pytest.mark.parametrize("gain_factor, resonance_factor", [(0.8, 0.9), (1.2, 1.1), (1.2, 0.9)])
def test_learning_on_a_stage_off_the_model_never_grows(gain_factor, resonance_factor) -> None:
    true = Plant(MODEL.gain * gain_factor, MODEL.resonance_hz * resonance_factor, 0.03, 0.0)
    rms = _run_trials(true, LearningGains(0.5, 0.0, 150.0), 8)
    assert np.all(np.diff(rms) <= 1e-12), rms * 1e9
    assert rms[-1] < 0.05 * rms[0]


def test_bound_refuses_a_diverging_gain_and_names_it() -> None:
    loops = (LOOP, LOOP)
    bound = convergence_bound(loops, DT, LearningGains(1.0, 0.0, 150.0), 0.2, 0.1)
    assert 1.2 < bound.scale < 3.0
    assert gains_problem(loops, DT, LearningGains(0.5, 0.0, 150.0), 0.2, 0.1) is None
    reason = gains_problem(loops, DT, LearningGains(2.0, 0.0, 150.0), 0.2, 0.1)
    assert reason is not None and "would diverge" in reason and "ilc_gain <=" in reason
    # with Q open over the uncertain resonance (360..440 Hz) only a tiny gain converges
    reason = gains_problem(loops, DT, LearningGains(0.1, 0.0, 400.0), 0.2, 0.1)
    assert reason is not None and "at 356.0 Hz" in reason and "ilc_q_cutoff" in reason


def test_a_gain_beyond_the_bound_diverges_on_the_worst_stage() -> None:
    gains = LearningGains(1.0, 0.0, 250.0)
    bound = convergence_bound((LOOP, LOOP), DT, gains, 0.2, 0.1)
    worst = Plant(MODEL.gain * 1.2, MODEL.resonance_hz * 0.9, 0.03, 0.0)
    above = _run_trials(worst, LearningGains(1.3 * bound.scale, 0.0, 250.0), 14)
    below = _run_trials(worst, LearningGains(0.7 * bound.scale, 0.0, 250.0), 14)
    assert above[-1] > above[1]
    assert below[-1] < below[1]


def test_model_inverse_first_trial_beats_feedback_alone() -> None:
    reference = np.stack([_reference(50.0), _reference(50.0)], axis=1)
    table = model_inverse_feedforward(reference, (LOOP, LOOP), DT, 250.0, (0.0, 0.0), (0.0, 0.0))
    alone = _run_trials(MODEL, LearningGains(0.0, 0.0, 150.0), 1, 50.0)
    inverse = _run_trials(MODEL, LearningGains(0.0, 0.0, 150.0), 1, 50.0, table)
    assert inverse[0] < 0.05 * alone[0]


def test_trial_learning_hands_over_each_trial_once() -> None:
    clock = TrialClock(1_000_000, 1000.0, 4, 2)
    learning = TrialLearning(clock, np.arange(8.0).reshape(4, 2))
    done = []
    for k in range(12):
        value, completed = learning.step(k * 1_000_000, np.ones(2), np.zeros(2))
        if completed is not None:
            # the table the trial ran with (trial 1: the one installed after trial 0)
            done.append((k, completed.trial, completed.missing, float(completed.table[1, 0])))
            learning.install(completed.table + 1.0)
        if k == 2:
            assert value.tolist() == [2.0, 3.0]  # trial 0, sample 1
        if k == 6:
            assert value.tolist() == [3.0, 4.0]  # trial 1, sample 1, updated table
    assert done == [(5, 0, 0, 2.0), (9, 1, 0, 3.0)]


def test_the_learned_signal_file_round_trips_and_refuses_another_trial(tmp_path) -> None:
    table = np.linspace(-1e-3, 1e-3, 200).reshape(100, 2)
    target = tmp_path / "learned.npz"
    save_table(target, table, DT, 3)
    assert np.array_equal(load_table(target, DT, 100), table)
    with pytest.raises(ValueError, match="learned on another path or rate"):
        load_table(target, DT, 101)
    with pytest.raises(ValueError, match="cannot read"):
        load_table(tmp_path / "missing.npz", DT, 100)
    assert math.isfinite(float(np.max(table)))


def test_a_trial_with_a_transient_or_gaps_is_not_learned_from() -> None:
    clock = TrialClock(0, 1000.0, 100, 2)
    learning = TrialLearning(clock)
    for k in range(101):
        # a start-up transient: 3 um of error for 10 samples (a path started before the loop)
        error = np.full(2, 3e-6 if 20 <= k < 30 else 1e-9)
        _, completed = learning.step(k * 1_000_000, error, np.zeros(2))
    assert completed is not None and completed.trial == 0
    assert completed.problem(1e-6) == "axial error up to 3 um, more than ilc_max_error 1 um"
    assert completed.problem(5e-6) is None
    learning = TrialLearning(clock)
    for k in list(range(50)) + [100]:  # half the trial missed
        _, completed = learning.step(k * 1_000_000, np.zeros(2), np.zeros(2))
    assert completed.problem(1e-6) == "50 of 100 samples missed"


@pytest.mark.parametrize("rate", [100.0, 200.0])
def test_a_slow_loop_starts_with_learning_off_and_refuses_it_on_above_nyquist(rate) -> None:
    """The default Q cut-off (150 Hz) is unused with learning and model inverse off."""
    from ccc_common.parameter_table import defaults
    from ccc_controller.learning_setup import LEARNING_TABLE, learning_problem
    from ccc_controller.parameters import with_defaults

    law = with_defaults({})
    off = defaults(LEARNING_TABLE)
    assert off["ilc_q_cutoff"] == 150.0 and not off["ilc_enabled"]
    assert learning_problem(off, law, 1.0 / rate) is None
    for switch in ("ilc_enabled", "model_inverse_feedforward"):
        problem = learning_problem({**off, switch: True}, law, 1.0 / rate)
        assert problem is not None and f"Nyquist frequency {rate / 2:g} Hz" in problem, problem
        assert "set it lower" in problem
    lowered = {**off, "model_inverse_feedforward": True, "ilc_q_cutoff": 0.3 * rate / 2}
    assert learning_problem(lowered, law, 1.0 / rate) is None
