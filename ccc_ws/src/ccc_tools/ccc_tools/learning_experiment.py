# SPDX-License-Identifier: Apache-2.0
"""
Iterative learning offline: a repeated path through the cores the nodes run, trial by trial.

The closed loop of ``ccc_tools.offline_experiment`` (sample, compute, hold) with what the stage
driver adds (``output``: e.g. its noise-shaped DAC output, ``ccc_stage_driver.noise_shaping``) and
what the controller node adds (the
learned feed-forward of ``ccc_controller.learning``, indexed by the sample within the trial and
updated at each trial's end, as ``ccc_controller.learning_node`` does in lockstep):

    u_k = clip(law.step(P_k, ..., y_k) + u_j[m]),   u_{j+1} = Q[u_j + g_a L_a e_j + g_c L_n eps_j]

Scored per trial like ``ccc_report`` scores a bag of the same run (``analysis.trial_metrics``), so
the through-the-nodes figures can be checked against it sample for sample.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Optional

import numpy as np

from ccc_controller.law import CrossCouplingController
from ccc_controller.learning import (
    LearningFilter,
    model_inverse_feedforward,
    TrialClock,
    TrialLearning,
)
from ccc_controller.learning_setup import (
    feedforward_gains,
    loops_from_parameters,
    settings_from_parameters,
)
from ccc_controller.parameters import config_and_gains_from_parameters
from ccc_paths.path import ContourPath, SCORED_LABELS
from ccc_paths.reference import NS_PER_S, reference_from_path, sample_count, sample_times_ns
from ccc_paths.repetition import repeat_path, repeat_reference
from ccc_sim.model import PiezoStage, StageParams
from ccc_tools.analysis import align_run, SegmentMetrics, trial_metrics


def run_trials(
    path: ContourPath,
    repetitions: int,
    law_values: Mapping[str, Any],
    learning_values: Mapping[str, Any],
    stage: StageParams,
    rate: float = 1000.0,
    seed: int = 0,
    output: Optional[Callable[[np.ndarray], np.ndarray]] = None,
    model_values: Optional[Mapping[str, Any]] = None,
    true_position: bool = False,
) -> list[SegmentMetrics]:
    """
    Scored statistics per trial of ``path`` repeated ``repetitions`` times.

    ``law_values``: the controller's parameters (``with_defaults`` applied); ``learning_values``:
    its ``ilc_*`` / ``model_inverse_feedforward`` parameters; ``model_values``: the parameters
    the learning model is built from when they differ from the law's (a model off the stage);
    ``output``: what the driver does to a command before the stage (None: nothing);
    ``true_position``: score the noise-free simulated position instead of the measured one (what
    the sensor's noise and quantisation add to the figures).
    """
    dt = 1.0 / rate
    config, gains = config_and_gains_from_parameters(law_values, dt)
    law = CrossCouplingController(config, gains)
    settings = settings_from_parameters(learning_values)
    loops = loops_from_parameters(model_values or law_values, dt)
    repeated, plan = repeat_path(path, repetitions, rate)
    n = sample_count(repeated.duration, rate)
    t0_ns = round(repeated.segment_times[0] * NS_PER_S)
    ref = repeat_reference(
        reference_from_path(repeated, sample_times_ns(t0_ns, rate, n)), plan, rate
    )
    samples, first = plan.samples_per_trial(rate), plan.first_sample(rate)
    first_ns = int(ref.t_ns[first])
    table = None
    if settings.model_inverse:
        static, velocity = feedforward_gains(law_values)
        table = model_inverse_feedforward(
            ref.position[first: first + samples], loops, dt, settings.gains.q_cutoff_hz,
            static, velocity,
        )
    learning = TrialLearning(TrialClock(first_ns, rate, samples, plan.repetitions), table)
    learning_filter = LearningFilter(loops, dt, settings.gains, samples)
    plant = PiezoStage(stage, rate, batch=1, seed=seed)
    measured, true = np.empty((n, 2)), np.empty((n, 2))
    apply = settings.enabled or settings.model_inverse
    for k in range(n):
        true[k] = plant.true_position[0]
        measured[k] = plant.measure()[0]
        out = law.step(
            ref.position[k], ref.velocity[k], ref.tangent[k], ref.curvature[k], measured[k]
        )
        command = np.asarray(out.command).reshape(2)
        if apply:
            learned, completed = learning.step(
                int(ref.t_ns[k]),
                np.asarray(out.error).reshape(2),
                np.asarray(out.contour.vector).reshape(2),
            )
            learn = completed is not None and settings.enabled
            if learn and completed.problem(settings.max_error) is None:
                learning.install(
                    learning_filter.update(completed.table, completed.error, completed.contour)
                )
            command = np.clip(command + learned, config.u_min, config.u_max)
        plant.step(output(command) if output is not None else command)
    series = align_run(repeated, ref.t_ns, true if true_position else measured)
    trial_ns = samples * NS_PER_S / rate
    return trial_metrics(series, first_ns, trial_ns, plan.repetitions, SCORED_LABELS)
