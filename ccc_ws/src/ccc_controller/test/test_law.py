# SPDX-License-Identifier: Apache-2.0
"""
The discrete PI + cross-coupling law (eq. 15) in closed loop with a trivial stage written here.

The test stage is a first-order lag per axis at the 1 kHz control rate, static gain 6 um/V
(the paper's stage: 1 V of amplifier input moves it about 6 um), optionally with an offset:
``x_{k+1} = a x_k + (1 - a) (g u_k + d)``, ``a = exp(-dt / tau)``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ccc_controller.contour import estimate_contour_error
from ccc_controller.law import (
    ControllerConfig,
    CrossCouplingController,
    DEFAULT_TRACKING_TIME_CONSTANT_SAMPLES,
    Gains,
)

NM = 1e-9
DT = 1e-3
STAGE_GAIN = 6e-6  # m/V
CENTRE = np.array([25e-6, 25e-6])  # mid-range bias point of the 50 um stage
RADIUS = 400 * NM
OMEGA = 2 * np.pi  # 1 Hz


class FirstOrderStage:
    """``x_{k+1} = a x_k + (1 - a) (g u_k + offset)`` per axis, batched over leading axes."""

    def __init__(
        self, position: np.ndarray, tau: tuple[float, float] = (5e-3, 5e-3), offset: float = 0.0
    ):
        self.position = np.array(position, dtype=float)
        self.pole = np.exp(-DT / np.asarray(tau))
        self.offset = offset

    def step(self, command: np.ndarray) -> None:
        self.position = self.pole * self.position + (1 - self.pole) * (
            STAGE_GAIN * command + self.offset
        )


def _gains(
    loop_gain: float = 0.5,
    integral_time: float = 10e-3,
    coupling_gain: float = 0.0,
    coupling_integral_gain: float = 0.0,
) -> Gains:
    """
    Gains from dimensionless loop gains.

    Kp g = loop_gain, Ti = kp / ki, kd g = coupling_gain, kci g = coupling_integral_gain (1/s).
    """
    kp = loop_gain / STAGE_GAIN
    return Gains(
        kp=(kp, kp),
        ki=(kp / integral_time, kp / integral_time),
        kd=(coupling_gain / STAGE_GAIN,) * 2,
        kci=(coupling_integral_gain / STAGE_GAIN,) * 2,
    )


def _circle_sample(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Reference, velocity, tangent and curvature at sample k of the 1 Hz, 800 nm CCW circle."""
    phase = OMEGA * k * DT
    direction = np.array([-np.sin(phase), np.cos(phase)])
    reference = CENTRE + RADIUS * np.array([np.cos(phase), np.sin(phase)])
    return reference, RADIUS * OMEGA * direction, direction, 1.0 / RADIUS


def _rest_voltage(position: np.ndarray) -> tuple[float, float]:
    return tuple(float(v) for v in np.asarray(position) / STAGE_GAIN)


def _run_circle(
    controller: CrossCouplingController,
    stage: FirstOrderStage,
    samples: int,
    change_at=None,
    change=None,
):
    """
    Closed loop on the circle.

    Returns commands (V), errors (m) and exact contour errors |A - C| - R (m).
    """
    commands, errors, contour = [], [], []
    for k in range(samples):
        if k == change_at:
            change(controller)
        output = controller.step(*_circle_sample(k), stage.position)
        commands.append(output.command)
        errors.append(output.error)
        contour.append(np.linalg.norm(stage.position - CENTRE, axis=-1) - RADIUS)
        stage.step(output.command)
    return np.array(commands), np.array(errors), np.array(contour)


# ---- the law itself --------------------------------------------------------------------------


@pytest.mark.parametrize("feedforward", [False, True])
def test_perfect_plant_gives_feedforward_plus_unchanged_integrator(feedforward: bool) -> None:
    kpos, kvel = (1 / STAGE_GAIN, 2e-3 / STAGE_GAIN) if feedforward else (0.0, 0.0)
    u_initial = _rest_voltage(CENTRE + [RADIUS, 0.0])
    config = ControllerConfig(
        dt=DT, ff_position_gain=(kpos,) * 2, ff_velocity_gain=(kvel,) * 2, u_initial=u_initial
    )
    controller = CrossCouplingController(config, _gains(coupling_gain=1.0))
    for k in range(300):
        reference, velocity, tangent, curvature = _circle_sample(k)
        output = controller.step(reference, velocity, tangent, curvature, reference)
        feedforward_command = kpos * reference + kvel * velocity
        if k == 0:
            # bumpless start: the stage rests under u_initial, the integrator takes up the
            # feed-forward
            integrator = np.asarray(u_initial) - feedforward_command
        np.testing.assert_array_equal(output.error, [0.0, 0.0])
        np.testing.assert_array_equal(output.contour.vector, [0.0, 0.0])
        np.testing.assert_allclose(controller.state.integrator, integrator, rtol=0, atol=1e-15)
        np.testing.assert_allclose(
            output.command, feedforward_command + integrator, rtol=0, atol=1e-14
        )
    assert controller.state.samples == 300


def test_integral_action_removes_a_constant_offset_that_p_alone_leaves() -> None:
    setpoint = np.array([30e-6, 20e-6])
    residual = {}
    for name, integral_time in (("PI", 10e-3), ("P", np.inf)):
        gains = _gains(loop_gain=0.5, integral_time=integral_time)
        controller = CrossCouplingController(ControllerConfig(dt=DT), gains)
        stage = FirstOrderStage(np.zeros(2), offset=2e-6)  # 2 um drift the model does not know
        for _ in range(1000):
            output = controller.step(
                setpoint, np.zeros(2), np.array([1.0, 0.0]), 0.0, stage.position
            )
            stage.step(output.command)
        residual[name] = np.max(np.abs(output.error))
    # P alone: e = (P - d) / (1 + kp g) = 18.7 um on x; PI: below 1e-3 nm after 1 s
    assert residual["P"] == pytest.approx((30e-6 - 2e-6) / 1.5, rel=1e-6)
    assert residual["PI"] < 1e-3 * NM


@pytest.mark.parametrize("anti_windup", ["none", "conditional_integration", "back_calculation"])
def test_commands_never_leave_the_limits_and_saturated_flags_say_where(anti_windup: str) -> None:
    rng = np.random.default_rng(7)
    config = ControllerConfig(
        dt=DT, u_min=(0.5, -1.0), u_max=(8.0, 9.5), anti_windup=anti_windup, u_initial=(1.0, 1.0)
    )
    controller = CrossCouplingController(config, _gains(coupling_gain=2.0), batch=64)
    saturated_samples = 0
    for _ in range(200):
        reference = rng.uniform(0, 50e-6, (64, 2))
        measured = reference + rng.normal(0, 20e-6, (64, 2))
        angle = rng.uniform(0, 2 * np.pi, 64)
        tangent = np.stack((np.cos(angle), np.sin(angle)), axis=-1)
        output = controller.step(
            reference, np.zeros(2), tangent, rng.uniform(-1e6, 1e6, 64), measured
        )
        assert np.all(output.command >= [0.5, -1.0]) and np.all(output.command <= [8.0, 9.5])
        outside = (output.unsaturated < [0.5, -1.0]) | (output.unsaturated > [8.0, 9.5])
        np.testing.assert_array_equal(output.saturated, outside)
        np.testing.assert_array_equal(output.command[~outside], output.unsaturated[~outside])
        saturated_samples += int(outside.sum())
    assert saturated_samples > 1000  # the test drives the limits hard


def _recovery_after_long_saturation(anti_windup: str) -> tuple[int, int, float]:
    """
    Reference 70 um (beyond the 60 um reachable at 10 V) for 0.5 s, then 30 um.

    Returns samples until |e| < 10 nm for good, samples still saturated after the return,
    integrator (V).
    """
    config = ControllerConfig(
        dt=DT, anti_windup=anti_windup, u_initial=_rest_voltage([25e-6, 25e-6])
    )
    controller = CrossCouplingController(config, _gains(loop_gain=1.0, integral_time=5e-3))
    stage = FirstOrderStage(np.array([25e-6, 25e-6]))
    errors, saturated = [], []
    for k in range(1000):
        if k == 500:
            wound_up = float(controller.state.integrator[0])
        reference = np.full(2, 70e-6 if k < 500 else 30e-6)
        output = controller.step(reference, np.zeros(2), np.array([1.0, 0.0]), 0.0, stage.position)
        stage.step(output.command)
        errors.append(output.error[0])
        saturated.append(output.saturated[0])
    after = np.abs(np.array(errors[500:]))
    settle = int(np.nonzero(after > 10 * NM)[0].max()) + 1
    return settle, int(np.sum(saturated[500:])), wound_up


def test_anti_windup_recovers_from_a_long_saturation_five_times_faster_than_none() -> None:
    settle_none, stuck_none, integrator_none = _recovery_after_long_saturation("none")
    # measured: none 220 samples (162 of them still at 10 V, integrator 177 V);
    # conditional 46, back-calculation 44 samples, never saturated after the return
    assert settle_none >= 200 and stuck_none >= 150 and integrator_none > 100.0
    for anti_windup in ("conditional_integration", "back_calculation"):
        settle, stuck, integrator = _recovery_after_long_saturation(anti_windup)
        assert settle <= 0.25 * settle_none, anti_windup
        assert stuck == 0, anti_windup
        assert integrator < 11.0, anti_windup


def test_back_calculation_holds_the_excess_at_tt_times_the_integral_rate_while_saturated() -> None:
    # constant errors while saturated: I_k += dt (ki e + kci eps) + dt/Tt (u_max - v_k) settles
    # where v - u_max = Tt (ki e + kci eps); moving along +x, eps = (0, e_y): x sees ki alone, y ki
    # + kci
    config = ControllerConfig(
        dt=DT, anti_windup="back_calculation", tracking_time_constant=4 * DT, u_initial=(9.9, 9.9)
    )
    gains = _gains(loop_gain=0.5, integral_time=10e-3, coupling_integral_gain=25.0)
    controller = CrossCouplingController(config, gains)
    error = 1e-6
    for _ in range(200):
        output = controller.step(
            [50e-6, 50e-6], [0.0, 0.0], [1.0, 0.0], 0.0, [50e-6 - error, 50e-6 - error]
        )
    np.testing.assert_allclose(output.contour.vector, [0.0, error], rtol=1e-12, atol=1e-20)
    np.testing.assert_allclose(
        output.unsaturated - 10.0,
        4 * DT * (gains.ki * error + gains.kci * [0.0, error]),
        rtol=1e-9,
    )
    assert (
        DEFAULT_TRACKING_TIME_CONSTANT_SAMPLES * DT
        == ControllerConfig(dt=DT).tracking_time_constant
    )


def test_conditional_integration_stops_only_while_pushing_further_into_saturation() -> None:
    config = ControllerConfig(dt=DT, anti_windup="conditional_integration", u_initial=(9.9, 9.9))
    gains = _gains(loop_gain=0.5, integral_time=10e-3, coupling_gain=1.0)
    controller = CrossCouplingController(config, gains)
    reference = np.array([50e-6, 50e-6])
    # e = +10 um on both axes: above u_max and the integral would push further -> not integrated
    pushing = controller.step(reference, [0.0, 0.0], [1.0, 0.0], 0.0, reference - 10e-6)
    assert pushing.saturated.all() and (pushing.unsaturated > 10.0).all()
    np.testing.assert_array_equal(controller.state.integrator, [9.9, 9.9])
    # 45 deg tangent, e = (-0.01, -60) um: eps = ((e_x - e_y) / 2, (e_y - e_x) / 2) = (+30, -30)
    # um, so the cross-coupling term keeps x above u_max while its error (and integral) pulls back
    # -> x integrates; y is below u_min with a negative integral -> y does not
    error = np.array([-0.01e-6, -60e-6])
    mixed = controller.step(
        reference, [0.0, 0.0], np.array([1.0, 1.0]) / np.sqrt(2), 0.0, reference - error
    )
    assert mixed.unsaturated[0] > 10.0 and mixed.unsaturated[1] < 0.0
    np.testing.assert_allclose(
        controller.state.integrator, [9.9 + gains.ki[0] * DT * error[0], 9.9], rtol=1e-12
    )


def test_conditional_integration_treats_the_kci_increment_like_the_ki_increment() -> None:
    # ki = 0, so the whole increment is kci dt eps; 45 deg tangent, e = (20, 10) um: eps = (+5, -5)
    # um, kp e puts both axes above u_max; x's increment pushes further out (held), y's pulls back
    # (integrated)
    config = ControllerConfig(dt=DT, anti_windup="conditional_integration", u_initial=(9.9, 9.9))
    kp = 0.5 / STAGE_GAIN
    gains = Gains(kp=(kp, kp), ki=(0.0, 0.0), kd=(0.0, 0.0), kci=(25.0 / STAGE_GAIN,) * 2)
    controller = CrossCouplingController(config, gains)
    reference = np.array([50e-6, 50e-6])
    error = np.array([20e-6, 10e-6])
    output = controller.step(
        reference, [0.0, 0.0], np.array([1.0, 1.0]) / np.sqrt(2), 0.0, reference - error
    )
    np.testing.assert_allclose(output.contour.vector, [5e-6, -5e-6], rtol=1e-12)
    assert (output.unsaturated > 10.0).all()
    # kci g = 25/s on 5 um: the y integrator moves by -125 uV
    np.testing.assert_allclose(
        controller.state.integrator, [9.9, 9.9 - 25.0 / STAGE_GAIN * DT * 5e-6], rtol=1e-12
    )


def test_cross_coupling_off_ignores_kd_whatever_its_value() -> None:
    runs = {}
    for coupling_gain in (0.0, 3.0):
        config = ControllerConfig(
            dt=DT,
            cross_coupling=False,
            estimator="circle",
            u_initial=_rest_voltage(CENTRE + [RADIUS, 0]),
        )
        controller = CrossCouplingController(config, _gains(coupling_gain=coupling_gain))
        runs[coupling_gain] = _run_circle(
            controller, FirstOrderStage(CENTRE + [RADIUS, 0], tau=(2e-3, 8e-3)), 300
        )[0]
    np.testing.assert_array_equal(runs[0.0], runs[3.0])


def test_cross_coupling_reduces_the_contour_error_of_a_weak_pi() -> None:
    # weak PI (kp g = 0.3, Ti = 30 ms) on the 1 Hz circle; exact contour error over the second turn
    worst = {}
    for coupling_gain in (0.0, 2.0):
        config = ControllerConfig(dt=DT, u_initial=_rest_voltage(CENTRE + [RADIUS, 0]))
        controller = CrossCouplingController(config, _gains(0.3, 30e-3, coupling_gain))
        stage = FirstOrderStage(CENTRE + [RADIUS, 0], tau=(1e-3, 20e-3))
        worst[coupling_gain] = np.max(np.abs(_run_circle(controller, stage, 2000)[2][1000:]))
    # measured: 86.2 nm with PI alone, 62.1 nm with kd g = 2
    assert worst[0.0] == pytest.approx(86.2 * NM, rel=0.01)
    assert worst[2.0] < 0.75 * worst[0.0]


def test_cross_coupling_off_ignores_kci_whatever_its_value() -> None:
    runs = {}
    for coupling_integral_gain in (0.0, 25.0, 500.0):
        config = ControllerConfig(
            dt=DT, cross_coupling=False, u_initial=_rest_voltage(CENTRE + [RADIUS, 0])
        )
        controller = CrossCouplingController(
            config, _gains(coupling_gain=2.0, coupling_integral_gain=coupling_integral_gain)
        )
        stage = FirstOrderStage(CENTRE + [RADIUS, 0], tau=(2e-3, 8e-3))
        runs[coupling_integral_gain] = _run_circle(controller, stage, 300)[0]
    np.testing.assert_array_equal(runs[0.0], runs[25.0])
    np.testing.assert_array_equal(runs[0.0], runs[500.0])


def _previous_law_commands(
    config: ControllerConfig, gains: Gains, stage: FirstOrderStage, samples: int
) -> np.ndarray:
    """
    Commands of the law before kci (I_k = I_{k-1} + ki dt e_k) on the circle.

    Written out independently of the law.
    """
    integrator = np.array(config.u_initial)
    tracking_rate = config.dt / config.tracking_time_constant
    commands = []
    for k in range(samples):
        reference, _, tangent, curvature = _circle_sample(k)
        error = reference - stage.position
        eps = estimate_contour_error(config.estimator, error, tangent, curvature).vector
        terms = gains.kp * error + gains.kd * eps
        increment = (gains.ki * config.dt) * error
        unsaturated = terms + (integrator + increment)
        command = np.clip(unsaturated, config.u_min, config.u_max)
        if config.anti_windup == "conditional_integration":
            winding = increment * (unsaturated - command) > 0.0
            integrator = np.where(winding, integrator, integrator + increment)
            command = np.clip(terms + integrator, config.u_min, config.u_max)
        else:
            integrator = integrator + increment
            if config.anti_windup == "back_calculation":
                integrator = integrator - tracking_rate * (unsaturated - command)
        commands.append(command)
        stage.step(command)
    return np.array(commands)


@pytest.mark.parametrize("anti_windup", ["none", "conditional_integration", "back_calculation"])
def test_kci_zero_reproduces_the_previous_law_bit_for_bit(anti_windup: str) -> None:
    # u_min = 4.15 V clips the low side of the circle (4.10..4.23 V on each axis), so the
    # anti-windup branch is part of the comparison
    config = ControllerConfig(
        dt=DT,
        u_min=(4.15, 4.15),
        anti_windup=anti_windup,
        u_initial=_rest_voltage(CENTRE + [RADIUS, 0]),
    )
    gains = _gains(
        loop_gain=0.5, integral_time=10e-3, coupling_gain=1.0, coupling_integral_gain=0.0
    )
    start = CENTRE + [RADIUS, 0]
    commands = _run_circle(
        CrossCouplingController(config, gains), FirstOrderStage(start, tau=(2e-3, 8e-3)), 1500
    )[0]
    previous = _previous_law_commands(
        config, gains, FirstOrderStage(start, tau=(2e-3, 8e-3)), 1500
    )
    np.testing.assert_array_equal(commands, previous)
    assert np.sum(commands == 4.15) > 100


@pytest.mark.parametrize(
    ("axial", "tau", "worst_nm"),
    [
        # weak PI (kp g = 0.3, Ti = 30 ms), as in the static-kd test above; measured 86.2 -> 20.5
        # nm
        ({"loop_gain": 0.3, "integral_time": 30e-3}, (1e-3, 20e-3), (86.2, 20.5)),
        # integral-only axes, ki g = 30/s (the brief's piezo tuning); measured 8.07 -> 4.86 nm
        ({"loop_gain": 1e-9, "integral_time": 1e-9 / 30.0}, (1e-3, 20e-3), (8.07, 4.86)),
    ],
)
def test_the_cross_coupling_integral_lowers_the_steady_contour_error_on_the_circle(
    axial, tau, worst_nm
) -> None:
    worst = {}
    for coupling_integral_gain in (0.0, 25.0):
        config = ControllerConfig(dt=DT, u_initial=_rest_voltage(CENTRE + [RADIUS, 0]))
        controller = CrossCouplingController(
            config, _gains(**axial, coupling_integral_gain=coupling_integral_gain)
        )
        stage = FirstOrderStage(CENTRE + [RADIUS, 0], tau=tau)
        # exact contour error over the second turn (the first is the start transient; turns 2..6
        # agree to 1e-3 nm)
        worst[coupling_integral_gain] = np.max(
            np.abs(_run_circle(controller, stage, 2000)[2][1000:])
        )
    assert worst[0.0] == pytest.approx(worst_nm[0] * NM, rel=0.01)
    assert worst[25.0] == pytest.approx(worst_nm[1] * NM, rel=0.01)
    assert worst[25.0] < 0.65 * worst[0.0]


@pytest.mark.parametrize("estimator", ["linear", "circle", "curvature"])
def test_the_contour_output_is_the_chosen_estimator_and_kd_multiplies_its_vector(
    estimator: str,
) -> None:
    config = ControllerConfig(dt=DT, estimator=estimator, anti_windup="none", u_initial=(5.0, 5.0))
    gains = _gains(coupling_gain=1.5)
    controller = CrossCouplingController(config, gains)
    reference, velocity, tangent, curvature = _circle_sample(123)
    measured = reference - np.array([60e-9, -35e-9])
    output = controller.step(reference, velocity, tangent, curvature, measured)
    expected = estimate_contour_error(estimator, reference - measured, tangent, curvature)
    np.testing.assert_allclose(output.contour.vector, expected.vector, rtol=1e-12, atol=1e-24)
    np.testing.assert_allclose(output.contour.signed, expected.signed, rtol=1e-12, atol=1e-24)
    e = reference - measured
    np.testing.assert_allclose(
        output.command,
        5.0 + gains.kp * e + gains.ki * DT * e + gains.kd * expected.vector,
        rtol=1e-12,
    )


# ---- bumpless changes -----------------------------------------------------------------------


def _step_change(
    change, samples: int = 400, at: int = 250, gains: Gains | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    The same circle run with and without ``change`` applied before sample ``at``.

    Commands and errors.

    ``gains`` default to ``_gains(coupling_gain=1.0)``.
    """
    results = []
    for apply in (False, True):
        config = ControllerConfig(dt=DT, u_initial=_rest_voltage(CENTRE + [RADIUS, 0]))
        controller = CrossCouplingController(
            config, gains if gains is not None else _gains(coupling_gain=1.0)
        )
        stage = FirstOrderStage(CENTRE + [RADIUS, 0], tau=(2e-3, 8e-3))
        results.append(_run_circle(controller, stage, samples, at if apply else None, change))
    (unchanged, errors, _), (changed, _, _) = results
    return unchanged, changed, errors


def test_a_tenfold_kp_change_mid_run_does_not_step_the_output() -> None:
    at = 250
    old = _gains(coupling_gain=1.0)
    new = replace(old, kp=10 * old.kp)
    unchanged, changed, errors = _step_change(lambda c: c.set_gains(new), at=at)
    np.testing.assert_array_equal(changed[:at], unchanged[:at])
    # the output after the change differs only by the new gain acting on the change of error
    np.testing.assert_allclose(
        changed[at] - unchanged[at], (new.kp - old.kp) * (errors[at] - errors[at - 1]), atol=1e-12
    )
    jump = np.max(np.abs(changed[at] - changed[at - 1]))
    window = slice(at - 20, at + 20)
    usual = np.max(np.abs(np.diff(unchanged[window], axis=0)))
    naive = np.max(np.abs((new.kp - old.kp) * errors[at - 1]))
    # measured: jump 0.45 mV, usual step-to-step change 0.41 mV; without the correction the 48 nm
    # error times the new kp would step the output by 36 mV
    assert jump <= 1.5 * usual
    assert naive > 50 * jump


def test_a_ki_change_is_bumpless_by_construction() -> None:
    at = 250
    old = _gains(coupling_gain=1.0)
    new = replace(old, ki=10 * old.ki)
    unchanged, changed, errors = _step_change(lambda c: c.set_gains(new), at=at)
    np.testing.assert_allclose(
        changed[at] - unchanged[at], (new.ki - old.ki) * DT * errors[at], atol=1e-12
    )


def _linear_eps(k: int, error: np.ndarray) -> np.ndarray:
    """eps_vec = (I - t t^T) e at sample k of the circle (m)."""
    _, _, tangent, curvature = _circle_sample(k)
    return estimate_contour_error("linear", error, tangent, curvature).vector


def test_a_kci_change_is_bumpless_by_construction() -> None:
    at = 250
    old = _gains(coupling_gain=1.0, coupling_integral_gain=10.0)
    new = replace(old, kci=10 * old.kci)
    unchanged, changed, errors = _step_change(lambda c: c.set_gains(new), at=at, gains=old)
    np.testing.assert_array_equal(changed[:at], unchanged[:at])
    eps = np.array([_linear_eps(k, errors[k]) for k in range(at + 1)])
    # kci weights the increment only: the outputs differ by (kci_new - kci_old) dt eps_k alone
    np.testing.assert_allclose(
        changed[at] - unchanged[at], (new.kci - old.kci) * DT * eps[at], rtol=0, atol=1e-15
    )
    jump = np.max(np.abs(changed[at] - changed[at - 1]))
    window = slice(at - 20, at + 20)
    usual = np.max(np.abs(np.diff(unchanged[window], axis=0)))
    # an integrator of eps multiplied by kci would step by (kci_new - kci_old) * integral of eps
    naive = np.max(np.abs((new.kci - old.kci) * DT * eps.sum(axis=0)))
    # measured: jump 0.412 mV (0.085 mV of it from the new kci), usual 0.414 mV; naive 13.5 mV
    assert jump <= 1.1 * usual
    assert naive > 20 * jump


def test_switching_cross_coupling_off_with_kci_on_keeps_the_integral_and_is_bumpless() -> None:
    at = 250
    gains = _gains(coupling_gain=1.0, coupling_integral_gain=25.0)
    unchanged, changed, errors = _step_change(
        lambda c: c.set_config(replace(c.config, cross_coupling=False)), at=at, gains=gains
    )
    eps_now, eps_before = _linear_eps(at, errors[at]), _linear_eps(at - 1, errors[at - 1])
    # kd is absorbed as for any term (its change of eps remains); the kci increment of this sample
    # is dropped
    expected = -gains.kd * (eps_now - eps_before) - gains.kci * DT * eps_now
    np.testing.assert_allclose(changed[at] - unchanged[at], expected, rtol=0, atol=1e-15)
    window = slice(at - 20, at + 20)
    usual = np.max(np.abs(np.diff(unchanged[window], axis=0)))
    assert np.max(np.abs(changed[at] - changed[at - 1])) <= 1.5 * usual


def _terms(config: ControllerConfig, gains: Gains, k: int, error: np.ndarray) -> np.ndarray:
    """
    Kp e + kd eps (with cross-coupling) + u_ff at sample k of the circle (V).

    Computed independently of the law.
    """
    reference, velocity, tangent, curvature = _circle_sample(k)
    terms = (
        gains.kp * error + config.ff_position_gain * reference + config.ff_velocity_gain * velocity
    )
    if config.cross_coupling:
        terms = (
            terms
            + gains.kd * estimate_contour_error(config.estimator, error, tangent, curvature).vector
        )
    return terms


@pytest.mark.parametrize(
    "edit",
    [
        {"cross_coupling": False},
        {"estimator": "circle"},
        {"estimator": "curvature"},
        {
            "ff_position_gain": (1 / STAGE_GAIN, 1 / STAGE_GAIN),
            "ff_velocity_gain": (1e-3 / STAGE_GAIN,) * 2,
        },
    ],
)
def test_config_changes_are_bumpless(edit: dict) -> None:
    at = 250
    old = ControllerConfig(dt=DT, u_initial=_rest_voltage(CENTRE + [RADIUS, 0]))
    new = replace(old, **edit)
    gains = _gains(coupling_gain=1.0)
    unchanged, changed, errors = _step_change(
        lambda c: c.set_config(replace(c.config, **edit)), at=at
    )
    # the output after the change differs from the unchanged one only by the change of the new
    # terms since the last sample: kd (eps_k - eps_{k-1}) for the estimator, kpos dP + kvel dV for
    # feed-forward
    expected = (_terms(new, gains, at, errors[at]) - _terms(old, gains, at, errors[at])) - (
        _terms(new, gains, at - 1, errors[at - 1]) - _terms(old, gains, at - 1, errors[at - 1])
    )
    np.testing.assert_allclose(changed[at] - unchanged[at], expected, rtol=0, atol=1e-12)
    jump = np.max(np.abs(changed[at] - changed[at - 1]))
    window = slice(at - 20, at + 20)
    usual = np.max(np.abs(np.diff(unchanged[window], axis=0)))
    # the feed-forward's own contribution per sample (kpos R omega dt = 0.42 mV) adds to the usual
    # change
    assert jump <= 1.5 * usual + np.max(np.abs(expected)), edit
    # without the correction the jump would be the whole new term at the last sample: 1.1 mV for
    # cross-coupling off, 4.2 V for the feed-forward (an estimator switch only changes eps by
    # kappa e_t^2 / 2, 0.5 mV here, so it has no bump to speak of)
    naive = np.max(
        np.abs(
            _terms(new, gains, at - 1, errors[at - 1]) - _terms(old, gains, at - 1, errors[at - 1])
        )
    )
    if "estimator" not in edit:
        assert naive > 2.5 * jump, edit
    # the new configuration is in force afterwards (it changes the output later on)
    later = slice(at + 50, None)
    assert np.max(np.abs(changed[later] - unchanged[later])) > 1e-6


# ---- batching, rejection, reset ----------------------------------------------------------------


def test_a_batched_step_equals_independent_single_steps_exactly() -> None:
    rng = np.random.default_rng(3)
    batch = 5
    kp = rng.uniform(0.2, 0.8, (batch, 2)) / STAGE_GAIN
    kci = rng.uniform(0, 50, (batch, 2)) / STAGE_GAIN
    kci[0] = 0.0  # a row without the kci term runs the kci-free path as a single controller
    gains = Gains(
        kp=kp,
        ki=kp / rng.uniform(5e-3, 20e-3, (batch, 2)),
        kd=rng.uniform(0, 2, (batch, 2)) / STAGE_GAIN,
        kci=kci,
    )
    config = ControllerConfig(
        dt=DT, estimator="circle", ff_velocity_gain=(1e-3 / STAGE_GAIN,) * 2, u_initial=(4.0, 4.2)
    )
    batched = CrossCouplingController(config, gains)
    singles = [
        CrossCouplingController(
            config, Gains(kp=gains.kp[i], ki=gains.ki[i], kd=gains.kd[i], kci=gains.kci[i])
        )
        for i in range(batch)
    ]
    stages = FirstOrderStage(np.tile(CENTRE, (batch, 1)), tau=(2e-3, 8e-3))
    for k in range(200):
        reference, velocity, tangent, curvature = _circle_sample(k)
        output = batched.step(reference, velocity, tangent, curvature, stages.position)
        for i, single in enumerate(singles):
            expected = single.step(reference, velocity, tangent, curvature, stages.position[i])
            np.testing.assert_array_equal(output.command[i], expected.command)
            np.testing.assert_array_equal(output.unsaturated[i], expected.unsaturated)
            np.testing.assert_array_equal(output.contour.signed[i], expected.contour.signed)
        stages.step(output.command)
    assert output.command.shape == (batch, 2) and batched.state.integrator.shape == (batch, 2)
    assert (
        singles[0].state.integrator.shape == (2,)
        and batched.batch == batch
        and singles[0].batch is None
    )


def test_per_row_and_shared_inputs_give_the_same_batched_result() -> None:
    gains = _gains(coupling_gain=1.0)
    config = ControllerConfig(dt=DT, estimator="curvature", u_initial=(4.0, 4.0))
    shared = CrossCouplingController(config, gains, batch=3)
    per_row = CrossCouplingController(config, gains, batch=3)
    measured = CENTRE + np.array([[1e-8, 0.0], [0.0, -2e-8], [3e-8, 3e-8]])
    reference, velocity, tangent, curvature = _circle_sample(40)
    a = shared.step(reference, velocity, tangent, curvature, measured)
    b = per_row.step(
        np.tile(reference, (3, 1)),
        np.tile(velocity, (3, 1)),
        np.tile(tangent, (3, 1)),
        np.full(3, curvature),
        measured,
    )
    np.testing.assert_array_equal(a.command, b.command)


@pytest.mark.parametrize(
    "name", ["reference", "reference_velocity", "tangent", "curvature", "measured"]
)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_input_is_rejected_by_name_and_leaves_the_state_unchanged(
    name: str, bad: float
) -> None:
    config = ControllerConfig(
        dt=DT, ff_velocity_gain=(1e-3 / STAGE_GAIN,) * 2, u_initial=(4.0, 4.0)
    )
    hit = CrossCouplingController(config, _gains(coupling_gain=1.0))
    clean = CrossCouplingController(config, _gains(coupling_gain=1.0))
    stage_position = CENTRE + np.array([5e-9, -5e-9])
    for k in range(10):
        hit.step(*_circle_sample(k), stage_position)
        clean.step(*_circle_sample(k), stage_position)
    reference, velocity, tangent, curvature = _circle_sample(10)
    inputs = {
        "reference": reference,
        "reference_velocity": velocity,
        "tangent": tangent,
        "curvature": curvature,
        "measured": stage_position,
    }
    inputs[name] = bad if name == "curvature" else np.array([bad, 0.5])
    before = hit.state.integrator
    with pytest.raises(ValueError, match=f"^{name} contains NaN or inf"):
        hit.step(**inputs)
    np.testing.assert_array_equal(hit.state.integrator, before)
    assert hit.state.samples == 10
    # the bumpless reference (last sample) is untouched too: a gain change then the next step agree
    for controller in (hit, clean):
        controller.set_gains(_gains(loop_gain=0.8, coupling_gain=1.0))
    np.testing.assert_array_equal(
        hit.step(reference, velocity, tangent, curvature, stage_position).command,
        clean.step(reference, velocity, tangent, curvature, stage_position).command,
    )


def test_bad_shapes_and_non_unit_tangents_are_rejected() -> None:
    controller = CrossCouplingController(ControllerConfig(dt=DT), _gains(), batch=4)
    good = {
        "reference": np.zeros(2),
        "reference_velocity": np.zeros(2),
        "tangent": np.array([1.0, 0.0]),
        "curvature": 0.0,
        "measured": np.zeros((4, 2)),
    }
    with pytest.raises(ValueError, match=r"measured must have shape \(2,\) or \(4, 2\)"):
        controller.step(**{**good, "measured": np.zeros((3, 2))})
    with pytest.raises(ValueError, match=r"curvature must have shape"):
        controller.step(**{**good, "curvature": np.zeros(3)})
    with pytest.raises(ValueError, match="unit vector"):
        controller.step(**{**good, "tangent": np.array([2e-6, 0.0])})
    assert controller.state.samples == 0


def test_reset_restarts_from_u_initial() -> None:
    controller = CrossCouplingController(ControllerConfig(dt=DT, u_initial=(3.0, 4.0)), _gains())
    for _ in range(20):
        controller.step([1e-6, 1e-6], [0.0, 0.0], [1.0, 0.0], 0.0, [0.0, 0.0])
    controller.reset()
    np.testing.assert_array_equal(controller.state.integrator, [3.0, 4.0])
    first = controller.step([1e-6, 1e-6], [0.0, 0.0], [1.0, 0.0], 0.0, [1e-6, 1e-6])
    np.testing.assert_array_equal(first.command, [3.0, 4.0])
    controller.reset(u_initial=[7.0, 2.0])
    np.testing.assert_array_equal(
        controller.step([0.0, 0.0], [0.0, 0.0], [1.0, 0.0], 0.0, [0.0, 0.0]).command, [7.0, 2.0]
    )
    with pytest.raises(ValueError, match="within the command limits"):
        controller.reset(u_initial=[11.0, 0.0])


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"dt": 0.0}, "dt must be a finite sample period > 0 s"),
        ({"dt": -1e-3}, "dt must be"),
        ({"dt": float("nan")}, "dt must be"),
        ({"dt": DT, "tracking_time_constant": 0.5 * DT}, "shorter than the sample period"),
        ({"dt": DT, "estimator": "spline"}, "unknown estimator"),
        ({"dt": DT, "anti_windup": "clamp"}, "unknown anti_windup"),
        ({"dt": DT, "u_min": (5.0, 0.0), "u_max": (5.0, 10.0)}, "u_min must be < u_max"),
        ({"dt": DT, "u_max": (10.0, 12.0)}, "leave the amplifier input range"),
        ({"dt": DT, "ff_velocity_gain": (-1.0, 0.0)}, "ff_velocity_gain must be >= 0"),
        ({"dt": DT, "u_initial": (-0.5, 0.0)}, "u_initial must lie within"),
        ({"dt": DT, "cross_coupling": 1}, "cross_coupling must be a bool"),
    ],
)
def test_bad_configurations_are_rejected_at_construction(fields: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ControllerConfig(**fields)


def test_bad_gains_are_rejected_and_batches_must_match() -> None:
    with pytest.raises(ValueError, match="kp must be >= 0"):
        Gains(kp=(-1.0, 1.0), ki=(0.0, 0.0), kd=(0.0, 0.0))
    with pytest.raises(ValueError, match="ki contains NaN or inf"):
        Gains(kp=(1.0, 1.0), ki=(np.nan, 0.0), kd=(0.0, 0.0))
    with pytest.raises(ValueError, match="different batch sizes"):
        Gains(kp=np.ones((3, 2)), ki=np.ones((4, 2)), kd=(0.0, 0.0))
    with pytest.raises(ValueError, match="kci must be >= 0"):
        Gains(kp=(1.0, 1.0), ki=(1.0, 1.0), kd=(0.0, 0.0), kci=(0.0, -1.0))
    with pytest.raises(ValueError, match="kci contains NaN or inf"):
        Gains(kp=(1.0, 1.0), ki=(1.0, 1.0), kd=(0.0, 0.0), kci=(np.inf, 0.0))
    with pytest.raises(ValueError, match=r"different batch sizes \[3, 5\]"):
        Gains(kp=np.ones((3, 2)), ki=(1.0, 1.0), kd=(0.0, 0.0), kci=np.ones((5, 2)))
    np.testing.assert_array_equal(
        Gains(kp=(1.0, 1.0), ki=(1.0, 1.0), kd=(0.0, 0.0)).kci, [0.0, 0.0]
    )
    assert Gains(kp=(1.0, 1.0), ki=(1.0, 1.0), kd=(0.0, 0.0), kci=np.ones((6, 2))).batch == 6
    batched = Gains(kp=np.ones((3, 2)), ki=(0.0, 0.0), kd=(0.0, 0.0))
    with pytest.raises(ValueError, match="batched for B = 3"):
        CrossCouplingController(ControllerConfig(dt=DT), batched, batch=4)
    controller = CrossCouplingController(ControllerConfig(dt=DT), _gains())
    with pytest.raises(ValueError, match="unbatched"):
        controller.set_gains(batched)
