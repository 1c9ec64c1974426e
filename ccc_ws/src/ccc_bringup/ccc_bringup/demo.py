# SPDX-License-Identifier: Apache-2.0
"""
The main job: the paper's experiment on the simulated stage, through the real nodes.

For each preset (``line_circle``, ``tangent_circle``) and controller (``pi``, ``pi+ccc``) it starts
the trajectory publisher, the controller and the stage driver as separate processes in lockstep
(the driver owns ``/clock``, so the run does not depend on CPU load) plus the bag recorder, waits
for the path to finish while showing progress, stops everything, then runs ``ccc_report`` over the
four bags and prints the summary table. Output: ``OUT/<preset>_<controller>/`` (a rosbag2 bag per
run) and ``OUT/report.md``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import random
import shutil
import sys
import threading
import time
from typing import Optional, Sequence

from ccc_bringup.launcher import start_suite, stop_all
from ccc_paths.presets import build_preset, PresetParams, PRESETS
from ccc_tools.offline_experiment import CONTROLLERS

RUN_TIMEOUT_FACTOR = 20.0  # a lockstep run slower than 1/20 of real time is stuck, not slow


def run_name(preset: str, controller: str) -> str:
    return f"{preset}_{controller.replace('+', '_')}"


class Progress:
    """Follows /stage/position stamps in this process to show how far a run is."""

    def __init__(self) -> None:
        from geometry_msgs.msg import PointStamped
        import rclpy
        from rclpy.node import Node

        from ccc_common.qos import STREAM

        rclpy.init()
        self._rclpy = rclpy
        self.node = Node("ccc_experiment_progress")
        self.stamp_s = -1.0
        self.samples = 0
        self.node.create_subscription(PointStamped, "/stage/position", self._on_position, STREAM)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _on_position(self, msg) -> None:
        self.stamp_s = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        self.samples += 1

    def _spin(self) -> None:
        while self._rclpy.ok():
            self._rclpy.spin_once(self.node, timeout_sec=0.1)

    def reset(self) -> None:
        self.stamp_s, self.samples = -1.0, 0

    def close(self) -> None:
        self.node.destroy_node()
        self._rclpy.try_shutdown()
        self._thread.join(timeout=2.0)


def run_all(
    out: Path,
    rate: float,
    seed: int,
    presets: Sequence[str],
    controllers: Sequence[str],
    verbose: bool,
) -> list[Path]:
    bags = []
    progress = Progress()
    try:
        for preset in presets:
            duration = build_preset(preset, PresetParams()).duration
            for controller in controllers:
                name = run_name(preset, controller)
                bag = out / name
                if bag.exists():
                    shutil.rmtree(bag)
                overrides = {
                    "trajectory_publisher": {"preset": preset, "sample_rate": rate},
                    "ccc_controller": {
                        "cross_coupling": controller == "pi+ccc",
                        "control_rate": rate,
                    },
                    # the controller, the recorder and our progress display must all see sample 0,
                    # and the recorder must have matched the controller's topics as well
                    "stage_driver": {
                        "control_rate": rate,
                        "seed": seed,
                        "duration": duration,
                        "wait_for_subscribers": 3,
                        "start_delay": 1.5,
                    },
                }
                progress.reset()
                started = time.monotonic()
                processes = start_suite(
                    lockstep=True, overrides=overrides, record=str(bag), echo=verbose
                )
                try:
                    _wait_for_end(progress, duration, processes, name, started)
                finally:
                    stop_all(processes)
                print(
                    f"{chr(13) if sys.stdout.isatty() else ''}{name:<28} done: {progress.samples} "
                    f"samples in {time.monotonic() - started:5.1f} s"
                    f"{'':<20}",
                    flush=True,
                )
                bags.append(bag)
    finally:
        progress.close()
    return bags


def _wait_for_end(
    progress: Progress, duration: float, processes, name: str, started: float
) -> None:
    deadline = started + 30.0 + duration * RUN_TIMEOUT_FACTOR
    reported = 0
    while progress.stamp_s < duration - 1e-9:
        dead = [p for p in processes if p.popen.poll() is not None]
        if dead:
            raise RuntimeError(
                f"{name}: {dead[0].name} exited with code {dead[0].popen.returncode} "
                "(rerun with --verbose to see its output)"
            )
        if time.monotonic() > deadline:
            raise RuntimeError(
                f"{name}: no progress past t={progress.stamp_s:.3f} s of {duration:.1f} s; "
                "is another ROS graph on this ROS_DOMAIN_ID? (rerun with --verbose)"
            )
        fraction = max(progress.stamp_s, 0.0) / duration
        if sys.stdout.isatty():
            bar = "#" * int(fraction * 30)
            print(
                f"\r{name:<28} [{bar:<30}] {100 * fraction:5.1f} %  "
                f"t={max(progress.stamp_s, 0):5.2f}/{duration:.1f} s",
                end="",
                flush=True,
            )
        elif int(fraction * 4) > reported:  # a log, not a terminal: a line per quarter
            reported = int(fraction * 4)
            print(f"{name:<28} {25 * reported:3d} %", flush=True)
        time.sleep(0.25)
    time.sleep(0.5)  # let the recorder take the last samples before the driver is stopped


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(
        prog="ccc_run_experiment", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument(
        "--out", type=Path, default=Path("out"), help="output folder (default out/)"
    )
    parser.add_argument(
        "--rate", type=float, default=1000.0, help="control rate (Hz), default 1000"
    )
    parser.add_argument("--seed", type=int, default=0, help="sensor-noise seed")
    parser.add_argument(
        "--preset", choices=PRESETS, action="append", help="only this preset (repeatable)"
    )
    parser.add_argument(
        "--controller", choices=CONTROLLERS, action="append", help="only this controller"
    )
    parser.add_argument("--verbose", action="store_true", help="show the nodes' output")
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(100, 199)))
    args.out.mkdir(parents=True, exist_ok=True)
    print(
        f"ccc experiment through the nodes (lockstep, {args.rate:g} Hz, "
        f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']})"
    )
    try:
        bags = run_all(
            args.out,
            args.rate,
            args.seed,
            args.preset or PRESETS,
            args.controller or CONTROLLERS,
            args.verbose,
        )
    except RuntimeError as exc:
        print(f"\nccc_run_experiment: {exc}", file=sys.stderr)
        return 1
    from ccc_tools import report

    print()
    code = report.main([*map(str, bags), "--out", str(args.out), "--csv"])
    print(f"\nbags: {', '.join(str(b) for b in bags)}\nreport: {args.out / 'report.md'}")
    return code


if __name__ == "__main__":
    sys.exit(main())
