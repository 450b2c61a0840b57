# Sensor profile (limu_damping/params/profiles.py): `sensor_profile: tactical_fog` on any node,
# `--sensor-profile tactical_fog` on the tools. A parameter set explicitly overrides the profile.
# Units are in the names; per-axis lists are x, y, z of the body frame FLU (x forward, y left, z up,
# REP-103); rotations are right-handed about the axis.
description: >-
  Tactical-grade fibre-optic-gyro IMU (400 Hz, digital output): angle random walk dominates and the
  output quantum is far below it, so smoothing has nothing to remove and is bypassed. The drift is
  estimated at stops and published on /limu/drift but not compensated (K_omega 0): on a vehicle the
  primary's estimate from a stop at another heading is biased by the attitude it assumes, and the
  secondary's filter estimates the drift itself.
datasheet:
  imu_rate_hz: 400
  gyro_bias_repeatability_deg_per_h: [0.5, 2.0]
  gyro_bias_instability_deg_per_h: 0.1
  gyro_bias_correlation_s: 600.0
  gyro_arw_deg_per_sqrt_h: 0.02
  gyro_resolution_arcsec: 0.05
  gyro_range_deg_s: 490.0
  accel_bias_repeatability_ug: 300.0
  accel_bias_instability_ug: 30.0
  accel_bias_correlation_s: 600.0
  accel_vrw_mps_per_sqrt_h: 0.04         # 68 ug/sqrt(Hz)
  accel_range_g: 30.0
rlg_simulator:
  gyro_random_readout: true
  gyro_scale_factor_ppm: [80.0, -50.0, 60.0]
  gyro_misalignment_arcsec: [20.0, -15.0, 10.0, -25.0, 12.0, 18.0]
  accel_scale_factor_ppm: [200.0, -150.0, 250.0]
  accel_misalignment_arcsec: [30.0, -20.0, 25.0, -15.0, 20.0, -30.0]
primary_processing:
  smoothing_bypass: true
  smoothing_window_s: 0.25
  spike_threshold_mad: 8.0
  spike_max_run: 3
  K_omega: 0.0
  drift_initial_sigma_deg_per_h: 4.0
  stationary_max_rate_deg_per_s: 0.05
  stationary_max_accel_std_mps2: 0.05
  stationary_max_gravity_dev_mps2: 0.1
secondary_processing:
  alignment: in_motion                   # gyrocompassing needs a bias well below the Earth rate
  minor_per_major: 4                     # 100 Hz attitude/velocity updates
  initial_sigma_gyro_drift_deg_per_h: 2.0
  initial_sigma_accel_bias_ug: 600.0
  initial_sigma_gyro_scale_ppm: 150.0
  initial_sigma_accel_scale_ppm: 500.0
  gyro_misalignment_noise_arcsec: 60.0
  motion_alignment_heading_sigma_deg: 1.5
  motion_alignment_max_residual_mps: 0.7
