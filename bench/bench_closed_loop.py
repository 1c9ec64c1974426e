# SPDX-License-Identifier: Apache-2.0
"""Benchmarks of the closed loop (results are written down in docs/performance.md).

1. offline: plant + controller steps per second, one run and batched (B gain sets in one batch),
   on one core and split over both cores (``--processes 2``);
2. across processes in real time: the driver at 500 Hz, 1 kHz and 2 kHz answered by the controller
   node: fraction of late commands and the round-trip latency distribution (from /diagnostics);
3. lockstep: simulated samples per second through the three processes.

    python bench/bench_closed_loop.py [--skip-ros] [--skip-offline]
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import time

import numpy as np

from ccc_controller.law import CrossCouplingController
from ccc_controller.parameters import with_defaults
from ccc_controller.parameters import config_and_gains_from_parameters
from ccc_tools.offline_experiment import controller_parameters
from ccc_sim.model import PiezoStage, StageParams, default_stage_yaml
from ccc_tools.tuning import gains_from_columns

RATE = 1000.0


def offline_steps_per_second(batch: int, steps: int) -> float:
    """Plant + controller steps per second (a step of B members counts B)."""
    values = controller_parameters("pi+ccc")
    config, gains = config_and_gains_from_parameters(with_defaults(values), 1.0 / RATE)
    # kci too: without it the batched law skips the contour integrator and times a cheaper law than the shipped one
    batched = gains_from_columns(np.full(batch, gains.kp[0]), np.full(batch, gains.ki[0]), np.full(batch, gains.kd[0]),
                                 np.full(batch, gains.kci[0]))
    law = CrossCouplingController(config, batched, batch=batch)
    stage = PiezoStage(StageParams.from_yaml(default_stage_yaml()), RATE, batch=batch, seed=0)
    reference, velocity = np.array([25e-6, 25e-6]), np.array([1e-6, 0.0])
    tangent, curvature = np.array([1.0, 0.0]), np.float64(0.0)
    start = time.perf_counter()
    for _ in range(steps):
        out = law.step(reference, velocity, tangent, curvature, stage.measure())
        stage.step(out.command)
    return batch * steps / (time.perf_counter() - start)


def _worker(args: tuple[int, int]) -> float:
    return offline_steps_per_second(*args)


def offline(processes: int) -> list[dict]:
    rows = []
    for batch, steps in ((1, 3000), (256, 400), (4096, 100), (16384, 40)):
        rate = offline_steps_per_second(batch, steps)
        rows.append({"batch": batch, "processes": 1, "steps_per_s": rate})
        print(f"offline  B={batch:>6}  1 process : {rate / 1e6:8.3f} M steps/s", flush=True)
    if processes > 1:
        for batch, steps in ((4096, 400), (16384, 100)):
            with multiprocessing.get_context("spawn").Pool(processes) as pool:
                # each worker times its own loop; they run at the same time, so the rates add up
                rate = sum(pool.map(_worker, [(batch, steps)] * processes))
            rows.append({"batch": batch, "processes": processes, "steps_per_s": rate})
            print(f"offline  B={batch:>6}  {processes} processes: {rate / 1e6:8.3f} M steps/s", flush=True)
    return rows


def realtime(rates: list[float], seconds: float) -> list[dict]:
    from ccc_bringup.testing import GraphClient, private_ros_env, start_suite, stop_all, wait_until
    from diagnostic_msgs.msg import DiagnosticArray

    rows = []
    for rate in rates:
        env = private_ros_env()
        client = GraphClient(env)
        arrays = client.collect(DiagnosticArray, "/diagnostics", 10)
        processes = start_suite(env=env, echo=False, overrides={
            "trajectory_publisher": {"sample_rate": rate, "start_delay": 2.0},
            "ccc_controller": {"control_rate": rate},
            "stage_driver": {"control_rate": rate, "duration": seconds + 2.0},
        })
        try:
            def driver_statuses() -> list:
                return [s for a in arrays for s in a.status if s.name == "/stage_driver: stage"]

            wait_until(lambda: any(s.message == "finished" for s in driver_statuses()[-1:]), seconds + 60.0,
                       f"the {rate:g} Hz run to finish", poll=0.2)
            values = {kv.key: kv.value for kv in driver_statuses()[-1].values}
        finally:
            stop_all(processes)
            client.close()
        row = {"rate_hz": rate, "samples": int(values["samples"]), "late_fraction": float(values["late_fraction"]),
               "missed_ticks": int(values.get("missed_ticks", 0)),
               "latency_p50_ms": float(values.get("latency_p50_ms", "nan")),
               "latency_p99_ms": float(values.get("latency_p99_ms", "nan")),
               "latency_max_ms": float(values.get("latency_max_ms", "nan"))}
        rows.append(row)
        print(f"realtime {rate:>6g} Hz: {row['samples']} samples, {100 * (1 - row['late_fraction']):6.2f} % on time, "
              f"round trip p50 {row['latency_p50_ms']:.3f} ms, p99 {row['latency_p99_ms']:.3f} ms, "
              f"max {row['latency_max_ms']:.3f} ms (last 5000 samples); the timer fell {row['missed_ticks']} ticks behind",
              flush=True)
    return rows


def lockstep(seconds: float) -> dict:
    from ccc_bringup.testing import GraphClient, private_ros_env, start_suite, stop_all, wait_until
    from geometry_msgs.msg import PointStamped

    from ccc_common.qos import STREAM

    env = private_ros_env()
    client = GraphClient(env)
    positions = client.collect(PointStamped, "/stage/position", STREAM)
    processes = start_suite(lockstep=True, env=env, echo=False, overrides={"stage_driver": {"duration": seconds,
                                                                                    "wait_for_subscribers": 2}})
    try:
        wait_until(lambda: len(positions) > 100, 60.0, "the first lockstep samples")
        t0, n0 = time.perf_counter(), len(positions)
        n = int(seconds * RATE)
        wait_until(lambda: len(positions) >= n, 120.0, "the lockstep run", poll=0.05)
        rate = (len(positions) - n0) / (time.perf_counter() - t0)
    finally:
        stop_all(processes)
        client.close()
    print(f"lockstep across 3 processes: {rate:,.0f} samples/s ({rate / RATE:.2f}x real time at 1 kHz)", flush=True)
    return {"lockstep_samples_per_s": rate}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--skip-ros", action="store_true")
    parser.add_argument("--skip-offline", action="store_true")
    parser.add_argument("--processes", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=10.0, help="length of each real-time run")
    parser.add_argument("--json", help="also write the results to this file")
    args = parser.parse_args()
    results: dict = {}
    if not args.skip_offline:
        results["offline"] = offline(args.processes)
    if not args.skip_ros:
        results["realtime"] = realtime([500.0, 1000.0, 2000.0], args.seconds)
        results["lockstep"] = lockstep(8.0)
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(results, handle, indent=2)


if __name__ == "__main__":
    main()
