"""Which aligner starts (or restarts) the secondary navigation, and when.

The algorithm: docs/algorithms.md, Alignment.

``alignment.kind``:

* ``auto`` (default) runs the stationary aligner (levelling + gyrocompassing over ``duration_s``,
  :mod:`limu_damping.core.secondary.alignment`) and the in-motion aligner
  (:mod:`limu_damping.core.secondary.motion_alignment`, GPS velocity integration) side by side: the
  stationary one restarts whenever its 1 s windows or the GPS speed (> :data:`MOTION_SPEED_MPS`) show
  motion, so it finishes only at a standstill; the in-motion one finishes once its heading sigma is
  small enough (a turn or a speed change). Without GPS velocity, ``auto`` waits for a standstill.
* ``stationary``: the stationary aligner alone, whatever the motion (``alignment['stationary']``
  flags it); ``in_motion``: the in-motion one alone; ``parameters``: the initial state parameters.

An IMU gap up to ``alignment.max_bridged_gap_s`` (0.5 s) is bridged, the rates held over it
(``counts['alignment_gaps_bridged']``); a longer one restarts both windows. After a backwards time
jump the processor aligns again from scratch; after an IMU gap longer than ``realign_gap_s`` while
moving it drops the navigation state but keeps the sensor-error estimates and their covariance
block and aligns again (:meth:`AlignmentSupervisor.renew` with the kept errors;
``counts['realigns']``). No output until aligned; :attr:`AlignmentSupervisor.status`
(diagnostics) says which aligner, its window and sigmas.
"""
from __future__ import annotations

import math

import numpy as np

from limu_damping.core.secondary.alignment import StationaryAligner, attitude_from_euler
from limu_damping.core.secondary.epoch_filter import NavStart
from limu_damping.core.secondary.motion_alignment import MotionAligner

__all__ = ['AlignmentSupervisor', 'ALIGNMENTS', 'MOTION_SPEED_MPS']

#: alignment kinds: auto (stationary at a standstill, in motion from GPS velocity otherwise),
#: stationary (levelling + gyrocompassing whatever the data), in_motion, parameters
ALIGNMENTS = ('auto', 'stationary', 'in_motion', 'parameters')
#: a horizontal speed above this (GPS velocity, or the navigation before an IMU gap) is motion: 10x
#: the receiver's velocity noise (0.05 m/s), well below any drive
MOTION_SPEED_MPS = 0.5


class AlignmentSupervisor:
    """The aligners and the rule that picks one (module docstring).

    Parameters
    ----------
    config : SecondaryConfig
    noise : NoiseModel
        Sensor noise (the stationary aligner's sigmas).
    gps : GpsQueue
        The aligners take (or discard) the GPS up to the processed IMU.
    counts : dict
        The processor's counters (``alignment_restarts``).
    """

    def __init__(self, config, noise, gps, counts: dict):
        if config.alignment.kind not in ALIGNMENTS:
            raise ValueError(f'alignment {config.alignment.kind!r} is not one of {", ".join(ALIGNMENTS)}')
        self.config = config
        self.noise = noise
        self.gps = gps
        self.counts = counts
        self.k = int(config.timing.minor_per_major)
        self.kept: dict | None = None
        self.renew()

    def renew(self, reason: str = '', kept: dict | None = None) -> None:
        """Fresh alignment state (start, reset, re-alignment after a gap). ``kept``: the sensor
        errors carried over (:meth:`EpochFilter.sensor_state`); the in-motion fit's residual
        sensor-error sigmas are then the kept filter's instead of the initial ones."""
        c, ini, al = self.config, self.config.initial, self.config.alignment
        self.kept = kept
        self._aligner = StationaryAligner(ini.lla[0], ini.lla[2],
                                          accel_bias_sigma=self.noise.accel_bias_sigma * 5,
                                          gyro_bias_sigma=ini.sigma_gyro_bias_rad_s,
                                          accel_vrw=self.noise.accel_vrw, gyro_arw=self.noise.gyro_arw)
        sig_a, sig_g = ini.sigma_accel_bias_mps2, ini.sigma_gyro_bias_rad_s
        if kept is not None:
            d = np.diag(kept['P'])
            sig_a, sig_g = float(np.sqrt(d[0:3].max())), float(np.sqrt(d[3:6].max()))
        self._motion = MotionAligner(
            ini.lla[0], ini.lla[2], minor_per_major=self.k,
            min_window_s=al.motion_min_window_s, max_window_s=al.motion_max_window_s,
            heading_sigma_rad=al.motion_heading_sigma_rad,
            max_residual_mps=al.motion_max_residual_mps,
            course_min_speed_mps=al.motion_course_min_speed_mps,
            course_sigma_rad=al.motion_course_sigma_rad, accel_bias_sigma=sig_a, gyro_bias_sigma=sig_g)
        self._moving = False
        self._fixes: list = []          # valid fixes during the alignment (the start position)
        self.status = {'state': 'parameters' if c.alignment.kind == 'parameters' else 'aligning',
                       'kind': c.alignment.kind}
        if reason:
            self.status['reason'] = reason

    def take_kept(self) -> dict | None:
        """The kept sensor errors, handed to the navigation start once (then forgotten)."""
        kept, self.kept = self.kept, None
        return kept

    def align(self, t, th, dv, dt, gaps, compensate) -> tuple[int, NavStart | None]:
        """Align from samples ``t`` on: ``(samples consumed, the navigation start or None)``.
        ``compensate(t, th, dv, dt)``: the increments with the sensor errors known so far removed."""
        c, ini = self.config, self.config.initial
        kind = c.alignment.kind
        if kind == 'parameters':
            t0 = int(t[0] - int(round(dt[0] * 1e9)))
            self.gps.drop_until(t0)
            q = attitude_from_euler(*ini.rpy_rad)
            return 0, NavStart(t0, ini.lla, ini.vel_n_mps, q, ini.sigma_tilt_rad, ini.sigma_heading_rad,
                               ini.sigma_pos_m)
        if kind == 'stationary':
            return self._align_stationary(t, th, dv, dt)
        return self._align_auto(t, th, dv, dt, gaps, compensate)

    def _align_stationary(self, t, th, dv, dt):
        duration = self.config.alignment.duration_s
        need = duration - self._aligner.accumulated_s
        cum = np.cumsum(dt)
        j = min(int(np.searchsorted(cum, need - 1e-9)) + 1, t.size)
        self._aligner.add(th[:j], dv[:j], dt[:j])
        self.gps.drop_until(int(t[j - 1]), self._fixes)
        if self._aligner.duration_s < duration - 1e-6:
            return t.size, None
        return j, self._stationary_start(int(t[j - 1]))

    def _stationary_start(self, t_ns: int) -> NavStart:
        c, ini = self.config, self.config.initial
        res = self._aligner.result()
        lla = np.asarray(ini.lla, float)
        sig_pos = ini.sigma_pos_m
        # the fixes received during the alignment give the start position; the parameter is the
        # gyrocompassing latitude and the fallback (limu_damping.offline.process.secondary_values)
        if self._fixes:
            lla = np.mean(self._fixes, axis=0)
            sig_pos = max(sig_pos / np.sqrt(len(self._fixes)), 1.0)
        self.status = {'state': 'aligned', 'kind': c.alignment.kind, 'method': 'stationary',
                       'duration_s': res.duration_s,
                       'sigma_tilt_rad': res.sigma_tilt_rad,
                       'sigma_heading_rad': res.sigma_heading_rad, 'stationary': res.stationary,
                       'gps_fixes_used': len(self._fixes),
                       'kept_sensor_errors': self.kept is not None}
        return NavStart(t_ns, lla, np.zeros(3), res.quat_nb, max(res.sigma_tilt_rad, 1e-5),
                        max(res.sigma_heading_rad, 1e-4), sig_pos)

    def _restart(self, reason: str) -> None:
        """An IMU gap (or motion for the stationary aligner): what was accumulated cannot be chained
        to what follows."""
        self.counts['alignment_restarts'] += 1
        if reason == 'gap':
            self._motion.restarts['gap'] += 1
            self._motion.restart()
        self._aligner.reset()
        self._fixes = []

    def _take_fixes(self, t_end_ns: int) -> None:
        """GPS fixes up to the processed IMU: the stationary mean and the in-motion start position."""
        q = self.gps.pos
        while q and q[0][0] <= t_end_ns:
            ts, lla, sig, status = q.popleft()
            if status >= 0 and np.all(np.isfinite(lla)):
                self._fixes.append(lla)
                self._motion.add_gps_fix(ts, lla, sig)

    def _align_auto(self, t, th, dv, dt, gaps, compensate):
        """``auto``: the stationary aligner while nothing moves, the in-motion aligner (GPS velocity)
        when something does; ``in_motion``: the latter only. Windows restart after an IMU gap."""
        c = self.config
        duration = c.alignment.duration_s
        auto = c.alignment.kind == 'auto'
        n = t.size
        th_c, dv_c = compensate(t, th, dv, dt)
        if gaps.any():
            # a short gap (lost messages under load, a restart of the primary) is bridged: the rate
            # held over it, as the specific force already is; only a longer one restarts
            short = gaps & (dt <= c.alignment.max_bridged_gap_s)
            if short.any():
                th_c = th_c.copy()
                th_c[short] *= (dt[short] / c.timing.nominal_dt_s)[:, None]
                gaps = gaps & ~short
                self.counts['alignment_gaps_bridged'] += int(short.sum())
        ma, q = self._motion, self.gps.vel
        i = 0
        while i < n:
            if gaps[i]:
                # the gap sample's interval is the whole gap: a new window starts after it
                self._restart('gap')
                self.gps.drop_until(int(t[i]))
                i += 1
                continue
            g = np.flatnonzero(gaps[i:])
            end = i + int(g[0]) if g.size else n
            j = end
            if auto:
                need = duration - self._aligner.accumulated_s
                cum = np.cumsum(dt[i:end])
                j = min(j, i + int(np.searchsorted(cum, need - 1e-9)) + 1)
            if q and q[0][0] <= t[end - 1]:
                # stop at the first major-interval end at or after the next GPS velocity: the solves
                # happen there, whatever the chunking
                m = int(np.searchsorted(t[i:end], q[0][0], side='left')) + 1
                pend = ma.pending
                m = -(-(m + pend) // self.k) * self.k - pend
                j = min(j, i + m)
            ma.add_imu(t[i:j], th_c[i:j], dv_c[i:j], dt[i:j])
            if auto:
                self._aligner.add(th_c[i:j], dv_c[i:j], dt[i:j])
            self._take_fixes(int(t[j - 1]))
            i = j
            solve = False
            t_e = ma.t_end_ns
            while q and ma.pending == 0 and t_e is not None and q[0][0] <= t_e:
                ts, v, sig, _ = q.popleft()
                # the newest GPS speed says whether the vehicle moves now
                self._moving = math.hypot(v[0], v[1]) > MOTION_SPEED_MPS
                ma.add_gps_vel(ts, v, sig)
                solve = True
            if auto:
                if self._aligner.moving() or (self._moving and self._aligner.accumulated_s > 0.0):
                    # not a standstill: waiting for the full stationary window is pointless
                    self._aligner.reset()
                    self._fixes = []
                elif self._aligner.duration_s >= duration - 1e-6:
                    res = self._aligner.result()
                    if res.stationary:
                        start = self._stationary_start(int(t[i - 1]))
                        self.gps.drop_until(int(t[i - 1]))
                        return i, start
                    self._aligner.reset()
                    self._fixes = []
            if solve:
                res = ma.try_align()
                if res is not None:
                    return i, self._motion_start(res)
                self.status = {'state': 'aligning', 'kind': c.alignment.kind,
                               'moving': self._moving, **ma.status()}
                if self.kept is not None:
                    self.status['reason'] = 'imu_gap'
        return n, None

    def _motion_start(self, res) -> NavStart:
        c, ini = self.config, self.config.initial
        lla, sig_pos = res.lla, res.sigma_pos_m
        if lla is None:
            lla, sig_pos = np.asarray(ini.lla, float), ini.sigma_pos_m
        self.status = {'state': 'aligned', 'kind': c.alignment.kind, 'method': res.method,
                       'duration_s': res.duration_s, 'sigma_tilt_rad': res.sigma_tilt_rad,
                       'sigma_heading_rad': res.sigma_heading_rad, 'stationary': False,
                       'residual_rms_mps': res.solution.residual_rms_mps,
                       'excitation_mps': res.solution.excitation_mps,
                       'gps_vel_used': res.solution.n_pairs + 1,
                       'kept_sensor_errors': self.kept is not None,
                       'restarts': dict(self._motion.restarts)}
        self.gps.drop_until(res.t_ns)
        return NavStart(res.t_ns, lla, res.vel_n, res.quat_nb, max(res.sigma_tilt_rad, 1e-5),
                        max(res.sigma_heading_rad, 1e-4), max(sig_pos, 1.0),
                        max(res.sigma_vel_mps, ini.sigma_vel_mps),
                        None if res.method == 'gps_course' else res.solution.cov_att)
