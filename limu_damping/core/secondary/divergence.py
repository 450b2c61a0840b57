"""Divergence of the secondary navigation: physical limits and the innovations over a window.

A filter that diverges (an alignment accepted on bad data, a model far off) runs away undetected:
the robust update down-weights every GPS measurement as an outlier while the SINS integrates
km/s. :class:`DivergenceMonitor` checks every filter epoch:

* the corrected solution within physical limits: horizontal and vertical speed below
  ``max_speed_mps``, height within +-``max_height_m``, the attitude turning slower than
  ``max_attitude_rate_rad_s`` over the epoch; a non-finite state is divergence at once;
* the GPS position innovations: the median NIS of the last ``nis_window`` updates (flagged ones
  included: a diverged filter flags them all) above ``nis_median_max`` (a consistent filter's median
  NIS is 2.4 for 3 degrees of freedom; a GPS step of 20 m against 2.5 m sigma gives ~130).

The processor then re-aligns from scratch (the sensor-error estimates are not kept: they diverged
with the rest), counts it (``counts['divergences']``) and names the reason in its alignment status
(``reason``: ``divergence: ...``), reported at ERROR by the node.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

__all__ = ['DivergenceMonitor']


class DivergenceMonitor:
    """Per-epoch divergence checks (module docstring); ``config``: the
    :class:`~limu_damping.params.secondary.DivergenceConfig`."""

    def __init__(self, config):
        self.config = config
        self.reason: str | None = None
        self._nis: deque = deque(maxlen=max(int(config.nis_window), 1))
        self._q_prev = None

    def clear(self) -> None:
        """A new navigation start."""
        self.reason = None
        self._nis.clear()
        self._q_prev = None

    def add_nis(self, nis: float) -> None:
        """NIS of one GPS position update (accepted or flagged)."""
        if math.isfinite(nis):
            self._nis.append(float(nis))

    def check(self, T: float, lla, vel_n, quat_nb) -> str | None:
        """The reason the solution at the end of an epoch of ``T`` s has diverged, or None.
        ``lla`` (rad, rad, m), ``vel_n`` (m/s), ``quat_nb`` (xyzw): the corrected solution."""
        c = self.config
        lla, vel_n, q = np.asarray(lla, float), np.asarray(vel_n, float), np.asarray(quat_nb, float)
        if not (np.all(np.isfinite(lla)) and np.all(np.isfinite(vel_n)) and np.all(np.isfinite(q))):
            self.reason = 'non-finite navigation state'
            return self.reason
        reason = None
        speed = float(np.linalg.norm(vel_n))
        if c.max_speed_mps > 0 and speed > c.max_speed_mps:
            reason = f'speed {speed:.4g} m/s beyond {c.max_speed_mps:g} m/s'
        elif c.max_height_m > 0 and abs(lla[2]) > c.max_height_m:
            reason = f'height {lla[2]:.4g} m beyond +-{c.max_height_m:g} m'
        if reason is None and c.max_attitude_rate_rad_s > 0 and self._q_prev is not None and T > 0:
            # the angle between the attitudes at the two epoch ends, per second
            dot = min(abs(float(np.dot(q, self._q_prev))) / max(float(np.linalg.norm(q)), 1e-300), 1.0)
            rate = 2.0 * math.acos(dot) / T
            if rate > c.max_attitude_rate_rad_s:
                reason = (f'attitude rate {math.degrees(rate):.4g} deg/s beyond '
                          f'{math.degrees(c.max_attitude_rate_rad_s):g} deg/s')
        self._q_prev = q / max(float(np.linalg.norm(q)), 1e-300)
        if reason is None and c.nis_median_max > 0 and len(self._nis) == self._nis.maxlen:
            med = float(np.median(self._nis))
            if med > c.nis_median_max:
                reason = (f'median NIS {med:.4g} of the last {len(self._nis)} GPS position '
                          f'updates beyond {c.nis_median_max:g}')
        self.reason = reason
        return reason
