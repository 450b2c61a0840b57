# Secondary processing: SINS + robust error-state filter + damping, GPS and IMU input checks. Units
# are in the names; every value is validated at start-up (limu_damping/params/secondary.py).
# Generated from the parameter tables by `python -m limu_damping.cli.config_files`; every parameter
# of the node is listed (a name not listed is rejected at start-up). Relative topic names resolve in
# the node's namespace (/limu unless -r __ns:=... or a launch namespace says otherwise); a bag names
# them /limu/..., /gps/fix, /gps/vel.
/**/secondary_processing:
  ros__parameters:
    # Sensor profile (config/profiles/): sets the noise model, rate, smoothing, spike rejection,
    # drift estimation and alignment thresholds for the IMU grade; a parameter set explicitly
    # (parameter file, -p, --set) overrides it. navigation_rlg = the defaults listed here. Allowed:
    # one of 'consumer_mems', 'industrial_mems', 'navigation_rlg', 'tactical_fog' or the path of a
    # profile file (.yaml).
    sensor_profile: 'navigation_rlg'
    # Input IMU increments (sensor_msgs/Imu, rates = increments/dt). Allowed: any str.
    imu_topic: 'imu/corrected'
    # GPS fixes (sensor_msgs/NavSatFix). Allowed: any str.
    gps_fix_topic: 'gps/fix'
    # GPS velocity (geometry_msgs/TwistWithCovarianceStamped, ENU). Allowed: any str.
    gps_vel_topic: 'gps/vel'
    # Navigation output (nav_msgs/Odometry, ENU pose, body twist). Allowed: any str.
    odometry_topic: 'nav/odometry'
    # Navigation output (sensor_msgs/NavSatFix). Allowed: any str.
    fix_topic: 'nav/fix'
    # Estimated gyro drift (Vector3Stamped, rad/s). Allowed: any str.
    gyro_bias_topic: 'nav/gyro_bias'
    # Estimated accelerometer bias (Vector3Stamped, m/s^2). Allowed: any str.
    accel_bias_topic: 'nav/accel_bias'
    # Tight coupling: cumulative drift request to the primary (diagnostic_msgs/DiagnosticStatus
    # key/values: session, seq, t_apply_ns, totals; see limu_damping/nodes/feedback.py). Allowed:
    # any str.
    feedback_topic: 'feedback/request'
    # Tight coupling: what the primary applied (DiagnosticStatus key/values: session, seq,
    # t_from_ns, applied totals). Allowed: any str.
    feedback_echo_topic: 'feedback/applied'
    # Local ENU frame of the pose (origin at the alignment point). Allowed: any str.
    world_frame_id: 'map'
    # Body frame (FLU) of the twist. Allowed: any str.
    body_frame_id: 'limu_link'
    # Broadcast world -> body on /tf. Allowed: any bool.
    publish_tf: false
    # IMU samples per attitude/velocity/position update (two-speed; 1 = per sample). Allowed: [1,
    # 1000].
    minor_per_major: 10
    # Longest filter epoch (also at every GPS stamp), s. Allowed: [0.001, 60.0].
    filter_period_s: 1.0
    # Navigation output rate, Hz. Allowed: (0.0, 1000.0].
    output_rate_hz: 10.0
    # Process IMU this far behind the newest stamp so late GPS is applied in time order (node: ~0.3
    # s), s. Allowed: [0.0, 10.0].
    imu_lag_s: 0.0
    # IMU rate assumed for the very first sample, Hz. Allowed: [1.0, inf].
    nominal_imu_rate_hz: 1000.0
    # Longer sample intervals count as IMU gaps (uncertainty widened), s. Allowed: (0.0, inf].
    max_gap_s: 0.05
    # Feedback of the error estimates (runtime: from the next filter epoch). Allowed: one of
    # 'open_loop', 'full', 'partial', 'adaptive'. Writable at run time.
    damping_mode: 'full'
    # Partial/adaptive initial Lambda, position (per filter period). Allowed: [0.0, 1.0].
    damping_lambda_pos: 0.5
    # Partial/adaptive initial Lambda, velocity. Allowed: [0.0, 1.0].
    damping_lambda_vel: 0.5
    # Partial/adaptive initial Lambda, attitude. Allowed: [0.0, 1.0].
    damping_lambda_att: 0.5
    # Partial/adaptive initial Lambda, accelerometer bias. Allowed: [0.0, 1.0].
    damping_lambda_accel_bias: 0.9
    # Partial/adaptive initial Lambda, gyro drift. Allowed: [0.0, 1.0].
    damping_lambda_gyro_bias: 0.9
    # Partial/adaptive initial Lambda, accelerometer and gyro scale factors (scale_factor_states).
    # Allowed: [0.0, 1.0].
    damping_lambda_scale_factor: 0.9
    # Adaptive: lower clamp of Lambda. Allowed: [0.0, 1.0].
    adaptive_lambda_min: 0.0
    # Adaptive: upper clamp of Lambda (also <= Phi_jj). Allowed: [0.0, 1.0].
    adaptive_lambda_max: 0.99
    # Adaptive: initial S (variance of Lambda, eq 9). Allowed: [1e-08, 10.0].
    adaptive_s0: 0.01
    # Adaptive: M, growth of S per epoch (eq 9). Allowed: [0.0, 1.0].
    adaptive_process_noise: 0.0001
    # Adaptive: pull towards the initial Lambda per epoch (0 = off). Allowed: [0.0, 1.0].
    adaptive_mean_reversion: 0.0
    # Adaptive: a state is not adapted in an epoch where its previous estimate |x| is below this
    # many sigmas of the update increment (cov eta = P- - P+). Allowed: [0.0, 10.0].
    adaptive_skip_ratio: 1.0
    # Influence function of the GPS updates. Allowed: one of 'huber', 'hampel', 'chi2', 'none'.
    robust_kind: 'huber'
    # Huber constant. Allowed: [0.1, 10.0].
    huber_c: 1.345
    # Hampel knots a <= b < c. Allowed: (0.0, inf].
    hampel_abc: [2.0, 4.0, 8.0]
    # Gate on beta^2 (chi2 kind) and outlier threshold (all kinds). Allowed: (0.0, inf].
    chi2_gate: 9.0
    # Consecutive outliers before P is inflated and the filter re-acquires (0 = never). Allowed: [0,
    # inf].
    max_rejections: 5
    # P inflation factor on re-acquisition. Allowed: [1.0, inf].
    reacquire_inflate: 100.0
    # Re-acquisition widens: targeted = the GPS error states for a GPS position fault (GPS velocity
    # agrees), else the navigation states; scale_all = all of P. Allowed: one of 'targeted',
    # 'scale_all'.
    reacquire_rule: 'targeted'
    # Running-MAD scale guard length (0 = off). Allowed: [0, inf].
    mad_window: 0
    # Covariance representation. Allowed: one of 'joseph', 'ud'.
    covariance_form: 'joseph'
    # Use /gps/vel as well as /gps/fix. Allowed: any bool.
    use_gps_velocity: true
    # GPS antenna position in the body frame (FLU), m. Allowed: any list.
    gps_lever_arm_b_m: [0.0, 0.0, 0.0]
    # Correlation time of the GPS position error carried as 3 extra filter states (0 = treat the fix
    # noise as white), s. Allowed: [0.0, inf].
    gps_pos_gm_tau_s: 60.0
    # Correlated GPS position error sigma, horizontal, m. Allowed: [0.0, inf].
    gps_pos_gm_sigma_h_m: 1.77
    # Correlated GPS position error sigma, vertical, m. Allowed: [0.0, inf].
    gps_pos_gm_sigma_v_m: 2.83
    # Estimate the GPS position noise level and its correlated share online from the innovations
    # (false: the reported sigma split by gps_pos_gm_sigma_*). Allowed: any bool.
    gps_noise_adaptive: true
    # GPS noise estimate: clean position updates in its sliding window. Allowed: [10, 100000].
    gps_noise_window: 120
    # GPS noise estimate: lower bound of the estimated over the reported sigma. Allowed: [0.01,
    # 1.0].
    gps_noise_sigma_ratio_min: 0.2
    # GPS noise estimate: upper bound of the estimated over the reported sigma. Allowed: [1.0,
    # 100.0].
    gps_noise_sigma_ratio_max: 5.0
    # GPS noise estimate: upper bound of the correlated share of the variance (with gps_pos_gm_tau_s
    # > 0). Allowed: [0.0, 0.99].
    gps_noise_share_max: 0.9
    # Accelerometer velocity random walk, ug/sqrt(Hz). Allowed: [0.0, inf].
    accel_vrw_ug_per_sqrt_hz: 20.0
    # Gyro angle random walk, deg/sqrt(h). Allowed: [0.0, inf].
    gyro_arw_deg_per_sqrt_h: 0.003
    # Accelerometer bias Gauss-Markov sigma, ug. Allowed: [0.0, inf].
    accel_bias_gm_sigma_ug: 10.0
    # Accelerometer bias correlation time, s. Allowed: (0.0, inf].
    accel_bias_tau_s: 600.0
    # Gyro drift Gauss-Markov sigma, deg/h. Allowed: [0.0, inf].
    gyro_drift_gm_sigma_deg_per_h: 0.01
    # Gyro drift correlation time, s. Allowed: (0.0, inf].
    gyro_drift_tau_s: 1800.0
    # Bias states: random constant + random walk (q = 2 sigma^2/tau) or first-order Gauss-Markov.
    # Allowed: one of 'random_walk', 'gauss_markov'.
    bias_model: 'random_walk'
    # 21-state model: also estimate the accelerometer and gyro scale-factor errors (false: 15
    # states). Allowed: any bool.
    scale_factor_states: true
    # Accelerometer scale-factor random walk (0 = random constant), ppm/sqrt(h). Allowed: [0.0,
    # inf].
    accel_scale_rw_ppm_per_sqrt_h: 0.0
    # Gyro scale-factor random walk (0 = random constant), ppm/sqrt(h). Allowed: [0.0, inf].
    gyro_scale_rw_ppm_per_sqrt_h: 0.0
    # Unmodelled gyro misalignment taken as attitude noise proportional to the body rotation in each
    # epoch (0 = off), arcsec. Allowed: [0.0, 3600.0].
    gyro_misalignment_noise_arcsec: 20.0
    # Initial attitude: auto (stationary alignment at a standstill, in-motion alignment from GPS
    # velocity when moving), stationary (levelling + gyrocompassing whatever the motion), in_motion
    # (GPS velocity only) or parameters. Allowed: one of 'auto', 'stationary', 'in_motion',
    # 'parameters'.
    alignment: 'auto'
    # Stationary alignment length, s. Allowed: [1.0, 3600.0].
    alignment_duration_s: 60.0
    # In-motion alignment: shortest window (first GPS velocity to the end), s. Allowed: [2.0,
    # 600.0].
    motion_alignment_min_s: 10.0
    # In-motion alignment: longest window; without heading by then: GPS course (if fast enough) or a
    # new window, s. Allowed: [2.0, 3600.0].
    motion_alignment_max_s: 60.0
    # In-motion alignment: accept once the heading sigma (from the fit geometry, residuals and
    # sensor-error sigmas) is at most this, deg. Allowed: [0.01, 30.0].
    motion_alignment_heading_sigma_deg: 1.0
    # In-motion alignment: a window whose IMU/GPS velocity fit leaves a larger RMS residual is
    # inconsistent and restarts, m/s. Allowed: [0.01, 10.0].
    motion_alignment_max_residual_mps: 0.5
    # In-motion alignment, last resort at the longest window: heading from the GPS course above this
    # speed (assumes body x along the direction of travel; 0 = off), m/s. Allowed: [0.0, 100.0].
    motion_alignment_course_min_speed_mps: 5.0
    # Alignment: an IMU gap up to this long is bridged (the rates held over it) instead of
    # restarting the windows; longer ones restart them, s. Allowed: [0.0, 10.0].
    motion_alignment_max_gap_s: 0.5
    # In-motion alignment: heading sigma of the GPS-course fallback (side-slip, mounting yaw), deg.
    # Allowed: [0.1, 90.0].
    motion_alignment_course_sigma_deg: 5.0
    # An IMU gap longer than this while moving (> 0.5 m/s) resets the navigation state, keeps the
    # sensor-error estimates and re-aligns (auto, in_motion; 0 = never), s. Allowed: [0.0, 3600.0].
    realign_gap_s: 5.0
    # Divergence: a solution faster than this (3-D) re-aligns the navigation from scratch with an
    # ERROR (raise it for aircraft; 0 = off), m/s. Allowed: [0.0, inf].
    divergence_max_speed_mps: 150.0
    # Divergence: a height beyond +- this re-aligns (0 = off), m. Allowed: [0.0, inf].
    divergence_max_height_m: 30000.0
    # Divergence: the solution turning faster than this over a filter epoch re-aligns (the net angle
    # between the epoch ends, so it must stay below 180 / filter_period_s; raise it or 0 = off for
    # agile platforms), deg/s. Allowed: [0.0, inf].
    divergence_max_attitude_rate_deg_s: 120.0
    # Divergence: GPS position updates in the NIS window. Allowed: [3, 10000].
    divergence_nis_window: 20
    # Divergence: a median NIS of the window beyond this re-aligns (3 degrees of freedom: 2.4 when
    # consistent; 0 = off). Allowed: [0.0, inf].
    divergence_nis_median: 400.0
    # Initial latitude (used until GPS fixes), deg. Allowed: [-89.0, 89.0].
    initial_lat_deg: 55.75
    # Initial longitude, deg. Allowed: [-180.0, 180.0].
    initial_lon_deg: 37.62
    # Initial ellipsoidal height, m. Allowed: [-1000.0, 10000.0].
    initial_alt_m: 150.0
    # alignment = parameters: roll (REP-103 ENU/FLU, Z-Y-X: right-handed about body x forward,
    # positive = right side down), deg. Allowed: [-180.0, 180.0].
    initial_roll_deg: 0.0
    # alignment = parameters: pitch (REP-103 ENU/FLU, Z-Y-X: right-handed about body y left,
    # positive = nose down), deg. Allowed: [-90.0, 90.0].
    initial_pitch_deg: 0.0
    # alignment = parameters: heading of body x, clockwise from North, deg. Allowed: [-360.0,
    # 360.0].
    initial_heading_deg: 0.0
    # alignment = parameters: ENU velocity, m/s. Allowed: any list.
    initial_vel_enu_mps: [0.0, 0.0, 0.0]
    # Initial position sigma, m. Allowed: (0.0, inf].
    initial_sigma_pos_m: 5.0
    # Initial velocity sigma, m/s. Allowed: (0.0, inf].
    initial_sigma_vel_mps: 0.1
    # alignment = parameters: tilt sigma, deg. Allowed: (0.0, inf].
    initial_sigma_tilt_deg: 0.05
    # alignment = parameters: heading sigma, deg. Allowed: (0.0, inf].
    initial_sigma_heading_deg: 5.0
    # Initial accelerometer bias sigma, ug. Allowed: (0.0, inf].
    initial_sigma_accel_bias_ug: 100.0
    # Initial gyro drift sigma, deg/h. Allowed: (0.0, inf].
    initial_sigma_gyro_drift_deg_per_h: 0.5
    # Initial accelerometer scale-factor sigma (scale_factor_states), ppm. Allowed: (0.0, inf].
    initial_sigma_accel_scale_ppm: 100.0
    # Initial gyro scale-factor sigma (scale_factor_states), ppm. Allowed: (0.0, inf].
    initial_sigma_gyro_scale_ppm: 20.0
    # loose: biases applied in the SINS only; tight: also fed back to the primary level. Allowed:
    # one of 'loose', 'tight'.
    coupling: 'loose'
    # Tight coupling: request period, s. Allowed: [0.1, inf].
    feedback_period_s: 10.0
    # Tight coupling: t_apply ahead of the processed IMU stamp, s. Allowed: [0.0, 10.0].
    feedback_latency_s: 0.2
    # Tight coupling: IMU data held at most this long waiting for an echo, s. Allowed: (0.0, inf].
    feedback_timeout_s: 2.0
    # Tight coupling: how the primary takes the secondary's gyro drift: external (compensated as
    # sent, outside its drift filters) or filter (an observation of its drift filters with the
    # secondary's sigma: one drift estimate). Allowed: one of 'external', 'filter'.
    feedback_fusion: 'external'
    # Expected frame_id of the IMU input; '' = the first one received (a message with another
    # frame_id is rejected and counted). Allowed: any str.
    input_frame_id: ''
    # Longer frame_id strings make a message oversized (rejected). Allowed: [1, 65536].
    max_frame_id_length: 256
    # Gyro range, deg/s: a rate at or beyond it is saturated (sample rejected). Allowed: (0.0, inf].
    gyro_full_scale_deg_s: 400.0
    # Accelerometer range, m/s^2 (default 20 g): at or beyond it is saturated (sample rejected).
    # Allowed: (0.0, inf].
    accel_full_scale_mps2: 196.133
    # A gyro axis repeating the same non-zero value this long is stuck (samples rejected while it
    # lasts); 0 = off. Allowed: [0.0, 60.0].
    stuck_window_s: 0.5
    # A stamp jumping further ahead (or back beyond the time-jump limit) is held; held samples are
    # dropped as corrupt stamps when the stream continues the old timeline, s. Allowed: (0.0, inf].
    stamp_hold_s: 1.0
    # Consecutive held samples, each 0 < step <= stamp_hold_s after the previous, that establish a
    # new timeline (a real gap or jump back); docs/reliability.md. Allowed: [1, 10000].
    stamp_confirm_samples: 5
    # Known constant gyro bias along body x, y, z (FLU: x forward, y left, z up, REP-103; positive =
    # the gyro reads above the true right-handed rate), subtracted from every sample, deg/h.
    # Allowed: [-1000000.0, 1000000.0].
    gyro_bias_b_deg_per_h: [0.0, 0.0, 0.0]
    # Known gyro scale-factor error per body axis x, y, z (positive = the gyro reads too large),
    # divided out of every sample, ppm. Allowed: [-500000.0, 500000.0].
    gyro_scale_factor_b_ppm: [0.0, 0.0, 0.0]
    # Known constant accelerometer bias along body x, y, z (FLU, REP-103; positive = the
    # accelerometer reads above the true specific force), subtracted from every sample, ug. Allowed:
    # [-10000000.0, 10000000.0].
    accel_bias_b_ug: [0.0, 0.0, 0.0]
    # Known accelerometer scale-factor error per body axis x, y, z (positive = reads too large),
    # divided out of every sample, ppm. Allowed: [-500000.0, 500000.0].
    accel_scale_factor_b_ppm: [0.0, 0.0, 0.0]
    # Expected frame_id of /gps/fix; '' = the first one received. Allowed: any str.
    gps_frame_id: ''
    # Expected frame_id of /gps/vel (an ENU velocity); '' = any frame but a body frame
    # (body_frame_id, input_frame_id, base_link, base_footprint): a velocity in another frame is
    # rejected and counted. Allowed: any str.
    gps_vel_frame_id: ''
    # GPS messages older than the newest IMU stamp by more than imu_lag_s + this (plus the sustained
    # latency below) are dropped as late (counted), s. Allowed: [0.0, inf].
    gps_max_late_s: 0.5
    # Largest sustained GPS latency (the smallest lateness of the last gps_latency_messages) added
    # to the late threshold; the messages are applied late by velocity extrapolation, in a 2 m/s^2
    # turn 1 s costs ~1 m, s. Allowed: [0.0, 10.0].
    gps_max_latency_s: 1.0
    # GPS messages (fixes and velocities) over which the sustained latency is the smallest lateness.
    # Allowed: [1, 1000].
    gps_latency_messages: 6
    # No valid fix for this long (IMU time) is reported as a GPS outage, s. Allowed: (0.0, inf].
    gps_outage_s: 5.0
    # Exit (code 0) once every publisher of the IMU input is gone and no message arrived for this
    # long, wall s: the queue is drained, so the node ends after its input with nothing lost (the
    # launch file sets it); 0 = run until stopped. Allowed: [0.0, 3600.0].
    end_with_input_s: 0.0
