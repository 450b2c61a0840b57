"""Parameters of the primary-processing node and core
(:class:`limu_damping.core.primary.processor.PrimaryProcessor`).

Units are in the names (``*_deg_per_h``, ``*_arcsec``, ...); :func:`to_core` converts to the SI dict the
core consumes.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

from .spec import ParameterError, ParamSpec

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
    ParamSpec('imu_rate_hz', 1000.0, 'nominal IMU rate (first interval after a reset)', 1.0, 1e5),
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
    ParamSpec('bench_roll_deg', 0.0, 'bench roll', -180.0, 180.0),
    ParamSpec('bench_pitch_deg', 0.0, 'bench pitch', -90.0, 90.0),
    ParamSpec('latitude_deg', 55.75, 'site latitude', -90.0, 90.0),
    ParamSpec('alignment_s', 60.0, 'stationary time averaged by the self-alignment', 1.0, 1e5),
    # --- stationarity detection ------------------------------------------------------------------
    ParamSpec('stationary_max_rate_deg_per_s', 0.05, 'epoch-mean |gyro rate| below this (Earth rate is '
              '0.004 deg/s)', 0.0, 1e3, low_open=True),
    ParamSpec('stationary_max_accel_std_mps2', 0.05, 'std of the specific force over the epoch', 0.0, 100.0,
              low_open=True),
    ParamSpec('stationary_max_gravity_dev_mps2', 0.1, '| |f_mean| - g | over the epoch', 0.0, 100.0,
              low_open=True),
    # --- node --------------------------------------------------------------------------------------
    ParamSpec('input_topic', '/limu/imu/raw', 'raw IMU (Imu, increments as rates)'),
    ParamSpec('output_topic', '/limu/imu/corrected', 'corrected IMU'),
    ParamSpec('drift_topic', '/limu/drift', 'total drift estimate (Vector3Stamped, rad/s) each epoch'),
    ParamSpec('qos_depth', 10000, 'queue depth of the IMU subscription and publication (10 s at 1 kHz: '
              'an overrun KEEP_LAST history loses and reorders samples)', 1, 1000000),
    ParamSpec('diagnostics_period_s', 1.0, 'period of /diagnostics', 0.05, 3600.0),
    # --- tight coupling with the secondary level (issue 4; limu_damping/nodes/feedback.py) ----------
    ParamSpec('feedback_enabled', False, "apply the secondary level's cumulative drift requests at the "
              'sensor level and echo what is applied (secondary coupling = tight)'),
    ParamSpec('feedback_request_topic', '/limu/feedback/request',
              'requests from the secondary (DiagnosticStatus: session, seq, t_apply_ns, totals)'),
    ParamSpec('feedback_echo_topic', '/limu/feedback/applied',
              'echo of the applied totals (DiagnosticStatus: session, seq, t_from_ns, totals, prev.*)'),
]


def to_core(values: Mapping[str, Any]) -> dict:
    """SI config dict for :class:`~limu_damping.core.primary.processor.PrimaryProcessor` from
    resolved values."""
    v = dict(values)
    if v['degree_min'] > v['degree_max']:
        raise ParameterError("parameter 'degree_min' must not exceed 'degree_max'")
    if v['window_length'] <= v['degree_max']:
        raise ParameterError("parameter 'window_length' must exceed 'degree_max'")
    if v['mad_block_samples'] % v['degree_block_samples']:
        raise ParameterError("parameter 'mad_block_samples' must be a multiple of 'degree_block_samples'")
    return {
        'window_length': int(v['window_length']),
        'degree_min': int(v['degree_min']),
        'degree_max': int(v['degree_max']),
        'degree_block': int(v['degree_block_samples']),
        'degree_memory_blocks': float(v['degree_memory_blocks']),
        'spike_k': float(v['spike_threshold_mad']),
        'spike_floor': float(v['spike_floor_pulses']),
        'spike_max_run': int(v['spike_max_run']),
        'mad_block': int(v['mad_block_samples']),
        'angle_quantum': v['angle_quantum_arcsec'] * ARCSEC,
        'smoothing_bypass': bool(v['smoothing_bypass']),
        'imu_rate_hz': float(v['imu_rate_hz']),
        'gap_factor': float(v['gap_factor']),
        'time_jump_back_s': float(v['time_jump_back_s']),
        'epoch_s': float(v['epoch_s']),
        'K_omega': float(v['K_omega']),
        'invariant_until_s': float(v['invariant_until_s']),
        'gauss_markov': v['drift_model'] == 'gauss_markov',
        'gm_sigma': v['drift_gm_sigma_deg_per_h'] * DEG_PER_H,
        'gm_tau': float(v['drift_gm_tau_s']),
        'arw': v['arw_deg_per_sqrt_h'] * DEG_PER_SQRT_H,
        'initial_sigma': v['drift_initial_sigma_deg_per_h'] * DEG_PER_H,
        'angle_noise_floor': v['angle_noise_floor_arcsec'] * ARCSEC,
        'robust_kind': v['robust_kind'],
        'robust_c': float(v['robust_c']),
        'robust_chi2_gate': float(v['robust_chi2_gate']),
        'robust_max_rejections': int(v['robust_max_rejections']),
        'robust_mad_window': int(v['robust_mad_window']),
        'cov_form': v['covariance_form'],
        'attitude_source': v['attitude_source'],
        'heading': v['bench_heading_deg'] * DEG,
        'roll': v['bench_roll_deg'] * DEG,
        'pitch': v['bench_pitch_deg'] * DEG,
        'latitude': v['latitude_deg'] * DEG,
        'alignment_s': float(v['alignment_s']),
        'stat_max_rate': v['stationary_max_rate_deg_per_s'] * DEG,
        'stat_max_accel_std': float(v['stationary_max_accel_std_mps2']),
        'stat_max_gravity_dev': float(v['stationary_max_gravity_dev_mps2']),
    }


def default_core_config(**overrides) -> dict:
    """Core config from the defaults updated by ``overrides`` (parameter names), for tests and tools."""
    from .spec import resolve
    return to_core(resolve(PRIMARY_SPECS, overrides))
