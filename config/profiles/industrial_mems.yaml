# Sensor profile (limu_damping/params/profiles.py): `sensor_profile: industrial_mems` on any node,
# `--sensor-profile industrial_mems` on the tools. A parameter set explicitly overrides the profile.
# Units are in the names; per-axis lists are x, y, z of the body frame FLU (x forward, y left, z up,
# REP-103); rotations are right-handed about the axis.
description: >-
  Industrial MEMS IMU (200 Hz): white rate noise and a turn-on bias of tens of deg/h. Smoothing and
  spike replacement would only distort the motion (there is no quantization to remove), so the
  primary level passes the increments through (smoothing bypassed, K_omega 0: the drift is still
  estimated and published, the secondary's filter estimates and applies the bias).
datasheet:
  imu_rate_hz: 200
  gyro_bias_repeatability_deg_per_h: [10.0, 50.0]
  gyro_bias_instability_deg_per_h: 2.0
  gyro_bias_correlation_s: 300.0
  gyro_arw_deg_per_sqrt_h: 0.1
  gyro_resolution_arcsec: 0.01
  gyro_range_deg_s: 450.0
  accel_bias_repeatability_ug: 1000.0
  accel_bias_instability_ug: 20.0
  accel_bias_correlation_s: 300.0
  accel_vrw_mps_per_sqrt_h: 0.03         # 51 ug/sqrt(Hz)
  accel_range_g: 16.0
rlg_simulator:
  gyro_random_readout: true
  gyro_scale_factor_ppm: [400.0, -300.0, 350.0]
  gyro_misalignment_arcsec: [60.0, -40.0, 50.0, -70.0, 45.0, 55.0]
  accel_scale_factor_ppm: [800.0, -600.0, 700.0]
  accel_misalignment_arcsec: [60.0, -50.0, 40.0, -45.0, 55.0, -65.0]
primary_processing:
  smoothing_bypass: true
  smoothing_window_s: 0.25
  spike_threshold_mad: 12.0
  spike_max_run: 0
  K_omega: 0.0
  drift_initial_sigma_deg_per_h: 100.0
  stationary_max_rate_deg_per_s: 0.1
  stationary_max_accel_std_mps2: 0.08
  stationary_max_gravity_dev_mps2: 0.15
secondary_processing:
  alignment: in_motion                   # gyrocompassing needs a bias well below the Earth rate
  minor_per_major: 2                     # 100 Hz attitude/velocity updates
  initial_sigma_gyro_drift_deg_per_h: 50.0
  initial_sigma_accel_bias_ug: 2000.0
  initial_sigma_gyro_scale_ppm: 800.0
  initial_sigma_accel_scale_ppm: 1500.0
  gyro_misalignment_noise_arcsec: 150.0
  motion_alignment_heading_sigma_deg: 2.0
  motion_alignment_max_residual_mps: 1.5
