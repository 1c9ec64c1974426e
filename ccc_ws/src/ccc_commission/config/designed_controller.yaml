# SPDX-License-Identifier: Apache-2.0
# ccc_controller parameters designed by ccc_commission.design (SI: V/m, V/(m s), Hz, s).
# plant g = 6e-06 m/V, resonance 400 Hz, damping 0.03, amplifier 3000 Hz, delay 0 s, ZOH at 1000 Hz
# margins over hysteresis gain scales [0.8, 1.0, 1.2] and extra delays [0, 1] samples:
#   normal loop (PI + cross-coupling): gain 6.0 dB, phase 62.8 deg, crossover 50.3 Hz
#   axial loop (PI alone): gain 12.0 dB, phase 76.7 deg, crossover 24.8 Hz
#   required: gain >= 6 dB, phase >= 45 deg
# quantisation: DAC step 0.305 mV = 1.83 nm of travel, ADC step 1.53 nm; white DAC noise through the resonance: x4.6 in RMS (2.42 nm)
ccc_controller:
  ros__parameters:
    control_rate: 1000.0
    cross_coupling: true
    hysteresis_feedforward: true
    plant_delay: 0.0
    kp_x: 0.0
    ki_x: 25911458.333333332
    kd_x: 0.0
    kci_x: 25911458.333333332
    ff_position_gain_x: 0.0
    ff_velocity_gain_x: 96.15414819351379
    notch_frequency_x: 400.0
    notch_bandwidth_x: 100.0
    notch_depth_x: 0.0
    hysteresis_thresholds_x: [0.0, 0.8333333333333333, 1.6666666666666665, 2.5, 3.333333333333333,
      4.166666666666667]
    hysteresis_weights_x: [4.8e-06, 4.8e-07, 4.8e-07, 4.8e-07, 4.8e-07, 4.8e-07]
    plant_gain_x: 6.0e-06
    plant_resonance_x: 400.0
    plant_damping_x: 0.03
    kp_y: 0.0
    ki_y: 25911458.333333332
    kd_y: 0.0
    kci_y: 25911458.333333332
    ff_position_gain_y: 0.0
    ff_velocity_gain_y: 96.15414819351379
    notch_frequency_y: 400.0
    notch_bandwidth_y: 100.0
    notch_depth_y: 0.0
    hysteresis_thresholds_y: [0.0, 0.8333333333333333, 1.6666666666666665, 2.5, 3.333333333333333,
      4.166666666666667]
    hysteresis_weights_y: [4.8e-06, 4.8e-07, 4.8e-07, 4.8e-07, 4.8e-07, 4.8e-07]
    plant_gain_y: 6.0e-06
    plant_resonance_y: 400.0
    plant_damping_y: 0.03
