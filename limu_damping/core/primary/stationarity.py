"""Stationarity of the base over one epoch, from its exact sums (docs/algorithms.md, Stationarity and the
Earth-rate invariant).

Stationary when the mean gyro rate is small (the Earth rate is 0.004 deg/s), the specific force hardly
varies and its mean magnitude is gravity's.
"""
from __future__ import annotations

import math

from limu_damping.core.common import earth
from limu_damping.core.primary.epoch_sums import EpochSums
from limu_damping.params.primary import StationarityConfig

__all__ = ['StationarityTest']


class StationarityTest:
    """The per-epoch stationarity decision at a site of latitude ``latitude_rad``."""

    def __init__(self, stationarity: StationarityConfig, latitude_rad: float):
        self.config = stationarity
        self.g = float(earth.gravity_magnitude(latitude_rad, 0.0))

    def __call__(self, sums: EpochSums) -> bool:
        c = self.config
        T, n = sums.duration_s, sums.n_samples
        d0, d1, d2 = sums.dtheta_rad
        v0, v1, v2 = sums.dv_mps
        rate = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) / T
        dt_mean = T / n
        mean_sq = (v0 / n) ** 2 + (v1 / n) ** 2 + (v2 / n) ** 2
        var = (sums.dv2_m2ps2 / n - mean_sq) / dt_mean ** 2
        f_mean = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2) / T
        return bool(rate < c.max_rate_rad_s and math.sqrt(max(var, 0.0)) < c.max_accel_std_mps2
                    and abs(f_mean - self.g) < c.max_gravity_dev_mps2)
