# Sensor profile (limu_damping/params/profiles.py): `sensor_profile: navigation_rlg` on any node,
# `--sensor-profile navigation_rlg` on the tools. A parameter set explicitly overrides the profile.
# Units are in the names; per-axis lists are x, y, z of the body frame FLU (x forward, y left, z up,
# REP-103); rotations are right-handed about the axis.
description: >-
  Navigation-grade ring-laser-gyro IMU (the paper's LIMU, 1 kHz): quantized accumulated angle
  (3.3 arcsec pulses), smoothed by the adaptive Gram filter; drift estimated from the Earth-rate
  invariant at stops and compensated (K_omega 1). These are the parameter tables' defaults.
datasheet:
  imu_rate_hz: 1000
  gyro_bias_repeatability_deg_per_h: [0.1, 0.5]
  gyro_bias_instability_deg_per_h: 0.01
  gyro_bias_correlation_s: 1800.0
  gyro_arw_deg_per_sqrt_h: 0.003
  gyro_resolution_arcsec: 3.3
  gyro_range_deg_s: 400.0
  accel_bias_repeatability_ug: 50.0
  accel_bias_instability_ug: 10.0
  accel_bias_correlation_s: 600.0
  accel_vrw_mps_per_sqrt_h: 0.01177      # 20 ug/sqrt(Hz)
  accel_range_g: 20.0
rlg_simulator:
  # the simulated unit's own errors (per axis, signed)
  gyro_random_readout: true
  gyro_scale_factor_ppm: [10.0, -5.0, 5.0]
  gyro_misalignment_arcsec: [5.0, -3.0, 4.0, -6.0, 2.0, 3.0]
  accel_scale_factor_ppm: [50.0, -30.0, 40.0]
  accel_misalignment_arcsec: [10.0, -8.0, 6.0, -5.0, 7.0, -9.0]
primary_processing:
  smoothing_bypass: false
  smoothing_window_s: 0.257              # 257 samples at 1 kHz
  spike_threshold_mad: 8.0
  spike_max_run: 3
  K_omega: 1.0
  drift_initial_sigma_deg_per_h: 1.0
  stationary_max_rate_deg_per_s: 0.01
  stationary_max_accel_std_mps2: 0.05
  stationary_max_gravity_dev_mps2: 0.05
secondary_processing:
  alignment: auto
  minor_per_major: 10                    # 100 Hz attitude/velocity updates
  initial_sigma_gyro_drift_deg_per_h: 0.5
  initial_sigma_accel_bias_ug: 100.0
  initial_sigma_gyro_scale_ppm: 20.0
  initial_sigma_accel_scale_ppm: 100.0
  gyro_misalignment_noise_arcsec: 20.0
  motion_alignment_heading_sigma_deg: 1.0
  motion_alignment_max_residual_mps: 0.5
