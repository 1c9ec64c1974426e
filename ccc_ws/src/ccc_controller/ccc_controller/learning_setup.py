# SPDX-License-Identifier: Apache-2.0
"""
The controller's learning parameters and their mapping onto ``ccc_controller.learning`` (ROS-free).

:data:`LEARNING_TABLE` is declared by the node beside its law table. The loops the learning filter
inverts are built from the law's parameters (gains, notch, ``plant_*``):
:func:`loops_from_parameters`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Optional

from ccc_common.parameter_table import names, ParameterSpec, ParameterTable
from ccc_controller.learning import AxisLoop, gains_problem, LearningGains
from ccc_controller.notch import IDENTITY, notch_coefficients
from ccc_controller.parameters import plants_from_parameters

LEARNING_TABLE: ParameterTable = (
    ParameterSpec(
        "ilc_enabled",
        False,
        "iterative learning control: learn a feed-forward from each trial of a repeated path "
        "(trajectory_publisher repetitions) and add it to the command of the next",
    ),
    ParameterSpec(
        "ilc_gain",
        0.5,
        "learning gain on the axial errors (per-axis ILC; 1 = the whole error in one trial on the "
        "model); refused above the convergence bound",
        low=0.0,
        high=2.0,
    ),
    ParameterSpec(
        "ilc_contour_gain",
        0.0,
        "learning gain on the contour-error vector (cross-coupled ILC, Barton & Alleyne 2008); "
        "adds to ilc_gain along the path normal",
        low=0.0,
        high=2.0,
    ),
    ParameterSpec(
        "ilc_q_cutoff",
        150.0,
        "cut-off of the zero-phase robustness filter Q (-6 dB): nothing above it is learned",
        unit="Hz",
        low=1.0,
        high=25000.0,
    ),
    ParameterSpec(
        "ilc_gain_uncertainty",
        0.2,
        "relative plant-gain error the convergence check must tolerate",
        low=0.0,
        high=0.9,
    ),
    ParameterSpec(
        "ilc_resonance_uncertainty",
        0.1,
        "relative resonance error the convergence check must tolerate",
        low=0.0,
        high=0.5,
    ),
    ParameterSpec(
        "ilc_max_error",
        1e-6,
        "a trial whose axial error exceeds this anywhere (a start-up or fault transient) is not "
        "learned from",
        unit="m",
        low=1e-9,
        high=1e-3,
    ),
    ParameterSpec(
        "model_inverse_feedforward",
        False,
        "add the stable inverse of the plant model (beyond the static and velocity feed-forward) "
        "over each trial, also on a path run once; the starting point of learning",
    ),
    ParameterSpec(
        "ilc_save_file",
        "",
        "write the learned feed-forward (.npz) here after every trial ('' = not saved)",
    ),
    ParameterSpec(
        "ilc_load_file",
        "",
        "start learning from this saved feed-forward when a path of the same trial length starts "
        "('' = from the model inverse or zero)",
    ),
)
LEARNING_PARAMETERS = tuple(names(LEARNING_TABLE))
#: as the other node tables are named (docs/interfaces.md is generated from it)
TABLE = LEARNING_TABLE


@dataclass(frozen=True)
class LearningSettings:
    """The learning parameters, typed."""

    enabled: bool
    gains: LearningGains
    gain_uncertainty: float
    resonance_uncertainty: float
    max_error: float
    model_inverse: bool
    save_file: str
    load_file: str


def settings_from_parameters(values: Mapping[str, Any]) -> LearningSettings:
    return LearningSettings(
        bool(values["ilc_enabled"]),
        LearningGains(
            float(values["ilc_gain"]),
            float(values["ilc_contour_gain"]),
            float(values["ilc_q_cutoff"]),
        ),
        float(values["ilc_gain_uncertainty"]),
        float(values["ilc_resonance_uncertainty"]),
        float(values["ilc_max_error"]),
        bool(values["model_inverse_feedforward"]),
        str(values["ilc_save_file"]),
        str(values["ilc_load_file"]),
    )


def loops_from_parameters(law_values: Mapping[str, Any], dt: float) -> tuple[AxisLoop, AxisLoop]:
    """Per axis the plant model (``plant_*``) and the law's feedback as configured."""
    plants = plants_from_parameters(law_values)
    loops = []
    for index, axis in enumerate("xy"):
        frequency = float(law_values.get(f"notch_frequency_{axis}", 0.0))
        notch = (
            notch_coefficients(
                frequency,
                float(law_values[f"notch_bandwidth_{axis}"]),
                float(law_values[f"notch_depth_{axis}"]),
                dt,
            )
            if frequency > 0.0
            else IDENTITY
        )
        loops.append(
            AxisLoop(
                plants[index],
                float(law_values[f"kp_{axis}"]),
                float(law_values[f"ki_{axis}"]),
                float(law_values[f"kd_{axis}"]),
                float(law_values[f"kci_{axis}"]),
                notch,
                bool(law_values["cross_coupling"]),
            )
        )
    return loops[0], loops[1]


def feedforward_gains(
    law_values: Mapping[str, Any],
) -> tuple[tuple[float, float], tuple[float, float]]:
    """``(s_0, kvel)`` per axis: the static (V/m) and velocity feed-forward the law already has."""
    plants = plants_from_parameters(law_values)
    hysteresis = bool(law_values["hysteresis_feedforward"])
    static = tuple(
        1.0 / plants[i].gain if hysteresis else float(law_values[f"ff_position_gain_{axis}"])
        for i, axis in enumerate("xy")
    )
    velocity = tuple(float(law_values[f"ff_velocity_gain_{axis}"]) for axis in "xy")
    return static, velocity  # type: ignore[return-value]


def learning_problem(
    values: Mapping[str, Any], law_values: Mapping[str, Any], dt: float
) -> Optional[str]:
    """
    Why this learning set cannot be used with this law (bound included), or None.

    ``ilc_q_cutoff`` is checked against the Nyquist frequency only where it is used (learning
    or the model inverse on): its default, 150 Hz, is above the Nyquist frequency of a 100 or
    200 Hz loop, which must still start with both off. Switching either on checks it then.
    """
    settings = settings_from_parameters(values)
    if not (settings.enabled or settings.model_inverse):
        return None
    nyquist = 0.5 / dt
    if not settings.gains.q_cutoff_hz < nyquist:
        return (
            f"ilc_q_cutoff {settings.gains.q_cutoff_hz:g} Hz must be below the Nyquist frequency "
            f"{nyquist:g} Hz of control_rate {2.0 * nyquist:g} Hz: set it lower (e.g. "
            f"{0.3 * nyquist:g}) with learning or the model inverse on"
        )
    if not settings.enabled:
        return None
    return gains_problem(
        loops_from_parameters(law_values, dt),
        dt,
        settings.gains,
        settings.gain_uncertainty,
        settings.resonance_uncertainty,
    )
