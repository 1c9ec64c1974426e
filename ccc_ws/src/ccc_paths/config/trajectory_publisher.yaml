# trajectory_publisher parameters (SI: m, s, rad, Hz). Usable with --ros-args --params-file.
# Every value equals its default in ccc_paths/parameters.py TABLE (a test checks both).
trajectory_publisher:
  ros__parameters:
    preset: line_circle         # line_circle | tangent_circle
    diameter: 8.0e-7            # m (800 nm)
    frequency: 1.0              # Hz, circle revolutions per second
    turns: 4                    # full circles
    line_duration: 2.0          # s
    line_angle: 0.7853981633974483   # rad (45 deg)
    line_length: 4.0e-7         # m, tangent_circle's line; line_circle's is radial (R long)
    bias_x: 2.5e-5              # m, circle centre: mid of the 50 um sensor range
    bias_y: 2.5e-5              # m
    rest_x: 0.0                 # m, where the stage rests at 0 V
    rest_y: 0.0                 # m
    approach_duration: 2.0      # s
    settle_duration: 1.0        # s
    direction: 1                # +1 CCW, -1 CW
    profile: constant           # constant (the paper) | smooth
    sample_rate: 1000.0         # Hz, must equal stage_driver's control_rate (read-only)
    chunk_size: 1000            # reference samples per ccc/reference message (read-only)
    frame_id: stage             # frame of all published poses (read-only)
    start_mode: auto            # auto | service (~/start)
    start_delay: 1.0            # s of real time: lead before the path starts
