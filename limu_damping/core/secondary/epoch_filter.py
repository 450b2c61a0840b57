"""The navigation of the secondary level once aligned: SINS, error-state filter, damping, GPS updates.

The algorithm: docs/algorithms.md, Error-state model; Damping; GPS measurements.

Between filter epochs the strapdown (:class:`~limu_damping.core.secondary.mechanization.Strapdown`)
integrates the compensated increments a segment at a time; a segment ends on the major boundary at
or after the next epoch (every ``filter_period_s`` and at every GPS stamp). At an epoch:

1. the error model at the epoch's mean state (mean attitude matrix, specific force from the velocity
   change; with the 21-state model the epoch means of ``C_nb diag(increment)``) is discretised, plus
   the unmodelled gyro misalignment as attitude noise proportional to the epoch's body rotation;
2. covariance predict, damping ``Y -= (Phi - Lambda) x``, ``x = Lambda x`` (the correction ``u`` goes
   into the SINS and the sensor-error totals);
3. the GPS measurements whose stamp has been reached, SINS extrapolated back to the stamp (one older
   than ``filter_period_s`` counts as ``gps_late``, one older than 10 s is dropped; one inside an IMU
   gap has no SINS state to compare with and is dropped); the adaptive damping learns from them.

The sensor-error totals ``b_g``, ``b_a`` (and ``s_g``, ``s_a``) are what the SINS has applied (with
tight coupling: including what the primary applied); the filter state ``x`` is the residual.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np
from scipy.spatial.transform import Rotation

from limu_damping.core.common import earth
from limu_damping.core.common.accumulate import running_sum
from limu_damping.core.secondary.divergence import DivergenceMonitor
from limu_damping.core.secondary.error_model import (
    ATT,
    BA,
    BG,
    N_STATES,
    N_STATES_SF,
    POS,
    SA,
    SG,
    VEL,
    augment_gps,
    discretize,
    lla_add_enu,
    lla_remove_error,
    system_matrices,
)
from limu_damping.core.secondary.error_state_filter import ErrorStateFilter
from limu_damping.core.secondary.gap_model import widen_for_gaps
from limu_damping.core.secondary.gps_noise import GpsNoiseEstimator
from limu_damping.core.secondary.mechanization import Strapdown

__all__ = ['EpochFilter', 'NavStart', 'GPS_STALE_S']

#: GPS older than this (behind the epoch it would be applied at) is dropped
GPS_STALE_S = 10.0


class NavStart:
    """Where an aligner (or the parameters) starts the navigation: stamp, state and initial sigmas;
    ``cov_att`` the attitude covariance of an in-motion fit (tilt/heading correlated) or None."""

    __slots__ = ('t_ns', 'lla', 'vel_n', 'quat_nb', 'sigma_tilt', 'sigma_heading', 'sigma_pos',
                 'sigma_vel', 'cov_att')

    def __init__(self, t_ns, lla, vel_n, quat_nb, sigma_tilt, sigma_heading, sigma_pos,
                 sigma_vel=None, cov_att=None):
        self.t_ns, self.lla, self.vel_n, self.quat_nb = int(t_ns), lla, vel_n, quat_nb
        self.sigma_tilt, self.sigma_heading, self.sigma_pos = sigma_tilt, sigma_heading, sigma_pos
        self.sigma_vel, self.cov_att = sigma_vel, cov_att


class EpochFilter:
    """SINS + error-state filter + damping over the epochs (module docstring).

    Parameters
    ----------
    config : SecondaryConfig
    noise : NoiseModel
    damping : Damping
    gps : GpsQueue
        Measurements applied at the epochs.
    counts : dict
        The processor's counters.
    sampler : NavOutputSampler
        Output-grid solutions, sampled in every segment.
    recorder : EvaluationRecorder or None
        Per-epoch records (opt-in).
    """

    def __init__(self, config, noise, damping, gps, counts: dict, sampler, recorder=None):
        self.config = config
        self.noise = noise
        self.damping = damping
        self.gps = gps
        self.counts = counts
        self.sampler = sampler
        self.recorder = recorder
        self.sf = bool(config.scale_factor_states)
        self.n_nav = self.n_states(config)
        self.k = int(config.timing.minor_per_major)
        self._epoch_ns = int(round(config.timing.filter_period_s * 1e9))
        self.gps_states = config.gps.gm_tau_s > 0.0
        self.monitor = DivergenceMonitor(config.divergence)
        self.clear()

    @staticmethod
    def n_states(config) -> int:
        """15 model states, or 21 with the scale factors (the GPS states come on top)."""
        return N_STATES_SF if config.scale_factor_states else N_STATES

    def clear(self) -> None:
        """No navigation, no sensor-error estimates (start, or a backwards time jump)."""
        self.sd: Strapdown | None = None
        self.kf: ErrorStateFilter | None = None
        self.b_g = np.zeros(3)          # total gyro-drift estimate applied (SINS + primary), rad/s
        self.b_a = np.zeros(3)
        self.s_g = np.zeros(3)          # total scale-factor estimates applied in the SINS (21 states)
        self.s_a = np.zeros(3)
        n = self.n_nav + (3 if self.gps_states else 0)
        self.F = np.zeros((n, n))
        self.t_epoch_ns = None
        self.gap_spans: deque = deque(maxlen=16)      # (last stamp before, first after) IMU gaps
        g = self.config.gps
        lo, hi = g.noise_sigma_ratio
        self.gps_noise = GpsNoiseEstimator(
            g.gm_sigma_enu_m if self.gps_states else np.zeros(3),
            adaptive=g.noise_adaptive, window=g.noise_window,
            min_samples=min(30, g.noise_window), scale_min=lo ** 2, scale_max=hi ** 2,
            share_max=g.noise_share_max)
        self.diverged: str | None = None              # why, once the monitor says so
        self.monitor.clear()

    # -- navigation state ---------------------------------------------------------------------------
    def sensor_state(self) -> dict:
        """Total sensor-error estimates and their covariance block (kept over a re-alignment)."""
        x, P = self.kf.x, self.kf.P
        idx = np.r_[BA, BG, SA, SG] if self.sf else np.r_[BA, BG]
        return {'b_a': self.b_a + x[BA], 'b_g': self.b_g + x[BG],
                's_a': self.s_a + x[SA] if self.sf else self.s_a,
                's_g': self.s_g + x[SG] if self.sf else self.s_g,
                'idx': idx, 'P': P[np.ix_(idx, idx)].copy()}

    def drop_navigation(self, keep: dict) -> None:
        """Forget the navigation state, keep the sensor errors ``keep`` (:meth:`sensor_state`)."""
        self.b_a, self.b_g, self.s_a, self.s_g = keep['b_a'], keep['b_g'], keep['s_a'], keep['s_g']
        self.sd = None
        self.kf = None
        self.t_epoch_ns = None
        self.diverged = None
        self.monitor.clear()

    def start(self, s: NavStart, kept: dict | None = None) -> None:
        """Start the SINS and the filter at ``s``; ``kept``: the sensor-error covariance block a
        re-alignment carries over (:meth:`sensor_state`)."""
        c, ini = self.config, self.config.initial
        self.sd = Strapdown(s.lla, s.vel_n, s.quat_nb, self.k)
        sig_vel = ini.sigma_vel_mps if s.sigma_vel is None else s.sigma_vel
        sig_pos, sig_tilt = s.sigma_pos, s.sigma_tilt
        P0 = np.concatenate([np.full(2, sig_pos) ** 2, [max(sig_pos, ini.sigma_pos_m) ** 2],
                             np.full(3, sig_vel ** 2),
                             [sig_tilt ** 2, sig_tilt ** 2, s.sigma_heading ** 2],
                             np.full(3, ini.sigma_accel_bias_mps2 ** 2),
                             np.full(3, ini.sigma_gyro_bias_rad_s ** 2)])
        if self.sf:
            P0 = np.concatenate([P0, np.full(3, ini.sigma_accel_scale ** 2),
                                 np.full(3, ini.sigma_gyro_scale ** 2)])
        if self.gps_states:
            P0 = np.concatenate([P0, self.gps_noise.gm_sigma() ** 2])
        if s.cov_att is not None:
            # in-motion alignment: tilt and heading errors are correlated (the fit's covariance)
            P0 = np.diag(P0)
            P0[ATT, ATT] = 0.5 * (s.cov_att + s.cov_att.T) + np.eye(3) * 1e-12
        if kept is not None:
            # re-alignment: the sensor errors are what the filter had learnt, not the start values
            idx = kept['idx']
            P0 = np.diag(P0) if P0.ndim == 1 else P0
            P0[np.ix_(idx, idx)] = kept['P']
        self.kf = ErrorStateFilter(P0, c.covariance_form, c.robust.as_kwargs(), list(c.gps.lever_arm_b_m),
                                   n_nav=self.n_nav)
        self.t_epoch_ns = s.t_ns
        self.t_major_ns = s.t_ns
        self._c_sum, self._c_count = np.zeros((3, 3)), 0
        # 21 states: epoch sums of C_nb diag(dv_b), C_nb diag(dtheta_b) per major interval, and the
        # increments of a major interval not yet completed (carried into the next segment)
        self._cf_sum, self._cw_sum = np.zeros((3, 3)), np.zeros((3, 3))
        self._sf_carry = np.zeros((2, 3))
        self._th_epoch = np.zeros(3)        # body rotation over the epoch (misalignment noise)
        self._epoch_state = (self.sd.lla, self.sd.vel_n)

    def speed(self) -> float:
        """Horizontal speed of the corrected solution, m/s."""
        v = self.sd.vel_n - self.kf.x[VEL]
        return float(math.hypot(v[0], v[1]))

    def compensated(self, seg_t, th, dv, seg_dt, coupling):
        """Increments with the sensor errors the SINS must remove (what the primary did not already
        apply, per the :class:`~limu_damping.core.common.coupling.CouplingLedger` ``coupling``; the
        scale factors: ``(inc - b dt) / (1 + s)``)."""
        comp_g, comp_a = self.b_g, self.b_a
        if coupling.tight:
            applied = [coupling.applied_at(int(s)) for s in (seg_t[0], seg_t[-1])]
            if any(np.any(a[0] != applied[0][0]) for a in applied):
                ag = np.array([coupling.applied_at(int(s))[0] for s in seg_t])
                aa = np.array([coupling.applied_at(int(s))[1] for s in seg_t])
            else:
                ag, aa = applied[0]
            comp_g, comp_a = self.b_g - ag, self.b_a - aa
        th_c = th - comp_g * seg_dt[:, None]
        dv_c = dv - comp_a * seg_dt[:, None]
        if self.sf:
            # measured = (1 + s) true + b dt  ->  true = (measured - b dt) / (1 + s)
            th_c /= 1.0 + self.s_g
            dv_c /= 1.0 + self.s_a
        return th_c, dv_c

    def reconcile_echo(self, d_gyro_b, d_accel_b, span_s: float) -> None:
        """The primary removed ``d_gyro_b`` / ``d_accel_b`` more than assumed over the last ``span_s``
        of processed samples: rotate and correct the SINS by that much."""
        rot = Rotation.from_rotvec(d_gyro_b * span_s)
        q = (Rotation.from_quat(self.sd.quat_nb) * rot).as_quat()
        vel = self.sd.vel_n + Rotation.from_quat(q).apply(d_accel_b * span_s)
        self.sd.set_state(self.sd.lla, vel, q)

    # -- segments and epochs ------------------------------------------------------------------------
    def run_segment(self, t, th, dv, dt, gaps, i, coupling) -> int:
        """Integrate from sample i up to the next epoch (or the end); returns the next index."""
        n = t.size
        t_next = self.gps.next_stamp_ns(self.t_epoch_ns + self._epoch_ns, self.t_major_ns)
        # samples whose stamp reaches t_next, completed to a major boundary
        m = max(int(np.searchsorted(t, t_next, side='left')) + 1 - i, 1)
        pend = self.sd.pending
        m = -(-(m + pend) // self.k) * self.k - pend
        j = min(i + m, n)
        seg_t = t[i:j]
        seg_dt = dt[i:j]
        th_c, dv_c = self.compensated(seg_t, th[i:j], dv[i:j], seg_dt, coupling)
        if gaps[i:j].any():
            # samples were lost: sensor noise over the lost time and the vehicle's unseen motion
            widen_for_gaps(self.kf, seg_dt[gaps[i:j]])
            self.counts['gaps_widened'] += int(gaps[i:j].sum())
        base = self.sd.samples + self.sd.pending
        self._th_epoch = running_sum(self._th_epoch, th_c)
        out = self.sd.run(th_c, dv_c, seg_dt)
        if out.t.size and not (np.isfinite(out.quat_nb).all() and np.isfinite(out.vel_n).all()
                               and np.isfinite(out.lla).all()):
            self.diverged = 'non-finite navigation state'      # nothing of it is output
            return j
        if out.t.size:
            stamps = seg_t[out.sample_index - 1 - base]
            # mean attitude matrix over the epoch: the sensor-error columns of Phi integrate C_nb,
            # which turns by up to 15 deg within an epoch in a bend
            C_m = Rotation.from_quat(out.quat_nb).as_matrix()
            self._c_sum = running_sum(self._c_sum, C_m)
            self._c_count += out.t.size
            if self.sf:
                self._accumulate_sf(C_m, out.sample_index - 1 - base, th_c, dv_c)
            self.sampler.sample(stamps, out, self)
            self.t_major_ns = int(stamps[-1])
            if self.t_major_ns >= t_next:
                self._epoch(self.t_major_ns)
        elif self.sf:
            self._sf_carry = running_sum(self._sf_carry, np.stack([th_c, dv_c], axis=1))
        return j

    def _accumulate_sf(self, C_m, ends, th_c, dv_c) -> None:
        """Add ``sum_m C_m diag(increment_m)`` of the major intervals ending at segment rows ``ends``
        (the scale-factor columns of F are their epoch means)."""
        # increments of each major interval, summed in sample order from the carried part of the
        # interval the previous segment left open (core.accumulate: the same bits for any chunking)
        inc_rows = np.stack([th_c, dv_c], axis=1)
        inc = np.empty((ends.size, 2, 3))
        inc[0] = running_sum(self._sf_carry, inc_rows[:ends[0] + 1])
        if ends.size > 1:
            # the later intervals are whole: k consecutive rows each, summed along the interval
            whole = inc_rows[ends[0] + 1:ends[-1] + 1].reshape(ends.size - 1, self.k, 2, 3)
            inc[1:] = np.cumsum(whole, axis=1)[:, -1]
        self._cw_sum = running_sum(self._cw_sum, C_m * inc[:, 0][:, None, :])
        self._cf_sum = running_sum(self._cf_sum, C_m * inc[:, 1][:, None, :])
        self._sf_carry = running_sum(np.zeros((2, 3)), inc_rows[ends[-1] + 1:])

    def _epoch(self, t_ns: int) -> None:
        T = (t_ns - self.t_epoch_ns) * 1e-9
        if T <= 0.0:
            return
        if not (np.isfinite(self.sd.quat_nb).all() and np.isfinite(self.kf.x).all()):
            self.diverged = 'non-finite navigation state'
            return
        lla0, vel0 = self._epoch_state
        lla1, vel1 = self.sd.lla, self.sd.vel_n
        lla_m, vel_m = 0.5 * (lla0 + lla1), 0.5 * (vel0 + vel1)
        C_nb = Rotation.from_quat(self.sd.quat_nb).as_matrix()
        C_mean = self._c_sum / self._c_count if self._c_count else C_nb
        self._c_sum, self._c_count = np.zeros((3, 3)), 0
        # mean specific force over the epoch from the velocity change (cheaper than summing C dv)
        cor = np.cross(2.0 * earth.omega_ie_n(lla_m[0]) + earth.omega_en_n(lla_m[0], lla_m[2], vel_m),
                       vel_m)
        f_n = (vel1 - vel0) / T - earth.gravity_n(lla_m[0], lla_m[2]) + cor
        if self.sf:
            C_f, C_w = self._cf_sum / T, self._cw_sum / T
            self._cf_sum, self._cw_sum = np.zeros((3, 3)), np.zeros((3, 3))
        else:
            C_f = C_w = None
        F, G = system_matrices(lla_m, vel_m, C_mean, f_n, self.noise, C_f, C_w)
        qc = self.noise.qc(self.sf)
        if self.gps_states:
            F, G, qc = augment_gps(F, G, qc, self.config.gps.gm_tau_s, self.gps_noise.gm_sigma())
        Phi, Qd = discretize(F, G, qc, T)
        sig_m = self.noise.gyro_misalignment_sigma
        if sig_m > 0.0:
            # unmodelled gyro misalignment: axis i sees sum_j m_ij dtheta_j (j != i); taken as white
            # per epoch with m_ij ~ N(0, sig_m^2): the attitude uncertainty grows in the turns
            d2 = self._th_epoch ** 2
            var = sig_m ** 2 * (d2.sum() - d2)
            Qd[ATT, ATT] += (C_mean * var[None, :]) @ C_mean.T
        self._th_epoch = np.zeros(3)
        self.kf.predict(Phi, Qd)
        # the prior variances: with the posterior ones, the adaptive Lambda's cov(eta) = P- - P+
        x_prior, u = self.damping.propagate(self.kf.x, Phi, T, self.kf.cov.diag)
        self.kf.x = x_prior
        if np.any(u != 0.0):
            self._apply_correction(u)
        self.F = F
        self.t_epoch_ns = t_ns
        flagged, updated = self._gps_updates(t_ns, C_nb)
        if updated:
            self.damping.adapt(self.kf.x, self.kf.cov.diag, flagged)
        self._epoch_state = (self.sd.lla, self.sd.vel_n)
        if self.recorder is not None:
            self.recorder.add_epoch(t_ns, self, self.damping.current_lambda())
        self.counts['epochs'] += 1
        x = self.kf.x
        q = (Rotation.from_rotvec(x[ATT]) * Rotation.from_quat(self.sd.quat_nb)).as_quat() \
            if np.isfinite(x[ATT]).all() else np.full(4, np.nan)
        self.diverged = self.monitor.check(T, lla_remove_error(self.sd.lla, x[POS]),
                                           self.sd.vel_n - x[VEL], q)

    def _gps_updates(self, t_ns: int, C_nb) -> tuple[bool, bool]:
        """The measurements whose stamp has been reached; ``(any flagged, any accepted)``."""
        flagged, updated = False, False
        for q, kind in ((self.gps.pos, 'pos'), (self.gps.vel, 'vel')):
            while q and q[0][0] <= t_ns:
                ts, val, sig, status = q.popleft()
                if any(a < ts < b for a, b in self.gap_spans):
                    self.counts['gps_in_imu_gap'] += 1   # no SINS state to compare it with
                    continue
                back = (t_ns - ts) * 1e-9
                if back > self.config.timing.filter_period_s + 1e-9:
                    self.counts['gps_late'] += 1
                if back > GPS_STALE_S:
                    self.counts['gps_stale_dropped'] += 1
                    continue
                if kind == 'pos':
                    # the fix's sigma is the total; its correlated part is a filter state
                    sig = self.gps_noise.white_sigma(sig)
                    lla_at = lla_add_enu(self.sd.lla, -self.sd.vel_n * back)
                    rep = self.kf.update_position(lla_at, C_nb, val, sig, status)
                    self.monitor.add_nis(rep.nis)
                else:
                    rep = self.kf.update_velocity(self.sd.vel_n, C_nb, self.sd.omega_ib_b, val, sig,
                                                  status)
                if rep.accepted and kind == 'pos':
                    self.gps_noise.add(ts, rep.innovation, rep.innovation_sigma,
                                       rep.outlier | rep.rejected | rep.reacquired)
                if rep.accepted:
                    updated = True
                    flagged |= rep.flagged
                    if self.recorder is not None:
                        self.recorder.add_innovation(ts, kind, rep)
        return flagged, updated

    def _apply_correction(self, u: np.ndarray) -> None:
        lla = lla_remove_error(self.sd.lla, u[POS])
        vel = self.sd.vel_n - u[VEL]
        q = (Rotation.from_rotvec(u[ATT]) * Rotation.from_quat(self.sd.quat_nb)).as_quat()
        self.sd.set_state(lla, vel, q)
        self.b_a = self.b_a + u[BA]
        self.b_g = self.b_g + u[BG]
        if self.sf:
            self.s_a = self.s_a + u[SA]
            self.s_g = self.s_g + u[SG]
