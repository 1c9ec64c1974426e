"""The controller's parameters: names, defaults, descriptions with units, ranges (ROS-free).

One table serves the node's declarations and the ROS-free tools that read the same parameter files.
"""
from __future__ import annotations

from typing import Any, Mapping

from ccc_controller.validation import ANTI_WINDUP_MODES

GAIN_LIMIT = 1e12  # descriptor range only; validate_controller_parameters checks the physics

# (name, default, description, low, high)
FLOAT_PARAMETERS = (
    ("kp_x", 0.0, "proportional gain on the axial error e_x (V/m)", 0.0, GAIN_LIMIT),
    ("kp_y", 0.0, "proportional gain on the axial error e_y (V/m)", 0.0, GAIN_LIMIT),
    ("ki_x", 0.0, "integral gain on e_x (V/(m s))", 0.0, GAIN_LIMIT),
    ("ki_y", 0.0, "integral gain on e_y (V/(m s))", 0.0, GAIN_LIMIT),
    ("kd_x", 0.0, "cross-coupling gain on the contour-error component eps_x (V/m; the paper's Kd, not a derivative gain)",
     0.0, GAIN_LIMIT),
    ("kd_y", 0.0, "cross-coupling gain on eps_y (V/m)", 0.0, GAIN_LIMIT),
    ("kci_x", 0.0, "cross-coupling integral gain on eps_x (V/(m s)); 0 = the paper's eq. (15)", 0.0, GAIN_LIMIT),
    ("kci_y", 0.0, "cross-coupling integral gain on eps_y (V/(m s)); 0 = the paper's eq. (15)", 0.0, GAIN_LIMIT),
    ("tracking_time_constant", 0.005, "back-calculation anti-windup time constant Tt (s)", 1e-6, 100.0),
    ("u_min_x", 0.0, "lowest amplifier input command, x (V)", -2.0, 10.0),
    ("u_min_y", 0.0, "lowest amplifier input command, y (V)", -2.0, 10.0),
    ("u_max_x", 10.0, "highest amplifier input command, x (V)", -2.0, 10.0),
    ("u_max_y", 10.0, "highest amplifier input command, y (V)", -2.0, 10.0),
    ("ff_velocity_gain_x", 0.0, "velocity feed-forward, x (V/(m/s))", 0.0, GAIN_LIMIT),
    ("ff_velocity_gain_y", 0.0, "velocity feed-forward, y (V/(m/s))", 0.0, GAIN_LIMIT),
    ("ff_position_gain_x", 0.0, "static feed-forward of the reference position, x (V/m)", 0.0, GAIN_LIMIT),
    ("ff_position_gain_y", 0.0, "static feed-forward of the reference position, y (V/m)", 0.0, GAIN_LIMIT),
)
ANTI_WINDUP = ANTI_WINDUP_MODES  # one list: what the node offers is what the validation accepts
PARAMETER_NAMES = [name for name, *_ in FLOAT_PARAMETERS] + ["cross_coupling", "estimator", "anti_windup"]
DEFAULTS: dict[str, Any] = {name: default for name, default, *_ in FLOAT_PARAMETERS}
DEFAULTS.update(cross_coupling=True, estimator="linear", anti_windup="back_calculation")


def with_defaults(values: Mapping[str, Any]) -> dict[str, Any]:
    """Complete a parameter-file section with the node's defaults; unknown names are an error."""
    unknown = sorted(set(values) - set(DEFAULTS) - {"control_rate", "frame_id", "use_sim_time"})
    if unknown:
        raise ValueError(f"unknown ccc_controller parameters: {', '.join(unknown)}; known: {', '.join(PARAMETER_NAMES)}")
    merged = dict(DEFAULTS)
    merged.update({k: v for k, v in values.items() if k in DEFAULTS})
    return merged
