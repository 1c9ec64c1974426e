# Simulated piezo XY stage (ccc_sim.model.StageParams). SI units: V, m, s, Hz.
# Every value states its source: the paper (Jywe et al. 2006, sections 2 and 4), a data sheet
# figure, or the reasoning behind a choice. docs/stage_model.md derives the model.

# DAC (dSPACE DS1103 analog output, paper section 4): 16 bit over +/-10 V, 1 LSB = 0.305 mV.
dac_bits: 16
dac_min_v: -10.0
dac_max_v: 10.0

# Amplifier SVR 1000-3 (paper section 4, 1000 V supply).
# Input range -2..10 V so the output reaches the stack's -200..+1000 V limits (gain 100): taken from
# ccc_common.amplifier unless amplifier_input_min_v / amplifier_input_max_v are given here.
amplifier_gain: 100.0
# First-order small-signal bandwidth with the stack as load. Choice: 3 kHz (tau = 53 us), i.e. an
# output resistance of ~18 ohm into ~3 uF; well above the 400 Hz flexure resonance.
amplifier_bandwidth_hz: 3000.0
# Slew-rate limit = peak current / stack capacitance: ~0.3 A into ~3 uF (PSt 1000/10/60, a few uF)
# -> 1e5 V/s (a full 1000 V swing takes 10 ms).
amplifier_slew_rate_v_per_s: 1.0e+5
amplifier_output_min_v: -200.0
amplifier_output_max_v: 1000.0

# Piezo stack PSt 1000/10/60 VS18 (paper section 2): 60 um nominal stroke at 1000 V (before creep).
stroke_m: 6.0e-5
stroke_voltage_v: 1000.0
# Prandtl-Ishlinskii hysteresis: loop width of the full 0..1000..0 V cycle as a fraction of the
# stroke (typical for soft PZT stacks: 10-15 %). Calibrated at construction.
hysteresis_width_fraction: 0.12
# Number of play operators, thresholds j * 1000 V / 12 = 83, 167, 250, 333, 417 V: the loop is
# piecewise linear in 167 V steps. Each operator costs ~8 % of the plant speed (7 -> 5: 1.3x).
hysteresis_operators: 5
# Creep: fraction of the step per time decade (typical 1-2 % for PZT stacks), realised by one
# first-order lag per decade from creep_tau_min_s to creep_tau_max_s (a standard log-creep fit).
creep_per_decade: 0.015
creep_tau_min_s: 0.01
creep_tau_max_s: 1000.0

# Cross-axis coupling of the flexure (paper: none given). Choice: the x stack moves y by 1 % of
# its stroke and vice versa, typical of a serial/parallel flexure XY stage.
coupling_x_to_y: 0.01
coupling_y_to_x: 0.01

# Flexure hinge mechanics (paper: not given). Choice: first resonance 400 Hz with light damping,
# typical of a loaded flexure stage with stack actuators; unit static gain.
resonance_hz: 400.0
damping_ratio: 0.03

# Capacitive sensor PI D-050 + E-509 (paper section 2): 0.2 V/um over 0..50 um.
sensor_gain_v_per_m: 2.0e+5
sensor_min_m: 0.0
sensor_max_m: 5.0e-5
# White position noise (1 sigma, m), seedable. ~0.7 nm is the D-050/E-509 class at a few kHz bandwidth.
noise_rms: 7.0e-10

# ADC (DS1103 analog input): 16 bit over +/-10 V, 1 LSB = 0.305 mV = 1.53 nm at 0.2 V/um.
adc_bits: 16
adc_min_v: -10.0
adc_max_v: 10.0

# Internal integration rate: sub-steps per control period = ceil(internal_rate_hz / control rate)
# (5 at 1 kHz, 10 at 500 Hz, 1 at 20 kHz). The linear chain is solved exactly at any sub-step, so
# this only sets the accuracy of slewing and play-operator kinks: <= 0.5 % of the motion on violent
# large moves, <= 0.12 nm in tracking (docs/stage_model.md, section 3); 10 kHz would halve the speed.
internal_rate_hz: 5000.0
