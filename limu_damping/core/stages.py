"""The per-message stages around the processors that the nodes, ``limu-damping process`` and the
fault suite share: what a processor call rejected or noticed, named as the nodes name it in
/diagnostics (docs/input_checks.md).

The checks in front of the processors are :class:`~limu_damping.core.input.path.ImuInputPath`
(field and value checks, stamp guard, interval rule) and
:class:`~limu_damping.core.input.health.GpsInputCheck`; what the primary publishes for its outputs is
:func:`~limu_damping.core.input.path.primary_published`. The processors count what they reject
themselves; the watches here turn those counters into fault names, one call per processor call
(one sample in a node, a block in the fault suite), so every caller reports the same names for the
same input.
"""
from __future__ import annotations

import numpy as np

__all__ = ['PrimaryEvents', 'SecondaryImuEvents', 'GpsEvents', 'GpsInput', 'SECONDARY_IMU_KINDS',
           'GPS_KINDS']

#: the secondary processor's IMU counters that are fault names
SECONDARY_IMU_KINDS = ('imu_nonfinite', 'imu_dropped_bad_dt', 'imu_gaps', 'resets', 'divergences')
#: what :class:`GpsEvents` reports, in this order
GPS_KINDS = ('gps_late', 'gps_stale_dropped', 'gps_outlier', 'gps_reacquired')


class PrimaryEvents:
    """What a :class:`~limu_damping.core.primary.processor.PrimaryProcessor` call rejected (by
    reason), whether it reset (``time_jump``) or resynchronised after a gap (``gap``), and the
    discordant samples (spikes) it replaced.

    Usage: :meth:`before` ahead of ``proc.process(...)``, :meth:`after` once it returned.
    """

    __slots__ = ('_counts', '_resets', '_gaps', 'spikes')

    def __init__(self) -> None:
        self._counts: dict = {}
        self._resets = 0
        self._gaps = 0
        self.spikes = 0                    # spikes since the processor's last reset, as last read

    def before(self, proc) -> None:
        """Note the processor's counters ahead of a call."""
        self._counts = dict(proc.counts)
        self._resets = proc.n_resets
        self._gaps = proc.n_gaps

    def after(self, proc) -> list:
        """The fault names of the call since :meth:`before`: rejection reasons (in the processor's
        order), then ``'time_jump'`` and ``'gap'``."""
        before = self._counts
        kinds = [reason for reason, count in proc.counts.items() if count != before.get(reason, 0)]
        if proc.n_resets != self._resets:
            kinds.append('time_jump')
        if proc.n_gaps != self._gaps:
            kinds.append('gap')
        return kinds

    def new_spikes(self, proc) -> int:
        """Spikes replaced since the last call (0 after a reset, which restarts the count)."""
        spikes = proc.n_spikes_since_reset
        new = spikes - self.spikes
        self.spikes = spikes
        return new if new > 0 else 0


class SecondaryImuEvents:
    """What a :class:`~limu_damping.core.secondary.processor.SecondaryProcessor` ``add_imu`` call
    rejected or noticed: :data:`SECONDARY_IMU_KINDS` whose counter moved."""

    __slots__ = ('_before',)

    def __init__(self) -> None:
        self._before = (0, 0, 0, 0, 0)

    def before(self, proc) -> None:
        c = proc.counts
        self._before = (c['imu_nonfinite'], c['imu_dropped_bad_dt'], c['imu_gaps'], c['resets'],
                        c['divergences'])

    def after(self, proc) -> list:
        c = proc.counts
        return [k for k, n in zip(SECONDARY_IMU_KINDS, self._before) if c[k] != n]


class GpsEvents:
    """Late and stale GPS messages, robust rejections and re-acquisitions of the secondary
    processor's filter, read once per filter epoch (the counters only move at an epoch)."""

    __slots__ = ('_epochs', '_seen')

    def __init__(self) -> None:
        self._epochs = -1
        self._seen = (0, 0, 0, 0)

    def poll(self, proc) -> list:
        """``[(kind, new, total)]`` for each of :data:`GPS_KINDS` that grew since the last epoch read
        (empty when no epoch closed since the last call)."""
        counts = proc.counts
        if counts['epochs'] == self._epochs:
            return []
        self._epochs = counts['epochs']
        fc = proc.kf.counts if proc.kf is not None else {}
        now = (counts['gps_late'], counts['gps_stale_dropped'],
               fc.get('pos_rejected', 0) + fc.get('pos_outliers', 0), fc.get('reacquisitions', 0))
        out = [(kind, a - b, a) for kind, a, b in zip(GPS_KINDS, now, self._seen) if a > b]
        self._seen = now
        return out


class GpsInput:
    """One GPS message from its check (:class:`~limu_damping.core.input.health.GpsInputCheck`) into
    the secondary processor: accepted messages go in with the sigmas the check settled on (the
    message's own, or the fallback where its covariance is unusable)."""

    __slots__ = ('check',)

    def __init__(self, check) -> None:
        self.check = check

    def fix(self, proc, t_ns: int, lla, pos_var_enu, status: int, frame_id: str = '',
            newest_imu_ns: int | None = None) -> tuple[bool, list]:
        """``(accepted, fault names)`` of one NavSatFix (``lla`` rad/rad/m, ``pos_var_enu`` m^2)."""
        ok, sigma, kinds = self.check.check_fix(t_ns, lla, pos_var_enu, status, frame_id,
                                                newest_imu_ns=newest_imu_ns)
        if ok:
            proc.add_gps_fix(t_ns, np.asarray(lla, float)[None, :], sigma[None, :], status)
        return ok, kinds

    def vel(self, proc, t_ns: int, vel_n, vel_var, frame_id: str | None = None,
            newest_imu_ns: int | None = None) -> tuple[bool, list]:
        """``(accepted, fault names)`` of one ENU velocity (m/s, variances (m/s)^2); ``frame_id`` None
        skips its size check (a stream without frame ids)."""
        ok, sigma, kinds = self.check.check_vel(vel_n, vel_var, frame_id, t_ns=t_ns,
                                                newest_imu_ns=newest_imu_ns)
        if ok:
            proc.add_gps_vel(t_ns, np.asarray(vel_n, float)[None, :], sigma[None, :])
        return ok, kinds
