# stage_driver parameters (SI: Hz, V, s). Usable with --ros-args --params-file.
# Every value equals its default in ccc_stage_driver/parameters.py TABLE (a test checks both).
stage_driver:
  ros__parameters:
    # structural (read-only)
    backend: sim                # the ccc_sim piezo stage, in-process
    initial_state: active       # lifecycle: active | inactive | unconfigured at start-up
    mode: realtime              # realtime | lockstep (owns /clock)
    control_rate: 1000.0        # Hz; see docs/performance.md for why 1 kHz
    model_file: ""              # empty: ccc_sim's config/stage.yaml
    seed: 0                     # sensor-noise seed (same seed, same run)
    duration: 0.0               # s of stage time; 0 = until stopped
    frame_id: stage             # frame of the published positions
    retransmit_period: 0.2      # s of wall time, lockstep: re-send a pending sample
    wait_for_subscribers: 1     # lockstep: first sample once this many stage/position subscribers
    start_delay: 0.5            # s of wall time, lockstep: after the subscribers match
    clock_period: 0.01          # s of stage time between /clock messages, lockstep
    max_catch_up: 0.1           # s of wall time a realtime driver catches up after a stall
    # real-time policy of the process (read-only; docs/realtime.md): applied before the node
    # starts, so the DDS threads inherit it; what the OS refuses is said in one line
    realtime_priority: 0        # SCHED_FIFO 1..99 (e.g. 80); 0 = the normal scheduler
    cpu_affinity: []            # cores, e.g. [1]; [] = every core
    lock_memory: false          # mlockall(MCL_CURRENT | MCL_FUTURE)
    gc_policy: automatic        # automatic | deferred (freeze at activation, collect in slack)
    # nidaqmx backend (read-only; docs/hardware.md has the wiring and a PCIe-6363 file)
    daq_device: Dev1            # DAQmx device name
    daq_ai_channels: [ai0, ai1] # x, y sensor conditioner outputs
    daq_ao_channels: [ao0, ao1] # x, y amplifier inputs
    daq_terminal_config: DIFF   # RSE | NRSE | DIFF | PSEUDO_DIFF | DEFAULT
    daq_ai_min: 0.0             # V
    daq_ai_max: 10.0            # V
    daq_ao_min: -10.0           # V
    daq_ao_max: 10.0            # V
    sensor_v_per_m_x: 200000.0  # V/m (0.2 V/um)
    sensor_v_per_m_y: 200000.0  # V/m
    sensor_offset_v_x: 0.0      # V at 0 m
    sensor_offset_v_y: 0.0      # V
    amplifier_gain_x: 100.0     # V/V
    amplifier_gain_y: 100.0     # V/V
    daq_grpc_address: ""        # "" = the local NI driver; host:port = an NI gRPC Device Server
    # command guard (writable)
    u_min_x: 0.0                # V, amplifier input
    u_min_y: 0.0                # V
    u_max_x: 10.0               # V
    u_max_y: 10.0               # V
    refuse_margin: 0.5          # V beyond the limits before a command is refused
    command_timeout: 0.05       # s without commands -> ramp to safe value, ERROR
    safe_value_x: 0.0           # V
    safe_value_y: 0.0           # V
    ramp_rate: 20.0             # V/s
    slew_rate: 100.0            # V/s, fastest change of the amplifier input
    # sensor plausibility and soft limits (writable): outside them the driver faults to safe
    position_min_x: -1.0e-06    # m
    position_min_y: -1.0e-06    # m
    position_max_x: 5.1e-05     # m
    position_max_y: 5.1e-05     # m
    max_speed: 0.02             # m/s, a faster reading is a sensor glitch
    stuck_samples: 200          # unchanged readings while the output moves -> stuck sensor
    stuck_output_change: 0.5    # V the output must move for that
    # noise-shaped DAC output (writable): the rounding error notched out of the flexure resonance
    dac_noise_shaping: false    # true: error-feedback quantiser on the DAC's code grid
    noise_shaping_frequency: 400.0  # Hz, the notch: the shipped stage's resonance
    noise_shaping_radius: 0.5   # pole radius behind the notch's zeros, 0..0.95
