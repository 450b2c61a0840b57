"""Stationarity of the base over one epoch (docs/algorithms.md, Stationarity and the Earth-rate invariant).

A car cruising straight rotates little, so a small net rotation is not enough. Stationary when all of:

* the epoch-mean gyro rate is small (the Earth rate is 0.004 deg/s);
* the mean specific force has gravity's magnitude and the per-sample specific force hardly varies;
* the spread of the short-bin rates (:mod:`limu_damping.core.primary.motion`: bins of
  ``bin_samples``) stays at the sensor's level: the gyro bin rates against the quantization and
  angle random walk (a rocking or turning body shows far more), the specific-force bin means against
  the velocity random walk (tilting and accelerating show more);
* with the loop closed, the secondary's speed (a fix at most ``fix_max_age_s`` old) is below
  ``max_speed_mps``.
"""
from __future__ import annotations

import math

from limu_damping.core.common import earth
from limu_damping.core.primary import motion as mo
from limu_damping.core.primary.epoch_sums import EpochSums
from limu_damping.params.primary import StationarityConfig

__all__ = ['StationarityTest', 'REASONS']

#: why an epoch was not stationary (the first failing test is counted)
REASONS = ('rate', 'accel_std', 'gravity', 'gyro_spread', 'accel_spread', 'speed')


class StationarityTest:
    """The per-epoch stationarity decision at a site of latitude ``latitude_rad``."""

    def __init__(self, stationarity: StationarityConfig, latitude_rad: float):
        self.config = stationarity
        self.g = float(earth.gravity_magnitude(latitude_rad, 0.0))
        self.counts = dict.fromkeys(REASONS, 0)
        self.last_spread = (float('nan'), float('nan'))

    def __call__(self, sums: EpochSums, motion_state: list | None = None,
                 speed_mps: float = float('nan')) -> bool:
        """Whether the epoch of ``sums`` was stationary (``motion_state``: the bins of the epoch;
        ``speed_mps``: the secondary's speed, nan when not known)."""
        reason = self._failing(sums, motion_state, speed_mps)
        if reason is not None:
            self.counts[reason] += 1
        return reason is None

    def _failing(self, sums, s, speed_mps):
        c = self.config
        T, n = sums.duration_s, sums.n_samples
        d0, d1, d2 = sums.dtheta_rad
        v0, v1, v2 = sums.dv_mps
        if not math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) / T < c.max_rate_rad_s:
            return 'rate'
        dt_mean = T / n
        mean_sq = (v0 / n) ** 2 + (v1 / n) ** 2 + (v2 / n) ** 2
        var = (sums.dv2_m2ps2 / n - mean_sq) / dt_mean ** 2
        if not math.sqrt(max(var, 0.0)) < c.max_accel_std_mps2:
            return 'accel_std'
        f_mean = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2) / T
        if not abs(f_mean - self.g) < c.max_gravity_dev_mps2:
            return 'gravity'
        if s is not None and s[mo.BINS] >= 2.0:
            nb = s[mo.BINS]
            Tb = dt_mean * c.bin_samples
            g_sp = f_sp = 0.0
            for a in range(3):
                m = s[mo.TH_SUM + a] / nb
                g_sp = max(g_sp, math.sqrt(max(s[mo.TH_SQ + a] / nb - m * m, 0.0)) / Tb)
                m = s[mo.DV_SUM + a] / nb
                f_sp = max(f_sp, math.sqrt(max(s[mo.DV_SQ + a] / nb - m * m, 0.0)) / Tb)
            self.last_spread = (g_sp, f_sp)
            if not g_sp < c.max_gyro_spread_rad_s:
                return 'gyro_spread'
            if not f_sp < c.max_accel_spread_mps2:
                return 'accel_spread'
        if math.isfinite(speed_mps) and not speed_mps < c.max_speed_mps:
            return 'speed'
        return None
