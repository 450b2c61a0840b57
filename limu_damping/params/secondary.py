"""Parameters of the secondary processing (node ``secondary_processing``, ``limu-damping process``).

Names carry their units at this edge (deg, deg/h, ug, ...); :func:`secondary_config` validates values
against :data:`SECONDARY_SPECS` and converts them into the frozen :class:`SecondaryConfig` in SI units,
the only form :class:`limu_damping.core.secondary.processor.SecondaryProcessor` takes; the topic and
frame parameters concern the node and stay out of it. Heading follows the simulator's convention
(body x clockwise from North); the core's yaw is about Up from East.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from limu_damping.params.spec import ParameterError, ParamSpec, resolve

__all__ = ['SECONDARY_SPECS', 'NODE_NAME', 'SecondaryConfig', 'TimingConfig', 'DampingConfig',
           'RobustUpdateConfig', 'GpsConfig', 'SensorNoiseConfig', 'InitialStateConfig',
           'AlignmentConfig', 'CouplingConfig', 'secondary_config']

NODE_NAME = 'secondary_processing'

DEG = math.pi / 180.0
DEG_PER_H = DEG / 3600.0
DEG_PER_SQRT_H = DEG / 60.0
UG = 1e-6 * 9.80665
PPM = 1e-6

_P = ParamSpec
_MODES = ('open_loop', 'full', 'partial', 'adaptive')
SECONDARY_SPECS = [
    # topics and frames (used by the node)
    _P('imu_topic', 'imu/corrected', 'Input IMU increments (sensor_msgs/Imu, rates = increments/dt)'),
    _P('gps_fix_topic', 'gps/fix', 'GPS fixes (sensor_msgs/NavSatFix)'),
    _P('gps_vel_topic', 'gps/vel', 'GPS velocity (geometry_msgs/TwistWithCovarianceStamped, ENU)'),
    _P('odometry_topic', 'nav/odometry', 'Navigation output (nav_msgs/Odometry, ENU pose, body twist)'),
    _P('fix_topic', 'nav/fix', 'Navigation output (sensor_msgs/NavSatFix)'),
    _P('gyro_bias_topic', 'nav/gyro_bias', 'Estimated gyro drift (Vector3Stamped, rad/s)'),
    _P('accel_bias_topic', 'nav/accel_bias', 'Estimated accelerometer bias (Vector3Stamped, m/s^2)'),
    _P('feedback_topic', 'feedback/request',
       'Tight coupling: cumulative drift request to the primary (diagnostic_msgs/DiagnosticStatus '
       'key/values: session, seq, t_apply_ns, totals; see limu_damping/nodes/feedback.py)'),
    _P('feedback_echo_topic', 'feedback/applied',
       'Tight coupling: what the primary applied (DiagnosticStatus key/values: session, seq, t_from_ns, '
       'applied totals)'),
    _P('world_frame_id', 'map', 'Local ENU frame of the pose (origin at the alignment point)'),
    _P('body_frame_id', 'limu_link', 'Body frame (FLU) of the twist'),
    _P('publish_tf', False, 'Broadcast world -> body on /tf'),
    # timing
    _P('minor_per_major', 10, 'IMU samples per attitude/velocity/position update (two-speed; 1 = per '
       'sample)', low=1, high=1000),
    _P('filter_period_s', 1.0, 'Longest filter epoch (also at every GPS stamp), s', low=0.001, high=60.0),
    _P('output_rate_hz', 10.0, 'Navigation output rate, Hz', low=0.0, low_open=True, high=1000.0),
    _P('imu_lag_s', 0.0, 'Process IMU this far behind the newest stamp so late GPS is applied in time '
       'order (node: ~0.3 s), s', low=0.0, high=10.0),
    _P('nominal_imu_rate_hz', 1000.0, 'IMU rate assumed for the very first sample, Hz', low=1.0),
    _P('max_gap_s', 0.05, 'Longer sample intervals count as IMU gaps (uncertainty widened), s',
       low=0.0, low_open=True),
    # damping
    _P('damping_mode', 'full', 'Feedback of the error estimates (runtime: from the next filter epoch)',
       choices=_MODES, read_only=False),
    _P('damping_lambda_pos', 0.5, 'Partial/adaptive initial Lambda, position (per filter period)',
       low=0.0, high=1.0),
    _P('damping_lambda_vel', 0.5, 'Partial/adaptive initial Lambda, velocity', low=0.0, high=1.0),
    _P('damping_lambda_att', 0.5, 'Partial/adaptive initial Lambda, attitude', low=0.0, high=1.0),
    _P('damping_lambda_accel_bias', 0.9, 'Partial/adaptive initial Lambda, accelerometer bias',
       low=0.0, high=1.0),
    _P('damping_lambda_gyro_bias', 0.9, 'Partial/adaptive initial Lambda, gyro drift', low=0.0, high=1.0),
    _P('damping_lambda_scale_factor', 0.9, 'Partial/adaptive initial Lambda, accelerometer and gyro '
       'scale factors (scale_factor_states)', low=0.0, high=1.0),
    _P('adaptive_lambda_min', 0.0, 'Adaptive: lower clamp of Lambda', low=0.0, high=1.0),
    _P('adaptive_lambda_max', 0.99, 'Adaptive: upper clamp of Lambda (also <= Phi_jj)', low=0.0, high=1.0),
    # S0 0.01: on a matched model Lambda is a martingale whose spread is at most sqrt(S0) = 0.1
    _P('adaptive_s0', 0.01, 'Adaptive: initial S (variance of Lambda, eq 9)', low=1e-8, high=10.0),
    # M 1e-4: a random walk of 0.01 per epoch, Lambda can follow a change within some 100 epochs
    _P('adaptive_process_noise', 1e-4, 'Adaptive: M, growth of S per epoch (eq 9)', low=0.0, high=1.0),
    _P('adaptive_mean_reversion', 0.0, 'Adaptive: pull towards the initial Lambda per epoch (0 = off)',
       low=0.0, high=1.0),
    _P('adaptive_skip_ratio', 1.0, 'Adaptive: a state is not adapted in an epoch where its previous '
       'estimate |x| is below this many sigmas of the update increment (cov eta = P- - P+)',
       low=0.0, high=10.0),
    # robust update
    _P('robust_kind', 'huber', 'Influence function of the GPS updates',
       choices=('huber', 'hampel', 'chi2', 'none')),
    _P('huber_c', 1.345, 'Huber constant', low=0.1, high=10.0),
    _P('hampel_abc', [2.0, 4.0, 8.0], 'Hampel knots a <= b < c', low=0.0, low_open=True),
    _P('chi2_gate', 9.0, 'Gate on beta^2 (chi2 kind) and outlier threshold (all kinds)', low=0.0,
       low_open=True),
    _P('max_rejections', 5, 'Consecutive outliers before P is inflated and the filter re-acquires '
       '(0 = never)', low=0),
    _P('reacquire_inflate', 100.0, 'P inflation factor on re-acquisition', low=1.0),
    _P('reacquire_rule', 'targeted', 'Re-acquisition widens: targeted = the GPS error states for a GPS '
       'position fault (GPS velocity agrees), else the navigation states; scale_all = all of P',
       choices=('targeted', 'scale_all')),
    _P('mad_window', 0, 'Running-MAD scale guard length (0 = off)', low=0),
    _P('covariance_form', 'joseph', 'Covariance representation', choices=('joseph', 'ud')),
    _P('use_gps_velocity', True, 'Use /gps/vel as well as /gps/fix'),
    _P('gps_lever_arm_b_m', [0.0, 0.0, 0.0], 'GPS antenna position in the body frame (FLU), m'),
    _P('gps_pos_gm_tau_s', 60.0, 'Correlation time of the GPS position error carried as 3 extra filter '
       'states (0 = treat the fix noise as white), s', low=0.0),
    _P('gps_pos_gm_sigma_h_m', 1.77, 'Correlated GPS position error sigma, horizontal, m', low=0.0),
    _P('gps_pos_gm_sigma_v_m', 2.83, 'Correlated GPS position error sigma, vertical, m', low=0.0),
    # online GPS noise estimate (limu_damping/core/secondary/gps_noise.py, docs/algorithms.md)
    _P('gps_noise_adaptive', True, 'Estimate the GPS position noise level and its correlated share '
       'online from the innovations (false: the reported sigma split by gps_pos_gm_sigma_*)'),
    _P('gps_noise_window', 120, 'GPS noise estimate: clean position updates in its sliding window',
       low=10, high=100000),
    _P('gps_noise_sigma_ratio_min', 0.2, 'GPS noise estimate: lower bound of the estimated over the '
       'reported sigma', low=0.01, high=1.0),
    _P('gps_noise_sigma_ratio_max', 5.0, 'GPS noise estimate: upper bound of the estimated over the '
       'reported sigma', low=1.0, high=100.0),
    _P('gps_noise_share_max', 0.9, 'GPS noise estimate: upper bound of the correlated share of the '
       'variance (with gps_pos_gm_tau_s > 0)', low=0.0, high=0.99),
    # sensor noise model of the filter
    _P('accel_vrw_ug_per_sqrt_hz', 20.0, 'Accelerometer velocity random walk, ug/sqrt(Hz)', low=0.0),
    _P('gyro_arw_deg_per_sqrt_h', 0.003, 'Gyro angle random walk, deg/sqrt(h)', low=0.0),
    _P('accel_bias_gm_sigma_ug', 10.0, 'Accelerometer bias Gauss-Markov sigma, ug', low=0.0),
    _P('accel_bias_tau_s', 600.0, 'Accelerometer bias correlation time, s', low=0.0, low_open=True),
    _P('gyro_drift_gm_sigma_deg_per_h', 0.01, 'Gyro drift Gauss-Markov sigma, deg/h', low=0.0),
    _P('gyro_drift_tau_s', 1800.0, 'Gyro drift correlation time, s', low=0.0, low_open=True),
    _P('bias_model', 'random_walk', 'Bias states: random constant + random walk (q = 2 sigma^2/tau) '
       'or first-order Gauss-Markov', choices=('random_walk', 'gauss_markov')),
    _P('scale_factor_states', True, '21-state model: also estimate the accelerometer and gyro '
       'scale-factor errors (false: 15 states)'),
    _P('accel_scale_rw_ppm_per_sqrt_h', 0.0, 'Accelerometer scale-factor random walk (0 = random '
       'constant), ppm/sqrt(h)', low=0.0),
    _P('gyro_scale_rw_ppm_per_sqrt_h', 0.0, 'Gyro scale-factor random walk (0 = random constant), '
       'ppm/sqrt(h)', low=0.0),
    # 20: ~3x the simulated misalignments, for the coherent build-up over a turn that the white
    # per-epoch model misses (1 h vehicle, 5 seeds, clean GPS: ANEES 35.6 -> 14.9)
    _P('gyro_misalignment_noise_arcsec', 20.0, 'Unmodelled gyro misalignment taken as attitude noise '
       'proportional to the body rotation in each epoch (0 = off), arcsec', low=0.0, high=3600.0),
    # initial state
    _P('alignment', 'auto', 'Initial attitude: auto (stationary alignment at a standstill, in-motion '
       'alignment from GPS velocity when moving), stationary (levelling + gyrocompassing whatever the '
       'motion), in_motion (GPS velocity only) or parameters',
       choices=('auto', 'stationary', 'in_motion', 'parameters')),
    _P('alignment_duration_s', 60.0, 'Stationary alignment length, s', low=1.0, high=3600.0),
    # in-motion alignment (limu_damping/core/secondary/motion_alignment.py)
    _P('motion_alignment_min_s', 10.0, 'In-motion alignment: shortest window (first GPS velocity to '
       'the end), s', low=2.0, high=600.0),
    _P('motion_alignment_max_s', 60.0, 'In-motion alignment: longest window; without heading by then: '
       'GPS course (if fast enough) or a new window, s', low=2.0, high=3600.0),
    # 1 deg: what a turn or a speed change gives within 10-40 s; a stationary gyrocompassing gives
    # 0.7-3.4 deg with this gyro, and the filter refines heading in the manoeuvres that follow
    _P('motion_alignment_heading_sigma_deg', 1.0, 'In-motion alignment: accept once the heading sigma '
       '(from the fit geometry, residuals and sensor-error sigmas) is at most this, deg', low=0.01,
       high=30.0),
    _P('motion_alignment_max_residual_mps', 0.5, 'In-motion alignment: a window whose IMU/GPS velocity '
       'fit leaves a larger RMS residual is inconsistent and restarts, m/s', low=0.01, high=10.0),
    _P('motion_alignment_course_min_speed_mps', 5.0, 'In-motion alignment, last resort at the longest '
       'window: heading from the GPS course above this speed (assumes body x along the direction of '
       'travel; 0 = off), m/s', low=0.0, high=100.0),
    _P('motion_alignment_max_gap_s', 0.5, 'Alignment: an IMU gap up to this long is bridged (the '
       'rates held over it) instead of restarting the windows; longer ones restart them, s',
       low=0.0, high=10.0),
    _P('motion_alignment_course_sigma_deg', 5.0, 'In-motion alignment: heading sigma of the GPS-course '
       'fallback (side-slip, mounting yaw), deg', low=0.1, high=90.0),
    # 5 s: the gap widening (core/secondary/gap_model.py, 5 deg/s of heading) has put 25 deg of
    # heading sigma on the filter by then, beyond what its linearised updates pull in reliably
    _P('realign_gap_s', 5.0, 'An IMU gap longer than this while moving (> 0.5 m/s) resets the '
       'navigation state, keeps the sensor-error estimates and re-aligns (auto, in_motion; 0 = never), s',
       low=0.0, high=3600.0),
    _P('divergence_max_speed_mps', 150.0, 'Divergence: a solution faster than this (3-D) re-aligns '
       'the navigation from scratch with an ERROR (raise it for aircraft; 0 = off), m/s', low=0.0),
    _P('divergence_max_height_m', 30000.0, 'Divergence: a height beyond +- this re-aligns (0 = off), m',
       low=0.0),
    _P('divergence_max_attitude_rate_deg_s', 120.0, 'Divergence: the solution turning faster than '
       'this over a filter epoch re-aligns (the net angle between the epoch ends, so it must stay '
       'below 180 / filter_period_s; raise it or 0 = off for agile platforms), deg/s', low=0.0),
    _P('divergence_nis_window', 20, 'Divergence: GPS position updates in the NIS window', low=3,
       high=10000),
    _P('divergence_nis_median', 400.0, 'Divergence: a median NIS of the window beyond this re-aligns '
       '(3 degrees of freedom: 2.4 when consistent; 0 = off)', low=0.0),
    _P('initial_lat_deg', 55.75, 'Initial latitude (used until GPS fixes), deg', low=-89.0, high=89.0),
    _P('initial_lon_deg', 37.62, 'Initial longitude, deg', low=-180.0, high=180.0),
    _P('initial_alt_m', 150.0, 'Initial ellipsoidal height, m', low=-1000.0, high=10000.0),
    _P('initial_roll_deg', 0.0, 'alignment = parameters: roll (REP-103 ENU/FLU, Z-Y-X: '
       'right-handed about body x forward, positive = right side down), deg', low=-180.0, high=180.0),
    _P('initial_pitch_deg', 0.0, 'alignment = parameters: pitch (REP-103 ENU/FLU, Z-Y-X: '
       'right-handed about body y left, positive = nose down), deg', low=-90.0, high=90.0),
    _P('initial_heading_deg', 0.0, 'alignment = parameters: heading of body x, clockwise from North, deg',
       low=-360.0, high=360.0),
    _P('initial_vel_enu_mps', [0.0, 0.0, 0.0], 'alignment = parameters: ENU velocity, m/s'),
    _P('initial_sigma_pos_m', 5.0, 'Initial position sigma, m', low=0.0, low_open=True),
    _P('initial_sigma_vel_mps', 0.1, 'Initial velocity sigma, m/s', low=0.0, low_open=True),
    _P('initial_sigma_tilt_deg', 0.05, 'alignment = parameters: tilt sigma, deg', low=0.0, low_open=True),
    _P('initial_sigma_heading_deg', 5.0, 'alignment = parameters: heading sigma, deg', low=0.0,
       low_open=True),
    _P('initial_sigma_accel_bias_ug', 100.0, 'Initial accelerometer bias sigma, ug', low=0.0,
       low_open=True),
    _P('initial_sigma_gyro_drift_deg_per_h', 0.5, 'Initial gyro drift sigma, deg/h', low=0.0,
       low_open=True),
    _P('initial_sigma_accel_scale_ppm', 100.0, 'Initial accelerometer scale-factor sigma '
       '(scale_factor_states), ppm', low=0.0, low_open=True),
    _P('initial_sigma_gyro_scale_ppm', 20.0, 'Initial gyro scale-factor sigma (scale_factor_states), ppm',
       low=0.0, low_open=True),
    # integrated processing
    _P('coupling', 'loose', 'loose: biases applied in the SINS only; tight: also fed back to the '
       'primary level', choices=('loose', 'tight')),
    _P('feedback_period_s', 10.0, 'Tight coupling: request period, s', low=0.1),
    _P('feedback_latency_s', 0.2, 'Tight coupling: t_apply ahead of the processed IMU stamp, s',
       low=0.0, high=10.0),
    _P('feedback_timeout_s', 2.0, 'Tight coupling: IMU data held at most this long waiting for an echo, s',
       low=0.0, low_open=True),
    _P('feedback_fusion', 'external', "Tight coupling: how the primary takes the secondary's gyro drift: "
       'external (compensated as sent, outside its drift filters) or filter (an observation of its drift '
       "filters with the secondary's sigma: one drift estimate)", choices=('external', 'filter')),
]


@dataclass(frozen=True)
class TimingConfig:
    """Rates and intervals of the processing loop."""

    minor_per_major: int             # IMU samples per attitude/velocity/position update
    filter_period_s: float           # longest filter epoch
    output_period_s: float           # navigation output grid (0: no outputs)
    imu_lag_s: float                 # IMU processed this far behind the newest stamp
    nominal_dt_s: float              # interval assumed before the first sample
    max_gap_s: float                 # longer sample intervals are IMU gaps


@dataclass(frozen=True)
class DampingConfig:
    """Closed-loop damping of the error estimates (:class:`~limu_damping.core.secondary.damping.Damping`)."""

    mode: str                        # open_loop, full, partial or adaptive
    lambdas: tuple[float, ...]       # per state group: 5, or 7 with the scale factors
    lambda_min: float
    lambda_max: float
    s0: float                        # adaptive: initial covariance of Lambda
    m_process: float                 # adaptive: process noise of Lambda per epoch
    mean_reversion: float
    skip_ratio: float                # adaptive: skip below this many sigmas of the increment (cov eta)


@dataclass(frozen=True)
class RobustUpdateConfig:
    """Robust GPS updates (:class:`~limu_damping.core.common.robust.influence.RobustScheme` and the
    re-acquisition rule)."""

    kind: str                        # huber, hampel, chi2 or none
    c: float                         # Huber constant
    hampel: tuple[float, float, float]
    chi2_gate: float
    max_rejections: int
    inflate_factor: float
    mad_window: int
    reacquire: str                   # targeted or scale_all

    def as_kwargs(self) -> dict[str, Any]:
        """The ``robust`` mapping :class:`~limu_damping.core.secondary.error_state_filter.ErrorStateFilter`
        takes."""
        return {'kind': self.kind, 'c': self.c, 'hampel': self.hampel, 'chi2_gate': self.chi2_gate,
                'max_rejections': self.max_rejections, 'inflate_factor': self.inflate_factor,
                'mad_window': self.mad_window, 'reacquire': self.reacquire}


@dataclass(frozen=True)
class GpsConfig:
    """How the GPS measurements enter the filter."""

    use_velocity: bool
    lever_arm_b_m: tuple[float, float, float]     # antenna in the body frame (FLU)
    gm_tau_s: float                  # correlated position error as 3 filter states (0: white)
    gm_sigma_enu_m: tuple[float, float, float]
    noise_adaptive: bool = True      # online level and correlated share (core/secondary/gps_noise)
    noise_window: int = 120          # clean position updates in its window
    noise_sigma_ratio: tuple[float, float] = (0.2, 5.0)   # bounds of estimated / reported sigma
    noise_share_max: float = 0.9     # upper bound of the correlated share


@dataclass(frozen=True)
class SensorNoiseConfig:
    """Continuous-time sensor noise of the filter
    (:class:`~limu_damping.core.secondary.error_model.NoiseModel`, same field names)."""

    accel_vrw: float                 # m/s/sqrt(s)
    gyro_arw: float                  # rad/sqrt(s)
    accel_bias_sigma: float          # m/s^2
    accel_bias_tau: float            # s
    gyro_bias_sigma: float           # rad/s
    gyro_bias_tau: float             # s
    bias_model: str                  # random_walk or gauss_markov
    accel_sf_rw: float               # 1/sqrt(s)
    gyro_sf_rw: float                # 1/sqrt(s)
    gyro_misalignment_sigma: float   # rad


@dataclass(frozen=True)
class InitialStateConfig:
    """The state and sigmas the navigation starts from (``alignment = parameters``: all of them; an
    aligner: the position fallback and the sensor-error sigmas)."""

    lla: tuple[float, float, float]  # rad, rad, m
    rpy_rad: tuple[float, float, float]           # roll, pitch, yaw about Up from East
    vel_n_mps: tuple[float, float, float]         # ENU
    sigma_pos_m: float
    sigma_vel_mps: float
    sigma_tilt_rad: float
    sigma_heading_rad: float
    sigma_accel_bias_mps2: float
    sigma_gyro_bias_rad_s: float
    sigma_accel_scale: float         # relative (21 states)
    sigma_gyro_scale: float


@dataclass(frozen=True)
class DivergenceConfig:
    """When the navigation has diverged (:mod:`limu_damping.core.secondary.divergence`); 0 = off."""

    max_speed_mps: float
    max_height_m: float
    max_attitude_rate_rad_s: float
    nis_window: int
    nis_median_max: float


@dataclass(frozen=True)
class AlignmentConfig:
    """Which aligner starts the navigation, its windows, and the re-alignment after a long IMU gap."""

    kind: str                        # auto, stationary, in_motion or parameters
    duration_s: float                # stationary window
    motion_min_window_s: float
    motion_max_window_s: float
    motion_heading_sigma_rad: float
    motion_max_residual_mps: float
    motion_course_min_speed_mps: float
    motion_course_sigma_rad: float
    max_bridged_gap_s: float         # IMU gaps up to this long do not restart the windows
    realign_gap_s: float             # 0: never


@dataclass(frozen=True)
class CouplingConfig:
    """Integrated processing with the primary level (:mod:`limu_damping.core.common.coupling`)."""

    mode: str                        # loose or tight
    feedback_period_s: float
    feedback_latency_s: float        # t_apply ahead of the processed IMU
    feedback_timeout_s: float        # IMU held at most this long waiting for an echo
    fusion: str = 'external'         # external or filter (the request carries the drift's sigma)


@dataclass(frozen=True)
class SecondaryConfig:
    """Everything :class:`~limu_damping.core.secondary.processor.SecondaryProcessor` runs with, in SI
    units."""

    timing: TimingConfig
    damping: DampingConfig
    robust: RobustUpdateConfig
    covariance_form: str             # joseph or ud
    gps: GpsConfig
    noise: SensorNoiseConfig
    scale_factor_states: bool        # 21 states instead of 15
    initial: InitialStateConfig
    alignment: AlignmentConfig
    divergence: DivergenceConfig
    coupling: CouplingConfig


def secondary_config(values: Mapping[str, Any] | None = None) -> SecondaryConfig:
    """The secondary configuration from parameter values (:data:`SECONDARY_SPECS` names; defaults for
    the rest), validated, in SI units.

    Raises
    ------
    ParameterError
        On an unknown name, a value out of range or a combination the ranges cannot express.
    """
    v = resolve(SECONDARY_SPECS, values)
    a, b, c = v['hampel_abc']
    if not 0.0 < a <= b < c:
        raise ParameterError(f"parameter 'hampel_abc' must satisfy 0 < a <= b < c, got {[a, b, c]!r}")
    if v['adaptive_lambda_min'] > v['adaptive_lambda_max']:
        raise ParameterError("parameter 'adaptive_lambda_min' must be <= 'adaptive_lambda_max'")
    if v['motion_alignment_min_s'] > v['motion_alignment_max_s']:
        raise ParameterError("parameter 'motion_alignment_min_s' must be <= 'motion_alignment_max_s'")
    sf = bool(v['scale_factor_states'])
    return SecondaryConfig(
        timing=TimingConfig(
            minor_per_major=int(v['minor_per_major']),
            filter_period_s=float(v['filter_period_s']),
            output_period_s=1.0 / v['output_rate_hz'],
            imu_lag_s=float(v['imu_lag_s']),
            nominal_dt_s=1.0 / v['nominal_imu_rate_hz'],
            max_gap_s=float(v['max_gap_s'])),
        damping=DampingConfig(
            mode=v['damping_mode'],
            lambdas=tuple(float(x) for x in
                          [v['damping_lambda_pos'], v['damping_lambda_vel'], v['damping_lambda_att'],
                           v['damping_lambda_accel_bias'], v['damping_lambda_gyro_bias']]
                          + ([v['damping_lambda_scale_factor']] * 2 if sf else [])),
            lambda_min=float(v['adaptive_lambda_min']),
            lambda_max=float(v['adaptive_lambda_max']),
            s0=float(v['adaptive_s0']),
            m_process=float(v['adaptive_process_noise']),
            mean_reversion=float(v['adaptive_mean_reversion']),
            skip_ratio=float(v['adaptive_skip_ratio'])),
        robust=RobustUpdateConfig(
            kind=v['robust_kind'], c=float(v['huber_c']), hampel=(float(a), float(b), float(c)),
            chi2_gate=float(v['chi2_gate']), max_rejections=int(v['max_rejections']),
            inflate_factor=float(v['reacquire_inflate']), mad_window=int(v['mad_window']),
            reacquire=v['reacquire_rule']),
        covariance_form=v['covariance_form'],
        gps=GpsConfig(
            use_velocity=bool(v['use_gps_velocity']),
            lever_arm_b_m=tuple(float(x) for x in v['gps_lever_arm_b_m']),
            gm_tau_s=float(v['gps_pos_gm_tau_s']),
            gm_sigma_enu_m=(float(v['gps_pos_gm_sigma_h_m']),) * 2 + (float(v['gps_pos_gm_sigma_v_m']),),
            noise_adaptive=bool(v['gps_noise_adaptive']), noise_window=int(v['gps_noise_window']),
            noise_sigma_ratio=(float(v['gps_noise_sigma_ratio_min']), float(v['gps_noise_sigma_ratio_max'])),
            noise_share_max=float(v['gps_noise_share_max'])),
        noise=SensorNoiseConfig(
            accel_vrw=v['accel_vrw_ug_per_sqrt_hz'] * UG,
            gyro_arw=v['gyro_arw_deg_per_sqrt_h'] * DEG_PER_SQRT_H,
            accel_bias_sigma=v['accel_bias_gm_sigma_ug'] * UG,
            accel_bias_tau=float(v['accel_bias_tau_s']),
            gyro_bias_sigma=v['gyro_drift_gm_sigma_deg_per_h'] * DEG_PER_H,
            gyro_bias_tau=float(v['gyro_drift_tau_s']),
            bias_model=v['bias_model'],
            accel_sf_rw=v['accel_scale_rw_ppm_per_sqrt_h'] * PPM / 60.0,
            gyro_sf_rw=v['gyro_scale_rw_ppm_per_sqrt_h'] * PPM / 60.0,
            gyro_misalignment_sigma=v['gyro_misalignment_noise_arcsec'] * DEG / 3600.0),
        scale_factor_states=sf,
        initial=InitialStateConfig(
            lla=(v['initial_lat_deg'] * DEG, v['initial_lon_deg'] * DEG, float(v['initial_alt_m'])),
            rpy_rad=(v['initial_roll_deg'] * DEG, v['initial_pitch_deg'] * DEG,
                     (90.0 - v['initial_heading_deg']) * DEG),
            vel_n_mps=tuple(float(x) for x in v['initial_vel_enu_mps']),
            sigma_pos_m=float(v['initial_sigma_pos_m']),
            sigma_vel_mps=float(v['initial_sigma_vel_mps']),
            sigma_tilt_rad=v['initial_sigma_tilt_deg'] * DEG,
            sigma_heading_rad=v['initial_sigma_heading_deg'] * DEG,
            sigma_accel_bias_mps2=v['initial_sigma_accel_bias_ug'] * UG,
            sigma_gyro_bias_rad_s=v['initial_sigma_gyro_drift_deg_per_h'] * DEG_PER_H,
            sigma_accel_scale=v['initial_sigma_accel_scale_ppm'] * PPM,
            sigma_gyro_scale=v['initial_sigma_gyro_scale_ppm'] * PPM),
        divergence=DivergenceConfig(
            max_speed_mps=float(v['divergence_max_speed_mps']),
            max_height_m=float(v['divergence_max_height_m']),
            max_attitude_rate_rad_s=v['divergence_max_attitude_rate_deg_s'] * DEG,
            nis_window=int(v['divergence_nis_window']),
            nis_median_max=float(v['divergence_nis_median'])),
        alignment=AlignmentConfig(
            kind=v['alignment'],
            duration_s=float(v['alignment_duration_s']),
            motion_min_window_s=float(v['motion_alignment_min_s']),
            motion_max_window_s=float(v['motion_alignment_max_s']),
            motion_heading_sigma_rad=v['motion_alignment_heading_sigma_deg'] * DEG,
            motion_max_residual_mps=float(v['motion_alignment_max_residual_mps']),
            motion_course_min_speed_mps=float(v['motion_alignment_course_min_speed_mps']),
            motion_course_sigma_rad=v['motion_alignment_course_sigma_deg'] * DEG,
            max_bridged_gap_s=float(v['motion_alignment_max_gap_s']),
            realign_gap_s=float(v['realign_gap_s'])),
        coupling=CouplingConfig(
            mode=v['coupling'],
            feedback_period_s=float(v['feedback_period_s']),
            feedback_latency_s=float(v['feedback_latency_s']),
            feedback_timeout_s=float(v['feedback_timeout_s']),
            fusion=v['feedback_fusion']),
    )
