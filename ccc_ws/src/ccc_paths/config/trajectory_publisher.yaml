# trajectory_publisher parameters (SI: m, s, rad, Hz). Usable with --ros-args --params-file.
trajectory_publisher:
  ros__parameters:
    preset: line_circle         # line_circle | tangent_circle
    diameter: 8.0e-7            # 800 nm
    frequency: 1.0              # circle revolutions per second
    turns: 4
    line_duration: 2.0
    line_angle: 0.7853981633974483   # 45 deg
    line_length: 4.0e-7         # tangent_circle's line; line_circle's is radial (R long)
    bias_x: 2.5e-5              # circle centre: mid of the 50 um sensor range
    bias_y: 2.5e-5
    rest_x: 0.0
    rest_y: 0.0
    approach_duration: 2.0
    settle_duration: 1.0
    direction: 1                # +1 CCW, -1 CW
    profile: constant           # constant (the paper) | smooth
    sample_rate: 1000.0         # Hz, must equal stage_driver's control_rate
    start_mode: auto            # auto | service (~/start)
    start_delay: 1.0            # real time: lead before the path starts (s)
