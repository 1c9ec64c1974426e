# SPDX-License-Identifier: Apache-2.0
# A stage the commissioning example (make commission) identifies through the driver; the design never
# reads this file. Flexure resonance 520 Hz (shipped 400), damping 0.02 (0.03), stroke 54 um (60),
# hysteresis loop 10 % (12 %), coupling 2 % / 1.5 % (1 %); everything else as ccc_sim's stage.yaml.
dac_bits: 16
dac_min_v: -10.0
dac_max_v: 10.0
amplifier_input_min_v: -2.0
amplifier_input_max_v: 10.0
amplifier_gain: 100.0
amplifier_bandwidth_hz: 3000.0
amplifier_slew_rate_v_per_s: 100000.0
amplifier_output_min_v: -200.0
amplifier_output_max_v: 1000.0
stroke_m: 5.4000000000000005e-05
stroke_voltage_v: 1000.0
hysteresis_width_fraction: 0.1
hysteresis_operators: 5
creep_per_decade: 0.015
creep_tau_min_s: 0.01
creep_tau_max_s: 1000.0
coupling_x_to_y: 0.02
coupling_y_to_x: 0.015
resonance_hz: 520.0
damping_ratio: 0.02
sensor_gain_v_per_m: 200000.0
sensor_min_m: 0.0
sensor_max_m: 5.0e-05
noise_rms: 7.0e-10
adc_bits: 16
adc_min_v: -10.0
adc_max_v: 10.0
internal_rate_hz: 5000.0
