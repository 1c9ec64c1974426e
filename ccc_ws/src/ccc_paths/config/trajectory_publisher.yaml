# trajectory_publisher parameters (SI: m, s, rad, Hz). Usable with --ros-args --params-file.
# Every value equals its default in ccc_paths/parameters.py TABLE (a test checks both).
trajectory_publisher:
  ros__parameters:
    preset: line_circle         # line_circle | tangent_circle | raster | spiral | lissajous
    diameter: 8.0e-7            # m (800 nm)
    frequency: 1.0              # Hz, circle revolutions per second
    turns: 4                    # full circles
    repetitions: 1              # trials on one time base (iterative learning control)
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
    # Scans (ccc_paths.scan); centre = bias_x/y, start = rest_x/y, approach_duration shared.
    raster_lines: 21                    # scan lines (20 um x 20 um with the defaults)
    raster_line_length: 2.0e-5          # m
    raster_line_spacing: 1.0e-6         # m
    raster_speed: 2.0e-5                # m/s, on lines and turnarounds
    raster_angle: 0.0                   # rad, fast axis from +x
    raster_max_acceleration: 1.0e-3     # m/s^2, turnarounds' v^2 / R (smooth: their peak)
    raster_turnaround: arc              # arc | smooth (continuous curvature)
    raster_overscan: 1.0e-6             # m, unscored straight run past both line ends
    raster_lead_length: 2.0e-6          # m, lead-in/-out at scan speed
    spiral_outer_radius: 1.0e-5         # m
    spiral_inner_radius: 1.0e-6         # m, start (curvature is infinite at r = 0)
    spiral_pitch: 1.0e-6                # m between turns
    spiral_speed: 2.0e-5                # m/s, constant linear speed
    spiral_direction: 1                 # +1 CCW, -1 CW
    spiral_tolerance: 5.0e-11           # m (0.05 nm), true spiral to its arcs
    spiral_max_acceleration: 1.0e-3     # m/s^2, v^2 kappa at the inner radius
    spiral_lead_length: 2.0e-6          # m
    lissajous_amplitude_x: 1.0e-5       # m
    lissajous_amplitude_y: 1.0e-5       # m
    lissajous_frequency_x: 0.25         # Hz
    lissajous_frequency_y: 0.3          # Hz (5 : 6, period 20 s)
    lissajous_phase: 0.0                # rad
    lissajous_periods: 1                # whole periods of the pattern
    lissajous_tolerance: 5.0e-11        # m (0.05 nm), true curve to its arcs
    lissajous_speed_tolerance: 1.0e-3   # relative speed error of the arcs (0.1 %)
    lissajous_max_acceleration: 1.0e-3  # m/s^2, bound on the figure's peak acceleration
    lissajous_lead_length: 2.0e-6       # m
    # A program instead of the preset (ccc_paths.program_path): read, placed, checked, planned.
    path_file: ""                       # G-code .ngc/.gcode/.nc/.tap or CSV .csv; "": the preset
    path_format: auto                   # auto (by extension) | gcode | csv (read-only)
    path_scale: 1.0e-6                  # m per program unit (a program mm is a um; 1.0: metres)
    path_offset_x: 2.5e-5               # m, where the program origin lands
    path_offset_y: 2.5e-5               # m
    path_rotation: 0.0                  # rad, counter-clockwise
    max_speed: 1.0e-5                   # m/s, also rapids and the approach
    max_acceleration: 1.0e-4            # m/s^2, along the path and v^2 / R on arcs
    max_jerk: 1.0e-2                    # m/s^3
    contour_tolerance: 0.0              # m, corner junction deviation (0: stop at corners)
    sample_rate: 1000.0         # Hz, must equal stage_driver's control_rate (read-only)
    chunk_size: 1000            # reference samples per ccc/reference message (read-only)
    frame_id: stage             # frame of all published poses (read-only)
    start_mode: auto            # auto | service (~/start)
    start_delay: 1.0            # s of real time: lead before the path starts
