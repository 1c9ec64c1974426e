# ccc_controller parameters (SI: V/m, V/(m s), V, s). Usable with --ros-args --params-file.
# The tuned defaults (docs/results.md; found with `python -m ccc_sim.tuning`, 8 s): axial integral
# action at 1/6 of its stability limit (ki*g = 30 1/s, 15.6 dB gain margin, g = 6e-6 m/V), and the
# cross-coupling PI on the contour error: kd*g = 0.01 (a static gain is bounded by the 400 Hz flexure
# resonance to kd*g < ~0.06) plus kci*g = 30 1/s. The offline experiment and the node read this file.
ccc_controller:
  ros__parameters:
    control_rate: 1000.0        # Hz, must equal stage_driver's control_rate (read-only)
    cross_coupling: true        # false: PI alone
    estimator: linear           # linear (eqs. 13-14) | circle (eq. 1) | curvature (2nd order)
    anti_windup: back_calculation
    tracking_time_constant: 0.005
    kp_x: 0.0
    kp_y: 0.0
    ki_x: 5.0e+6
    ki_y: 5.0e+6
    kd_x: 1666.67
    kd_y: 1666.67
    kci_x: 5.0e+6
    kci_y: 5.0e+6
    u_min_x: 0.0
    u_min_y: 0.0
    u_max_x: 10.0
    u_max_y: 10.0
    ff_velocity_gain_x: 0.0
    ff_velocity_gain_y: 0.0
    ff_position_gain_x: 0.0
    ff_position_gain_y: 0.0
