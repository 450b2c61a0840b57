"""Parameters of the primary-processing node and core
(:class:`limu_damping.core.primary.processor.PrimaryProcessor`).

Units are in the parameter names (``*_deg_per_h``, ``*_arcsec``, ...). :func:`primary_config` validates
values against :data:`PRIMARY_SPECS` and converts them into the frozen :class:`PrimaryConfig` in SI
units, the only form the core takes; the topic, QoS, diagnostics and feedback parameters concern the
node and stay out of it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from .spec import ParameterError, ParamSpec, resolve

#: the rate a bare core object starts from while ``imu_rate_hz`` is 0 (auto) and no stamp was
#: measured yet (the node and ``process`` measure it first: core/common/imu_rate.py)
PROVISIONAL_RATE_HZ = 1000.0

__all__ = ['PRIMARY_SPECS', 'PrimaryConfig', 'SmoothingConfig', 'StreamConfig', 'RobustConfig',
           'DriftFilterConfig', 'AttitudeConfig', 'StationarityConfig', 'primary_config']

DEG = math.pi / 180.0
ARCSEC = DEG / 3600.0
DEG_PER_H = DEG / 3600.0
DEG_PER_SQRT_H = DEG / 60.0

PRIMARY_SPECS = [
    # --- smoothing ------------------------------------------------------------------------------
    ParamSpec('window_length', 257, 'Gram smoothing window N (samples); noise gain ~(m+1)^2/N', 3, 4001),
    ParamSpec('degree_min', 1, 'lowest polynomial degree the adaptation may choose', 0, 4),
    ParamSpec('degree_max', 3, 'highest polynomial degree (<= 4: int64 moments)', 0, 4),
    ParamSpec('degree_block_samples', 32, 'samples per degree decision', 1, 100000),
    ParamSpec('degree_memory_blocks', 8.0, 'time constant (blocks) of the weighted prediction MSE', 0.5, 1e6),
    ParamSpec('slow_pulses_per_window', 0, 'a window spanning fewer net pulses than this (a slow '
              'staircase: the pulse interval near or above the window) outputs the moving average '
              '(degree 0, no ringing) until it spans twice as many; 0 = off (the default: on a vehicle the '
              'level axes lag and keep more drift, docs/measurements.md; 4 for a slow plain counter)',
              0, 10**9),
    ParamSpec('spike_threshold_mad', 8.0, 'discordance threshold in MAD-sigmas of the one-step residual',
              1.0, 1e3),
    ParamSpec('spike_floor_pulses', 3.0, 'threshold floor in angle quanta (quantization is not a spike)',
              0.5, 1e9),
    ParamSpec('spike_max_run', 3, 'at most this many consecutive discordant samples are replaced', 0, 1000),
    ParamSpec('mad_block_samples', 4096, 'samples per MAD scale estimate (multiple of degree_block_samples)',
              1, 10**7),
    ParamSpec('angle_quantum_arcsec', 3.3, 'integer angle unit of the smoother: the RLG pulse weight '
              '(or an integer fraction of it); finer input is split into counts + a passed-through remainder',
              1e-9, 1e4, low_open=True),
    ParamSpec('smoothing_bypass', False, 'output raw increments (drift compensation still applied): use '
              'under vibration/coning where smoothing would cost accuracy', read_only=False),
    # --- input checks -----------------------------------------------------------------------------
    ParamSpec('imu_rate_hz', 0.0, 'IMU rate (the first interval after a reset, the gap threshold); '
              '0 = auto: 1 / the median interval of the first stamps (reported); a rate that '
              'disagrees with that median by more than 10 % is an error at start', 0.0, 1e5),
    ParamSpec('gap_factor', 5.0, 'an interval longer than gap_factor / imu_rate_hz is a gap: resynchronise',
              1.5, 1e6),
    ParamSpec('time_jump_back_s', 0.5, 'a stamp this far behind the last one is a time jump (looped bag): '
              'reset; smaller steps back are rejected as out of order', 0.0, 1e6, low_open=True),
    # --- drift filter -----------------------------------------------------------------------------
    ParamSpec('epoch_s', 2.0, 'drift-filter epoch T_s (s)', 0.01, 3600.0),
    ParamSpec('invariant_until_s', 0.0, 'use the Earth-rate invariant only during the first S seconds '
              '(calibration window), then hold the estimate; 0 = wherever the base is stationary',
              0.0, 1e9),
    ParamSpec('K_omega', 1.0, 'damping coefficient: 0 open loop, 1 full compensation (runtime: from the '
              'next epoch; the compensation applied so far is kept)', 0.0, 1.0, read_only=False),
    ParamSpec('drift_model', 'random_constant', 'random_constant (+ random walk 2 sigma^2/tau) or '
              'gauss_markov (phi = exp(-T/tau))', choices=('random_constant', 'gauss_markov')),
    ParamSpec('drift_gm_sigma_deg_per_h', 0.01, 'Gauss-Markov drift sigma', 0.0, 100.0),
    ParamSpec('drift_gm_tau_s', 1800.0, 'Gauss-Markov correlation time', 1.0, 1e8),
    ParamSpec('drift_noise_adaptive', False, 'identify the drift process noise online: a bank of '
              'filters over drift_gm_sigma x 10^(k/2) within the ratio, weighted by their innovation '
              'likelihood'),
    ParamSpec('drift_noise_sigma_ratio', 10.0, 'drift noise identification: bound of the candidate '
              'sigma over drift_gm_sigma_deg_per_h (both ways; 1 = only the configured one)', 1.0, 1000.0),
    ParamSpec('drift_noise_window_epochs', 900.0, 'drift noise identification: forgetting time of the '
              "candidates' likelihoods, epochs", 1.0, 1e7),
    ParamSpec('arw_deg_per_sqrt_h', 0.003, 'angle random walk N', 0.0, 100.0),
    ParamSpec('drift_initial_sigma_deg_per_h', 1.0, 'prior sigma of the drift', 0.0, 1e4, low_open=True),
    ParamSpec('angle_noise_floor_arcsec', 0.01, 'floor of the smoothed-angle error sigma (R)', 0.0, 1e3),
    ParamSpec('robust_kind', 'huber', 'robust update', choices=('huber', 'hampel', 'chi2', 'none')),
    ParamSpec('robust_c', 1.345, 'Huber constant', 0.1, 10.0),
    ParamSpec('robust_chi2_gate', 9.0, 'chi-square gate / outlier threshold on beta^2', 1.0, 1e4),
    ParamSpec('robust_max_rejections', 5, 'consecutive outliers before P is inflated (re-acquisition)', 0,
              10000),
    ParamSpec('robust_mad_window', 31, 'running-MAD scale guard length on beta (0 off); acts when the '
              'MAD sigma of beta exceeds 1.5', 0, 10000),
    ParamSpec('covariance_form', 'joseph', 'covariance form of the drift filter', choices=('joseph', 'ud')),
    # --- attitude for the Earth-rate projection ----------------------------------------------------
    ParamSpec('attitude_source', 'parameters', 'parameters (known bench orientation) or self_alignment '
              '(levelling + gyrocompassing; horizontal drifts are then absorbed into heading)',
              choices=('parameters', 'self_alignment')),
    ParamSpec('bench_heading_deg', 0.0, 'bench heading, clockwise from North', -360.0, 360.0),
    ParamSpec('bench_roll_deg', 0.0, 'bench roll (REP-103 ENU/FLU, Z-Y-X: right-handed about '
              'body x forward, positive = right side down)', -180.0, 180.0),
    ParamSpec('bench_pitch_deg', 0.0, 'bench pitch (REP-103 ENU/FLU, Z-Y-X: right-handed about '
              'body y left, positive = nose down)', -90.0, 90.0),
    ParamSpec('latitude_deg', 55.75, 'site latitude', -90.0, 90.0),
    ParamSpec('alignment_s', 60.0, 'stationary time averaged by the self-alignment', 1.0, 1e5),
    ParamSpec('attitude_carry', True, 'carry the attitude from stop to stop by the corrected increments, '
              're-levelled at each stop (false: the bench or self-aligned attitude throughout)'),
    ParamSpec('bench_heading_sigma_deg', 0.01, 'sigma of the bench heading (the invariant of a '
              'horizontal axis carries Omega_N times it: 0.01 deg -> 0.0015 deg/h at 55.75 N)', 0.0, 180.0),
    ParamSpec('bench_tilt_sigma_deg', 0.01, 'sigma of the bench roll and pitch', 0.0, 90.0),
    ParamSpec('level_sigma_mps2', 5e-4, 'levelling error from the accelerometer bias (tilt sigma = '
              'this / g)', 0.0, 10.0, low_open=True),
    ParamSpec('attitude_unmodelled_rate_deg_per_h', 1.0, 'attitude error rate of the carried attitude '
              'while moving besides the drift (transport rate ~ v / R, coning)', 0.0, 1e4),
    ParamSpec('attitude_fix_max_age_s', 1.0, 'an attitude fix older than this at an epoch close is '
              'stale (rejected)', 0.0, 1e6, low_open=True),
    ParamSpec('attitude_fix_gate_sigma', 3.0, 'reject an attitude fix whose tilt disagrees with the '
              'levelling of a stop by more than this many sigma', 0.5, 1e3),
    ParamSpec('invariant_max_sigma_deg_per_h', 1.0, 'hold (no update) an axis whose invariant is '
              'uncertain beyond this from the attitude (the projected attitude sigma)', 0.0, 1e6,
              low_open=True),
    # --- stationarity detection ------------------------------------------------------------------
    ParamSpec('stationary_max_rate_deg_per_s', 0.01, 'epoch-mean |gyro rate| below this (Earth rate is '
              '0.004 deg/s)', 0.0, 1e3, low_open=True),
    ParamSpec('stationary_max_accel_std_mps2', 0.05, 'std of the specific force over the epoch', 0.0, 100.0,
              low_open=True),
    ParamSpec('stationary_max_gravity_dev_mps2', 0.05, '| |f_mean| - g | over the epoch', 0.0, 100.0,
              low_open=True),
    ParamSpec('stationary_bin_samples', 100, 'samples per bin of the spread tests', 2, 10**7),
    ParamSpec('stationary_max_gyro_spread_deg_per_s', 0.01, 'std of the bin-mean gyro rates over the '
              'epoch (quantization and ARW give ~0.004 deg/s raw at 0.1 s bins, less smoothed)', 0.0, 1e3,
              low_open=True),
    ParamSpec('stationary_max_accel_spread_mps2', 0.005, 'std of the bin-mean specific force over the '
              'epoch (VRW 20 ug/sqrt(Hz) gives ~6e-4 at 0.1 s bins)', 0.0, 100.0, low_open=True),
    ParamSpec('stationary_max_speed_mps', 0.05, "the secondary's speed below this (loop closed)", 0.0, 1e3,
              low_open=True),
    # --- node --------------------------------------------------------------------------------------
    ParamSpec('input_topic', 'imu/raw', 'raw IMU (Imu, increments as rates)'),
    ParamSpec('output_topic', 'imu/corrected', 'corrected IMU'),
    ParamSpec('drift_topic', 'drift', 'total drift estimate (Vector3Stamped, rad/s) each epoch'),
    ParamSpec('qos_depth', 10000, 'queue depth of the IMU subscription and publication (10 s at 1 kHz: '
              'an overrun KEEP_LAST history loses and reorders samples)', 1, 1000000),
    ParamSpec('diagnostics_period_s', 1.0, 'period of /diagnostics', 0.05, 3600.0),
    # --- tight coupling with the secondary level (limu_damping/nodes/feedback.py) -------------------
    ParamSpec('feedback_enabled', False, "apply the secondary level's cumulative drift requests at the "
              'sensor level and echo what is applied (secondary coupling = tight)'),
    ParamSpec('feedback_request_topic', 'feedback/request',
              'requests from the secondary (DiagnosticStatus: session, seq, t_apply_ns, totals)'),
    ParamSpec('feedback_echo_topic', 'feedback/applied',
              'echo of the applied totals (DiagnosticStatus: session, seq, t_from_ns, totals, prev.*)'),
    ParamSpec('attitude_from_secondary', False, "take the secondary level's attitude (its odometry, "
              'with the rotation covariance) and latitude (its fix) as attitude fixes for the Earth-rate '
              'invariant and its speed for the stationarity test (the loop closed; a stale, NaN or '
              'levelling-inconsistent fix is rejected and the next source used)'),
    ParamSpec('nav_odometry_topic', 'nav/odometry', "the secondary's odometry (attitude fixes)"),
    ParamSpec('nav_fix_topic', 'nav/fix', "the secondary's position fix (latitude)"),
]


@dataclass(frozen=True)
class SmoothingConfig:
    """Adaptive Gram smoothing of each channel's accumulated angle (docs/algorithms.md, Gram smoothing)."""

    window_length: int               # N, samples
    degree_min: int
    degree_max: int                  # <= 4: the int64 moments cannot overflow
    degree_block_samples: int        # samples per degree decision
    degree_memory_blocks: float      # time constant of the weighted prediction MSE, in blocks
    slow_pulses_per_window: int      # fewer net pulses over the window: output degree 0
    spike_threshold_mad: float       # discordance threshold, MAD-sigmas of the one-step residual
    spike_floor_pulses: float        # threshold floor, angle quanta
    spike_max_run: int               # consecutive discordant samples replaced at most
    mad_block_samples: int           # samples per MAD scale estimate (a multiple of degree_block_samples)
    angle_quantum_rad: float         # integer angle unit of the smoother
    bypass: bool                     # output the raw increments (compensation still applied)


@dataclass(frozen=True)
class StreamConfig:
    """Timing of the input stream: what is a gap, what is a time jump."""

    imu_rate_hz: float               # nominal rate (the first interval after a reset)
    gap_factor: float                # an interval beyond gap_factor / imu_rate_hz is a gap
    time_jump_back_s: float          # a stamp this far behind the last one is a reset


@dataclass(frozen=True)
class RobustConfig:
    """Robust update of the drift filters (docs/algorithms.md, Robust sequential update)."""

    kind: str                        # influence function: huber, hampel, chi2 or none
    huber_c: float
    chi2_gate: float                 # gate / outlier threshold on beta^2
    max_rejections: int              # consecutive outliers before the re-acquisition
    mad_window: int                  # running-MAD scale guard length (0: off)


@dataclass(frozen=True)
class DriftFilterConfig:
    """Per-axis drift filters and the damping (docs/algorithms.md, Drift filter)."""

    epoch_s: float
    invariant_until_s: float         # > 0: use the Earth-rate invariant only up to this time
    K_omega: float                   # damping coefficient in [0, 1]
    gauss_markov: bool               # False: random constant + random walk
    gm_sigma_rad_s: float
    gm_tau_s: float
    arw_rad_sqrt_s: float
    initial_sigma_rad_s: float
    angle_noise_floor_rad: float     # floor of the smoothed-angle error sigma
    invariant_max_sigma_rad_s: float  # hold an axis whose invariant is less certain than this
    covariance_form: str             # joseph or ud
    robust: RobustConfig
    noise_adaptive: bool = False     # identify the drift process noise (core/primary/drift_noise)
    noise_sigma_ratio: float = 10.0  # its candidates: sigma within [1/ratio, ratio] x configured
    noise_window_epochs: float = 900.0   # forgetting time of the candidates' likelihoods


@dataclass(frozen=True)
class AttitudeConfig:
    """Where the attitude of the Earth-rate projection comes from (docs/algorithms.md, Stationarity and
    the Earth-rate invariant)."""

    source: str                      # parameters (known bench) or self_alignment
    bench_heading_rad: float         # clockwise from North
    bench_roll_rad: float
    bench_pitch_rad: float
    alignment_s: float               # stationary time averaged by the self-alignment
    carry: bool                      # carry the attitude between stops, re-level at each stop
    bench_heading_sigma_rad: float
    bench_tilt_sigma_rad: float
    level_sigma_mps2: float          # levelling error (accelerometer bias)
    unmodelled_rate_rad_s: float     # carried attitude error rate while moving besides the drift
    fix_max_age_s: float             # an older attitude fix is stale
    fix_gate_sigma: float            # levelling consistency gate of an attitude fix


@dataclass(frozen=True)
class StationarityConfig:
    """Per-epoch stationarity test."""

    max_rate_rad_s: float            # epoch-mean |gyro rate|
    max_accel_std_mps2: float        # std of the specific force
    max_gravity_dev_mps2: float      # | |f_mean| - g |
    bin_samples: int                 # samples per bin of the spread tests
    max_gyro_spread_rad_s: float     # std of the bin-mean gyro rates
    max_accel_spread_mps2: float     # std of the bin-mean specific force
    max_speed_mps: float             # the secondary's speed (loop closed)


@dataclass(frozen=True)
class PrimaryConfig:
    """Everything :class:`~limu_damping.core.primary.processor.PrimaryProcessor` runs with, in SI units."""

    latitude_rad: float
    smoothing: SmoothingConfig
    stream: StreamConfig
    drift: DriftFilterConfig
    attitude: AttitudeConfig
    stationarity: StationarityConfig


def primary_config(values: Mapping[str, Any] | None = None) -> PrimaryConfig:
    """The primary configuration from parameter values (:data:`PRIMARY_SPECS` names; defaults for the
    rest), validated, in SI units.

    Raises
    ------
    ParameterError
        On an unknown name, a value out of range or a combination the ranges cannot express.
    """
    v = resolve(PRIMARY_SPECS, values)
    if v['degree_min'] > v['degree_max']:
        raise ParameterError("parameter 'degree_min' must not exceed 'degree_max'")
    if v['window_length'] <= v['degree_max']:
        raise ParameterError("parameter 'window_length' must exceed 'degree_max'")
    if v['mad_block_samples'] % v['degree_block_samples']:
        raise ParameterError("parameter 'mad_block_samples' must be a multiple of 'degree_block_samples'")
    return PrimaryConfig(
        latitude_rad=v['latitude_deg'] * DEG,
        smoothing=SmoothingConfig(
            window_length=int(v['window_length']),
            degree_min=int(v['degree_min']),
            degree_max=int(v['degree_max']),
            degree_block_samples=int(v['degree_block_samples']),
            degree_memory_blocks=float(v['degree_memory_blocks']),
            slow_pulses_per_window=int(v['slow_pulses_per_window']),
            spike_threshold_mad=float(v['spike_threshold_mad']),
            spike_floor_pulses=float(v['spike_floor_pulses']),
            spike_max_run=int(v['spike_max_run']),
            mad_block_samples=int(v['mad_block_samples']),
            angle_quantum_rad=v['angle_quantum_arcsec'] * ARCSEC,
            bypass=bool(v['smoothing_bypass'])),
        stream=StreamConfig(
            imu_rate_hz=float(v['imu_rate_hz']) or PROVISIONAL_RATE_HZ,   # 0: not measured yet
            gap_factor=float(v['gap_factor']),
            time_jump_back_s=float(v['time_jump_back_s'])),
        drift=DriftFilterConfig(
            epoch_s=float(v['epoch_s']),
            invariant_until_s=float(v['invariant_until_s']),
            K_omega=float(v['K_omega']),
            gauss_markov=v['drift_model'] == 'gauss_markov',
            gm_sigma_rad_s=v['drift_gm_sigma_deg_per_h'] * DEG_PER_H,
            gm_tau_s=float(v['drift_gm_tau_s']),
            arw_rad_sqrt_s=v['arw_deg_per_sqrt_h'] * DEG_PER_SQRT_H,
            initial_sigma_rad_s=v['drift_initial_sigma_deg_per_h'] * DEG_PER_H,
            angle_noise_floor_rad=v['angle_noise_floor_arcsec'] * ARCSEC,
            invariant_max_sigma_rad_s=v['invariant_max_sigma_deg_per_h'] * DEG_PER_H,
            covariance_form=v['covariance_form'],
            robust=RobustConfig(
                kind=v['robust_kind'],
                huber_c=float(v['robust_c']),
                chi2_gate=float(v['robust_chi2_gate']),
                max_rejections=int(v['robust_max_rejections']),
                mad_window=int(v['robust_mad_window'])),
            noise_adaptive=bool(v['drift_noise_adaptive']),
            noise_sigma_ratio=float(v['drift_noise_sigma_ratio']),
            noise_window_epochs=float(v['drift_noise_window_epochs'])),
        attitude=AttitudeConfig(
            source=v['attitude_source'],
            bench_heading_rad=v['bench_heading_deg'] * DEG,
            bench_roll_rad=v['bench_roll_deg'] * DEG,
            bench_pitch_rad=v['bench_pitch_deg'] * DEG,
            alignment_s=float(v['alignment_s']),
            carry=bool(v['attitude_carry']),
            bench_heading_sigma_rad=v['bench_heading_sigma_deg'] * DEG,
            bench_tilt_sigma_rad=v['bench_tilt_sigma_deg'] * DEG,
            level_sigma_mps2=float(v['level_sigma_mps2']),
            unmodelled_rate_rad_s=v['attitude_unmodelled_rate_deg_per_h'] * DEG_PER_H,
            fix_max_age_s=float(v['attitude_fix_max_age_s']),
            fix_gate_sigma=float(v['attitude_fix_gate_sigma'])),
        stationarity=StationarityConfig(
            max_rate_rad_s=v['stationary_max_rate_deg_per_s'] * DEG,
            max_accel_std_mps2=float(v['stationary_max_accel_std_mps2']),
            max_gravity_dev_mps2=float(v['stationary_max_gravity_dev_mps2']),
            bin_samples=int(v['stationary_bin_samples']),
            max_gyro_spread_rad_s=v['stationary_max_gyro_spread_deg_per_s'] * DEG,
            max_accel_spread_mps2=float(v['stationary_max_accel_spread_mps2']),
            max_speed_mps=float(v['stationary_max_speed_mps'])),
    )
