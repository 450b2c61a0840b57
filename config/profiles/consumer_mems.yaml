# Sensor profile (limu_damping/params/profiles.py): `sensor_profile: consumer_mems` on any node,
# `--sensor-profile consumer_mems` on the tools. A parameter set explicitly overrides the profile.
# Units are in the names; per-axis lists are x, y, z of the body frame FLU (x forward, y left, z up,
# REP-103); rotations are right-handed about the axis.
description: >-
  Consumer MEMS IMU (phone / drone class, 100 Hz): large rate noise and a turn-on bias of hundreds of
  deg/h. The primary level passes the increments through (smoothing bypassed, K_omega 0); the
  secondary's filter starts with wide priors and a tolerant in-motion alignment.
datasheet:
  imu_rate_hz: 100
  gyro_bias_repeatability_deg_per_h: [100.0, 500.0]
  gyro_bias_instability_deg_per_h: 10.0
  gyro_bias_correlation_s: 100.0
  gyro_arw_deg_per_sqrt_h: 0.3
  gyro_resolution_arcsec: 0.01
  gyro_range_deg_s: 2000.0
  accel_bias_repeatability_ug: 3000.0
  accel_bias_instability_ug: 100.0
  accel_bias_correlation_s: 100.0
  accel_vrw_mps_per_sqrt_h: 0.15         # 255 ug/sqrt(Hz)
  accel_range_g: 16.0
rlg_simulator:
  gyro_random_readout: true
  gyro_scale_factor_ppm: [2000.0, -1500.0, 1000.0]
  gyro_misalignment_arcsec: [300.0, -200.0, 250.0, -350.0, 150.0, 200.0]
  accel_scale_factor_ppm: [3000.0, -2000.0, 2500.0]
  accel_misalignment_arcsec: [300.0, -250.0, 200.0, -150.0, 250.0, -300.0]
primary_processing:
  smoothing_bypass: true
  smoothing_window_s: 0.25
  spike_threshold_mad: 12.0
  spike_max_run: 0
  K_omega: 0.0
  drift_initial_sigma_deg_per_h: 1000.0
  stationary_max_rate_deg_per_s: 0.3
  stationary_max_accel_std_mps2: 0.15
  stationary_max_gravity_dev_mps2: 0.3
secondary_processing:
  alignment: in_motion                   # gyrocompassing needs a bias well below the Earth rate
  minor_per_major: 1                     # 100 Hz attitude/velocity updates
  initial_sigma_gyro_drift_deg_per_h: 500.0
  initial_sigma_accel_bias_ug: 6000.0
  initial_sigma_gyro_scale_ppm: 3000.0
  initial_sigma_accel_scale_ppm: 5000.0
  gyro_misalignment_noise_arcsec: 600.0
  motion_alignment_heading_sigma_deg: 3.0
  motion_alignment_max_residual_mps: 3.0
