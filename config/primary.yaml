# Primary processing (limu_damping.core.primary.processor): adaptive Gram smoothing of the
# accumulated gyro angle, spike rejection, per-axis drift filter with the stationary Earth-rate
# invariant, damping K_omega; the input checks (params/input_health.py). dv_b is passed through
# unchanged. Units are in the names (limu_damping/params/primary.py).
# Generated from the parameter tables by `python -m limu_damping.cli.config_files`; every parameter
# of the node is listed (a name not listed is rejected at start-up). Relative topic names resolve in
# the node's namespace (/limu unless -r __ns:=... or a launch namespace says otherwise); a bag names
# them /limu/..., /gps/fix, /gps/vel.
/**/primary_processing:
  ros__parameters:
    # Sensor profile (config/profiles/): sets the noise model, rate, smoothing, spike rejection,
    # drift estimation and alignment thresholds for the IMU grade; a parameter set explicitly
    # (parameter file, -p, --set) overrides it. navigation_rlg = the defaults listed here. Allowed:
    # one of 'consumer_mems', 'industrial_mems', 'navigation_rlg', 'tactical_fog' or the path of a
    # profile file (.yaml).
    sensor_profile: 'navigation_rlg'
    # Gram smoothing window N (samples); noise gain ~(m+1)^2/N. Allowed: [3, 4001].
    window_length: 257
    # lowest polynomial degree the adaptation may choose. Allowed: [0, 4].
    degree_min: 1
    # highest polynomial degree (<= 4: int64 moments). Allowed: [0, 4].
    degree_max: 3
    # samples per degree decision. Allowed: [1, 100000].
    degree_block_samples: 32
    # time constant (blocks) of the weighted prediction MSE. Allowed: [0.5, 1000000.0].
    degree_memory_blocks: 8.0
    # a window spanning fewer net pulses than this (a slow staircase: the pulse interval near or
    # above the window) outputs the moving average (degree 0, no ringing) until it spans twice as
    # many; 0 = off (the default: on a vehicle the level axes lag and keep more drift,
    # docs/measurements.md; 4 for a slow plain counter). Allowed: [0, 1000000000].
    slow_pulses_per_window: 0
    # discordance threshold in MAD-sigmas of the one-step residual. Allowed: [1.0, 1000.0].
    spike_threshold_mad: 8.0
    # threshold floor in angle quanta (quantization is not a spike). Allowed: [0.5, 1000000000.0].
    spike_floor_pulses: 3.0
    # at most this many consecutive discordant samples are replaced. Allowed: [0, 1000].
    spike_max_run: 3
    # samples per MAD scale estimate (multiple of degree_block_samples). Allowed: [1, 10000000].
    mad_block_samples: 4096
    # integer angle unit of the smoother: the RLG pulse weight (or an integer fraction of it); finer
    # input is split into counts + a passed-through remainder. Allowed: (1e-09, 10000.0].
    angle_quantum_arcsec: 3.3
    # output raw increments (drift compensation still applied): use under vibration/coning where
    # smoothing would cost accuracy. Allowed: any bool. Writable at run time.
    smoothing_bypass: false
    # IMU rate (the first interval after a reset, the gap threshold); 0 = auto: 1 / the median
    # interval of the first stamps (reported); a rate that disagrees with that median by more than
    # 10 % is an error at start. Allowed: [0.0, 100000.0].
    imu_rate_hz: 0.0
    # an interval longer than gap_factor / imu_rate_hz is a gap: resynchronise. Allowed: [1.5,
    # 1000000.0].
    gap_factor: 5.0
    # a stamp this far behind the last one is a time jump (looped bag): reset; smaller steps back
    # are rejected as out of order. Allowed: (0.0, 1000000.0].
    time_jump_back_s: 0.5
    # drift-filter epoch T_s (s). Allowed: [0.01, 3600.0].
    epoch_s: 2.0
    # use the Earth-rate invariant only during the first S seconds (calibration window), then hold
    # the estimate; 0 = wherever the base is stationary. Allowed: [0.0, 1000000000.0].
    invariant_until_s: 0.0
    # damping coefficient: 0 open loop, 1 full compensation (runtime: from the next epoch; the
    # compensation applied so far is kept). Allowed: [0.0, 1.0]. Writable at run time.
    K_omega: 1.0
    # random_constant (+ random walk 2 sigma^2/tau) or gauss_markov (phi = exp(-T/tau)). Allowed:
    # one of 'random_constant', 'gauss_markov'.
    drift_model: 'random_constant'
    # Gauss-Markov drift sigma. Allowed: [0.0, 100.0].
    drift_gm_sigma_deg_per_h: 0.01
    # Gauss-Markov correlation time. Allowed: [1.0, 100000000.0].
    drift_gm_tau_s: 1800.0
    # identify the drift process noise online: a bank of filters over drift_gm_sigma x 10^(k/2)
    # within the ratio, weighted by their innovation likelihood. Allowed: any bool.
    drift_noise_adaptive: false
    # drift noise identification: bound of the candidate sigma over drift_gm_sigma_deg_per_h (both
    # ways; 1 = only the configured one). Allowed: [1.0, 1000.0].
    drift_noise_sigma_ratio: 10.0
    # drift noise identification: forgetting time of the candidates' likelihoods, epochs. Allowed:
    # [1.0, 10000000.0].
    drift_noise_window_epochs: 900.0
    # angle random walk N. Allowed: [0.0, 100.0].
    arw_deg_per_sqrt_h: 0.003
    # prior sigma of the drift. Allowed: (0.0, 10000.0].
    drift_initial_sigma_deg_per_h: 1.0
    # floor of the smoothed-angle error sigma (R). Allowed: [0.0, 1000.0].
    angle_noise_floor_arcsec: 0.01
    # robust update. Allowed: one of 'huber', 'hampel', 'chi2', 'none'.
    robust_kind: 'huber'
    # Huber constant. Allowed: [0.1, 10.0].
    robust_c: 1.345
    # chi-square gate / outlier threshold on beta^2. Allowed: [1.0, 10000.0].
    robust_chi2_gate: 9.0
    # consecutive outliers before P is inflated (re-acquisition). Allowed: [0, 10000].
    robust_max_rejections: 5
    # running-MAD scale guard length on beta (0 off); acts when the MAD sigma of beta exceeds 1.5.
    # Allowed: [0, 10000].
    robust_mad_window: 31
    # covariance form of the drift filter. Allowed: one of 'joseph', 'ud'.
    covariance_form: 'joseph'
    # parameters (known bench orientation) or self_alignment (levelling + gyrocompassing; horizontal
    # drifts are then absorbed into heading). Allowed: one of 'parameters', 'self_alignment'.
    attitude_source: 'parameters'
    # bench heading, clockwise from North. Allowed: [-360.0, 360.0].
    bench_heading_deg: 0.0
    # bench roll (REP-103 ENU/FLU, Z-Y-X: right-handed about body x forward, positive = right side
    # down). Allowed: [-180.0, 180.0].
    bench_roll_deg: 0.0
    # bench pitch (REP-103 ENU/FLU, Z-Y-X: right-handed about body y left, positive = nose down).
    # Allowed: [-90.0, 90.0].
    bench_pitch_deg: 0.0
    # site latitude. Allowed: [-90.0, 90.0].
    latitude_deg: 55.75
    # stationary time averaged by the self-alignment. Allowed: [1.0, 100000.0].
    alignment_s: 60.0
    # carry the attitude from stop to stop by the corrected increments, re-levelled at each stop
    # (false: the bench or self-aligned attitude throughout). Allowed: any bool.
    attitude_carry: true
    # sigma of the bench heading (the invariant of a horizontal axis carries Omega_N times it: 0.01
    # deg -> 0.0015 deg/h at 55.75 N). Allowed: [0.0, 180.0].
    bench_heading_sigma_deg: 0.01
    # sigma of the bench roll and pitch. Allowed: [0.0, 90.0].
    bench_tilt_sigma_deg: 0.01
    # levelling error from the accelerometer bias (tilt sigma = this / g). Allowed: (0.0, 10.0].
    level_sigma_mps2: 0.0005
    # attitude error rate of the carried attitude while moving besides the drift (transport rate ~ v
    # / R, coning). Allowed: [0.0, 10000.0].
    attitude_unmodelled_rate_deg_per_h: 1.0
    # an attitude fix older than this at an epoch close is stale (rejected). Allowed: (0.0,
    # 1000000.0].
    attitude_fix_max_age_s: 1.0
    # reject an attitude fix whose tilt disagrees with the levelling of a stop by more than this
    # many sigma. Allowed: [0.5, 1000.0].
    attitude_fix_gate_sigma: 3.0
    # hold (no update) an axis whose invariant is uncertain beyond this from the attitude (the
    # projected attitude sigma). Allowed: (0.0, 1000000.0].
    invariant_max_sigma_deg_per_h: 1.0
    # epoch-mean |gyro rate| below this (Earth rate is 0.004 deg/s). Allowed: (0.0, 1000.0].
    stationary_max_rate_deg_per_s: 0.01
    # std of the specific force over the epoch. Allowed: (0.0, 100.0].
    stationary_max_accel_std_mps2: 0.05
    # | |f_mean| - g | over the epoch. Allowed: (0.0, 100.0].
    stationary_max_gravity_dev_mps2: 0.05
    # samples per bin of the spread tests. Allowed: [2, 10000000].
    stationary_bin_samples: 100
    # std of the bin-mean gyro rates over the epoch (quantization and ARW give ~0.004 deg/s raw at
    # 0.1 s bins, less smoothed). Allowed: (0.0, 1000.0].
    stationary_max_gyro_spread_deg_per_s: 0.01
    # std of the bin-mean specific force over the epoch (VRW 20 ug/sqrt(Hz) gives ~6e-4 at 0.1 s
    # bins). Allowed: (0.0, 100.0].
    stationary_max_accel_spread_mps2: 0.005
    # the secondary's speed below this (loop closed). Allowed: (0.0, 1000.0].
    stationary_max_speed_mps: 0.05
    # raw IMU (Imu, increments as rates). Allowed: any str.
    input_topic: 'imu/raw'
    # corrected IMU. Allowed: any str.
    output_topic: 'imu/corrected'
    # total drift estimate (Vector3Stamped, rad/s) each epoch. Allowed: any str.
    drift_topic: 'drift'
    # queue depth of the IMU subscription and publication (10 s at 1 kHz: an overrun KEEP_LAST
    # history loses and reorders samples). Allowed: [1, 1000000].
    qos_depth: 10000
    # period of /diagnostics. Allowed: [0.05, 3600.0].
    diagnostics_period_s: 1.0
    # apply the secondary level's cumulative drift requests at the sensor level and echo what is
    # applied (secondary coupling = tight). Allowed: any bool.
    feedback_enabled: false
    # requests from the secondary (DiagnosticStatus: session, seq, t_apply_ns, totals). Allowed: any
    # str.
    feedback_request_topic: 'feedback/request'
    # echo of the applied totals (DiagnosticStatus: session, seq, t_from_ns, totals, prev.*).
    # Allowed: any str.
    feedback_echo_topic: 'feedback/applied'
    # take the secondary level's attitude (its odometry, with the rotation covariance) and latitude
    # (its fix) as attitude fixes for the Earth-rate invariant and its speed for the stationarity
    # test (the loop closed; a stale, NaN or levelling-inconsistent fix is rejected and the next
    # source used). Allowed: any bool.
    attitude_from_secondary: false
    # the secondary's odometry (attitude fixes). Allowed: any str.
    nav_odometry_topic: 'nav/odometry'
    # the secondary's position fix (latitude). Allowed: any str.
    nav_fix_topic: 'nav/fix'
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
    # Exit (code 0) once every publisher of the IMU input is gone and no message arrived for this
    # long, wall s: the queue is drained, so the node ends after its input with nothing lost (the
    # launch file sets it); 0 = run until stopped. Allowed: [0.0, 3600.0].
    end_with_input_s: 0.0
