# SPDX-License-Identifier: Apache-2.0
"""
``trajectory_publisher``: plans a preset path or a program file and publishes it.

Topics and parameters: docs/interfaces.md. With ``path_file`` set, the program (G-code or CSV)
is read, placed (``path_scale``, ``path_offset_x/_y``, ``path_rotation``), checked against the
sensor range and feed-planned (``max_speed``, ``max_acceleration``, ``max_jerk``,
``contour_tolerance``) when the node is created (ccc_paths.program_path): a program that cannot
run stops the node with one error line naming file:line:column, before anything is published.

- ``/ccc/path`` (nav_msgs/Path, latched): the whole path at the control rate, for RViz and reports;
- ``/ccc/path_description`` (std_msgs/String JSON, latched): exact geometry, preset and parameters;
- ``/ccc/reference`` (trajectory_msgs/MultiDOFJointTrajectory, latched chunks): what the controller
tracks, sent at start ahead of time (the controller publishes ``/ccc/setpoint``, the sample it
used, so this node has no per-sample work and no timer).

The path starts at ``start`` (automatic: on start-up; ``service``: on ``~/start``). In real time
its start time is ``now + start_delay`` so the reference reaches the controller before it is
needed; under ``use_sim_time`` (lockstep) it starts at the current simulated time, before the
driver's first sample.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from typing import Any, Optional

from nav_msgs.msg import Path as PathMsg
from rclpy.node import Node
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ccc_common import qos, topics
from ccc_common.node_main import run
from ccc_common.parameter_table import names
from ccc_common.ros_parameters import declare_table, install_validated_parameters, parameter_values
from ccc_paths.parameters import (
    NODE_NAME,
    path_params_from_parameters,
    PATH_TABLE,
    TABLE,
    validate_parameters,
)
from ccc_paths.path import ContourPath
from ccc_paths.presets import build_path, PresetParams
from ccc_paths.program_path import (
    feed_cap_note,
    load_source,
    ProgramSource,
    source_from_parameters,
)
from ccc_paths.reference import (
    NS_PER_S,
    Reference,
    reference_from_path,
    sample_count,
    sample_count_problem,
    sample_times_ns,
)
from ccc_paths.reference_codec import path_message, reference_chunk_message
from ccc_paths.repetition import repeat_path, repeat_reference, TrialPlan
from ccc_paths.scan import ScanParams


#: m: the sensor range 0..50 um per axis; a program must stay inside it.
_SENSOR_RANGE = PresetParams().sensor_range


def path_description(
    path: ContourPath,
    t0_ns: int,
    preset: str,
    params: PresetParams | ScanParams | ProgramSource,
    sample_rate: float,
    trials: Optional[TrialPlan] = None,
) -> str:
    """
    ``/ccc/path_description``.

    The exact geometry plus what produced it; ``t0_ns`` is the start time in integer ns (a float of
    epoch seconds cannot hold ns).
    """
    description = path.to_dict()
    description.update(
        t0_ns=t0_ns,
        preset=preset,
        preset_params=dataclasses.asdict(params),
        sample_rate=sample_rate,
    )
    if trials is not None:
        description["trials"] = trials.to_dict()
    return json.dumps(description)


class TrajectoryPublisher(Node):
    """The trajectory_publisher node: publishes the preset path and its reference samples."""

    def __init__(self, intra_process: Any = None, **node_options: Any) -> None:
        """``node_options`` go to Node; the path topics are latched, so no intra-process bus."""
        super().__init__(NODE_NAME, **node_options)
        values = declare_table(self, TABLE)
        self.sample_rate = values["sample_rate"]
        self.chunk_size = values["chunk_size"]
        self.frame_id = values["frame_id"]
        self._names = names(PATH_TABLE)
        reason = validate_parameters(values)
        if reason:
            raise ValueError(f"invalid trajectory_publisher parameters: {reason}")
        install_validated_parameters(
            self,
            PATH_TABLE,
            lambda merged: validate_parameters({**merged, "sample_rate": self.sample_rate}),
            lambda _: None,
        )
        self._path_file = str(values["path_file"])
        self._path_format = str(values["path_format"])
        self._program: Optional[tuple[ProgramSource, ContourPath]] = None
        if self._path_file:
            try:
                self._program_path(values)
            except ValueError as error:  # ProgramError names file:line:column
                raise ValueError(f"cannot run path_file: {error}") from None

        self._path_pub = self.create_publisher(PathMsg, topics.PATH, qos.LATCHED)
        self._description_pub = self.create_publisher(String, topics.PATH_DESCRIPTION, qos.LATCHED)
        self._reference_pub = self.create_publisher(
            MultiDOFJointTrajectory, topics.REFERENCE, qos.REFERENCE
        )
        self._start_srv = self.create_service(Trigger, "~/start", self._on_start)
        self._reference: Optional[Reference] = None
        if self.get_parameter("start_mode").value == "auto":
            self.start()

    def _program_path(self, values: dict[str, Any]) -> tuple[ProgramSource, ContourPath]:
        """The planned program (t0 = 0), planned again only when its parameters changed."""
        source = source_from_parameters(
            {**values, "path_file": self._path_file, "path_format": self._path_format}
        )
        if self._program is None or self._program[0] != source:
            high = (_SENSOR_RANGE, _SENSOR_RANGE)
            self._program = (source, load_source(source, (0.0, 0.0), high))
            note = feed_cap_note(source)
            if note:
                self.get_logger().warning(f"{os.path.basename(self._path_file)}: {note}")
        return self._program

    def start(self) -> str:
        values = parameter_values(self, self._names)
        now_ns = self.get_clock().now().nanoseconds
        lockstep = self.get_parameter("use_sim_time").value
        t0_ns = now_ns if lockstep else now_ns + int(values["start_delay"] * NS_PER_S)
        params: PresetParams | ScanParams | ProgramSource
        if self._path_file:
            params, planned = self._program_path(values)
            path = planned.with_start_time(t0_ns / NS_PER_S)
            preset = os.path.basename(self._path_file)
        else:
            params = path_params_from_parameters(values)
            path = build_path(values["preset"], params, t0=t0_ns / NS_PER_S)
            preset = values["preset"]
        path, trials = repeat_path(path, int(values["repetitions"]), self.sample_rate)
        what = f"the {preset} path" + (
            f" repeated {trials.repetitions} times" if trials.repetitions > 1 else ""
        )
        problem = sample_count_problem(path.duration, self.sample_rate, what)
        if problem:
            raise ValueError(problem)
        count = sample_count(path.duration, self.sample_rate)
        ref = repeat_reference(
            reference_from_path(path, sample_times_ns(t0_ns, self.sample_rate, count)),
            trials,
            self.sample_rate,
        )
        self._description_pub.publish(
            String(data=path_description(path, t0_ns, preset, params, self.sample_rate, trials))
        )
        for start in range(0, len(ref), self.chunk_size):
            rows = slice(start, start + self.chunk_size)
            chunk = Reference(
                ref.t_ns[rows],
                ref.position[rows],
                ref.velocity[rows],
                ref.acceleration[rows],
                ref.tangent[rows],
                ref.curvature[rows],
            )
            self._reference_pub.publish(reference_chunk_message(t0_ns, chunk, self.frame_id))
        self._path_pub.publish(path_message(ref, self.frame_id))
        self._reference = ref
        summary = (
            f"{preset}: {len(ref)} samples at {self.sample_rate:g} Hz, "
            f"{path.duration:.3f} s, starting at t={t0_ns / NS_PER_S:.3f} s"
        )
        if trials.repetitions > 1:
            summary += (
                f"; {trials.repetitions} trials of {trials.trial_duration:.3f} s from "
                f"t0 + {trials.trial_start:.3f} s"
            )
        self.get_logger().info(f"published path {summary}")
        return summary

    def _on_start(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        try:
            response.message = self.start()
            response.success = True
        except ValueError as exc:
            response.success, response.message = False, f"cannot start: {exc}"
        return response


def main(args: Optional[list[str]] = None) -> int:
    return run(TrajectoryPublisher, args, name=NODE_NAME)


if __name__ == "__main__":
    sys.exit(main())
