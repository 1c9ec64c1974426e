# ccc_controller parameters (SI: V/m, V/(m s), V, s). Usable with --ros-args --params-file.
# Every value equals its default in ccc_controller/parameters.py TABLE (a test checks both).
# The tuned defaults (docs/results.md; found with `python -m ccc_tools.tuning`, 8 s): axial integral
# action at 1/6 of its stability limit (ki*g = 30 1/s, 15.6 dB gain margin, g = 6e-6 m/V), and the
# cross-coupling PI on the contour error: kd*g = 0.01 (a static gain is bounded by the 400 Hz flexure
# resonance to kd*g < ~0.06) plus kci*g = 30 1/s. The offline experiment and the node read this file.
ccc_controller:
  ros__parameters:
    control_rate: 1000.0        # Hz, must equal stage_driver's control_rate (read-only)
    frame_id: stage             # frame of the published error vectors (read-only)
    position_limit: 0.001       # m, measurements beyond +/- this are refused (read-only)
    measurement_timeout: 0.5    # s without stage/position -> /diagnostics ERROR (read-only)
    max_reference_jump: 2.0e-06 # m, a new path must start this close to the stage (read-only)
    divergence_error: 2.0e-05   # m, watchdog: saturated with an error beyond this ...
    saturation_time: 0.05       # s ... for this long: fault, commands stop (read-only)
    cross_coupling: true        # false: PI alone
    estimator: linear           # linear (eqs. 13-14) | circle (eq. 1) | curvature (2nd order)
    anti_windup: back_calculation   # none | conditional_integration | back_calculation
    tracking_time_constant: 0.005   # s, back-calculation Tt
    kp_x: 0.0                   # V/m
    kp_y: 0.0                   # V/m
    ki_x: 5.0e+6                # V/(m s)
    ki_y: 5.0e+6                # V/(m s)
    kd_x: 1666.67               # V/m, the paper's cross-coupling Kd
    kd_y: 1666.67               # V/m
    kci_x: 5.0e+6               # V/(m s)
    kci_y: 5.0e+6               # V/(m s)
    u_min_x: 0.0                # V, amplifier input
    u_min_y: 0.0                # V
    u_max_x: 10.0               # V
    u_max_y: 10.0               # V
    ff_velocity_gain_x: 0.0     # V/(m/s)
    ff_velocity_gain_y: 0.0     # V/(m/s)
    ff_position_gain_x: 0.0     # V/m
    ff_position_gain_y: 0.0     # V/m
    # Notch on the feedback command (before the feed-forward and the limits): off by default.
    notch_frequency_x: 0.0      # Hz, 0 = off; below control_rate / 2
    notch_frequency_y: 0.0      # Hz
    notch_bandwidth_x: 100.0    # Hz, -3 dB width
    notch_bandwidth_y: 100.0    # Hz
    notch_depth_x: 0.0          # linear gain at the centre (0 = full notch)
    notch_depth_y: 0.0
    # Inverse Prandtl-Ishlinskii feed-forward (replaces ff_position_gain * P): off by default. The
    # forward model is the shipped stage's (ccc_sim.model.hysteresis_operators, in amplifier-input V).
    hysteresis_feedforward: false
    hysteresis_thresholds_x: [0.0, 0.833333, 1.666667, 2.5, 3.333333, 4.166667]   # V
    hysteresis_thresholds_y: [0.0, 0.833333, 1.666667, 2.5, 3.333333, 4.166667]   # V
    hysteresis_weights_x: [4.8e-06, 4.8e-07, 4.8e-07, 4.8e-07, 4.8e-07, 4.8e-07]  # m/V
    hysteresis_weights_y: [4.8e-06, 4.8e-07, 4.8e-07, 4.8e-07, 4.8e-07, 4.8e-07]  # m/V
    # Where the inverse's play operators start (read-only): descending = after a full 0..V..0
    # cycle, ccc_sim's power-on state; virgin = all at rest at the first reference.
    hysteresis_initial_state: descending
    # The plant every gain set is checked against (linear stability of each axial loop, read-only):
    # the shipped stage, ccc_sim/config/stage.yaml (100 * 60 um / 1000 V = 6e-6 m/V).
    plant_gain_x: 6.0e-06       # m/V (read-only)
    plant_gain_y: 6.0e-06       # m/V (read-only)
    plant_resonance_x: 400.0    # Hz (read-only)
    plant_resonance_y: 400.0    # Hz (read-only)
    plant_damping_x: 0.03       # (read-only)
    plant_damping_y: 0.03       # (read-only)
    plant_delay: 0.0            # s besides the loop's one sample (read-only)
    # real-time policy of the process (read-only; docs/realtime.md): applied before the node
    # starts, so the DDS threads inherit it; what the OS refuses is said in one line
    realtime_priority: 0        # SCHED_FIFO 1..99 (e.g. 80); 0 = the normal scheduler
    cpu_affinity: []            # cores, e.g. [1]; [] = every core
    lock_memory: false          # mlockall(MCL_CURRENT | MCL_FUTURE)
    gc_policy: automatic        # automatic | deferred (freeze at activation, collect in slack)
