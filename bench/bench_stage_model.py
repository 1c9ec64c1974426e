# SPDX-License-Identifier: Apache-2.0
"""Speed (and, with --accuracy, accuracy) of the simulated piezo stage ``ccc_sim.model``.

Speed: plant steps per second (stages x control periods per CPU second) on one core at a
1 kHz control rate, for B = 1, 256, 4096, 16384; ``step()`` alone and ``measure()`` + ``step()``
(one closed-loop sample). Accuracy: largest deviation (nm) of the true position from a 400 kHz /
1 MHz internal-rate reference for four input scenarios, per internal rate and control rate.

    python bench/bench_stage_model.py                 # speed at the shipped internal rate
    python bench/bench_stage_model.py --sweep         # speed at B=4096 per internal rate
    python bench/bench_stage_model.py --accuracy      # accuracy table (~30 s)
"""

from __future__ import annotations

import os

# one core: BLAS must not spread the small matrix products over threads
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import pathlib  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

try:
    from ccc_sim import model
except ImportError:  # run from a source checkout without the workspace sourced
    for package in ("ccc_common", "ccc_sim"):
        sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "ccc_ws" / "src" / package))
    from ccc_sim import model

CONTROL_RATE_HZ = 1000.0


def steps_per_second(params: model.StageParams, batch: int, with_measure: bool, repeats: int = 7) -> float:
    """Best of ``repeats`` blocks of ~0.15 s: batch * steps / CPU seconds of this process.

    CPU time (single-threaded BLAS) instead of wall time, so a machine shared with other jobs
    does not count their time; best-of rejects the cache disturbance they still cause.
    """
    stage = model.PiezoStage(params, CONTROL_RATE_HZ, batch=batch, seed=1)
    rng = np.random.default_rng(0)
    # a tracking-like operating point: parked near 20 um, small command changes (no slewing)
    u = 4.0 + 0.01 * rng.standard_normal((batch, 2))

    def run(steps: int) -> float:
        start = time.process_time()
        for _ in range(steps):
            if with_measure:
                stage.measure()
            stage.step(u)
        return time.process_time() - start

    block = max(5, int(0.15 / (run(50) / 50)))
    return max(batch * block / run(block) for _ in range(repeats))


def speed(params: model.StageParams) -> None:
    substeps = model.substeps_for(params, 1.0 / CONTROL_RATE_HZ)
    print(f"control rate {CONTROL_RATE_HZ:.0f} Hz, internal rate {params.internal_rate_hz:.0f} Hz -> "
          f"{substeps} sub-steps, {params.hysteresis_operators} play operators, "
          f"{model.creep_time_constants_s(params).size} creep lags")
    print(f"{'B':>6} {'step() [steps/s]':>18} {'measure()+step() [steps/s]':>28}")
    for batch in (1, 256, 4096, 16384):
        alone = steps_per_second(params, batch, with_measure=False)
        loop = steps_per_second(params, batch, with_measure=True)
        print(f"{batch:>6} {alone:>18.3e} {loop:>28.3e}")


def sweep(params: model.StageParams) -> None:
    print(f"B=4096 at {CONTROL_RATE_HZ:.0f} Hz control rate")
    print(f"{'internal Hz':>12} {'sub-steps':>9} {'step() [steps/s]':>18} {'measure()+step()':>18}")
    for rate in (1000.0, 2000.0, 5000.0, 10000.0, 20000.0):
        swept = dataclasses.replace(params, internal_rate_hz=rate)
        substeps = model.substeps_for(swept, 1.0 / CONTROL_RATE_HZ)
        print(f"{rate:>12.0f} {substeps:>9d} {steps_per_second(swept, 4096, False):>18.3e} "
              f"{steps_per_second(swept, 4096, True):>18.3e}")


SCENARIOS = ("0.05 V step", "5 V step", "4+/-3 V 20 Hz sine", "random walk at 4 V")


def scenario_commands(rate_hz: float, approach_s: float = 0.5, duration_s: float = 0.1) -> np.ndarray:
    """(samples, 4 scenarios, 2 axes) commands; sine and walk start after a slow approach ramp."""
    samples = int(round(duration_s * rate_hz))
    approach = int(round(approach_s * rate_hz))
    t = np.arange(samples) / rate_hz
    ramp_up = 4.0 * np.arange(approach) / approach
    commands = np.zeros((approach + samples, 4, 2))
    commands[approach:, 0, 0] = 0.05
    commands[approach:, 1, 0] = 5.0
    commands[:approach, 2, 0] = ramp_up
    commands[approach:, 2, 0] = 4.0 + 3.0 * np.sin(2 * np.pi * 20.0 * t)
    commands[:approach, 3, 0] = ramp_up
    commands[approach:, 3, 0] = 4.0 + np.cumsum(np.random.default_rng(1).normal(0.0, 0.01, samples))
    commands[..., 1] = 0.5 * commands[..., 0]
    return commands


def true_positions(params: model.StageParams, rate_hz: float, commands: np.ndarray) -> np.ndarray:
    stage = model.PiezoStage(params, rate_hz, batch=commands.shape[1])
    positions = np.empty(commands.shape)
    for k, command in enumerate(commands):
        stage.step(command)
        positions[k] = stage.true_position
    return positions


def accuracy(params: model.StageParams) -> None:
    print("max |x - x_ref| (nm) after a 0.5 s approach, over 0.1 s; reference: internal rate 400 kHz "
          "(1 MHz at 20 kHz control)")
    print(f"{'control Hz':>10} {'internal Hz':>11} {'n':>4} " + " ".join(f"{name:>19}" for name in SCENARIOS))
    for rate in (500.0, 1000.0, 20000.0):
        commands = scenario_commands(rate)
        settled = int(round(0.5 * rate))
        reference_rate = 4e5 if rate < 1e4 else 1e6
        reference = true_positions(dataclasses.replace(params, internal_rate_hz=reference_rate), rate, commands)
        for internal in (1000.0, 2000.0, 5000.0, 10000.0, 20000.0, 50000.0):
            if internal < rate:
                continue
            tested = dataclasses.replace(params, internal_rate_hz=internal)
            error = np.abs(true_positions(tested, rate, commands) - reference)[settled:].max(axis=(0, 2)) / 1e-9
            print(f"{rate:>10.0f} {internal:>11.0f} {model.substeps_for(tested, 1 / rate):>4d} "
                  + " ".join(f"{value:>19.3g}" for value in error))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sweep", action="store_true", help="speed at B=4096 per internal rate")
    parser.add_argument("--accuracy", action="store_true", help="accuracy per internal rate")
    args = parser.parse_args()
    params = model.StageParams.default()
    if args.accuracy:
        accuracy(params)
    elif args.sweep:
        sweep(params)
    else:
        speed(params)


if __name__ == "__main__":
    main()
