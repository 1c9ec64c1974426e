# SPDX-License-Identifier: Apache-2.0
"""
``ccc_identify``: identify a stage through the stage driver's topics (simulated or real).

With the driver running and active and no controller (the driver takes one commander), it answers
every ``stage/position`` sample k with command k of the identification plan
(``ccc_commission.excitation.build_plan``) on ``stage/command``, records the positions, then runs
the offline estimator (``ccc_commission.identification.identify``) and writes the stage YAML,
sidecar, PNGs and Markdown (``ccc_commission.report.write_results``) into ``--output``, with
the raw record ``record.npz`` (``commands``, ``positions``: one row per sample).

    ccc_identify --output out/identified                      # the driver in the root namespace
    ccc_identify --output out/id --ros-args -r __ns:=/stage2  # a namespaced suite

The plan starts at 0 V, ramps to the bias, stays within bias +/- amplitude for the multisine and
within the cycle range, and ends with a ramp back to 0 V; every change is below the driver's slew
limit. Ctrl-C (SIGINT) or SIGTERM ramps from the last command to 0 V at the plan's ramp rate, then
exits without analysing; a second Ctrl-C exits at once (the driver then ramps to its safe value
on its command timeout). In lockstep the run takes as long as the round trips (about 20-40 s); in
real time the plan's duration (24 s by default) and the transport delay shows as one more sample.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import signal
import sys
import time
from typing import Optional, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, Vector3Stamped
import numpy as np
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from ccc_commission.excitation import build_plan, ExcitationConfig, Plan
from ccc_common import qos, topics

NODE_NAME = "ccc_identify"


class IdentifyNode(Node):
    """Answers each position sample with the plan's next command and records the samples."""

    def __init__(self, plan: Plan, **node_options) -> None:
        super().__init__(NODE_NAME, **node_options)
        self.plan = plan
        count = plan.commands.shape[0]
        self.positions = np.full((count, 2), np.nan)
        self.stamps_ns = np.zeros(count, dtype=np.int64)
        self.received = 0  # distinct samples recorded
        self.stopping = False  # Ctrl-C: ramp to 0 V instead of the plan
        self.stopped = False  # the ramp reached 0 V
        self.ramp_samples = 0
        self._last_stamp: Optional[int] = None
        self._last_command = np.zeros(2)
        self._answer: Optional[Vector3Stamped] = None
        self._ramp_step = plan.config.ramp_rate_v_per_s * plan.config.dt
        self._publisher = self.create_publisher(Vector3Stamped, topics.COMMAND, qos.STREAM)
        self.create_subscription(PointStamped, topics.POSITION, self._on_position, qos.STREAM)
        # the driver's counters (cumulative, once a second): in real time a command that missed
        # its period is applied a period later, and the record no longer matches the plan
        namespace = self.get_namespace().rstrip("/")
        self._status_name = f"{namespace}/stage_driver: stage"
        self.driver_status: list[dict[str, str]] = []
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, 10)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            # counted from the first report after this tool answered: a real-time driver counts
            # every tick before it as late
            if status.name == self._status_name and self.received > 0:
                self.driver_status.append({kv.key: kv.value for kv in status.values})

    @property
    def last_command(self) -> tuple[float, float]:
        """The command last sent (V)."""
        return float(self._last_command[0]), float(self._last_command[1])

    @property
    def done(self) -> bool:
        """Every command of the plan answered (or the Ctrl-C ramp finished)."""
        return self.stopped or self.received >= self.plan.commands.shape[0]

    def _on_position(self, msg: PointStamped) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if stamp == self._last_stamp:
            if self._answer is not None:  # a lockstep retransmission: the same answer again
                self._publisher.publish(self._answer)
            return
        self._last_stamp = stamp
        if self.stopping:
            change = np.clip(-self._last_command, -self._ramp_step, self._ramp_step)
            command = self._last_command + change
            self.ramp_samples += 1
            self.stopped = bool(np.all(command == 0.0))
        elif self.received < self.plan.commands.shape[0]:
            k = self.received
            self.positions[k] = (msg.point.x, msg.point.y)
            self.stamps_ns[k] = stamp
            self.received += 1
            command = self.plan.commands[k]
        else:
            command = np.zeros(2)  # the plan ended at 0 V: hold it until the tool exits
        self._last_command = np.asarray(command, dtype=float)
        answer = Vector3Stamped()
        answer.header.stamp = msg.header.stamp
        answer.header.frame_id = msg.header.frame_id
        answer.vector.x, answer.vector.y = float(command[0]), float(command[1])
        self._answer = answer
        self._publisher.publish(answer)


def lost_samples(stamps_ns: np.ndarray, period_s: float) -> int:
    """Samples missing between consecutive stamps (a realtime run that lost or skipped ticks)."""
    steps = np.diff(stamps_ns) / (period_s * 1e9)
    return int(np.clip(np.rint(steps) - 1, 0, None).sum())


def driver_problem(statuses: Sequence[dict[str, str]], samples: int) -> str:
    """
    Why the driver's record does not match the plan ("" when it does, or cannot be told).

    From its /diagnostics counters over the run: commands that missed their period in real time
    (applied a period late), skipped ticks.
    """
    if len(statuses) < 2:
        return ""
    first, last = statuses[0], statuses[-1]
    late = int(last.get("late_commands", 0)) - int(first.get("late_commands", 0))
    skipped = int(last.get("skipped_ticks", 0)) - int(first.get("skipped_ticks", 0))
    if late > max(2, 0.001 * samples) or skipped:
        return (
            f"the driver ({last.get('mode', '?')}) counted {late} late commands and {skipped} "
            "skipped ticks during the run: the stage did not get the plan's input at the plan's "
            "times; run the driver in lockstep (mode:=lockstep), or this tool on a less loaded "
            "machine beside a real-time driver"
        )
    return ""


def run_plan(plan: Plan, args: Optional[Sequence[str]] = None, timeout_s: float = 600.0) -> (
    tuple[np.ndarray, bool]
):
    """
    Run ``plan`` through the driver; ``(positions (n, 2) m, completed)``.

    ``completed`` is False after Ctrl-C / SIGTERM (the ramp to 0 V has then been sent) or when no
    sample arrived for ``timeout_s`` of wall time (the driver is not running, not active, or a
    controller already commands it).
    """
    rclpy.init(args=None if args is None else list(args),
               signal_handler_options=SignalHandlerOptions.NO)
    interrupts = []
    previous = {
        sig: signal.signal(sig, lambda number, _frame: interrupts.append(number))
        for sig in (signal.SIGINT, signal.SIGTERM)
    }
    node = IdentifyNode(plan)
    executor = EventsExecutor()  # keeps up with lockstep round trips; the default one does not
    executor.add_node(node)
    last_progress, last_count, last_report = time.monotonic(), -1, 0.0
    try:
        while not node.done:
            if len(interrupts) >= 2:
                break
            if interrupts and not node.stopping:
                node.get_logger().warning("interrupted: ramping to 0 V, then exiting")
                node.stopping = True
            executor.spin_once(timeout_sec=0.05)
            now = time.monotonic()
            if node.received != last_count:
                last_count, last_progress = node.received, now
            elif now - last_progress > timeout_s:
                node.get_logger().error(
                    f"no stage/position sample for {timeout_s:.0f} s: is the stage driver "
                    "running and active, with no controller commanding it?"
                )
                break
            if now - last_report > 5.0:
                last_report = now
                node.get_logger().info(
                    f"{node.received} / {plan.commands.shape[0]} samples "
                    f"({100.0 * node.received / plan.commands.shape[0]:.0f} %)"
                )
        if node.stopping:
            x, y = node.last_command
            node.get_logger().warning(
                f"stopped: last command ({x:.4f}, {y:.4f}) V after {node.ramp_samples} samples "
                "of ramp"
            )
        completed = node.received >= plan.commands.shape[0] and not node.stopping
        if completed:
            seen = len(node.driver_status)
            deadline = time.monotonic() + 2.5  # the driver reports once a second
            while len(node.driver_status) == seen and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
            problem = driver_problem(node.driver_status, plan.commands.shape[0])
            if problem:
                node.get_logger().error(problem)
                completed = False
            lost = lost_samples(node.stamps_ns, plan.config.dt)
            if lost:
                node.get_logger().error(
                    f"{lost} samples were lost or skipped between stamps: the record is not the "
                    "plan's; run the driver in lockstep or on a less loaded machine"
                )
                completed = False
        return node.positions.copy(), completed
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def argument_parser() -> argparse.ArgumentParser:
    """The command line of ``ccc_identify`` (``--ros-args ...`` is passed to rclpy)."""
    defaults = ExcitationConfig()
    parser = argparse.ArgumentParser(
        prog="ccc_identify",
        description="Identify the stage through the stage driver's topics (driver active, no "
        "controller running) and write its model, plots and summary.",
    )
    parser.add_argument("--output", required=True, help="output directory (created)")
    parser.add_argument("--bias", type=float, default=defaults.bias_v,
                        help="V, multisine operating point")
    parser.add_argument("--amplitude", type=float, default=defaults.amplitude_v,
                        help="V, largest multisine deviation from the bias")
    parser.add_argument("--cycle-low", type=float, default=defaults.cycle_low_v,
                        help="V, hysteresis cycle low end")
    parser.add_argument("--cycle-high", type=float, default=defaults.cycle_high_v,
                        help="V, hysteresis cycle high end (keep the position in the sensor "
                        "range)")
    parser.add_argument("--max-slew", type=float, default=defaults.max_slew_v_per_s,
                        help="V/s, fastest command change (below the driver's slew_rate)")
    parser.add_argument("--periods", type=int, default=defaults.periods,
                        help="multisine periods averaged")
    parser.add_argument("--hold", type=float, default=defaults.hold_s,
                        help="s at the bias for the creep step")
    parser.add_argument("--rate", type=float, default=defaults.sample_rate_hz,
                        help="Hz, the driver's control_rate")
    parser.add_argument("--template", default=None,
                        help="stage YAML with the known data-sheet values (default ccc_sim's)")
    parser.add_argument("--true-model", default=None,
                        help="stage YAML of the true stage (simulation), for the summary table")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    parser.add_argument("--timeout", type=float, default=30.0,
                        help="s of wall time without a sample before giving up")
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Console entry point; 0 when the model was written, 1 on bad input, 2 when interrupted."""
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = []
    if "--ros-args" in argv:
        index = argv.index("--ros-args")
        argv, ros_args = argv[:index], argv[index:]
    options = argument_parser().parse_args(argv)
    from ccc_sim.model import StageParams

    try:
        config = ExcitationConfig(
            sample_rate_hz=options.rate,
            bias_v=options.bias,
            amplitude_v=options.amplitude,
            cycle_low_v=options.cycle_low,
            cycle_high_v=options.cycle_high,
            max_slew_v_per_s=options.max_slew,
            ramp_rate_v_per_s=min(ExcitationConfig().ramp_rate_v_per_s, options.max_slew),
            periods=options.periods,
            hold_s=options.hold,
        )
        plan = build_plan(config)
        template = StageParams.from_yaml(options.template) if options.template else None
        truth = StageParams.from_yaml(options.true_model) if options.true_model else None
    except (ValueError, OSError) as error:
        print(f"ccc_identify: {error}", file=sys.stderr)
        return 1
    print(
        f"ccc_identify: {plan.commands.shape[0]} samples ({plan.duration_s:.1f} s of stage "
        f"time), commands {plan.commands.min():.3f} .. {plan.commands.max():.3f} V",
        flush=True,
    )
    started = time.monotonic()
    positions, completed = run_plan(plan, ["ccc_identify", *ros_args], options.timeout)
    if not completed:
        print("ccc_identify: the run did not complete; nothing written", file=sys.stderr)
        return 2
    measured = time.monotonic() - started
    output = pathlib.Path(options.output)
    output.mkdir(parents=True, exist_ok=True)
    # the raw record first, so a failed analysis can be repeated offline
    np.savez(output / "record.npz", commands=plan.commands, positions=positions)
    from ccc_commission.identification import identify
    from ccc_commission.report import write_results

    try:
        identification = identify(plan, positions, template)
        paths = write_results(identification, options.output, truth, plots=not options.no_plots)
    except ValueError as error:
        print(f"ccc_identify: {error}", file=sys.stderr)
        return 1
    fit = identification.axes
    print(
        f"ccc_identify: run {measured:.1f} s, analysis {time.monotonic() - started - measured:.1f}"
        f" s; resonance {fit[0].resonance_hz:.1f} / {fit[1].resonance_hz:.1f} Hz, damping "
        f"{fit[0].damping:.4f} / {fit[1].damping:.4f}, static gain "
        + " / ".join(f"{q.static_gain_m_per_v * 1e6:.3f}" for q in identification.quasi_static)
        + f" um/V; wrote {paths['stage']}",
        flush=True,
    )
    return 0 if all(math.isfinite(f.resonance_hz) for f in fit) else 1


if __name__ == "__main__":
    sys.exit(main())
