# SPDX-License-Identifier: Apache-2.0
"""
The controller node's learning side: parameters, the per-trial topic and the update between trials.

The maths is :mod:`ccc_controller.learning`; this module holds the ROS parts the node needs
(:class:`NodeLearning`): the ``ilc_*`` parameters (validated with the convergence bound against the
law as configured), ``ccc/learning/trial_error`` (``std_msgs/Float64MultiArray``, one message per
trial: ``[trial, rms e_x, rms e_y, rms |eps|, max |eps|, missing samples]``, m, from the
controller's own errors), ``~/reset_learning`` (``std_srvs/Trigger``) and the table file.

The update runs off the per-sample path: in real time on a worker thread (the previous table stays
in use until the new one is ready, a few samples into the next trial's opening dwell); in lockstep
synchronously at the trial boundary (the clock waits, so runs are reproducible).
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
import json
import time
from typing import Any, Callable, Mapping, Optional

import numpy as np
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from std_srvs.srv import Trigger

from ccc_common.ros_parameters import declare_table, install_validated_parameters, parameter_values
from ccc_controller.learning import (
    CompletedTrial,
    LearningFilter,
    LearningGains,
    load_table,
    model_inverse_feedforward,
    save_table,
    TrialClock,
    TrialLearning,
)
from ccc_controller.learning_setup import (
    feedforward_gains,
    LEARNING_PARAMETERS,
    learning_problem,
    LEARNING_TABLE,
    loops_from_parameters,
    settings_from_parameters,
)
from ccc_paths.repetition import TrialPlan

TRIAL_ERROR_TOPIC = "ccc/learning/trial_error"
TRIAL_ERROR_FIELDS = (
    "trial",
    "rms_error_x_m",
    "rms_error_y_m",
    "rms_contour_m",
    "max_contour_m",
    "missing_samples",
)


class NodeLearning:
    """Learned feed-forward for the controller node (module docstring)."""

    def __init__(
        self, node: Node, law_values: Callable[[], Mapping[str, Any]], dt: float, lockstep: bool
    ) -> None:
        """Declare the parameters, the topic and the service on ``node``."""
        self._node, self._law_values, self.dt, self.lockstep = node, law_values, dt, lockstep
        declared = declare_table(node, LEARNING_TABLE)
        reason = learning_problem(declared, law_values(), dt)
        if reason:
            raise ValueError(f"invalid ccc_controller learning parameters: {reason}")
        self.settings = settings_from_parameters(declared)
        install_validated_parameters(
            node,
            LEARNING_TABLE,
            lambda merged: learning_problem(merged, self._law_values(), self.dt),
            self._apply,
        )
        self._publisher = node.create_publisher(
            Float64MultiArray,
            TRIAL_ERROR_TOPIC,
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE),
        )
        node.create_service(Trigger, "~/reset_learning", self._on_reset)
        self._workers = None if lockstep else ThreadPoolExecutor(1, "ccc_learning")
        self._pending: Optional[Future[np.ndarray]] = None
        self._plan: Optional[tuple[int, TrialPlan, float]] = None
        self._learning: Optional[TrialLearning] = None
        self.update_seconds: list[float] = []

    def law_problem(self, law_values: Mapping[str, Any]) -> Optional[str]:
        """The learning bound under a proposed law change (a new ki changes ``S``)."""
        current = parameter_values(self._node, LEARNING_PARAMETERS)
        return learning_problem(current, law_values, self.dt)

    def _apply(self, values: Mapping[str, Any]) -> None:
        self.settings = settings_from_parameters(values)
        self._node.get_logger().info(
            "learning: " + ", ".join(f"{name}={values[name]}" for name in LEARNING_PARAMETERS)
        )

    # the path ---------------------------------------------------------------------------------
    def on_description(self, text: str, t0_ns: int, rate: float) -> None:
        """A new path: its trial plan (none: the whole path after its approach is one trial)."""
        try:
            trials = json.loads(text).get("trials")
            plan = TrialPlan.from_dict(trials) if trials is not None else None
        except (ValueError, AttributeError) as exc:
            self._node.get_logger().error(f"learning off for this path: {exc}")
            plan = None
        if self._plan is not None and self._plan[0] == t0_ns:
            return
        self._plan = (t0_ns, plan, rate) if plan is not None else None
        self._learning = None

    def _start(self, reference: Any) -> Optional[TrialLearning]:
        """The trial clock and first table, once the first trial's reference is all here."""
        t0_ns, plan, rate = self._plan  # type: ignore[misc]
        samples = plan.samples_per_trial(rate)
        first_ns = t0_ns + int(round(plan.first_sample(rate) * 1e9 / rate))
        held = reference.samples
        if held is None:
            return None
        rows = np.flatnonzero(held.t_ns >= first_ns)[:samples]
        if len(rows) < samples:
            return None  # the rest of the first trial has not arrived yet
        table = self._initial_table(held.position[rows], samples)
        return TrialLearning(TrialClock(first_ns, rate, samples, plan.repetitions), table)

    def _initial_table(self, positions: np.ndarray, samples: int) -> np.ndarray:
        settings, law = self.settings, self._law_values()
        if settings.load_file:
            try:
                table = load_table(settings.load_file, self.dt, samples)
                self._node.get_logger().info(f"learning starts from {settings.load_file}")
                return table
            except ValueError as exc:
                self._node.get_logger().error(f"{exc}; learning starts afresh")
        if settings.model_inverse:
            static, velocity = feedforward_gains(law)
            return model_inverse_feedforward(
                positions,
                loops_from_parameters(law, self.dt),
                self.dt,
                settings.gains.q_cutoff_hz,
                static,
                velocity,
            )
        return np.zeros((samples, 2))

    # per sample -------------------------------------------------------------------------------
    def feedforward(self, t_ns: int, out: Any, reference: Any) -> Optional[np.ndarray]:
        """The learned feed-forward (V, (2,)) for this sample, or None when there is none."""
        settings = self.settings
        if self._plan is None or not (settings.enabled or settings.model_inverse):
            return None
        if self._learning is None:
            self._learning = self._start(reference)
            if self._learning is None:
                return None
        if self._pending is not None and self._pending.done():
            self._install(self._pending.result())
        value, completed = self._learning.step(
            t_ns, np.asarray(out.error).reshape(2), np.asarray(out.contour.vector).reshape(2)
        )
        if completed is not None:
            self._trial_done(completed)
        return value

    def _trial_done(self, completed: CompletedTrial) -> None:
        summary = completed.summary
        message = Float64MultiArray(
            data=[float(summary.trial), *summary.rms_error, summary.rms_contour,
                  summary.max_contour, float(summary.missing)]
        )
        message.layout.dim = [
            MultiArrayDimension(label=",".join(TRIAL_ERROR_FIELDS), size=len(message.data))
        ]
        self._publisher.publish(message)
        self._node.get_logger().info(
            f"trial {summary.trial}: RMS contour {summary.rms_contour * 1e9:.2f} nm, max "
            f"{summary.max_contour * 1e9:.2f} nm, RMS e_x / e_y {summary.rms_error[0] * 1e9:.2f} "
            f"/ {summary.rms_error[1] * 1e9:.2f} nm (controller estimate)"
        )
        if not self.settings.enabled:
            return
        problem = completed.problem(self.settings.max_error)
        if problem:
            self._node.get_logger().warning(
                f"trial {summary.trial} not learned from: {problem}; the table stays"
            )
            return
        law, gains = self._law_values(), self.settings.gains
        if self._workers is None:
            self._install(self._timed_update(law, gains, completed))
        else:
            self._pending = self._workers.submit(self._timed_update, law, gains, completed)

    def _timed_update(
        self, law: Mapping[str, Any], gains: LearningGains, completed: CompletedTrial
    ) -> np.ndarray:
        """The next table (the filter's responses are evaluated here too: ~5 ms a 3.6 s trial)."""
        start = time.perf_counter()
        loops = loops_from_parameters(law, self.dt)
        learning_filter = LearningFilter(loops, self.dt, gains, len(completed.error))
        table = learning_filter.update(completed.table, completed.error, completed.contour)
        self.update_seconds.append(time.perf_counter() - start)
        if self.settings.save_file:
            try:
                save_table(self.settings.save_file, table, self.dt, completed.trial + 1)
            except OSError as exc:
                self._node.get_logger().error(f"cannot save the learned feed-forward: {exc}")
        return table

    def _install(self, table: np.ndarray) -> None:
        self._pending = None
        if self._learning is not None:
            self._learning.install(table)

    def _on_reset(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Forget what was learned: the next trial starts from the model inverse (or zero)."""
        self._pending = None
        self._learning = None
        response.success, response.message = True, "learned feed-forward cleared"
        return response

    def shutdown(self) -> None:
        if self._workers is not None:
            self._workers.shutdown(wait=False, cancel_futures=True)
