# SPDX-License-Identifier: Apache-2.0
"""
The main job: the paper's experiment on the simulated stage, through the real nodes.

For each preset (``line_circle``, ``tangent_circle``) and controller (``pi``, ``pi+ccc``) it runs
the trajectory publisher, the controller and the stage driver in lockstep (the driver owns
``/clock``, so the run does not depend on CPU load) plus the bag recorder, waits for the path to
finish while showing progress, stops everything, then runs ``ccc_report`` over the four bags and
prints the summary table. Output: ``OUT/<preset>_<controller>/`` (a rosbag2 bag per run) and
``OUT/report.md``.

By default the four nodes of a run are composed in this process (:mod:`ccc_bringup.container`:
the same node classes, parameter files and topics, intra-process delivery), which is about 4x
faster than one process per node (docs/performance.md); ``--processes`` starts them as separate
processes as ``ccc_bringup`` does, with the same results.

``--preset`` runs a scan (``raster``, ``spiral``, ``lissajous``) or one of the paper's presets,
``--path-file`` a program (G-code or CSV, e.g. ``examples/lettering.ngc``) in the same way.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import os
from pathlib import Path
import random
import shutil
import sys
import threading
import time
from typing import Any, Mapping, Optional, Sequence, Union

import yaml

from ccc_bringup.launcher import parse_set, start_suite, stop_all
from ccc_bringup.suite import SUITE
from ccc_paths.presets import build_path, PATH_PRESETS, PresetParams, PRESETS
from ccc_tools.offline_experiment import CONTROLLERS

REALTIME_MARGIN_S = 3.0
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

        rclpy.init(args=[])  # the demo's own command line is not for rcl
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


#: A run's path: a preset or scan name, or a program file (G-code or CSV) for ``path_file``.
PathChoice = Union[str, Path]


def path_overrides(path: PathChoice) -> dict[str, Any]:
    """The trajectory publisher's parameters that select ``path``."""
    if isinstance(path, Path):
        return {"path_file": str(path.resolve())}
    return {"preset": path}


def path_duration(path: PathChoice, values: Optional[Mapping[str, Any]] = None) -> float:
    """
    The path's duration (s) as the trajectory publisher plans it.

    From its shipped parameters with ``values`` (trajectory publisher parameters) on top.
    """
    from ccc_common.parameter_table import defaults
    from ccc_paths.parameters import path_params_from_parameters, TABLE
    from ccc_paths.program_path import load_source, source_from_parameters
    from ccc_paths.toolpath import ProgramError

    from ccc_paths.repetition import repeat_path

    parameters = {**defaults(TABLE), **(values or {}), **path_overrides(path)}
    try:
        if not isinstance(path, Path):
            planned = build_path(path, path_params_from_parameters(parameters))
        else:
            sensor_range = PresetParams().sensor_range
            source = source_from_parameters(parameters)
            planned = load_source(source, (0.0, 0.0), (sensor_range, sensor_range))
        rate = float(parameters["sample_rate"])
        return repeat_path(planned, int(parameters["repetitions"]), rate)[0].duration
    except (ProgramError, ValueError) as error:
        raise RuntimeError(f"cannot run {path}: {error}") from None


@dataclass(frozen=True)
class RunSettings:
    """What every run of one invocation shares."""

    rate: float = 1000.0
    seed: int = 0
    #: the simulated stage (ccc_sim YAML) the driver runs; None: ccc_sim's shipped stage
    stage_model: Optional[Path] = None
    #: parameters per node on top of its shipped file (a designed controller file's values, a
    #: circle's diameter): {"ccc_controller": {...}, "trajectory_publisher": {...}, ...}
    node_values: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    #: real time (the driver's clock paces the loop) instead of lockstep; composed runs only
    realtime: bool = False


def controller_file_values(path: Path) -> dict[str, Any]:
    """The ``ccc_controller`` section of a parameter file (``--params-file`` format)."""
    try:
        document = yaml.safe_load(path.read_text(encoding="utf-8"))
        return dict(document["ccc_controller"]["ros__parameters"])
    except (OSError, yaml.YAMLError, KeyError, TypeError) as error:
        raise RuntimeError(
            f"{path}: not a ccc_controller parameter file ({error}); it needs "
            "ccc_controller: ros__parameters: ..."
        ) from None


def shaping_values(noise_shaping: bool, frequency_hz: Optional[float]) -> dict[str, Any]:
    """The stage driver's noise-shaping parameters (a frequency alone switches it on)."""
    values: dict[str, Any] = {}
    if noise_shaping or frequency_hz is not None:
        values["dac_noise_shaping"] = True
    if frequency_hz is not None:
        values["noise_shaping_frequency"] = float(frequency_hz)
    return values


def run_overrides(
    path: PathChoice, controller: str, settings: RunSettings, duration: float, subscribers: int
) -> dict[str, dict[str, Any]]:
    rate = settings.rate
    driver: dict[str, Any] = {
        "control_rate": rate,
        "seed": settings.seed,
        # real time: the path starts start_delay (1 s) after it is published; leave room
        "duration": duration + (REALTIME_MARGIN_S if settings.realtime else 0.0),
        # everyone who must see sample 0 is matched first (controller, recorder, progress), and
        # the start delay lets the recorder match the controller's topics as well
        "wait_for_subscribers": subscribers,
        "start_delay": 1.5 if subscribers > 2 else 0.3,
    }
    if settings.stage_model is not None:
        driver["model_file"] = str(settings.stage_model.resolve())
    extra = settings.node_values
    return {
        "trajectory_publisher": {
            **extra.get("trajectory_publisher", {}),
            **path_overrides(path),
            "sample_rate": rate,
        },
        "ccc_controller": {
            **extra.get("ccc_controller", {}),
            "cross_coupling": controller == "pi+ccc",
            "control_rate": rate,
        },
        "stage_driver": {**extra.get("stage_driver", {}), **driver},
    }


def runs(
    paths: Sequence[PathChoice],
    controllers: Sequence[str],
    path_values: Optional[Mapping[str, Any]] = None,
):
    for path in paths:
        duration = path_duration(path, path_values)
        label = path.stem if isinstance(path, Path) else path
        for controller in controllers:
            yield path, controller, duration, run_name(label, controller)


def fresh_bag(out: Path, name: str) -> Path:
    bag = out / name
    if bag.exists():
        shutil.rmtree(bag)
    return bag


def show_progress(name: str, stage_time_s: float, duration: float, reported: list[int]) -> None:
    fraction = min(max(stage_time_s, 0.0) / duration, 1.0)
    if sys.stdout.isatty():
        bar = "#" * int(fraction * 30)
        print(
            f"\r{name:<28} [{bar:<30}] {100 * fraction:5.1f} %  "
            f"t={max(stage_time_s, 0):5.2f}/{duration:.1f} s",
            end="",
            flush=True,
        )
    elif int(fraction * 4) > reported[0]:  # a log, not a terminal: a line per quarter
        reported[0] = int(fraction * 4)
        print(f"{name:<28} {25 * reported[0]:3d} %", flush=True)


def show_done(name: str, samples: int, started: float) -> None:
    print(
        f"{chr(13) if sys.stdout.isatty() else ''}{name:<28} done: {samples} "
        f"samples in {time.monotonic() - started:5.1f} s{'':<20}",
        flush=True,
    )


def run_all_composed(
    out: Path,
    settings: RunSettings,
    presets: Sequence[PathChoice],
    controllers: Sequence[str],
    verbose: bool,
) -> list[Path]:
    """
    Each run's recorder, publisher, controller and driver composed in this process.

    In real time the process takes the stage driver's real-time policy (``--set
    stage_driver:realtime_priority:=80`` ...) before rclpy starts, as ``ccc_container`` does; it
    holds for every run of the invocation.
    """
    import rclpy
    from rclpy.logging import LoggingSeverity, set_logger_level

    from ccc_bringup.container import compose, policy_source
    from ccc_common import realtime
    from ccc_common.node_main import report_policy, spin_nodes, start_policy

    bags = []
    planned = list(runs(presets, controllers, settings.node_values.get("trajectory_publisher")))
    policy: Optional[list[Any]] = None
    if settings.realtime and planned:
        preset, controller, duration, _ = planned[0]
        source = policy_source(
            SUITE, False, run_overrides(preset, controller, settings, duration, 2), ""
        )
        if source is not None:
            try:
                policy = [start_policy(*source), source[1]]
            except ValueError as error:  # a value the real-time table refuses
                raise RuntimeError(f"{source[1]}: {error}") from None
    rclpy.init(args=[])  # the demo's own command line is not for rcl
    if not verbose:  # as with --processes, the nodes' output only on request; warnings always
        for logger in ("bag_recorder", *(spec.executable for spec in SUITE)):
            set_logger_level(logger, LoggingSeverity.WARN)
        # rclpy's LifecycleNode.destroy_node leaves its /rosout publisher registered, so the
        # second run's stage_driver gets "Publisher already registered" (harmless: same name)
        set_logger_level("rcl.logging_rosout", LoggingSeverity.ERROR)
    try:
        for preset, controller, duration, name in planned:
            bag = fresh_bag(out, name)
            started = time.monotonic()
            overrides = run_overrides(preset, controller, settings, duration, subscribers=2)
            nodes, bus = compose(
                lockstep=not settings.realtime, overrides=overrides, record=str(bag)
            )
            driver = nodes[-1]
            fifo = False
            if policy is not None:
                outcome = policy[0] = report_policy(nodes, policy[0], policy[1])
                fifo = outcome.fifo
            reported = [0]
            last_shown = [0.0]

            def finished() -> bool:
                if time.monotonic() - last_shown[0] > 0.25:
                    last_shown[0] = time.monotonic()
                    show_progress(name, driver.k / settings.rate, duration, reported)
                if time.monotonic() - started > 30.0 + duration * RUN_TIMEOUT_FACTOR:
                    raise RuntimeError(
                        f"{name}: no progress past sample {driver.k}; {_stall_state(nodes)}"
                    )
                return driver.finished

            try:
                spin_nodes(
                    nodes,
                    bus,
                    until=finished,
                    spin_window_ns=realtime.spin_window_ns(fifo),
                    collector=realtime.PROCESS_COLLECTOR,
                )
                # the last /diagnostics and /clock come through DDS: take them too
                settle = time.monotonic() + 0.2
                spin_nodes(nodes, bus, until=lambda: time.monotonic() > settle)
            finally:
                for node in reversed(nodes):
                    node.destroy_node()
            show_done(name, driver.counts["samples"], started)
            bags.append(bag)
    finally:
        rclpy.try_shutdown()
        if realtime.PROCESS_COLLECTOR is not None:
            realtime.PROCESS_COLLECTOR.deactivate()
            realtime.PROCESS_COLLECTOR = None
    return bags


def _stall_state(nodes: Sequence[Any]) -> str:
    """What a stalled composed lockstep run waits for (the controller's view of it)."""
    from rclpy.time import Time

    controller = next(n for n in nodes if n.get_name() == "ccc_controller")
    reference = controller.reference
    samples = reference.samples
    pending = controller._pending
    pending_s = None if pending is None else Time.from_msg(pending.header.stamp).nanoseconds / 1e9
    return (
        f"controller: pending sample {pending_s}"
        f", reference t0 {reference.t0_ns} ns, end {reference.end_ns} ns, "
        f"{0 if samples is None else len(samples)} samples up to "
        f"{None if samples is None else int(samples.t_ns[-1])} ns, counts {controller.counts}"
    )


def run_all(
    out: Path,
    settings: RunSettings,
    presets: Sequence[PathChoice],
    controllers: Sequence[str],
    verbose: bool,
) -> list[Path]:
    """Each node of each run in its own process, as ``ccc_bringup`` starts them."""
    bags = []
    progress = Progress()
    try:
        for preset, controller, duration, name in runs(
            presets, controllers, settings.node_values.get("trajectory_publisher")
        ):
            bag = fresh_bag(out, name)
            overrides = run_overrides(preset, controller, settings, duration, subscribers=3)
            progress.reset()
            started = time.monotonic()
            processes = start_suite(
                lockstep=True, overrides=overrides, record=str(bag), echo=verbose
            )
            try:
                _wait_for_end(progress, duration, processes, name, started)
            finally:
                stop_all(processes)
            show_done(name, progress.samples, started)
            bags.append(bag)
    finally:
        progress.close()
    return bags


def _wait_for_end(
    progress: Progress, duration: float, processes, name: str, started: float
) -> None:
    deadline = started + 30.0 + duration * RUN_TIMEOUT_FACTOR
    reported = [0]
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
        show_progress(name, progress.stamp_s, duration, reported)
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
        "--preset",
        choices=PATH_PRESETS,
        action="append",
        help="a preset or scan instead of the paper's two (repeatable)",
    )
    parser.add_argument(
        "--path-file",
        type=Path,
        action="append",
        help="a program (G-code .ngc/.gcode/.nc/.tap or CSV) instead (repeatable); placed and "
        "planned with the trajectory publisher's shipped parameters",
    )
    parser.add_argument(
        "--controller", choices=CONTROLLERS, action="append", help="only this controller"
    )
    parser.add_argument(
        "--stage-model",
        type=Path,
        help="the simulated stage to run (a ccc_sim stage YAML, e.g. an identified one); "
        "default: ccc_sim's config/stage.yaml",
    )
    parser.add_argument(
        "--controller-params",
        type=Path,
        help="a ccc_controller parameter file applied on top of the shipped one (e.g. the "
        "design of ccc_commission)",
    )
    parser.add_argument(
        "--noise-shaping",
        action="store_true",
        help="the stage driver's noise-shaped DAC output (dac_noise_shaping)",
    )
    parser.add_argument(
        "--noise-shaping-frequency",
        type=float,
        help="Hz: the resonance the shaped DAC noise avoids (default the driver's, 400 Hz)",
    )
    parser.add_argument(
        "--realtime",
        action="store_true",
        help="real time at --rate (composed) instead of lockstep: results depend on the load",
    )
    parser.add_argument("--verbose", action="store_true", help="show the nodes' output")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NODE:PARAM:=VALUE",
        help="a parameter of one node on top of the files, as ccc_bringup takes it, e.g. "
        "trajectory_publisher:frequency:=10.0 (repeatable)",
    )
    parser.add_argument(
        "--processes",
        action="store_true",
        help="one process per node (as ccc_bringup starts them) instead of composed in this one",
    )
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(100, 199)))
    args.out.mkdir(parents=True, exist_ok=True)
    how = "one process per node" if args.processes else "composed in one process"
    print(
        f"ccc experiment through the nodes ({'real time' if args.realtime else 'lockstep'}, "
        f"{args.rate:g} Hz, {how}, "
        f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']})"
    )
    presets = [*(args.preset or ()), *(args.path_file or ())] or list(PRESETS)
    controllers = args.controller or CONTROLLERS
    try:
        node_values: dict[str, dict[str, Any]] = {
            "ccc_controller": (
                controller_file_values(args.controller_params) if args.controller_params else {}
            ),
            "stage_driver": shaping_values(args.noise_shaping, args.noise_shaping_frequency),
        }
        try:
            overrides = parse_set(args.set)
        except ValueError as exc:
            raise RuntimeError(str(exc)) from None
        unknown = sorted(set(overrides) - {spec.executable for spec in SUITE})
        if unknown:
            raise RuntimeError(
                f"--set names unknown node(s) {unknown}; the nodes are "
                f"{[spec.executable for spec in SUITE]}"
            )
        for node, values in overrides.items():
            node_values[node] = {**node_values.get(node, {}), **values}
        settings = RunSettings(args.rate, args.seed, args.stage_model, node_values,
                               realtime=args.realtime)
        if args.realtime and args.processes:
            raise RuntimeError("--realtime runs composed: drop --processes")
        run = run_all if args.processes else run_all_composed
        bags = run(args.out, settings, presets, controllers, args.verbose)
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
