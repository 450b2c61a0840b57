"""The uncertainty the filter adds for IMU samples that never arrived (one model for every gap).

The algorithm: docs/algorithms.md, IMU gaps in the secondary.

A gap sample's interval ``dt`` is the whole gap (the stream rule of
:mod:`limu_damping.core.common.imu_stream`), so the SINS bridged it with the held increments. Two
terms are added to the filter covariance for each segment that contains gaps, in this order:

* sensor noise over the lost time ``L`` (summed over the segment's gaps): attitude
  ``(1 deg/h * L)^2``, velocity ``(0.01 m/s^2 * L)^2``;
* the vehicle's unseen motion over each gap ``l``: attitude ``(sigma_rate * l)^2`` (tilt and heading
  rates :data:`GAP_SIGMA_TILT_RATE`, :data:`GAP_SIGMA_HEADING_RATE`), velocity
  ``(sigma_a * l)^2`` and position ``(sigma_a * l^2 / 2)^2`` (:data:`GAP_SIGMA_ACCEL`), so that the GPS
  after the gap is weighed against a realistic error instead of being rejected as an outlier.

Correlations are left untouched. The same model serves the node and the offline tool, which both
feed the gaps through :class:`~limu_damping.core.secondary.processor.SecondaryProcessor`.
"""
from __future__ import annotations

import math

import numpy as np

from limu_damping.core.secondary.error_model import ATT, POS, VEL

__all__ = ['GAP_SIGMA_HEADING_RATE', 'GAP_SIGMA_TILT_RATE', 'GAP_SIGMA_ACCEL', 'GAP_GYRO_RATE_NOISE',
           'GAP_ACCEL_NOISE', 'widen_for_gaps', 'widen_for_unseen_motion']

#: unmodelled motion over an IMU gap (one sigma per second of gap): rate change (rad/s) for the
#: heading and the tilt, acceleration change (m/s^2); in the fault suite's vehicle run a 1 s / 3 s gap
#: in motion gave 18.9 m / 46.7 m and ~55 s to recover without it
GAP_SIGMA_HEADING_RATE = math.radians(5.0)
GAP_SIGMA_TILT_RATE = math.radians(0.5)
GAP_SIGMA_ACCEL = 1.0
#: sensor noise over the lost time: attitude rate (rad/s), acceleration (m/s^2)
GAP_GYRO_RATE_NOISE = np.radians(1.0) / 3600.0
GAP_ACCEL_NOISE = 0.01


def widen_for_gaps(kf, gaps_s) -> None:
    """Both terms (module docstring) for the gaps ``gaps_s`` (s, one per gap) of one segment, on the
    filter ``kf`` (an :class:`~limu_damping.core.secondary.error_state_filter.ErrorStateFilter`)."""
    gaps_s = np.asarray(gaps_s, float)
    lost = float(gaps_s.sum())
    P = kf.P
    P[ATT, ATT] += np.eye(3) * (GAP_GYRO_RATE_NOISE * lost) ** 2
    P[VEL, VEL] += np.eye(3) * (GAP_ACCEL_NOISE * lost) ** 2
    kf.cov.P = P
    for gap_s in gaps_s.tolist():
        widen_for_unseen_motion(kf, gap_s)


def widen_for_unseen_motion(kf, lost_s: float) -> bool:
    """The unseen-motion term for one gap of ``lost_s`` seconds; False (nothing added) without a
    running filter (``kf`` None) or for a non-positive gap."""
    if kf is None or lost_s <= 0.0:
        return False
    P = np.array(kf.cov.P)
    ia, iv, ip = (np.arange(s.start, s.stop) for s in (ATT, VEL, POS))
    P[ia, ia] += (np.array([GAP_SIGMA_TILT_RATE, GAP_SIGMA_TILT_RATE, GAP_SIGMA_HEADING_RATE]) ** 2
                  * lost_s ** 2)
    P[iv, iv] += (GAP_SIGMA_ACCEL * lost_s) ** 2
    P[ip, ip] += (0.5 * GAP_SIGMA_ACCEL * lost_s ** 2) ** 2
    kf.cov.P = P
    return True
