# stage_driver parameters (SI: Hz, V, s). Usable with --ros-args --params-file.
stage_driver:
  ros__parameters:
    backend: sim                # the ccc_sim piezo stage, in-process
    mode: realtime              # realtime | lockstep (owns /clock)
    control_rate: 1000.0        # Hz; see docs/performance.md for why 1 kHz
    model_file: ""              # empty: ccc_sim's config/stage.yaml
    seed: 0
    duration: 0.0               # s of stage time; 0 = until stopped
    u_min_x: 0.0
    u_min_y: 0.0
    u_max_x: 10.0
    u_max_y: 10.0
    refuse_margin: 0.5          # V beyond the limits before a command is refused
    command_timeout: 0.05       # s without commands -> ramp to safe value, ERROR
    safe_value_x: 0.0
    safe_value_y: 0.0
    ramp_rate: 20.0             # V/s
    retransmit_period: 0.2      # lockstep: re-send a pending sample (s, wall clock)
