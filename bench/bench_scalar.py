# SPDX-License-Identifier: Apache-2.0
"""
Cost of one control sample at batch size 1: the scalar fast paths against the numpy paths.

Times, on one core (CPU time of this process, best and median of ``--repeats`` blocks of
``--samples`` calls, after a warm-up block):

- the law: ``CrossCouplingController.step`` unbatched (scalar path) and with ``batch=1`` (numpy
  path), for the shipped ``pi+ccc`` parameters and for a configuration that switches every term
  on (circle estimator, feed-forward, conditional integration, saturating);
- the stage: ``PiezoStage.measure()`` + ``step(u)`` at B = 1 (scalar path) and with
  ``fast_path=False`` (numpy kernel), tracking about 4 V and slewing between far set-points;
- one of the paper's runs (``offline_experiment.run``, line_circle, pi+ccc: 9001 samples) both
  ways, per sample.

Targets (issue 8): <= 5 us per law step, <= 20 us per stage sample (step + measure).

    python bench/bench_scalar.py [--samples 2000] [--repeats 15] [--breakdown] [--json FILE]
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
import functools
import json
import os
import pathlib
import statistics
import sys
import time
import timeit

# one core: BLAS must not spread anything over threads (set before numpy loads it)
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import numpy as np  # noqa: E402

_SRC = pathlib.Path(__file__).resolve().parents[1] / "ccc_ws" / "src"
for _package in ("ccc_common", "ccc_paths", "ccc_controller", "ccc_sim", "ccc_tools"):
    if str(_SRC / _package) not in sys.path:  # a source checkout without the workspace sourced
        sys.path.append(str(_SRC / _package))

from ccc_controller import law as law_module  # noqa: E402
from ccc_controller.law import ControllerConfig, CrossCouplingController, Gains  # noqa: E402
from ccc_controller.parameters import config_and_gains_from_parameters  # noqa: E402
from ccc_sim.model import PiezoStage, StageParams  # noqa: E402
from ccc_tools import offline_experiment  # noqa: E402

RATE_HZ = 1000.0
LAW_TARGET_US = 5.0
STAGE_TARGET_US = 20.0


def timed(block: Callable[[], None], calls: int, repeats: int) -> tuple[float, float]:
    """(best, median) CPU microseconds per call of ``block`` (which makes ``calls`` calls)."""
    block()  # warm-up: caches, specialisation of the bytecode, the first noise block
    per_call = []
    for _ in range(repeats):
        start = time.process_time()
        block()
        per_call.append((time.process_time() - start) / calls * 1e6)
    return min(per_call), statistics.median(per_call)


def law_inputs(samples: int, seed: int = 0) -> list[tuple[np.ndarray, ...]]:
    """Samples as the offline experiment passes them: (2,) arrays and a numpy float curvature."""
    rng = np.random.default_rng(seed)
    angles = np.cumsum(rng.normal(0.0, 0.01, samples))
    inputs = []
    for angle in angles:
        tangent = np.array([np.cos(angle), np.sin(angle)])
        reference = np.array([25e-6, 25e-6]) + 400e-9 * tangent
        measured = reference + rng.normal(0.0, 20e-9, 2)
        inputs.append((reference, 2.5e-6 * tangent, tangent, np.float64(2.5e6), measured))
    return inputs


def shipped_law(batch: int | None) -> CrossCouplingController:
    """The node's ``pi+ccc`` parameters (linear estimator, back-calculation, kd and kci)."""
    values = offline_experiment.controller_parameters("pi+ccc")
    config, gains = config_and_gains_from_parameters(values, 1.0 / RATE_HZ)
    return CrossCouplingController(config, gains, batch=batch)


def every_term_law(batch: int | None) -> CrossCouplingController:
    """Circle estimator, feed-forward, conditional integration, narrow limits (saturating)."""
    config = ControllerConfig(
        dt=1.0 / RATE_HZ,
        estimator="circle",
        anti_windup="conditional_integration",
        u_min=(4.0, 4.0),
        u_max=(4.2, 4.2),
        ff_velocity_gain=(200.0, 200.0),
        ff_position_gain=(1.6e5, 1.6e5),
        u_initial=(4.1, 4.1),
    )
    gains = Gains(kp=(1e5, 1e5), ki=(5e6, 5e6), kd=(1.6e3, 1.6e3), kci=(5e6, 5e6))
    return CrossCouplingController(config, gains, batch=batch)


def time_law(build: Callable[[int | None], CrossCouplingController], args) -> dict[str, float]:
    inputs = law_inputs(args.samples)
    results = {}
    for label, batch in (("scalar", None), ("numpy", 1)):
        law = build(batch)

        def block(law: CrossCouplingController = law) -> None:
            for sample in inputs:
                law.step(*sample)

        results[label], results[f"{label}_median"] = timed(block, len(inputs), args.repeats)
    return results


def stage_commands(samples: int, scenario: str) -> list[np.ndarray]:
    rng = np.random.default_rng(1)
    if scenario == "tracking":  # about 20 um, small moves, no slewing
        return list(4.0 + np.cumsum(rng.normal(0.0, 0.002, (samples, 2)), axis=0))
    # a new set-point between 0 and 9 V every 10 samples: the amplifier slews in most sub-steps
    return list(np.repeat(rng.uniform(0.0, 9.0, (samples // 10 + 1, 2)), 10, axis=0)[:samples])


def time_stage(scenario: str, args) -> dict[str, float]:
    params = StageParams.default()
    commands = stage_commands(args.samples, scenario)
    results = {}
    for label, fast_path in (("scalar", True), ("numpy", False)):
        stage = PiezoStage(params, RATE_HZ, seed=0, fast_path=fast_path)

        def block(stage: PiezoStage = stage) -> None:
            for command in commands:
                stage.measure()
                stage.step(command)

        results[label], results[f"{label}_median"] = timed(block, len(commands), args.repeats)
    return results


def time_paper_run(repeats: int) -> dict[str, float]:
    """``offline_experiment.run("line_circle", "pi+ccc")`` per sample, both ways."""
    results = {}
    for label in ("scalar", "numpy"):
        if label == "numpy":  # the same loop with the numpy law (batch=1) and stage kernel
            offline_experiment.CrossCouplingController = functools.partial(  # type: ignore
                CrossCouplingController, batch=1
            )
            offline_experiment.PiezoStage = functools.partial(  # type: ignore
                PiezoStage, fast_path=False
            )
        try:
            samples = len(offline_experiment.run("line_circle", "pi+ccc").command)
            results[label], results[f"{label}_median"] = timed(
                lambda: offline_experiment.run("line_circle", "pi+ccc"), samples, repeats
            )
        finally:
            offline_experiment.CrossCouplingController = CrossCouplingController
            offline_experiment.PiezoStage = PiezoStage
    return results


def breakdown(repeats: int) -> None:
    """Where a scalar law step and a scalar stage sample go (best us per call, by part)."""
    law = shipped_law(None)
    reference, velocity, tangent, curvature, measured = law_inputs(1)[0]
    for _ in range(10):
        law.step(reference, velocity, tangent, curvature, measured)
    stage = PiezoStage(StageParams.default(), RATE_HZ)
    u = np.array([4.0, 4.0])
    for _ in range(200):
        stage.step(u)
    namespace = {
        "law": law,
        "inputs": (reference, velocity, tangent, curvature, measured),
        "finite_floats": law_module._finite_floats,
        "scalar_terms": law_module._scalar_terms,
        "coefficients": law._scalar,
        "sample": (*reference, *velocity, *tangent, float(curvature), 1e-9, -2e-9),
        "outputs": law_module._OutputSlots(),
        "stage": stage,
        "kernel": stage._scalar,
        "u": u,
        "command": (4.0, 4.0),
    }
    parts = [
        ("law step(), all of it", "law.step(*inputs)"),
        ("  input types, shapes, finiteness", "finite_floats(*inputs)"),
        ("  T = kp e + kd eps + u_ff and eps", "scalar_terms('linear', coefficients, sample)"),
        ("  output: 6 read-only arrays, 2 objects", "outputs.output(*sample, False, True)"),
        ("stage measure()", "stage.measure()"),
        ("stage step(u), all of it", "stage.step(u)"),
        ("  command check", "kernel.command(u)"),
        ("  DAC, 5 sub-steps, creep", "kernel.advance(command)"),
    ]
    print("\nby part (best us per call; the rest of a step is its own bookkeeping):")
    for name, statement in parts:
        timer = timeit.Timer(statement, globals=namespace)
        best = min(timer.repeat(repeat=repeats, number=5000)) / 5000 * 1e6
        print(f"  {name:<42} {best:6.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--samples", type=int, default=2000, help="calls per timed block")
    parser.add_argument("--repeats", type=int, default=15, help="timed blocks (best and median)")
    parser.add_argument("--paper-repeats", type=int, default=5, help="timed paper runs")
    parser.add_argument("--breakdown", action="store_true", help="time the law step's parts")
    parser.add_argument("--json", type=pathlib.Path, help="also write the numbers to this file")
    args = parser.parse_args()

    rows = {
        ("law step", "shipped pi+ccc", LAW_TARGET_US): time_law(shipped_law, args),
        ("law step", "every term on", LAW_TARGET_US): time_law(every_term_law, args),
        ("stage sample", "tracking 4 V", STAGE_TARGET_US): time_stage("tracking", args),
        ("stage sample", "slewing", STAGE_TARGET_US): time_stage("slewing", args),
        ("paper run sample", "line_circle pi+ccc", None): time_paper_run(args.paper_repeats),
    }
    print(f"us per call, CPU time, best (median) of {args.repeats} blocks of {args.samples}")
    print(f"{'':<18}{'case':<20}{'scalar':>16}{'numpy':>18}{'speed-up':>10}{'target':>9}")
    for (what, case, target), numbers in rows.items():
        scalar = f"{numbers['scalar']:.2f} ({numbers['scalar_median']:.2f})"
        numpy_path = f"{numbers['numpy']:.1f} ({numbers['numpy_median']:.1f})"
        verdict = "" if target is None else f"{'met' if numbers['scalar'] <= target else 'MISSED'}"
        print(
            f"{what:<18}{case:<20}{scalar:>16}{numpy_path:>18}"
            f"{numbers['numpy'] / numbers['scalar']:>9.1f}x{verdict:>9}"
        )
    if args.breakdown:
        breakdown(args.repeats)
    if args.json:
        args.json.write_text(
            json.dumps(
                [{"what": w, "case": c, "target_us": t, **n} for (w, c, t), n in rows.items()],
                indent=2,
            )
        )


if __name__ == "__main__":
    main()
