# ccc_controller parameters (SI: V/m, V/(m s), V, s). Usable with --ros-args --params-file.
# These are the tuned defaults of docs/tuning.md (found with `python -m ccc_sim.tuning`);
# the offline experiment and the node read this same file.
ccc_controller:
  ros__parameters:
    control_rate: 1000.0        # Hz, must equal stage_driver's control_rate (read-only)
    cross_coupling: true        # false: PI alone
    estimator: linear           # linear (eqs. 13-14) | circle (eq. 1) | curvature (2nd order)
    anti_windup: back_calculation
    tracking_time_constant: 0.005
    kp_x: 0.0
    kp_y: 0.0
    ki_x: 2.0e+6
    ki_y: 2.0e+6
    kd_x: 0.0
    kd_y: 0.0
    kci_x: 0.0
    kci_y: 0.0
    u_min_x: 0.0
    u_min_y: 0.0
    u_max_x: 10.0
    u_max_y: 10.0
    ff_velocity_gain_x: 0.0
    ff_velocity_gain_y: 0.0
    ff_position_gain_x: 0.0
    ff_position_gain_y: 0.0
