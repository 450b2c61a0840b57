"""Parameters of the input path (:mod:`limu_damping.core.input`), shared by the primary and secondary
nodes: IMU checks and the known calibration in both (:data:`IMU_HEALTH_SPECS`), GPS checks in the
secondary (:data:`GPS_HEALTH_SPECS`). :func:`to_core` converts validated values to the core's SI dict.

The known calibration (:mod:`limu_damping.core.input.calibration`) is corrected by the node that
reads the raw stream: the primary (its output is then calibrated, so the secondary's stay zero), or
the secondary when it reads the raw stream itself."""
from __future__ import annotations

import math
from typing import Any, Mapping

from limu_damping.params.spec import ParamSpec

__all__ = ['IMU_HEALTH_SPECS', 'GPS_HEALTH_SPECS', 'to_core']

_P = ParamSpec
IMU_HEALTH_SPECS = [
    _P('input_frame_id', '', "Expected frame_id of the IMU input; '' = the first one received "
                             '(a message with another frame_id is rejected and counted)'),
    _P('max_frame_id_length', 256, 'Longer frame_id strings make a message oversized (rejected)',
       low=1, high=65536),
    _P('gyro_full_scale_deg_s', 400.0, 'Gyro range, deg/s: a rate at or beyond it is saturated '
                                       '(sample rejected)', low=0.0, low_open=True),
    _P('accel_full_scale_mps2', 196.133, 'Accelerometer range, m/s^2 (default 20 g): at or beyond it '
                                        'is saturated (sample rejected)', low=0.0, low_open=True),
    _P('stuck_window_s', 0.5, 'A gyro axis repeating the same non-zero value this long is stuck '
                              '(samples rejected while it lasts); 0 = off', low=0.0, high=60.0),
    _P('stamp_hold_s', 1.0, 'A stamp jumping further ahead (or back beyond the time-jump limit) '
                            'is held; held samples are dropped as corrupt stamps when the stream '
                            'continues the old timeline, s', low=0.0, low_open=True),
    _P('stamp_confirm_samples', 5, 'Consecutive held samples, each 0 < step <= stamp_hold_s after '
                                   'the previous, that establish a new timeline (a real gap or '
                                   'jump back); docs/reliability.md', low=1, high=10000),
    # known constant sensor errors (measured = true * (1 + scale factor) + bias), body FLU axes
    _P('gyro_bias_b_deg_per_h', [0.0, 0.0, 0.0], 'Known constant gyro bias along body x, y, z (FLU: '
       'x forward, y left, z up, REP-103; positive = the gyro reads above the true right-handed '
       'rate), subtracted from every sample, deg/h', low=-1e6, high=1e6),
    _P('gyro_scale_factor_b_ppm', [0.0, 0.0, 0.0], 'Known gyro scale-factor error per body axis x, y, '
       'z (positive = the gyro reads too large), divided out of every sample, ppm', low=-5e5,
       high=5e5),
    _P('accel_bias_b_ug', [0.0, 0.0, 0.0], 'Known constant accelerometer bias along body x, y, z '
       '(FLU, REP-103; positive = the accelerometer reads above the true specific force), '
       'subtracted from every sample, ug', low=-1e7, high=1e7),
    _P('accel_scale_factor_b_ppm', [0.0, 0.0, 0.0], 'Known accelerometer scale-factor error per body '
       'axis x, y, z (positive = reads too large), divided out of every sample, ppm', low=-5e5,
       high=5e5),
]
GPS_HEALTH_SPECS = [
    _P('gps_frame_id', '', "Expected frame_id of /gps/fix; '' = the first one received"),
    _P('gps_vel_frame_id', '', "Expected frame_id of /gps/vel (an ENU velocity); '' = any frame "
                               'but a body frame (body_frame_id, input_frame_id, base_link, '
                               'base_footprint): a velocity in another frame is rejected and counted'),
    _P('gps_max_late_s', 0.5, 'GPS messages older than the newest IMU stamp by more than imu_lag_s + '
                              'this (plus the sustained latency below) are dropped as late '
                              '(counted), s', low=0.0),
    _P('gps_max_latency_s', 1.0, 'Largest sustained GPS latency (the smallest lateness of the last '
                                 'gps_latency_messages) added to the late threshold; the messages '
                                 'are applied late by velocity extrapolation, in a 2 m/s^2 turn '
                                 '1 s costs ~1 m, s', low=0.0, high=10.0),
    _P('gps_latency_messages', 6, 'GPS messages (fixes and velocities) over which the sustained '
                                  'latency is the smallest lateness', low=1, high=1000),
    _P('gps_outage_s', 5.0, 'No valid fix for this long (IMU time) is reported as a GPS outage, s',
       low=0.0, low_open=True),
]


def to_core(v: Mapping[str, Any], nominal_dt_s: float, jump_back_s: float = 0.5) -> dict:
    """SI config of :class:`~limu_damping.core.input.health.ImuInputCheck` /
    :class:`~limu_damping.core.input.health.StampGuard` / ``GpsInputCheck`` from validated values
    (GPS keys only when present)."""
    out = {'expected_frame_id': v['input_frame_id'], 'max_frame_id_length': v['max_frame_id_length'],
           'gyro_full_scale_rad_s': math.radians(v['gyro_full_scale_deg_s']),
           'accel_full_scale_mps2': v['accel_full_scale_mps2'], 'stuck_window_s': v['stuck_window_s'],
           'nominal_dt_s': float(nominal_dt_s), 'stamp_hold_s': v['stamp_hold_s'],
           'stamp_confirm_samples': v['stamp_confirm_samples'], 'jump_back_s': float(jump_back_s)}
    if 'gyro_bias_b_deg_per_h' in v:            # the known calibration, SI
        out.update({
            'gyro_bias_b_rad_s': [math.radians(x) / 3600.0 for x in v['gyro_bias_b_deg_per_h']],
            'gyro_scale_factor_b': [x * 1e-6 for x in v['gyro_scale_factor_b_ppm']],
            'accel_bias_b_mps2': [x * 1e-6 * 9.80665 for x in v['accel_bias_b_ug']],
            'accel_scale_factor_b': [x * 1e-6 for x in v['accel_scale_factor_b_ppm']]})
    if 'gps_outage_s' in v:
        out.update({'gps_expected_frame_id': v['gps_frame_id'], 'gps_outage_s': v['gps_outage_s'],
                    'gps_max_late_s': v['gps_max_late_s'],
                    'gps_max_latency_s': v['gps_max_latency_s'],
                    'gps_latency_messages': v['gps_latency_messages'],
                    'gps_vel_expected_frame_id': v['gps_vel_frame_id'],
                    'gps_vel_body_frame_ids': tuple(f for f in (
                        v.get('body_frame_id', ''), v['input_frame_id'], 'base_link',
                        'base_footprint') if f),
                    'imu_lag_s': float(v.get('imu_lag_s', 0.0))})
    return out


def default_values(gps: bool = False) -> dict:
    """Defaults of the tables (for the offline runner)."""
    specs = IMU_HEALTH_SPECS + (GPS_HEALTH_SPECS if gps else [])
    return {s.name: s.default for s in specs}
