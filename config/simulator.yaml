# Parameters of the LIMU/GPS simulator (node rlg_simulator and `limu-damping simulate --params`).
# Units are in the names (deg/h, arcsec, ug, ppm, s, m, Hz); the code converts to SI at the edge
# (limu_damping/params/simulator.py). Window lists are flat [start_s, duration_s, ...]; a window of
# duration 0 is ignored.
# Generated from the parameter tables by `python -m limu_damping.cli.config_files`; every parameter
# of the node is listed (a name not listed is rejected at start-up). Relative topic names resolve in
# the node's namespace (/limu unless -r __ns:=... or a launch namespace says otherwise); a bag names
# them /limu/..., /gps/fix, /gps/vel.
/**/rlg_simulator:
  ros__parameters:
    # Sensor profile (config/profiles/): sets the noise model, rate, smoothing, spike rejection,
    # drift estimation and alignment thresholds for the IMU grade; a parameter set explicitly
    # (parameter file, -p, --set) overrides it. navigation_rlg = the defaults listed here. Allowed:
    # one of 'consumer_mems', 'industrial_mems', 'navigation_rlg', 'tactical_fog' or the path of a
    # profile file (.yaml).
    sensor_profile: 'navigation_rlg'
    # Trajectory: static bench, turntable indexing or vehicle drive. Allowed: one of 'static',
    # 'turntable', 'vehicle'.
    scenario: 'static'
    # Simulated duration, s (the node treats 0 as unbounded). Allowed: [0.0, inf].
    duration_s: 3600.0
    # Seed of every random source (same seed, bit-identical output). Allowed: [0, inf].
    seed: 1
    # IMU sample rate, Hz (must give an integer ns period). Allowed: (0, 100000].
    imu_rate_hz: 1000
    # Rate of the truth topics, Hz (must divide imu_rate_hz). Allowed: (0.0, inf].
    truth_rate_hz: 10.0
    # Simulated seconds per wall second; 0 = as fast as subscribers accept. Allowed: [0.0, inf].
    # Writable at run time.
    real_time_factor: 1.0
    # IMU samples published per timer tick (node). Allowed: [1, 1000].
    publish_batch: 10
    # Start latitude, deg (the paper bench: Moscow). Allowed: [-89.0, 89.0].
    lat0_deg: 55.75
    # Start longitude, deg. Allowed: [-180.0, 180.0].
    lon0_deg: 37.62
    # Start ellipsoidal height, m. Allowed: [-1000.0, 10000.0].
    alt0_m: 150.0
    # Initial heading of body x, clockwise from North, deg. Allowed: [-360.0, 360.0].
    heading_deg: 0.0
    # Static scenario: constant roll (REP-103 ENU/FLU, Z-Y-X: right-handed about body x forward,
    # positive = right side down), deg. Allowed: [-90.0, 90.0].
    static_roll_deg: 0.0
    # Static scenario: constant pitch (REP-103 ENU/FLU, Z-Y-X: right-handed about body y left,
    # positive = nose down), deg. Allowed: [-89.0, 89.0].
    static_pitch_deg: 0.0
    # Turntable: rotation per index step about body z, deg. Allowed: [-360.0, 360.0].
    turntable_step_deg: 90.0
    # Turntable: duration of one rotation (raised-cosine rate), s. Allowed: (0.0, inf].
    turntable_rotate_s: 4.0
    # Turntable: stationary dwell before each rotation, s. Allowed: [0.0, inf].
    turntable_dwell_s: 60.0
    # Vehicle: maximum speed, m/s. Allowed: (0.0, 100.0].
    vehicle_max_speed_mps: 20.0
    # Vehicle: peak longitudinal acceleration, m/s^2. Allowed: (0.0, 10.0].
    vehicle_max_accel_mps2: 1.5
    # Vehicle: peak yaw rate, deg/s. Allowed: (0.0, 90.0].
    vehicle_max_yaw_rate_deg_s: 15.0
    # Vehicle: peak lateral acceleration in turns, m/s^2. Allowed: (0.0, 10.0].
    vehicle_max_lat_accel_mps2: 2.0
    # Vehicle: rest at the start (alignment), s. Allowed: [1.0, inf].
    vehicle_initial_stationary_s: 120.0
    # Vehicle: roll/pitch rocking amplitude at max speed, deg. Allowed: [0.0, 10.0].
    vehicle_body_rock_deg: 0.5
    # Turn-on drift magnitude range [min, max], deg/h: drawn uniformly per axis, random sign.
    # Allowed: [0.0, 36000.0].
    gyro_turn_on_drift_deg_per_h: [0.1, 0.5]
    # Use gyro_turn_on_drift_b_deg_per_h instead of drawing the turn-on drift. Allowed: any bool.
    gyro_turn_on_drift_explicit: false
    # Explicit signed turn-on drift per body axis x, y, z (FLU, REP-103; positive = a rate reading
    # above the true rate about the axis, right-handed), deg/h (if gyro_turn_on_drift_explicit).
    # Allowed: [-36000.0, 36000.0].
    gyro_turn_on_drift_b_deg_per_h: [0.3, -0.2, 0.4]
    # Gauss-Markov drift stationary sigma, deg/h. Allowed: [0.0, inf].
    gyro_gm_sigma_deg_per_h: 0.01
    # Gauss-Markov drift correlation time, s. Allowed: (0.0, inf].
    gyro_gm_tau_s: 1800.0
    # Warm-up transient amplitude (random sign per axis), deg/h. Allowed: [0.0, inf].
    gyro_warmup_deg_per_h: 0.0
    # Warm-up transient time constant, s. Allowed: (0.0, inf].
    gyro_warmup_tau_s: 300.0
    # Angle random walk N, deg/sqrt(h). Allowed: [0.0, inf].
    gyro_arw_deg_per_sqrt_h: 0.003
    # Pulse weight (quantum) of the accumulated angle, arcsec. Allowed: (0.0, 3600.0].
    gyro_pulse_weight_arcsec: 3.3
    # Dithered (alternating-bias) readout randomizes the quantizer phase u per sample. Allowed: any
    # bool.
    gyro_random_readout: true
    # Constant quantizer phase u when the readout is not randomized. Allowed: [0.0, 1.0).
    gyro_readout_offset: 0.5
    # Bias-switching ripple amplitude on the angle (0 = off), arcsec. Allowed: [0.0, inf].
    gyro_ripple_arcsec: 0.0
    # Bias-switching ripple (square wave) frequency, Hz. Allowed: (0.0, inf].
    gyro_ripple_hz: 400.0
    # Gyro scale-factor errors x, y, z, ppm. Allowed: [-100000.0, 100000.0].
    gyro_scale_factor_ppm: [10.0, -5.0, 5.0]
    # Gyro misalignment xy, xz, yx, yz, zx, zy (sensor axis i to body axis j), arcsec. Allowed:
    # [-3600.0, 3600.0].
    gyro_misalignment_arcsec: [5.0, -3.0, 4.0, -6.0, 2.0, 3.0]
    # Accelerometer turn-on bias magnitude (random sign per axis), ug. Allowed: [0.0, inf].
    accel_bias_ug: 50.0
    # Accelerometer Gauss-Markov bias sigma, ug. Allowed: [0.0, inf].
    accel_gm_sigma_ug: 10.0
    # Accelerometer Gauss-Markov correlation time, s. Allowed: (0.0, inf].
    accel_gm_tau_s: 600.0
    # Velocity random walk, ug/sqrt(Hz). Allowed: [0.0, inf].
    accel_vrw_ug_per_sqrt_hz: 20.0
    # Accelerometer scale-factor errors, ppm. Allowed: [-100000.0, 100000.0].
    accel_scale_factor_ppm: [50.0, -30.0, 40.0]
    # Accelerometer misalignment xy, xz, yx, yz, zx, zy, arcsec. Allowed: [-3600.0, 3600.0].
    accel_misalignment_arcsec: [10.0, -8.0, 6.0, -5.0, 7.0, -9.0]
    # Simulate the GPS receiver. Allowed: any bool.
    gps_enabled: true
    # GPS fix rate, Hz (must divide imu_rate_hz). Allowed: (0.0, 100.0].
    gps_rate_hz: 1.0
    # Horizontal position noise sigma per axis (white + GM), m. Allowed: [0.0, inf].
    gps_pos_sigma_h_m: 2.5
    # Vertical position noise sigma (white + GM), m. Allowed: [0.0, inf].
    gps_pos_sigma_v_m: 4.0
    # Share of the position noise variance that is Gauss-Markov. Allowed: [0.0, 1.0].
    gps_pos_gm_fraction: 0.5
    # Position Gauss-Markov correlation time, s. Allowed: (0.0, inf].
    gps_pos_gm_tau_s: 60.0
    # Velocity noise sigma per ENU axis, m/s. Allowed: [0.0, inf].
    gps_vel_sigma_mps: 0.05
    # Probability of an outlier per fix. Allowed: [0.0, 1.0].
    gps_outlier_probability: 0.03
    # Outlier size (random 3-D direction), m. Allowed: [0.0, inf].
    gps_outlier_magnitude_m: 30.0
    # Position steps as flat [start_s, duration_s, ...]; duration 0 = none. Allowed: [0.0, inf].
    gps_step_windows_s: [0.0, 0.0]
    # Position offset during a step, ENU, m. Allowed: [-1000000.0, 1000000.0].
    gps_step_magnitude_enu_m: [20.0, 0.0, 0.0]
    # Outages (no message sent) as flat [start_s, duration_s, ...]; duration 0 = none. Allowed:
    # [0.0, inf].
    gps_outage_windows_s: [600.0, 60.0, 1800.0, 300.0]
    # Antenna position in the body frame (FLU), m. Allowed: [-100.0, 100.0].
    gps_lever_arm_b_m: [0.0, 0.0, 0.0]
    # IMU output topic (sensor_msgs/Imu). Allowed: any str.
    imu_topic: 'imu/raw'
    # GPS fix topic (sensor_msgs/NavSatFix). Allowed: any str.
    gps_fix_topic: 'gps/fix'
    # GPS velocity topic (geometry_msgs/TwistWithCovarianceStamped). Allowed: any str.
    gps_vel_topic: 'gps/vel'
    # Truth odometry topic (nav_msgs/Odometry). Allowed: any str.
    truth_odometry_topic: 'truth/odometry'
    # True gyro drift topic (Vector3Stamped, rad/s). Allowed: any str.
    truth_drift_topic: 'truth/drift'
    # True accelerometer bias topic (Vector3Stamped, m/s^2). Allowed: any str.
    truth_accel_bias_topic: 'truth/accel_bias'
    # True integral of omega_ib_b per axis (Vector3Stamped, rad). Allowed: any str.
    truth_angle_topic: 'truth/angle'
    # Publish the truth topics. Allowed: any bool.
    publish_truth: true
    # Publish /clock with the simulated time. Allowed: any bool.
    publish_clock: true
    # IMU body frame id (FLU). Allowed: any str.
    frame_id: 'limu_link'
    # GPS antenna frame id. Allowed: any str.
    gps_frame_id: 'gps_link'
    # Local ENU frame id (origin at the start point). Allowed: any str.
    world_frame_id: 'map'
    # History depth of the reliable writers of every topic: a KEEP_LAST writer drops samples a
    # reader has not acknowledged once this many are newer, so it covers a reader that stalls for 10
    # s at 1 kHz, as the processing nodes' input queues. Allowed: [1, 1000000].
    qos_depth: 10000
    # Subscribers each IMU topic must have matched (and every subscriber the graph shows on an
    # output topic) before the first message is published, at any rate: the primary subscribes once
    # it is ready (numba kernels compiled), so a first start loses nothing; 0 = publish at once.
    # Allowed: [0, 100].
    min_subscribers: 1
    # Longest wait for those subscribers, wall s, then start anyway with a warning; 0 = as long as
    # it takes. Allowed: [0.0, inf].
    wait_timeout_s: 0.0
    # Pause after the subscribers matched, wall s: the other side of discovery finishes (a volatile
    # reader drops what a writer sent before the reader matched it). Allowed: [0.0, 60.0].
    start_delay_s: 0.5
