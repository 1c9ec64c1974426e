# SPDX-License-Identifier: Apache-2.0
"""The linear loop of ccc_controller.stability: analytic bounds, the flexure, delays, margins."""

import math

import numpy as np
import pytest

from ccc_controller.notch import notch_coefficients
from ccc_controller.stability import (
    AxisGains,
    closed_loop_spectral_radius,
    discretise,
    gain_margin_db,
    Plant,
    stability_bound,
)

DT = 1e-3
G = 6e-6
STAGE = Plant(G, 400.0, 0.03)
# the flexure settles within a period (e^{-zeta w dt} = e^-440): y_{k+1} = g u_k
RIGID = Plant(G, 1e5, 0.7)


def test_rigid_plant_bounds_are_the_analytic_ones():
    # y_{k+1} = g u_k; P: z + kp g = 0 -> kp g < 1; I: z - 1 + ki g dt = 0 -> ki g dt < 2
    assert stability_bound("kp", AxisGains(), RIGID, DT) * G == pytest.approx(1.0, rel=1e-3)
    assert stability_bound("ki", AxisGains(), RIGID, DT) * G * DT == pytest.approx(2.0, rel=1e-3)
    # one sample more: z^2 - z + ki g dt = 0 -> |z|^2 = ki g dt < 1
    late = Plant(G, 1e5, 0.7, delay=DT)
    assert stability_bound("ki", AxisGains(), late, DT) * G * DT == pytest.approx(1.0, rel=1e-3)


def test_a_fractional_delay_joins_the_whole_sample_ones_continuously():
    bounds = [
        stability_bound("ki", AxisGains(), Plant(G, 1e5, 0.7, delay=d * DT), DT) * G * DT
        for d in (0.0, 1e-6, 0.5, 1.0 - 1e-6, 1.0)
    ]
    assert bounds[1] == pytest.approx(bounds[0], rel=1e-3)
    assert bounds[3] == pytest.approx(bounds[4], rel=1e-3)
    # a plant that settles within the period sees a delay below one period not at all
    assert bounds[2] == pytest.approx(bounds[0], rel=1e-3)
    assert bounds[4] == pytest.approx(0.5 * bounds[0], rel=1e-3)


def test_the_discretisation_holds_the_static_gain():
    phi, gamma_0, gamma_1, samples = discretise(Plant(G, 400.0, 0.03, delay=0.3e-3), DT)
    # x = (I - Phi)^-1 (Gamma_0 + Gamma_1) u at rest: y = g u
    rest = np.linalg.solve(np.eye(2) - phi, gamma_0 + gamma_1)
    assert rest[0] == pytest.approx(G, rel=1e-9) and abs(rest[1]) < 1e-12
    assert samples == 0 and np.abs(gamma_1).max() > 0


def _simulated_growth(ki: float, plant: Plant, samples: int = 1500, substeps: int = 200) -> float:
    """
    Growth of the I loop on the flexure: max |y| of the last 300 samples / of the first 300.

    Integrated independently of ``discretise``: semi-implicit Euler at dt / substeps, the input
    held over each period, the integrator and one sample of the loop as in the law.
    """
    omega = 2 * math.pi * plant.resonance_hz
    h = DT / substeps
    y, v, integral = 1e-9, 0.0, 0.0
    trace = []
    for _ in range(samples):
        error = -y
        integral += DT * ki * error
        u = integral
        for _ in range(substeps):
            v += h * (omega * omega * (plant.gain * u - y) - 2 * plant.damping * omega * v)
            y += h * v
        trace.append(abs(y))
    return max(trace[-300:]) / max(trace[:300])


def test_the_bound_separates_decay_from_growth_in_a_simulation():
    bound = stability_bound("ki", AxisGains(), STAGE, DT)
    assert _simulated_growth(0.9 * bound, STAGE) < 0.5
    assert _simulated_growth(1.1 * bound, STAGE) > 2.0


def test_the_flexure_bounds_match_the_measured_limits_of_the_stage_model():
    # docs/results.md: the integral-only loop on the hysteretic stage model diverges from
    # ki g = 190 1/s (10 1/s steps); after a reversal its small-signal slope is 80 % of g, so
    # the linear bound at the nominal g should sit near 0.8 * 190 = 152 1/s
    ki_bound = stability_bound("ki", AxisGains(), STAGE, DT) * G
    assert 140.0 < ki_bound < 160.0
    assert abs(ki_bound / 0.8 - 190.0) < 0.05 * 190.0
    # a static gain is bounded by the resonance peak, kp g < ~2 zeta (results.md: 0.06 .. 0.1)
    assert 0.06 < stability_bound("kp", AxisGains(), STAGE, DT) * G < 0.1


def test_cross_coupling_gains_add_to_the_axial_ones():
    alone = stability_bound("ki", AxisGains(), STAGE, DT)
    with_kci = stability_bound("ki", AxisGains(kci=0.4 * alone), STAGE, DT)
    assert with_kci == pytest.approx(0.6 * alone, rel=1e-3)
    assert stability_bound("kci", AxisGains(), STAGE, DT) == pytest.approx(alone, rel=1e-3)
    pi_only = stability_bound("ki", AxisGains(kci=0.4 * alone), STAGE, DT, cross_coupling=False)
    assert pi_only == pytest.approx(alone, rel=1e-3)
    assert stability_bound("kd", AxisGains(), STAGE, DT, cross_coupling=False) == math.inf


def test_a_notch_at_the_resonance_raises_the_integral_bound():
    # issue #11: a 400 Hz notch keeps the loop stable to ki g = 450 1/s
    notch = notch_coefficients(400.0, 100.0, 0.0, DT)
    assert stability_bound("ki", AxisGains(), STAGE, DT, notch) * G > 450.0
    assert closed_loop_spectral_radius(AxisGains(ki=450.0 / G), STAGE, DT, notch) < 1.0
    assert closed_loop_spectral_radius(AxisGains(ki=450.0 / G), STAGE, DT) > 1.0


def test_gain_margins_of_the_shipped_gains():
    shipped = AxisGains(kp=0.0, ki=5e6, kd=1666.67, kci=5e6)
    # PI alone at ki g = 30 1/s: 20 log10(bound / 30)
    expected = 20 * math.log10(stability_bound("ki", AxisGains(), STAGE, DT) * G / 30.0)
    pi_margin = gain_margin_db(shipped, STAGE, DT, cross_coupling=False)
    assert pi_margin == pytest.approx(expected, abs=0.02)
    assert 13.5 < pi_margin < 14.5
    # with the cross-coupling at its worst case (ki + kci, kp + kd): about 6 dB less
    assert 5.0 < gain_margin_db(shipped, STAGE, DT) < 6.5
    assert closed_loop_spectral_radius(shipped, STAGE, DT) < 0.98
    assert gain_margin_db(AxisGains(), STAGE, DT) == math.inf


def test_bad_gain_names_are_refused():
    with pytest.raises(ValueError, match="unknown gain 'kx'"):
        stability_bound("kx", AxisGains(), STAGE, DT)
    assert Plant(-1.0, 400.0, 0.03).problem("x").startswith("plant_gain_x must be")
    assert Plant(G, 400.0, 0.03, delay=-1.0).problem() == (
        "plant_delay must be a finite time >= 0 s; got -1.0"
    )
