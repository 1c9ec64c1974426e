# SPDX-License-Identifier: Apache-2.0
"""
The inverse-hysteresis feed-forward started in the stage's own state.

The stage (ccc_sim, eqs. (H1)-(H2) of docs/stage_model.md) powers up on the descending branch of
its loop, after a full 0..V..0 cycle. Its hysteresis is written here in ccc_sim's offset form, on
the amplifier input u (V), independently of ``ccc_controller.hysteresis``'s play operators:

    p_j <- clip(p_j - du, -2 r_j, 0),   p_j = 0 at reset,   P = W u + s sum_j p_j      (m)

with ``W = w_0 + N s``. Driven by the feed-forward's command (all feedback gains 0), it must give
the target back.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ccc_common.parameter_table import by_name
from ccc_controller.hysteresis import descending_offset, forward_model, inverse_model
from ccc_controller.law import ControllerConfig, CrossCouplingController, Gains
from ccc_controller.parameters import TABLE

DT = 1e-3
_SPECS = by_name(TABLE)
# the shipped stage's model (config/controller.yaml), the same on both axes
THRESHOLDS = tuple(_SPECS["hysteresis_thresholds_x"].default)
WEIGHTS = tuple(_SPECS["hysteresis_weights_x"].default)
OFFSET = sum(w * r for w, r in zip(WEIGHTS, THRESHOLDS))  # C = sum w_i r_i (m), 6 um
ZERO = Gains(kp=(0.0, 0.0), ki=(0.0, 0.0), kd=(0.0, 0.0))


class OffsetFormStage:
    """ccc_sim's hysteresis (H1)-(H2) of one axis on the amplifier input (V -> m), at reset."""

    def __init__(self) -> None:
        self.w0 = WEIGHTS[0]
        self.s = WEIGHTS[1]
        assert all(w == self.s for w in WEIGHTS[1:])  # ccc_sim's calibration: one play weight
        self.floor = [-2.0 * r for r in THRESHOLDS[1:]]
        self.play = [0.0] * len(self.floor)
        self.u = 0.0

    def __call__(self, u: float) -> float:
        du = u - self.u
        self.u = u
        self.play = [min(max(p - du, floor), 0.0) for p, floor in zip(self.play, self.floor)]
        gain = self.w0 + self.s * len(self.floor)
        return gain * u + self.s * sum(self.play)


def triangle(amplitude: float, ramp_samples: int, ramps: int, low: float = 0.0) -> np.ndarray:
    """Ramps between ``low`` and ``low + amplitude`` (m), starting at ``low``."""
    up = np.linspace(0.0, 1.0, ramp_samples + 1)[1:]
    rising = np.concatenate([up if k % 2 == 0 else 1.0 - up for k in range(ramps)])
    return low + amplitude * np.concatenate([[0.0], rising])


def stage_errors(path: np.ndarray, start: str, batch: int | None = None) -> np.ndarray:
    """Stage position minus target (m), x axis, with the feed-forward alone driving the stage."""
    config = ControllerConfig(
        dt=DT,
        u_min=(-2.0, -2.0),
        u_max=(10.0, 10.0),
        hysteresis_feedforward=True,
        hysteresis_thresholds=(THRESHOLDS, THRESHOLDS),
        hysteresis_weights=(WEIGHTS, WEIGHTS),
        hysteresis_initial_state=start,
    )
    controller = CrossCouplingController(config, ZERO, batch=batch)
    stage = OffsetFormStage()
    errors = []
    tangent = np.array([1.0, 0.0])
    for target in path:
        reference = np.array([target, 0.0])
        output = controller.step(reference, np.zeros(2), tangent, 0.0, reference)
        assert not np.any(output.saturated)
        errors.append(stage(float(np.reshape(output.command, -1)[0])) - target)
    return np.array(errors)


def test_the_descending_start_is_consistent_with_the_stage_at_reset():
    assert abs(descending_offset(THRESHOLDS, WEIGHTS) - OFFSET) < 1e-20
    assert abs(OFFSET - 6.0e-6) < 1e-12  # 4.8e-7 m/V * (0.83 + 1.67 + 2.5 + 3.33 + 4.17) V
    forward = forward_model(THRESHOLDS, WEIGHTS)
    inverse = inverse_model(THRESHOLDS, WEIGHTS)
    forward.descend(0.0)
    inverse.descend(OFFSET)
    assert abs(forward.output() - OFFSET) < 1e-20  # P = PI[u] - C = 0 at 0 V
    assert abs(inverse.output()) < 1e-15  # u_0 = sum w'_j (C + r'_j) = 0 V at P = 0
    stage = OffsetFormStage()
    worst = 0.0
    for u in np.concatenate([np.linspace(0.0, 9.0, 50), np.linspace(9.0, 3.0, 30)]):
        worst = max(worst, abs((forward.step(u) - OFFSET) - stage(u)))
    assert worst < 1e-18  # the play-operator form with C is ccc_sim's offset form


@pytest.mark.parametrize("batch", [None, 1], ids=["scalar", "numpy"])
def test_descending_start_tracks_a_slow_10_um_triangle_from_reset(batch):
    path = triangle(10e-6, 1000, 4)  # 10 um in 1 s, up and down twice
    errors = stage_errors(path, "descending", batch)
    assert np.max(np.abs(errors)) < 1e-12  # < 1 pm against ~20 nm with the virgin start
    virgin = stage_errors(path, "virgin", batch)
    assert np.max(np.abs(virgin)) > 10e-9


def test_virgin_start_leaves_the_offset_after_a_full_range_move():
    # 0 -> 55 um -> 0: the command (-0.8..8.5 V) spans 2 r_5 = 8.3 V both ways, so every operator
    # of the stage moves
    path = triangle(55e-6, 2000, 2)
    errors = stage_errors(path, "virgin")
    top, end = errors[2000], errors[-1]
    # the inverse at rest expects the virgin loop, the stage is C below it on either branch
    assert abs(top + OFFSET) < 0.01 * OFFSET, top
    assert abs(end + OFFSET) < 0.01 * OFFSET, end
    assert np.max(np.abs(stage_errors(path, "descending"))) < 1e-12


def test_switching_on_starts_descending_at_the_last_reference_bumplessly():
    base = ControllerConfig(
        dt=DT,
        u_min=(-2.0, -2.0),
        u_max=(10.0, 10.0),
        ff_position_gain=(1.0 / 7.2e-6, 1.0 / 7.2e-6),
        hysteresis_thresholds=(THRESHOLDS, THRESHOLDS),
        hysteresis_weights=(WEIGHTS, WEIGHTS),
    )
    gains = Gains(kp=(1e4, 1e4), ki=(3e6, 3e6), kd=(0.0, 0.0))
    controller = CrossCouplingController(base, gains)
    reference = np.array([20e-6, 5e-6])
    measured = reference - np.array([3e-9, -2e-9])
    tangent = np.array([1.0, 0.0])
    for _ in range(20):
        before = controller.step(reference, np.zeros(2), tangent, 0.0, measured).command
    switched = dataclasses.replace(base, ff_position_gain=(0.0, 0.0), hysteresis_feedforward=True)
    controller.set_config(switched)
    ki_step = 3e6 * DT * (reference - measured)  # the integrator's one-sample increment (V)
    after = controller.step(reference, np.zeros(2), tangent, 0.0, measured).command
    assert np.max(np.abs(after - before - ki_step)) < 1e-12
    # the model started on the descending branch through the last reference: moving down from
    # there it runs on that branch (slope 1 / S_n), moving up its small operators stick first
    inverse = inverse_model(THRESHOLDS, WEIGHTS)
    inverse.descend(reference[0] + OFFSET)
    start = inverse.output()
    down = inverse.step(reference[0] - 1e-6 + OFFSET) - start
    assert abs(down * 7.2e-6 + 1e-6) < 1e-15
    hysteresis_only = CrossCouplingController(
        dataclasses.replace(switched, u_initial=(start, start)), ZERO
    )
    first = hysteresis_only.step(reference, np.zeros(2), tangent, 0.0, reference).command
    lower = reference - np.array([1e-6, 0.0])
    second = hysteresis_only.step(lower, np.zeros(2), tangent, 0.0, lower).command
    assert abs(first[0] - start) < 1e-12
    assert abs((second[0] - first[0]) - down) < 1e-12
