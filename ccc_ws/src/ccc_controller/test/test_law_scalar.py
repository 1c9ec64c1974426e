# SPDX-License-Identifier: Apache-2.0
"""
The scalar fast path of the unbatched law against the numpy path (``batch=1``), bit for bit.

Every comparison is of the raw bytes (``tobytes``), so a differing sign of zero fails too. The
inputs are random and chosen to reach every branch: all estimators and anti-windup modes, the
cross-coupling P and I terms, feed-forward, saturation at both limits, bumpless gain and
configuration changes, resets, and every accepted and refused input form. The last test runs the
paper's experiment (``ccc_tools.offline_experiment``) through both paths of the law and the stage.
"""

from __future__ import annotations

import dataclasses
import functools
import zlib

import numpy as np
import pytest

from ccc_controller.contour import ContourError
from ccc_controller.law import (
    ANTI_WINDUP_MODES,
    ControllerConfig,
    ControlOutput,
    CrossCouplingController,
    Gains,
)

STAGE_GAIN = 6e-6  # m/V, the paper's stage
DT = 1e-3
CENTRE = np.array([25e-6, 25e-6])
INPUT_NAMES = ("reference", "reference_velocity", "tangent", "curvature", "measured")
OUTPUT_ARRAYS = ("command", "unsaturated", "error", "saturated")


def assert_same_bits(actual: object, expected: object) -> None:
    actual_array, expected_array = np.asarray(actual), np.asarray(expected)
    assert actual_array.shape == expected_array.shape
    assert actual_array.dtype == expected_array.dtype
    assert actual_array.tobytes() == expected_array.tobytes()


def assert_same_output(fast: ControlOutput, numpy_path: ControlOutput) -> None:
    """``fast`` (unbatched) equals row 0 of ``numpy_path`` (batch = 1); unbatched types."""
    assert type(fast) is ControlOutput and type(fast.contour) is ContourError
    pairs = [(getattr(fast, name), getattr(numpy_path, name)[0]) for name in OUTPUT_ARRAYS]
    pairs.append((fast.contour.vector, numpy_path.contour.vector[0]))
    pairs.append((fast.contour.signed, numpy_path.contour.signed[0, ...]))
    for actual, expected in pairs:
        assert type(actual) is np.ndarray
        assert not actual.flags.writeable and actual.flags.c_contiguous
        assert_same_bits(actual, expected)
    assert fast.command.shape == (2,) and fast.contour.signed.shape == ()
    assert fast.saturated.dtype == np.bool_ and fast.command.dtype == np.float64


def assert_same_state(fast: CrossCouplingController, numpy_path: CrossCouplingController) -> None:
    assert_same_bits(fast.state.integrator, numpy_path.state.integrator[0])
    assert fast.state.samples == numpy_path.state.samples


def twins(config: ControllerConfig, gains: Gains) -> tuple[CrossCouplingController, ...]:
    return CrossCouplingController(config, gains), CrossCouplingController(config, gains, batch=1)


def random_gains(rng: np.random.Generator, variant: str) -> Gains:
    """Gains of a loop gain ~0.1-1 on the 6 um/V stage; ``variant`` picks the terms present."""
    kp = rng.uniform(0.0, 1.0, 2) / STAGE_GAIN
    ki = rng.uniform(5.0, 200.0, 2) / STAGE_GAIN
    kd = rng.uniform(0.0, 0.5, 2) / STAGE_GAIN if variant != "pi" else np.zeros(2)
    kci = rng.uniform(0.0, 100.0, 2) / STAGE_GAIN if "kci" in variant else np.zeros(2)
    return Gains(kp=kp, ki=ki, kd=kd, kci=kci)


def random_config(
    rng: np.random.Generator, estimator: str, anti_windup: str, variant: str
) -> ControllerConfig:
    u_min = rng.uniform(0.0, 2.0, 2)
    feedforward = "ff" in variant
    return ControllerConfig(
        dt=DT,
        cross_coupling=variant != "pi",
        estimator=estimator,
        u_min=u_min,
        u_max=u_min + rng.uniform(1.0, 6.0, 2),
        anti_windup=anti_windup,  # type: ignore[arg-type]
        tracking_time_constant=rng.uniform(1.0, 10.0) * DT,
        ff_velocity_gain=rng.uniform(0.0, 1e-3, 2) / STAGE_GAIN if feedforward else (0.0, 0.0),
        ff_position_gain=rng.uniform(0.0, 0.5, 2) / STAGE_GAIN if feedforward else (0.0, 0.0),
        u_initial=u_min + 0.5,
    )


def random_sample(rng: np.random.Generator, k: int) -> tuple[object, ...]:
    """
    One random sample of (reference, velocity, tangent, curvature, measured).

    Errors of tens of nm with bursts of tens of um (saturation at both limits), curvatures from
    straight to an 80 nm radius of either sign, tangents at any angle and along the axes (zero
    components, signed zeros in the products).
    """
    reference = CENTRE + rng.normal(0.0, 5e-6, 2)
    velocity = rng.normal(0.0, 1e-4, 2)
    if k % 7 == 0:
        tangent = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]][k % 4])
    else:
        angle = rng.uniform(-np.pi, np.pi)
        tangent = np.array([np.cos(angle), np.sin(angle)])
    curvature = np.float64(rng.choice([0.0, 1.0 / 400e-9, -1.0 / 400e-9, rng.normal(0.0, 5e6)]))
    error = rng.normal(0.0, 50e-9, 2)
    if k % 53 < 6:  # alternate bursts: winding up, then back
        error = (-1.0) ** (k // 53) * rng.uniform(20e-6, 60e-6, 2)
    if k % 11 == 0:
        error = np.zeros(2)
    return reference, velocity, tangent, curvature, reference - error


@pytest.mark.parametrize("variant", ["pi", "ccc", "ccc+kci", "ccc+kci+ff"])
@pytest.mark.parametrize("anti_windup", ANTI_WINDUP_MODES)
@pytest.mark.parametrize("estimator", ["linear", "circle", "curvature"])
def test_random_samples_give_the_numpy_paths_numbers(
    estimator: str, anti_windup: str, variant: str
) -> None:
    rng = np.random.default_rng(zlib.crc32(f"{estimator} {anti_windup} {variant}".encode()))
    config = random_config(rng, estimator, anti_windup, variant)
    fast, numpy_path = twins(config, random_gains(rng, variant))
    saturated = 0
    for k in range(400):
        sample = random_sample(rng, k)
        output = fast.step(*sample)
        assert_same_output(output, numpy_path.step(*sample))
        assert_same_state(fast, numpy_path)
        saturated += int(output.saturated.sum())
    assert 0 < saturated < 800  # axis-samples at a limit: the limits were reached, and left


@pytest.mark.parametrize("anti_windup", ANTI_WINDUP_MODES)
def test_gain_config_and_reset_changes_mid_run_stay_identical(anti_windup: str) -> None:
    """set_gains / set_config (bumpless), before the first step and mid-run; reset; reset(u)."""
    rng = np.random.default_rng(len(anti_windup))
    config = random_config(rng, "linear", anti_windup, "ccc+kci+ff")
    fast, numpy_path = twins(config, random_gains(rng, "ccc"))
    changes = {
        0: lambda c: c.set_gains(random_gains(np.random.default_rng(1), "ccc+kci")),
        60: lambda c: c.set_gains(random_gains(np.random.default_rng(2), "ccc+kci")),
        90: lambda c: c.set_config(dataclasses.replace(c.config, estimator="circle")),
        120: lambda c: c.set_config(dataclasses.replace(c.config, ff_velocity_gain=(0.0, 0.0))),
        150: lambda c: c.set_config(dataclasses.replace(c.config, cross_coupling=False)),
        180: lambda c: c.set_config(
            dataclasses.replace(c.config, cross_coupling=True, estimator="curvature")
        ),
        200: lambda c: c.set_config(
            dataclasses.replace(c.config, anti_windup="conditional_integration")
        ),
        220: lambda c: c.reset(),
        240: lambda c: c.set_gains(random_gains(np.random.default_rng(3), "pi")),
        260: lambda c: c.reset(u_initial=c.config.u_max - 0.25),
        280: lambda c: c.set_config(dataclasses.replace(c.config, anti_windup=anti_windup)),
        300: lambda c: c.set_gains(random_gains(np.random.default_rng(4), "ccc+kci")),
    }
    for k in range(340):
        if k in changes:
            changes[k](fast)
            changes[k](numpy_path)
            assert_same_state(fast, numpy_path)
        sample = random_sample(rng, k)
        assert_same_output(fast.step(*sample), numpy_path.step(*sample))
        assert_same_state(fast, numpy_path)


def test_the_circle_estimator_at_the_centre_of_its_circle_clamps_as_numpy_does() -> None:
    """A at C = P + n / kappa: ``1 + kappa q`` is 0 or rounds a few ulp below it (then 0)."""
    rng = np.random.default_rng(10)
    config = ControllerConfig(dt=DT, estimator="circle", u_min=(0.0, 0.0), u_max=(10.0, 10.0))
    fast, numpy_path = twins(config, random_gains(rng, "ccc+kci"))
    below = 0
    for _ in range(200):
        angle = rng.uniform(-np.pi, np.pi)
        tangent = np.array([np.cos(angle), np.sin(angle)])
        curvature = rng.choice([-1.0, 1.0]) * rng.uniform(1e5, 1e7)
        error = -np.array([-tangent[1], tangent[0]]) / curvature
        normal = error[1] * tangent[0] - error[0] * tangent[1]
        numerator = 2.0 * normal + curvature * (error[0] * error[0] + error[1] * error[1])
        below += 1.0 + curvature * numerator < 0.0
        inputs = (CENTRE, np.zeros(2), tangent, np.float64(curvature), CENTRE - error)
        assert_same_output(fast.step(*inputs), numpy_path.step(*inputs))
    assert below > 10


def _input_forms(sample: tuple[object, ...]) -> list[tuple[object, ...]]:
    reference, velocity, tangent, curvature, measured = sample
    return [
        (list(reference), tuple(velocity), list(tangent), float(curvature), list(measured)),
        (reference[None], velocity[None], tangent[None], np.array([curvature]), measured[None]),
        (reference, velocity, tangent, np.array(curvature), measured),
        (
            reference.astype(np.float32),
            velocity,
            tangent.astype(np.float32),
            np.float32(curvature),
            measured.astype(np.float32),
        ),
        (np.array([25, 25]) * 1e-6, np.array([0, 0]), np.array([1, 0]), 0, [25e-6, 24e-6]),
        (reference[::-1][::-1], velocity, np.array([0.0, 9.0, 1.0])[::2], 0.0, measured),
    ]


def test_every_accepted_input_form_gives_the_same_numbers() -> None:
    rng = np.random.default_rng(5)
    config = random_config(rng, "circle", "back_calculation", "ccc+kci+ff")
    fast, numpy_path = twins(config, random_gains(rng, "ccc+kci"))
    for k in range(60):
        for inputs in _input_forms(random_sample(rng, k)):
            assert_same_output(fast.step(*inputs), numpy_path.step(*inputs))
            assert_same_state(fast, numpy_path)


def floats_of(sample: tuple[object, ...]) -> tuple[float, ...]:
    """The nine floats ``step_floats`` takes for a ``step`` sample."""
    reference, velocity, tangent, curvature, measured = sample
    return (
        *np.asarray(reference).tolist(), *np.asarray(velocity).tolist(),
        *np.asarray(tangent).tolist(), float(curvature), *np.asarray(measured).tolist(),
    )


@pytest.mark.parametrize("anti_windup", ANTI_WINDUP_MODES)
@pytest.mark.parametrize("estimator", ["linear", "circle", "curvature"])
def test_step_floats_gives_steps_numbers_and_refusals(estimator: str, anti_windup: str) -> None:
    rng = np.random.default_rng(zlib.crc32(f"floats {estimator} {anti_windup}".encode()))
    config = random_config(rng, estimator, anti_windup, "ccc+kci+ff")
    gains = random_gains(rng, "ccc+kci")
    from_floats, from_arrays = CrossCouplingController(config, gains), twins(config, gains)[1]
    for k in range(300):
        sample = random_sample(rng, k)
        assert_same_output(from_floats.step_floats(*floats_of(sample)), from_arrays.step(*sample))
        assert_same_state(from_floats, from_arrays)
    bad = list(floats_of(random_sample(rng, 300)))
    bad[7] = np.nan  # the measured x
    with pytest.raises(ValueError, match=r"^measured contains NaN or inf; sample rejected"):
        from_floats.step_floats(*bad)
    assert_same_state(from_floats, from_arrays)
    with pytest.raises(TypeError, match="unbatched"):
        from_arrays.step_floats(*floats_of(random_sample(rng, 301)))


@pytest.mark.parametrize("name", INPUT_NAMES)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_input_raises_the_numpy_message_and_changes_nothing(
    name: str, bad: float
) -> None:
    rng = np.random.default_rng(6)
    config = random_config(rng, "curvature", "back_calculation", "ccc+kci+ff")
    gains = random_gains(rng, "ccc+kci")
    fast, numpy_path = twins(config, gains)
    untouched = CrossCouplingController(config, gains)
    for k in range(5):
        sample = random_sample(rng, k)
        for controller in (fast, numpy_path, untouched):
            controller.step(*sample)
    inputs = dict(zip(INPUT_NAMES, random_sample(rng, 5), strict=True))
    inputs[name] = bad if name == "curvature" else np.array([0.5, bad])
    messages = []
    for controller in (fast, numpy_path):
        with pytest.raises(ValueError) as raised:
            controller.step(**inputs)
        messages.append(str(raised.value))
    assert messages[0] == messages[1]
    assert messages[0] == (
        f"{name} contains NaN or inf; sample rejected, controller state unchanged"
    )
    assert_same_state(fast, numpy_path)
    assert_same_bits(fast.state.integrator, untouched.state.integrator)
    # the last accepted sample (the bumpless reference) is untouched too
    for controller in (fast, numpy_path, untouched):
        controller.set_gains(random_gains(np.random.default_rng(7), "ccc+kci"))
    sample = random_sample(rng, 6)
    expected = untouched.step(*sample)
    output = fast.step(*sample)
    assert_same_output(output, numpy_path.step(*sample))
    for name in OUTPUT_ARRAYS:
        assert_same_bits(getattr(output, name), getattr(expected, name))
    assert_same_bits(fast.state.integrator, untouched.state.integrator)


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("reference", np.zeros(3), r"^reference must have shape \(2,\); got \(3,\)\. Sample"),
        ("measured", np.zeros((2, 2)), r"^measured must have shape \(2,\); got \(2, 2\)\. "),
        ("tangent", [[1.0], [0.0]], r"^tangent must have shape \(2,\); got \(2, 1\)\. "),
        ("reference_velocity", 0.0, r"^reference_velocity must have shape \(2,\); got \(\)\."),
        ("curvature", np.zeros(2), r"^curvature must have shape \(\) \(a scalar\); got \(2,\)"),
        ("tangent", np.array([1.0, 2e-3]), r"^tangent must be a unit vector .* state unchanged$"),
        ("tangent", [0.6, 0.79], r"^tangent must be a unit vector \(\|t\| = 1\): max "),
    ],
)
def test_bad_shapes_and_non_unit_tangents_are_refused_as_before(
    name: str, value: object, message: str
) -> None:
    """The unbatched messages name (2,) and () (not the batch's (1, 2)), as they always did."""
    rng = np.random.default_rng(8)
    fast, numpy_path = twins(ControllerConfig(dt=DT), random_gains(rng, "ccc"))
    inputs = dict(zip(INPUT_NAMES, random_sample(rng, 1), strict=True))
    inputs[name] = value
    with pytest.raises(ValueError, match=message) as refused:
        fast.step(**inputs)
    assert fast.state.samples == 0
    if "unit" in message:  # the same test and message as the numpy path
        with pytest.raises(ValueError) as raised:
            numpy_path.step(**inputs)
        assert str(refused.value) == str(raised.value)


def test_outputs_kept_by_the_caller_never_change_and_cannot_be_written() -> None:
    """More outputs than one preallocated block holds; each keeps the values of its own step."""
    rng = np.random.default_rng(9)
    fast, numpy_path = twins(
        random_config(rng, "linear", "none", "ccc+kci"), random_gains(rng, "ccc+kci")
    )
    kept, copies = [], []
    for k in range(700):
        sample = random_sample(rng, k)
        output = fast.step(*sample)
        assert_same_output(output, numpy_path.step(*sample))
        kept.append(output)
        copies.append(
            [getattr(output, name).copy() for name in OUTPUT_ARRAYS]
            + [output.contour.vector.copy(), output.contour.signed.copy()]
        )
    for output, copy in zip(kept, copies, strict=True):
        arrays = [getattr(output, name) for name in OUTPUT_ARRAYS]
        for array, expected in zip(arrays + [output.contour.vector, output.contour.signed], copy):
            assert_same_bits(array, expected)
    with pytest.raises(ValueError, match="read-only"):
        kept[0].command[0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        kept[-1].contour.signed[...] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        kept[0].command = np.zeros(2)  # type: ignore[misc]
    replaced = dataclasses.replace(kept[1], command=np.zeros(2))
    assert_same_bits(replaced.error, kept[1].error)
    assert repr(kept[2]).startswith("ControlOutput(command=array(")
    state = fast.state
    state.integrator[:] = 0.0  # a copy: the controller keeps its integrator
    assert_same_state(fast, numpy_path)


# ---- the paper's experiment ------------------------------------------------------------------

# ccc_tools depends on this package and on ccc_sim, so package.xml cannot name it (a cycle);
# an install without it skips this integration test.
experiment = pytest.importorskip("ccc_tools.offline_experiment")


@pytest.mark.parametrize("controller", ["pi", "pi+ccc"])
@pytest.mark.parametrize("preset", ["line_circle", "tangent_circle"])
def test_the_papers_runs_are_bit_identical_on_the_scalar_and_the_numpy_path(
    preset: str, controller: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """
    ``offline_experiment.run`` with the fast paths, then with numpy for the law and the stage.

    The numpy run builds the law with ``batch=1`` and the stage with ``fast_path=False``; every
    sample's command, measured and true position and contour estimate must be the same bits.
    """
    fast = experiment.run(preset, controller)
    monkeypatch.setattr(
        experiment,
        "CrossCouplingController",
        functools.partial(CrossCouplingController, batch=1),
    )
    monkeypatch.setattr(
        experiment, "PiezoStage", functools.partial(experiment.PiezoStage, fast_path=False)
    )
    numpy_path = experiment.run(preset, controller)
    assert len(fast.command) == len(numpy_path.command) > 8000
    for name in ("command", "measured", "true", "contour_estimate"):
        assert np.array_equal(getattr(fast, name), getattr(numpy_path, name)), name
        assert_same_bits(getattr(fast, name), getattr(numpy_path, name))
