# SPDX-License-Identifier: Apache-2.0
"""
The notch and the inverse-hysteresis feed-forward in the law.

Scalar fast path against the numpy path bit for bit (the pattern of test_law_scalar.py), where
the notch sits (feedback only, before the limits, anti-windup on the saturation), and bumpless
switching of both elements.
"""

from __future__ import annotations

import dataclasses
import zlib

import numpy as np
import pytest

from ccc_controller.hysteresis import forward_model, inverse_model
from ccc_controller.law import ANTI_WINDUP_MODES, ControllerConfig, CrossCouplingController, Gains
from ccc_controller.notch import frequency_response, notch_coefficients

STAGE_GAIN = 6e-6
DT = 1e-3
CENTRE = np.array([25e-6, 25e-6])
THRESHOLDS = ((0.0, 0.83, 1.67, 2.5, 3.33, 4.17), (0.0, 1.0, 2.0))
WEIGHTS = ((4.8e-6, 4.8e-7, 4.8e-7, 4.8e-7, 4.8e-7, 4.8e-7), (5e-6, 5e-7, 5e-7))
OUTPUTS = ("command", "unsaturated", "error", "saturated")


def same_bits(fast, numpy_path) -> bool:
    pairs = [(getattr(fast, name), getattr(numpy_path, name)[0]) for name in OUTPUTS]
    pairs.append((fast.contour.vector, numpy_path.contour.vector[0]))
    return all(np.asarray(a).tobytes() == np.asarray(b).tobytes() for a, b in pairs)


def elements_config(
    rng, anti_windup: str, notch: str, hysteresis: bool, start: str = "descending"
) -> ControllerConfig:
    u_min = rng.uniform(0.0, 2.0, 2)
    frequency = {"off": (0.0, 0.0), "x": (400.0, 0.0), "both": (400.0, 310.0)}[notch]
    return ControllerConfig(
        dt=DT,
        anti_windup=anti_windup,  # type: ignore[arg-type]
        u_min=u_min,
        u_max=u_min + rng.uniform(1.0, 6.0, 2),
        ff_velocity_gain=rng.uniform(0.0, 1e-3, 2) / STAGE_GAIN,
        ff_position_gain=(0.0, 0.0) if hysteresis else rng.uniform(0.0, 0.5, 2) / STAGE_GAIN,
        u_initial=u_min + 0.5,
        notch_frequency=frequency,
        notch_bandwidth=(100.0, 60.0),
        notch_depth=(0.0, 0.2),
        hysteresis_feedforward=hysteresis,
        hysteresis_thresholds=THRESHOLDS,
        hysteresis_weights=WEIGHTS,
        hysteresis_initial_state=start,
    )


def random_gains(rng) -> Gains:
    return Gains(
        kp=rng.uniform(0.0, 1.0, 2) / STAGE_GAIN,
        ki=rng.uniform(5.0, 200.0, 2) / STAGE_GAIN,
        kd=rng.uniform(0.0, 0.5, 2) / STAGE_GAIN,
        kci=rng.uniform(0.0, 100.0, 2) / STAGE_GAIN,
    )


def random_sample(rng, k: int):
    reference = CENTRE + rng.normal(0.0, 5e-6, 2)
    angle = rng.uniform(-np.pi, np.pi)
    tangent = np.array([np.cos(angle), np.sin(angle)])
    error = rng.normal(0.0, 50e-9, 2)
    if k % 53 < 6:  # bursts to both limits
        error = (-1.0) ** (k // 53) * rng.uniform(20e-6, 60e-6, 2)
    return reference, rng.normal(0.0, 1e-4, 2), tangent, np.float64(0.0), reference - error


@pytest.mark.parametrize("hysteresis", ["ff", "descending", "virgin"])
@pytest.mark.parametrize("notch", ["off", "x", "both"])
@pytest.mark.parametrize("anti_windup", ANTI_WINDUP_MODES)
def test_scalar_path_equals_numpy_path_bit_for_bit(anti_windup, notch, hysteresis):
    rng = np.random.default_rng(zlib.crc32(f"{anti_windup} {notch} {hysteresis}".encode()))
    on = hysteresis != "ff"
    start = hysteresis if on else "descending"
    config = elements_config(rng, anti_windup, notch, on, start)
    gains = random_gains(rng)
    fast = CrossCouplingController(config, gains)
    numpy_path = CrossCouplingController(config, gains, batch=1)
    saturated = 0
    for k in range(300):
        sample = random_sample(rng, k)
        output = fast.step(*sample)
        assert same_bits(output, numpy_path.step(*sample)), k
        saturated += int(output.saturated.sum())
    assert 0 < saturated < 600


def test_switching_the_elements_mid_run_stays_bit_for_bit():
    rng = np.random.default_rng(7)
    config = elements_config(rng, "back_calculation", "off", False)
    fast = CrossCouplingController(config, random_gains(rng))
    numpy_path = CrossCouplingController(config, fast.gains, batch=1)
    replace = dataclasses.replace
    changes = {
        30: lambda c: replace(c, notch_frequency=(400.0, 0.0)),
        60: lambda c: replace(c, notch_frequency=(350.0, 300.0), notch_depth=(0.1, 0.0)),
        90: lambda c: replace(c, ff_position_gain=(0.0, 0.0), hysteresis_feedforward=True),
        105: lambda c: replace(c, hysteresis_initial_state="virgin"),  # restarts the model
        120: lambda c: replace(c, notch_frequency=(0.0, 300.0)),
        150: lambda c: replace(c, notch_frequency=(0.0, 0.0)),
        180: lambda c: replace(c, hysteresis_feedforward=False),
        210: lambda c: replace(c, notch_frequency=(420.0, 420.0), anti_windup="none"),
    }
    for k in range(240):
        if k in changes:
            new = changes[k](fast.config)
            fast.set_config(new)
            numpy_path.set_config(new)
        sample = random_sample(rng, 1 + k % 40)  # no saturation bursts: bumps would show
        assert same_bits(fast.step(*sample), numpy_path.step(*sample)), k
    fast.set_gains(random_gains(rng))
    numpy_path.set_gains(fast.gains)
    sample = random_sample(rng, 1)
    assert same_bits(fast.step(*sample), numpy_path.step(*sample))


# an error at 370 Hz, near the notches: the filters' outputs differ from their inputs by ~10 mV
_WOBBLE = np.array([2e-6, -1e-6])
_PHASE = 2 * np.pi * 0.37


def _settled(config: ControllerConfig, gains: Gains, steps: int = 400):
    """A controller that has tracked a ramp for ``steps`` samples (the notch state is loaded)."""
    controller = CrossCouplingController(config, gains)
    for k in range(steps):
        reference = CENTRE + np.array([k * 1e-9, 0.5 * k * 1e-9])
        measured = reference - _WOBBLE * np.sin(_PHASE * k)
        controller.step(reference, np.array([1e-6, 0.5e-6]), np.array([1.0, 0.0]), 0.0, measured)
    return controller


def _held_commands(controller, count: int = 3, k: int = 399):
    """The next ``count`` commands with the inputs held at the last sample's (no new error)."""
    reference = CENTRE + np.array([k * 1e-9, 0.5 * k * 1e-9])
    measured = reference - _WOBBLE * np.sin(_PHASE * k)
    velocity, tangent = np.array([1e-6, 0.5e-6]), np.array([1.0, 0.0])
    outputs = [controller.step(reference, velocity, tangent, 0.0, measured) for _ in range(count)]
    return np.array([output.command for output in outputs])


@pytest.mark.parametrize(
    "change",
    [
        {"notch_frequency": (400.0, 300.0)},  # on
        {"notch_frequency": (350.0, 300.0), "notch_depth": (0.3, 0.0)},  # changed
        {"notch_frequency": (0.0, 0.0)},  # off
        {"ff_position_gain": (0.0, 0.0), "hysteresis_feedforward": True},  # hysteresis on
        {
            "ff_position_gain": (0.0, 0.0),
            "hysteresis_feedforward": True,
            "hysteresis_initial_state": "virgin",
        },
        {"ff_position_gain": (2e5, 1e5)},  # feed-forward gain through a notch
        {"hysteresis_feedforward": False, "_base": {"hysteresis_feedforward": True}},
    ],
    ids=[
        "notch on",
        "notch changed",
        "notch off",
        "hysteresis on",
        "virgin hysteresis on",
        "ff gain",
        "hysteresis off",
    ],
)
def test_switching_is_bumpless(change):
    base = dataclasses.replace(
        elements_config(np.random.default_rng(3), "back_calculation", "off", False),
        u_min=(0.0, 0.0),
        u_max=(10.0, 10.0),
        ff_position_gain=(1.5e5, 1.6e5),
    )
    change = dict(change)
    if "_base" in change:
        base = dataclasses.replace(base, ff_position_gain=(0.0, 0.0), **change.pop("_base"))
    if "notch_frequency" not in change or change["notch_frequency"] == (0.0, 0.0):
        base = dataclasses.replace(base, notch_frequency=(400.0, 300.0))
    # ki = kci = 0 so that held inputs hold the notch input too (an integrating error would move
    # it, and the new filter answers a moving input differently: that is not a bump)
    gains = Gains(kp=(2e4, 2e4), ki=(0.0, 0.0), kd=(1e4, 1e4), kci=(0.0, 0.0))
    reference_run, switched = _settled(base, gains), _settled(base, gains)
    switched.set_config(dataclasses.replace(base, **change))
    unchanged = _held_commands(reference_run)
    after = _held_commands(switched)
    # with the inputs held, the next two commands are the old law's to rounding (a notch switched
    # off: the next one), against ~10 mV of notch deviation or ~1 V of feed-forward that switched
    matched = 1 if change.get("notch_frequency") == (0.0, 0.0) else 2
    assert np.max(np.abs(after[:matched] - unchanged[:matched])) < 1e-12


def test_the_notch_filters_the_feedback_not_the_feedforward():
    f0 = 400.0
    config = ControllerConfig(
        dt=DT,
        u_min=(-2.0, -2.0),
        u_max=(10.0, 10.0),
        ff_position_gain=(1e5, 1e5),
        u_initial=(2.5, 2.5),
        notch_frequency=(f0, f0),
        notch_bandwidth=(100.0, 100.0),
    )
    gains = Gains(kp=(1e5, 0.0), ki=(0.0, 0.0), kd=(0.0, 0.0), kci=(0.0, 0.0))
    controller = CrossCouplingController(config, gains)
    k = np.arange(3000)
    wave = 1e-6 * np.sin(2 * np.pi * f0 * DT * k + 0.3)
    commands = []
    for wave_x in wave:
        reference = CENTRE + np.array([0.0, wave_x])  # y: a 400 Hz reference, fed forward
        measured = CENTRE - np.array([wave_x, 0.0])  # x: a 400 Hz error, fed back
        output = controller.step(reference, np.zeros(2), np.array([1.0, 0.0]), 0.0, measured)
        commands.append(output.command)
    commands = np.array(commands)[1500:]
    # x: kp e at 400 Hz is notched out (full notch); y: the feed-forward passes untouched
    assert np.ptp(commands[:, 0]) < 1e-6 * 1e5 * 2 * 1e-6
    fed_forward = commands[:, 1] - 1e5 * (CENTRE[1] + wave[1500:])  # the integrator: constant
    assert np.ptp(fed_forward) < 1e-12


def test_anti_windup_sees_the_saturation_after_the_notch():
    config = ControllerConfig(
        dt=DT, u_min=(0.0, 0.0), u_max=(5.0, 5.0), notch_frequency=(400.0, 400.0)
    )
    gains = Gains(kp=(0.0, 0.0), ki=(5e6, 5e6), kd=(0.0, 0.0), kci=(0.0, 0.0))
    controller = CrossCouplingController(config, gains)
    tangent = np.array([1.0, 0.0])
    for _ in range(500):  # 30 um error held: the command sits at u_max
        output = controller.step(CENTRE, np.zeros(2), tangent, 0.0, CENTRE - 30e-6)
    assert output.saturated.all()
    # back-calculation holds the integrator near the limit instead of winding to 500 * 150 V
    assert np.all(np.abs(controller.state.integrator - 5.0) < 2.0)
    recovered = [
        controller.step(CENTRE, np.zeros(2), tangent, 0.0, CENTRE + 30e-6).saturated.all()
        for _ in range(30)
    ]
    assert not recovered[-1]  # left the limit within 30 samples of the error reversing


def test_hysteresis_feedforward_is_the_inverse_model_and_inverts_the_stage_model():
    t = np.arange(2000) * DT
    path = np.stack([20e-6 + 15e-6 * np.sin(2 * np.pi * t), 10e-6 * np.cos(4 * np.pi * t)], axis=1)
    path[:, 1] += 12e-6
    # u_initial = the feed-forward at the start, so the integrator (no gains) holds 0
    starts = [inverse_model(THRESHOLDS[a], WEIGHTS[a]) for a in (0, 1)]
    for a in (0, 1):
        starts[a].settle(path[0, a])
    config = ControllerConfig(
        dt=DT,
        u_min=(-2.0, -2.0),
        u_max=(10.0, 10.0),
        u_initial=[starts[a].step(path[0, a]) for a in (0, 1)],
        hysteresis_feedforward=True,
        hysteresis_thresholds=THRESHOLDS,
        hysteresis_weights=WEIGHTS,
        hysteresis_initial_state="virgin",  # the operators at rest, as PlayOperators.settle
    )
    zero = Gains(kp=(0.0, 0.0), ki=(0.0, 0.0), kd=(0.0, 0.0))
    controller = CrossCouplingController(config, zero)
    inverse = [inverse_model(THRESHOLDS[a], WEIGHTS[a]) for a in (0, 1)]
    forward = [forward_model(THRESHOLDS[a], WEIGHTS[a]) for a in (0, 1)]
    worst = 0.0
    for k, point in enumerate(path):
        command = controller.step(point, np.zeros(2), np.array([1.0, 0.0]), 0.0, point).command
        if k == 0:
            for a in (0, 1):
                inverse[a].settle(point[a])
                forward[a].settle(command[a])
        expected = [inverse[a].step(point[a]) for a in (0, 1)]
        assert command.tolist() == pytest.approx(expected, rel=0, abs=1e-12)
        if k:
            worst = max(worst, max(abs(forward[a].step(command[a]) - point[a]) for a in (0, 1)))
    assert worst < 1e-12 * 35e-6  # the forward model gives the path back
    assert np.ptp(path[:, 0]) > 29e-6  # through reversals of 30 um


def test_hysteresis_and_position_gain_together_are_refused():
    with pytest.raises(ValueError, match="feed the position forward twice"):
        ControllerConfig(
            dt=DT,
            ff_position_gain=(1e5, 0.0),
            hysteresis_feedforward=True,
            hysteresis_thresholds=THRESHOLDS,
            hysteresis_weights=WEIGHTS,
        )
    with pytest.raises(ValueError, match="Nyquist"):
        ControllerConfig(dt=DT, notch_frequency=(600.0, 0.0))
    with pytest.raises(ValueError, match="hysteresis_weights_y"):
        ControllerConfig(
            dt=DT, hysteresis_thresholds=THRESHOLDS, hysteresis_weights=(WEIGHTS[0], (1e-6,))
        )


def test_notch_gain_in_the_loop_matches_the_design():
    coefficients = notch_coefficients(400.0, 100.0, 0.1, DT)
    assert abs(abs(frequency_response(coefficients, 400.0, DT)) - 0.1) < 1e-9
