# SPDX-License-Identifier: Apache-2.0
"""Offline benchmark of the closed loop (results are written down in docs/performance.md).

Plant + controller steps per second, one run and batched (B gain sets in one batch), on one core
and split over both cores (``--processes 2``). The nodes (lockstep and real time, separate
processes and composed, each beside a bare pair) are benchmarked by bench/bench_middleware.py.

    python bench/bench_closed_loop.py [--processes 2] [--json FILE]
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--processes", type=int, default=2)
    parser.add_argument("--json", help="also write the results to this file")
    args = parser.parse_args()
    results = {"offline": offline(args.processes)}
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(results, handle, indent=2)


if __name__ == "__main__":
    main()
