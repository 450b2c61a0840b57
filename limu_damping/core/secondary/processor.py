"""SecondaryProcessor: SINS + robust error-state filter + closed-loop damping + integrated feedback.

Data flow (all times int64 ns of the IMU/GPS stamps; an IMU sample covers (t_{k-1}, t_k])::

    add_gps_fix / add_gps_vel  -> time-ordered queues
    add_imu(t_ns, dtheta_b, dv_b)
        -> alignment (below), or the initial state from parameters
        -> bias compensation (what the primary did not already apply, see "Integrated processing")
           and, with ``scale_factor_states``, scale-factor compensation ``(inc - b dt) / (1 + s)``
        -> Strapdown (two-speed, K samples per major update)
        -> at each filter epoch (every ``filter_period_s`` and at every GPS stamp, on a major
           boundary): covariance predict, damping (Y -= (Phi - Lambda) x, x = Lambda x), the GPS
           updates whose stamp has been reached (SINS extrapolated back to the stamp), adaptation
        -> outputs at ``output_period_s``: nav solution corrected by the current estimate,
           ``Y - x(t)`` with ``x(t) = x + (t - t_i) F x`` between epochs

The IMU is processed up to ``imu_lag_s`` behind the newest IMU stamp so that GPS messages that arrive
late (live nodes) are still applied at their own stamp in time order; batch callers add the GPS first
(or use lag 0). A GPS stamp older than the processed IMU is applied at the current epoch with the SINS
extrapolated back by the velocity (counted as ``gps_late``).

Alignment (``alignment``)
-------------------------
``auto`` (default) runs the stationary aligner (levelling + gyrocompassing over
``alignment_duration_s``) and the in-motion aligner (:mod:`limu_damping.core.secondary.motion_alignment`, GPS
velocity integration) side by side: the stationary one restarts whenever its 1 s windows or the GPS
speed (> :data:`MOTION_SPEED_MPS`) show motion, so it finishes only at a standstill; the in-motion one
finishes once its heading sigma is small enough (a turn or a speed change). Without GPS velocity,
``auto`` waits for a standstill. ``stationary`` is the stationary aligner alone, whatever the motion
(``alignment['stationary']`` flags it); ``in_motion`` the in-motion one alone. An IMU gap restarts
both windows. After a reset (backwards time jump) the processor aligns again from scratch; after an
IMU gap longer than ``realign_gap_s`` while moving it drops the navigation state but keeps the
sensor-error estimates and their covariance block (``b_g``, ``b_a``, ``s_g``, ``s_a``) and aligns again
(``counts['realigns']``); the feedback exchange goes on untouched (no request while aligning). No
output until aligned; :attr:`alignment` (diagnostics) says which aligner, its window and sigmas.

Integrated processing (``coupling``)
------------------------------------
``loose``: the gyro-drift / accelerometer-bias estimates ``b_hat`` are subtracted inside the SINS.
``tight``: ``b_hat`` is also sent to the primary level, which compensates at the sensor level. The
exchange is *cumulative and idempotent*: a :class:`FeedbackRequest` carries the total ``b_hat``
(not an increment), a sequence number and ``t_apply_ns`` (a stamp ahead of the processed IMU). The
primary applies the newest request it has from its first sample with stamp ``>= t_apply_ns`` and
echoes ``(seq, t_from_ns, applied totals)`` (:meth:`add_primary_echo`). For every sample the SINS
subtracts ``b_hat - b_applied_by_primary(t)``, so a correction is never applied twice and never lost
whatever the latency: samples with stamps ``>= t_apply_ns`` of an un-echoed request are held until the
echo (or ``feedback_timeout_s`` of IMU data, after which the old value is assumed); an echo that still
arrives for samples already processed is reconciled by correcting the SINS attitude/velocity by the
rotation/velocity the primary removed in addition (``late_echo_fixups``). After a restart of either side
the echo (the primary re-echoes its state periodically) re-establishes ``b_applied``.

Across a backwards time jump (looped bag) both levels reset: the primary's jump threshold
(``time_jump_back_s``, 0.5 s by default) must not exceed ours (:data:`JUMP_BACK_NS`, 1 s) so that it
resets on every jump we reset on. The echoes of the old pass describe stamps of the old pass, which
the new pass repeats: :meth:`reset` forgets them and assumes what a reset primary applies (nothing,
until our next request), and the primary's reset echo ("nothing from the jump stamp on") confirms
it. That echo may overtake the jumped IMU: an echo of zero totals from more than :data:`JUMP_BACK_NS`
behind the processed IMU is such a one (or a stale start-up echo) and leaves the old pass alone
(``echo_skipped_jump``) instead of being reconciled into it.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from limu_damping.core.common import earth
from limu_damping.core.common.accumulate import running_sum
from limu_damping.core.input.health import widen_for_gap
from limu_damping.core.secondary.alignment import StationaryAligner, attitude_from_euler
from limu_damping.core.secondary.damping import Damping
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
    NoiseModel,
    augment_gps,
    discretize,
    lla_add_enu,
    lla_remove_error,
    system_matrices,
)
from limu_damping.core.secondary.error_state_filter import ErrorStateFilter
from limu_damping.core.secondary.mechanization import Strapdown
from limu_damping.core.secondary.motion_alignment import MotionAligner

__all__ = ['SecondaryProcessor', 'FeedbackRequest', 'NavOutputs', 'DEFAULT_CONFIG', 'JUMP_BACK_NS',
           'ALIGNMENTS', 'MOTION_SPEED_MPS']

#: alignment kinds: auto (stationary at a standstill, in motion from GPS velocity otherwise),
#: stationary (levelling + gyrocompassing whatever the data), in_motion, parameters
ALIGNMENTS = ('auto', 'stationary', 'in_motion', 'parameters')
#: a horizontal speed above this (GPS velocity, or the navigation before an IMU gap) is motion: 10x
#: the receiver's velocity noise (0.05 m/s), well below any drive
MOTION_SPEED_MPS = 0.5

#: A stamp this far behind the newest one is a backwards time jump (looped bag): reset.
JUMP_BACK_NS = 1_000_000_000

DEFAULT_CONFIG = {
    'minor_per_major': 10, 'filter_period_s': 1.0, 'output_period_s': 0.1, 'imu_lag_s': 0.0,
    'nominal_dt_s': 1e-3, 'max_gap_s': 0.05,
    'damping_mode': 'full', 'lambdas': [0.5, 0.5, 0.5, 0.9, 0.9], 'lambda_min': 0.0,
    'lambda_max': 1.0, 'adapt_s0': 0.1, 'adapt_m': 1e-3, 'adapt_mean_reversion': 0.0,
    'robust': {'kind': 'huber', 'c': 1.345, 'hampel': (2.0, 4.0, 8.0), 'chi2_gate': 9.0,
               'max_rejections': 5, 'inflate_factor': 100.0, 'mad_window': 0},
    'covariance_form': 'joseph', 'use_gps_velocity': True, 'lever_arm_b': [0.0, 0.0, 0.0],
    'gps_gm_tau_s': 60.0, 'gps_gm_sigma_enu_m': [1.77, 1.77, 2.83],
    'noise': {},
    # 21-state model: accelerometer and gyro scale-factor error states (initial sigmas, relative)
    'scale_factor_states': False, 'sigma_accel_scale': 100e-6, 'sigma_gyro_scale': 20e-6,
    'alignment': 'auto', 'alignment_duration_s': 60.0,
    # in-motion alignment (core/motion_alignment.py) and re-alignment after a long IMU gap in motion
    'motion_min_window_s': 10.0, 'motion_max_window_s': 60.0,
    'motion_heading_sigma_rad': np.radians(1.0), 'motion_max_residual_mps': 0.5,
    'motion_course_min_speed_mps': 5.0, 'motion_course_sigma_rad': np.radians(5.0),
    'realign_gap_s': 5.0,
    'initial_lla': [np.radians(earth.DEFAULT_LAT_DEG), np.radians(earth.DEFAULT_LON_DEG), 150.0],
    'initial_rpy': [0.0, 0.0, 0.0], 'initial_vel_n': [0.0, 0.0, 0.0],
    'sigma_pos_m': 5.0, 'sigma_vel_mps': 0.1, 'sigma_tilt_rad': np.radians(0.05),
    'sigma_heading_rad': np.radians(5.0), 'sigma_accel_bias': 100e-6 * 9.80665,
    'sigma_gyro_bias': np.radians(0.5) / 3600.0,
    'coupling': 'loose', 'feedback_period_s': 10.0, 'feedback_latency_s': 0.2,
    'feedback_timeout_s': 2.0,
}


@dataclass
class FeedbackRequest:
    """Cumulative sensor-error feedback to the primary level (tight coupling)."""

    seq: int
    t_apply_ns: int
    gyro_drift_b: np.ndarray
    accel_bias_b: np.ndarray


@dataclass
class NavOutputs:
    """Navigation solutions at the output rate (corrected by the current error estimate)."""

    t_ns: np.ndarray
    lla: np.ndarray
    vel_n: np.ndarray
    quat_nb: np.ndarray
    sigma: np.ndarray            # (m, 15) one-sigma of the 15 error states (ENU m, m/s, rad, ...)
    gyro_bias_b: np.ndarray      # total estimate of the stream's gyro drift, rad/s
    accel_bias_b: np.ndarray     # m/s^2
    P: np.ndarray | None = None  # full filter covariance at the last output (15 or 18 states)


class SecondaryProcessor:
    """The secondary-processing loop (module docstring). ``cfg`` keys: :data:`DEFAULT_CONFIG`."""

    def __init__(self, cfg: dict | None = None):
        c = dict(DEFAULT_CONFIG)
        c.update(cfg or {})
        c['robust'] = {**DEFAULT_CONFIG['robust'], **(cfg or {}).get('robust', {})}
        if c['alignment'] not in ALIGNMENTS:
            raise ValueError(f"alignment {c['alignment']!r} is not one of {', '.join(ALIGNMENTS)}")
        if c['coupling'] not in ('loose', 'tight'):
            raise ValueError(f"coupling {c['coupling']!r} is not 'loose' or 'tight'")
        self.cfg = c
        self.noise = NoiseModel(**c['noise'])
        self._sf = bool(c['scale_factor_states'])
        self.n_nav = N_STATES_SF if self._sf else N_STATES
        self.damping = Damping(c['damping_mode'], c['lambdas'], t_ref_s=c['filter_period_s'],
                               lambda_min=c['lambda_min'], lambda_max=c['lambda_max'],
                               s0=c['adapt_s0'], m_process=c['adapt_m'],
                               mean_reversion=c['adapt_mean_reversion'], n_states=self.n_nav)
        self.k = int(c['minor_per_major'])
        self._epoch_ns = int(round(c['filter_period_s'] * 1e9))
        self._out_ns = int(round(c['output_period_s'] * 1e9))
        self._lag_ns = int(round(c['imu_lag_s'] * 1e9))
        self.counts = {'imu': 0, 'imu_dropped_bad_dt': 0, 'imu_nonfinite': 0, 'imu_gaps': 0,
                       'resets': 0, 'epochs': 0, 'gps_late': 0, 'gps_stale_dropped': 0, 'gps_in_imu_gap': 0,
                       'late_echo_fixups': 0, 'feedback_timeouts': 0, 'echo_skipped_jump': 0,
                       'gaps_widened': 0, 'realigns': 0, 'alignment_restarts': 0}
        self._gps_pos: deque = deque()
        self._gps_vel: deque = deque()
        self._feedback_seq = 0
        self._next_feedback_ns: int | None = None
        self._pending_request: FeedbackRequest | None = None
        self._echo = self._echo_initial()         # [(t_from_ns, seq, b_g, b_a)], t_from increasing
        self._echo_seen = c['coupling'] == 'loose'
        self._reset_nav()

    # -- state ----------------------------------------------------------------------------------
    def _reset_nav(self) -> None:
        self.sd: Strapdown | None = None
        self.kf: ErrorStateFilter | None = None
        self.b_g = np.zeros(3)          # total gyro-drift estimate applied (SINS + primary), rad/s
        self.b_a = np.zeros(3)
        self.s_g = np.zeros(3)          # total scale-factor estimates applied in the SINS (21 states)
        self.s_a = np.zeros(3)
        self._t_last_ns: int | None = None
        self._last_in: int | None = None
        self._stage: list = []
        self._in_t = np.zeros(0, np.int64)
        self._in_th = np.zeros((0, 3))
        self._in_dv = np.zeros((0, 3))
        self._kept = None               # sensor errors carried over a re-alignment
        self._new_aligners()
        self._align_gps: list = []
        self._outs: list = []
        self._lam_trace: list = []
        self._epochs: list = []
        self._innov: list = []
        self._next_out_ns = None
        n = self.n_nav + (3 if self.cfg['gps_gm_tau_s'] > 0.0 else 0)
        self._F = np.zeros((n, n))
        self._t_epoch_ns = None
        self._gap_spans: deque = deque(maxlen=16)     # (last stamp before, first after) IMU gaps

    def _new_aligners(self, reason: str = '') -> None:
        """Fresh alignment state (start, reset, re-alignment after a gap). The residual sensor-error
        sigmas of the in-motion covariance are the initial ones, or the kept filter's."""
        c = self.cfg
        self._aligner = StationaryAligner(c['initial_lla'][0], c['initial_lla'][2],
                                          accel_bias_sigma=self.noise.accel_bias_sigma * 5,
                                          gyro_bias_sigma=c['sigma_gyro_bias'],
                                          accel_vrw=self.noise.accel_vrw, gyro_arw=self.noise.gyro_arw)
        sig_a, sig_g = c['sigma_accel_bias'], c['sigma_gyro_bias']
        if self._kept is not None:
            d = np.diag(self._kept['P'])
            sig_a, sig_g = float(np.sqrt(d[0:3].max())), float(np.sqrt(d[3:6].max()))
        self._motion = MotionAligner(
            c['initial_lla'][0], c['initial_lla'][2], minor_per_major=self.k,
            min_window_s=c['motion_min_window_s'], max_window_s=c['motion_max_window_s'],
            heading_sigma_rad=c['motion_heading_sigma_rad'],
            max_residual_mps=c['motion_max_residual_mps'],
            course_min_speed_mps=c['motion_course_min_speed_mps'],
            course_sigma_rad=c['motion_course_sigma_rad'], accel_bias_sigma=sig_a, gyro_bias_sigma=sig_g)
        self._moving = False
        self._align_gps = []
        self.alignment = {'state': 'parameters' if c['alignment'] == 'parameters' else 'aligning',
                          'kind': c['alignment']}
        if reason:
            self.alignment['reason'] = reason

    def _sensor_state(self) -> dict:
        """Total sensor-error estimates and their covariance block (kept over a re-alignment)."""
        x, P = self.kf.x, self.kf.P
        idx = np.r_[BA, BG, SA, SG] if self._sf else np.r_[BA, BG]
        return {'b_a': self.b_a + x[BA], 'b_g': self.b_g + x[BG],
                's_a': self.s_a + x[SA] if self._sf else self.s_a,
                's_g': self.s_g + x[SG] if self._sf else self.s_g,
                'idx': idx, 'P': P[np.ix_(idx, idx)].copy()}

    def _begin_realign(self, t_ns: int) -> None:
        """An IMU gap in motion too long for the filter to bridge: drop the navigation state, keep
        the sensor errors (estimates and covariance) and align again (in motion, or at a standstill)."""
        keep = self._sensor_state()
        self.counts['realigns'] += 1
        self.b_a, self.b_g, self.s_a, self.s_g = keep['b_a'], keep['b_g'], keep['s_a'], keep['s_g']
        self.sd = None
        self.kf = None
        self._kept = keep
        self._next_out_ns = None
        self._t_epoch_ns = None
        self._new_aligners('imu_gap')
        self.alignment['gap_end_s'] = int(t_ns) * 1e-9

    def _start_nav(self, t_ns: int, lla, vel_n, quat_nb, sig_tilt, sig_head, sig_pos,
                   sig_vel: float | None = None, cov_att=None) -> None:
        c = self.cfg
        self.sd = Strapdown(lla, vel_n, quat_nb, self.k)
        sig_vel = c['sigma_vel_mps'] if sig_vel is None else sig_vel
        P0 = np.concatenate([np.full(2, sig_pos) ** 2, [max(sig_pos, c['sigma_pos_m']) ** 2],
                             np.full(3, sig_vel ** 2),
                             [sig_tilt ** 2, sig_tilt ** 2, sig_head ** 2],
                             np.full(3, c['sigma_accel_bias'] ** 2),
                             np.full(3, c['sigma_gyro_bias'] ** 2)])
        if self._sf:
            P0 = np.concatenate([P0, np.full(3, c['sigma_accel_scale'] ** 2),
                                 np.full(3, c['sigma_gyro_scale'] ** 2)])
        self._gps_states = c['gps_gm_tau_s'] > 0.0
        if self._gps_states:
            self._gps_gm_sigma = np.asarray(c['gps_gm_sigma_enu_m'], float)
            P0 = np.concatenate([P0, self._gps_gm_sigma ** 2])
        if cov_att is not None:
            # in-motion alignment: tilt and heading errors are correlated (the fit's covariance)
            P0 = np.diag(P0)
            P0[ATT, ATT] = 0.5 * (cov_att + cov_att.T) + np.eye(3) * 1e-12
        if self._kept is not None:
            # re-alignment: the sensor errors are what the filter had learnt, not the start values
            idx = self._kept['idx']
            P0 = np.diag(P0) if P0.ndim == 1 else P0
            P0[np.ix_(idx, idx)] = self._kept['P']
            self._kept = None
        self.kf = ErrorStateFilter(P0, c['covariance_form'], c['robust'], c['lever_arm_b'],
                                   n_nav=self.n_nav)
        self._t_epoch_ns = int(t_ns)
        self._t_major_ns = int(t_ns)
        self._c_sum, self._c_count = np.zeros((3, 3)), 0
        # 21 states: epoch sums of C_nb diag(dv_b), C_nb diag(dtheta_b) per major interval, and the
        # increments of a major interval not yet completed (carried into the next segment)
        self._cf_sum, self._cw_sum = np.zeros((3, 3)), np.zeros((3, 3))
        self._sf_carry = np.zeros((2, 3))
        self._th_epoch = np.zeros(3)        # body rotation over the epoch (misalignment noise)
        self._epoch_state = (self.sd.lla, self.sd.vel_n)
        self._next_out_ns = int(t_ns)

    # -- inputs -----------------------------------------------------------------------------------
    def add_gps_fix(self, t_ns, lla, sigma_enu, status=0) -> None:
        """Queue GPS fixes: ``t_ns`` (m,), ``lla`` (m, 3) rad/m, ``sigma_enu`` (m, 3) m, ``status`` (m,)."""
        t_ns = np.atleast_1d(np.asarray(t_ns, np.int64))
        lla = np.asarray(lla, float).reshape(-1, 3)
        sig = np.broadcast_to(np.asarray(sigma_enu, float), (t_ns.size, 3)) if np.ndim(sigma_enu) < 2 \
            else np.asarray(sigma_enu, float).reshape(-1, 3)
        status = np.broadcast_to(np.asarray(status, int), t_ns.shape)
        for i in range(t_ns.size):
            self._gps_pos.append((int(t_ns[i]), lla[i].copy(), sig[i].copy(), int(status[i])))
        self._gps_pos = deque(sorted(self._gps_pos, key=lambda e: e[0]))
        self._pump()

    def add_gps_vel(self, t_ns, vel_n, sigma) -> None:
        """Queue GPS velocities: ``t_ns`` (m,), ``vel_n`` (m, 3) ENU m/s, ``sigma`` (m, 3) or scalar."""
        if not self.cfg['use_gps_velocity']:
            return
        t_ns = np.atleast_1d(np.asarray(t_ns, np.int64))
        vel = np.asarray(vel_n, float).reshape(-1, 3)
        sig = np.broadcast_to(np.asarray(sigma, float), (t_ns.size, 3)) if np.ndim(sigma) < 2 \
            else np.asarray(sigma, float).reshape(-1, 3)
        for i in range(t_ns.size):
            self._gps_vel.append((int(t_ns[i]), vel[i].copy(), sig[i].copy(), 0))
        self._gps_vel = deque(sorted(self._gps_vel, key=lambda e: e[0]))
        self._pump()

    def add_imu(self, t_ns, dtheta_b, dv_b) -> None:
        """Add IMU samples (arrays (n,), (n, 3), (n, 3); n = 1 for a node). Bad samples (non-finite,
        duplicated or out-of-order stamps) are dropped and counted; a backwards time jump of more
        than 1 s resets the processor. Any chunking gives the same numbers; a few samples may wait
        for a major interval to fill (:meth:`flush` processes them)."""
        t_ns = np.atleast_1d(np.asarray(t_ns, np.int64))
        th = np.asarray(dtheta_b, float).reshape(-1, 3)
        dv = np.asarray(dv_b, float).reshape(-1, 3)
        if t_ns.size <= 16:
            # node path: scalar checks into a staging list (numpy per call costs more than the work)
            for k in range(t_ns.size):
                tk = int(t_ns[k])
                if self._last_in is not None and tk < self._last_in - JUMP_BACK_NS:
                    self.reset()
                row_t, row_v = th[k].tolist(), dv[k].tolist()
                if not all(map(math.isfinite, row_t + row_v)):
                    self.counts['imu_nonfinite'] += 1
                    continue
                if self._last_in is not None and tk <= self._last_in:
                    self.counts['imu_dropped_bad_dt'] += 1
                    continue
                self._last_in = tk
                self._stage.append((tk, row_t, row_v))
            if len(self._stage) >= self.k:
                self.flush()
            return
        self._flush_stage()
        last = self._last_in
        if last is not None and t_ns.size and t_ns[0] < last - JUMP_BACK_NS:
            self.reset()
            last = None
        # per-sample validity: finite, strictly increasing stamps (against the running maximum)
        ok = np.all(np.isfinite(th), axis=1) & np.all(np.isfinite(dv), axis=1)
        self.counts['imu_nonfinite'] += int((~ok).sum())
        floor = last if last is not None else int(t_ns[0]) - 1
        running = np.maximum.accumulate(np.where(ok, t_ns, np.iinfo(np.int64).min))
        prev_max = np.maximum(np.concatenate([[floor], running[:-1]]), floor)
        mono = t_ns > prev_max
        self.counts['imu_dropped_bad_dt'] += int((ok & ~mono).sum())
        ok &= mono
        if ok.any():
            self._last_in = int(t_ns[ok][-1])
        self._in_t = np.concatenate([self._in_t, t_ns[ok]])
        self._in_th = np.concatenate([self._in_th, th[ok]])
        self._in_dv = np.concatenate([self._in_dv, dv[ok]])
        self._pump()

    def _flush_stage(self) -> None:
        if self._stage:
            st = self._stage
            self._stage = []
            self._in_t = np.concatenate([self._in_t, np.array([r[0] for r in st], np.int64)])
            self._in_th = np.concatenate([self._in_th, np.array([r[1] for r in st])])
            self._in_dv = np.concatenate([self._in_dv, np.array([r[2] for r in st])])

    def flush(self) -> None:
        """Process every staged sample now (end of data, or before reading outputs live)."""
        self._flush_stage()
        self._pump()

    def add_primary_echo(self, seq: int, t_from_ns: int, gyro_drift_b, accel_bias_b) -> None:
        """Tight coupling: the primary applied these totals to its samples from ``t_from_ns`` on."""
        g, a = np.asarray(gyro_drift_b, float), np.asarray(accel_bias_b, float)
        t_from_ns = int(t_from_ns)
        if (self._t_last_ns is not None and t_from_ns < self._t_last_ns - JUMP_BACK_NS
                and not np.any(g) and not np.any(a)):
            # "nothing applied" from well before what we processed: the primary reset on a
            # backwards jump not yet seen here (our reset assumes the same), or a stale start-up
            # echo (superseded): reconciling it would rotate the old pass by the whole jump
            self.counts['echo_skipped_jump'] += 1
            return
        if self._t_last_ns is not None and self.sd is not None and t_from_ns <= self._t_last_ns:
            # samples (t_from, t_last] were processed assuming the previous value: reconcile
            old_g, old_a = self._applied_at(t_from_ns)
            span = (self._t_last_ns - t_from_ns) * 1e-9
            if np.any(g != old_g) or np.any(a != old_a):
                rot = Rotation.from_rotvec((g - old_g) * span)
                q = (Rotation.from_quat(self.sd.quat_nb) * rot).as_quat()
                vel = self.sd.vel_n + Rotation.from_quat(q).apply((a - old_a) * span)
                self.sd.set_state(self.sd.lla, vel, q)
                self.counts['late_echo_fixups'] += 1
        self._echo = [e for e in self._echo if e[0] < t_from_ns] + [(t_from_ns, int(seq), g, a)]
        self._echo_seen = True
        if self._pending_request is not None and seq >= self._pending_request.seq:
            self._pending_request = None
        self._pump()

    def feedback_request(self) -> FeedbackRequest | None:
        """Tight coupling: a new cumulative request when one is due (else None)."""
        if self.cfg['coupling'] != 'tight' or self.sd is None or self._t_last_ns is None:
            return None
        due = self._next_feedback_ns
        if due is not None and self._t_last_ns < due:
            return None
        self._next_feedback_ns = self._t_last_ns + int(self.cfg['feedback_period_s'] * 1e9)
        self._feedback_seq += 1
        req = FeedbackRequest(self._feedback_seq,
                              self._t_last_ns + int(self.cfg['feedback_latency_s'] * 1e9),
                              self.b_g + self.kf.x[BG], self.b_a + self.kf.x[BA])
        self._pending_request = req
        return req

    def set_damping_mode(self, mode: str) -> None:
        """Change the damping mode at run time (``ros2 param set``), between samples: used from the
        next filter epoch. The estimate ``x`` is kept, so the corrected solution ``Y - x`` does not
        jump (open loop -> full applies the accumulated estimate to the SINS at that epoch)."""
        from limu_damping.core.secondary.damping import MODES
        if mode not in MODES:
            raise ValueError(f"damping mode {mode!r} is not one of {', '.join(MODES)}")
        self.damping.mode = mode
        self.cfg['damping_mode'] = mode

    @staticmethod
    def _echo_initial() -> list:
        """What a fresh (or reset) primary applies: nothing, for every stamp."""
        return [(-(2 ** 62), 0, np.zeros(3), np.zeros(3))]

    def reset(self) -> None:
        """Forget the navigation state (backwards time jump: looped bag).

        Tight coupling: the primary resets on the same jump (module docstring), so the echoes of the
        old pass no longer describe what it applies to the stamps coming now: they are forgotten and
        nothing is assumed applied until its next echo. The request sequence number keeps counting
        (the primary obeys only newer requests of this session)."""
        self.counts['resets'] += 1
        self._gps_pos.clear()
        self._gps_vel.clear()
        self._next_feedback_ns = None
        self._pending_request = None
        self._echo = self._echo_initial()
        self._reset_nav()

    # -- the processing pump ------------------------------------------------------------------------
    def _applied_at(self, t_ns: int):
        g, a = self._echo[0][2], self._echo[0][3]
        for t_from, _, gg, aa in self._echo:
            if t_from <= t_ns:
                g, a = gg, aa
        return g, a

    def _processable(self) -> int:
        """Number of buffered IMU samples that may be processed now."""
        n = self._in_t.size
        if n == 0:
            return 0
        limit = self._in_t[-1] - self._lag_ns
        if self.cfg['coupling'] == 'tight':
            newest = self._in_t[-1]
            timeout = int(self.cfg['feedback_timeout_s'] * 1e9)
            if not self._echo_seen:
                if newest - self._in_t[0] < timeout:
                    return 0
                self._echo_seen = True
                self.counts['feedback_timeouts'] += 1
            req = self._pending_request
            if req is not None:
                if newest - req.t_apply_ns < timeout:
                    limit = min(limit, req.t_apply_ns - 1)
                else:
                    self._pending_request = None
                    self.counts['feedback_timeouts'] += 1
        return int(np.searchsorted(self._in_t, limit, side='right'))

    def _pump(self) -> None:
        n = self._processable()
        if n == 0:
            return
        t, th, dv = self._in_t[:n], self._in_th[:n], self._in_dv[:n]
        self._in_t, self._in_th, self._in_dv = self._in_t[n:], self._in_th[n:], self._in_dv[n:]
        prev = self._t_last_ns
        dt_ns = np.diff(np.concatenate([[prev if prev is not None else
                                         t[0] - int(self.cfg['nominal_dt_s'] * 1e9)], t]))
        self._t_last_ns = int(t[-1])
        dt = dt_ns * 1e-9
        self.counts['imu'] += n
        gaps = dt > self.cfg['max_gap_s']
        if gaps.any():
            self.counts['imu_gaps'] += int(gaps.sum())
            # a gap sample's increments cover one nominal interval (imu_stream rule), its dt the
            # whole gap: hold its specific force over the gap, or gravity alone is integrated over
            # it (-g * gap of vertical velocity: 100 m/s after a 10 s restart of the primary)
            dv = dv.copy()
            dv[gaps] *= (dt[gaps] / self.cfg['nominal_dt_s'])[:, None]
            before = np.concatenate([[t[0] if prev is None else prev], t[:-1]])
            self._gap_spans.extend(zip(before[gaps].tolist(), t[gaps].tolist()))
        # gaps too long for the filter to bridge in motion: re-align there (auto / in_motion)
        rg = self.cfg['realign_gap_s']
        long_gaps = (np.flatnonzero(dt > rg) if rg > 0.0 and self.cfg['alignment'] in ('auto', 'in_motion')
                     else np.zeros(0, np.int64))
        i = 0
        while i < n:
            if self.sd is None:
                i += self._align(t[i:], th[i:], dv[i:], dt[i:], gaps[i:])
                continue
            if long_gaps.size and long_gaps[0] == i:
                long_gaps = long_gaps[1:]
                if self._speed() > MOTION_SPEED_MPS:
                    self._begin_realign(int(t[i]))
                    continue
            end = int(long_gaps[0]) if long_gaps.size else n
            if end < i:
                long_gaps = long_gaps[1:]
                continue
            if end == n:
                i = self._run_segment(t, th, dv, dt, gaps, i)
            else:
                i = self._run_segment(t[:end], th[:end], dv[:end], dt[:end], gaps[:end], i)

    def _speed(self) -> float:
        """Horizontal speed of the corrected solution, m/s."""
        v = self.sd.vel_n - self.kf.x[VEL]
        return float(math.hypot(v[0], v[1]))

    def _compensated(self, seg_t, th, dv, seg_dt):
        """Increments with the sensor errors the SINS must remove (bias not applied by the primary,
        scale factors)."""
        comp_g, comp_a = self.b_g, self.b_a
        if self.cfg['coupling'] == 'tight':
            applied = [self._applied_at(int(s)) for s in (seg_t[0], seg_t[-1])]
            if any(np.any(a[0] != applied[0][0]) for a in applied):
                ag = np.array([self._applied_at(int(s))[0] for s in seg_t])
                aa = np.array([self._applied_at(int(s))[1] for s in seg_t])
            else:
                ag, aa = applied[0]
            comp_g, comp_a = self.b_g - ag, self.b_a - aa
        th_c = th - comp_g * seg_dt[:, None]
        dv_c = dv - comp_a * seg_dt[:, None]
        if self._sf:
            # measured = (1 + s) true + b dt  ->  true = (measured - b dt) / (1 + s)
            th_c /= 1.0 + self.s_g
            dv_c /= 1.0 + self.s_a
        return th_c, dv_c

    def _drop_gps_until(self, t_end_ns: int, keep_fixes: bool) -> None:
        """Discard GPS up to the navigation start (fixes kept for the initial position)."""
        while self._gps_pos and self._gps_pos[0][0] <= t_end_ns:
            e = self._gps_pos.popleft()
            if keep_fixes and e[3] >= 0 and np.all(np.isfinite(e[1])):
                self._align_gps.append(e[1])
        while self._gps_vel and self._gps_vel[0][0] <= t_end_ns:
            self._gps_vel.popleft()

    def _align(self, t, th, dv, dt, gaps) -> int:
        """Initial state from samples ``t`` on; returns how many samples it consumed."""
        c = self.cfg
        if c['alignment'] == 'parameters':
            t0 = int(t[0] - int(round(dt[0] * 1e9)))
            self._drop_gps_until(t0, False)
            q = attitude_from_euler(*c['initial_rpy'])
            self._start_nav(t0, c['initial_lla'], c['initial_vel_n'], q,
                            c['sigma_tilt_rad'], c['sigma_heading_rad'], c['sigma_pos_m'])
            return 0
        if c['alignment'] == 'stationary':
            return self._align_stationary(t, th, dv, dt)
        return self._align_auto(t, th, dv, dt, gaps)

    def _align_stationary(self, t, th, dv, dt) -> int:
        c = self.cfg
        need = c['alignment_duration_s'] - self._aligner.accumulated_s
        cum = np.cumsum(dt)
        j = min(int(np.searchsorted(cum, need - 1e-9)) + 1, t.size)
        self._aligner.add(th[:j], dv[:j], dt[:j])
        self._drop_gps_until(int(t[j - 1]), True)
        if self._aligner.duration_s < c['alignment_duration_s'] - 1e-6:
            return t.size
        self._start_stationary(int(t[j - 1]))
        return j

    def _start_stationary(self, t_ns: int) -> None:
        c = self.cfg
        res = self._aligner.result()
        lla = np.asarray(c['initial_lla'], float)
        sig_pos = c['sigma_pos_m']
        # the rule (limu_damping.offline.process.secondary_values): fixes received during the alignment give
        # the start position; the parameter is the gyrocompassing latitude and the fallback
        if self._align_gps:
            lla = np.mean(self._align_gps, axis=0)
            sig_pos = max(sig_pos / np.sqrt(len(self._align_gps)), 1.0)
        self.alignment = {'state': 'aligned', 'kind': c['alignment'], 'method': 'stationary',
                          'duration_s': res.duration_s,
                          'sigma_tilt_rad': res.sigma_tilt_rad,
                          'sigma_heading_rad': res.sigma_heading_rad, 'stationary': res.stationary,
                          'gps_fixes_used': len(self._align_gps),
                          'kept_sensor_errors': self._kept is not None}
        self._start_nav(t_ns, lla, np.zeros(3), res.quat_nb, max(res.sigma_tilt_rad, 1e-5),
                        max(res.sigma_heading_rad, 1e-4), sig_pos)

    def _restart_alignment(self, reason: str) -> None:
        """An IMU gap (or motion for the stationary aligner): what was accumulated cannot be chained
        to what follows."""
        self.counts['alignment_restarts'] += 1
        if reason == 'gap':
            self._motion.restarts['gap'] += 1
            self._motion.restart()
        self._aligner.reset()
        self._align_gps = []

    def _take_fixes(self, t_end_ns: int) -> None:
        """GPS fixes up to the processed IMU: the stationary mean and the in-motion start position."""
        q = self._gps_pos
        while q and q[0][0] <= t_end_ns:
            ts, lla, sig, status = q.popleft()
            if status >= 0 and np.all(np.isfinite(lla)):
                self._align_gps.append(lla)
                self._motion.add_gps_fix(ts, lla, sig)

    def _align_auto(self, t, th, dv, dt, gaps) -> int:
        """``auto``: the stationary aligner while nothing moves, the in-motion aligner (GPS velocity)
        when something does; ``in_motion``: the latter only. Windows restart after an IMU gap."""
        c = self.cfg
        auto = c['alignment'] == 'auto'
        n = t.size
        th_c, dv_c = self._compensated(t, th, dv, dt)
        ma, q = self._motion, self._gps_vel
        i = 0
        while i < n:
            if gaps[i]:
                # the gap sample's interval is the whole gap: a new window starts after it
                self._restart_alignment('gap')
                self._drop_gps_until(int(t[i]), False)
                i += 1
                continue
            g = np.flatnonzero(gaps[i:])
            end = i + int(g[0]) if g.size else n
            j = end
            if auto:
                need = c['alignment_duration_s'] - self._aligner.accumulated_s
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
                    self._align_gps = []
                elif self._aligner.duration_s >= c['alignment_duration_s'] - 1e-6:
                    res = self._aligner.result()
                    if res.stationary:
                        self._start_stationary(int(t[i - 1]))
                        self._drop_gps_until(int(t[i - 1]), False)
                        return i
                    self._aligner.reset()
                    self._align_gps = []
            if solve:
                res = ma.try_align()
                if res is not None:
                    self._start_motion(res)
                    return i
                self.alignment = {'state': 'aligning', 'kind': c['alignment'],
                                  'moving': self._moving, **ma.status()}
                if self._kept is not None:
                    self.alignment['reason'] = 'imu_gap'
        return n

    def _start_motion(self, res) -> None:
        c = self.cfg
        lla, sig_pos = res.lla, res.sigma_pos_m
        if lla is None:
            lla, sig_pos = np.asarray(c['initial_lla'], float), c['sigma_pos_m']
        self.alignment = {'state': 'aligned', 'kind': c['alignment'], 'method': res.method,
                          'duration_s': res.duration_s, 'sigma_tilt_rad': res.sigma_tilt_rad,
                          'sigma_heading_rad': res.sigma_heading_rad, 'stationary': False,
                          'residual_rms_mps': res.solution.residual_rms_mps,
                          'excitation_mps': res.solution.excitation_mps,
                          'gps_vel_used': res.solution.n_pairs + 1,
                          'kept_sensor_errors': self._kept is not None,
                          'restarts': dict(self._motion.restarts)}
        self._drop_gps_until(res.t_ns, False)
        self._start_nav(res.t_ns, lla, res.vel_n, res.quat_nb, max(res.sigma_tilt_rad, 1e-5),
                        max(res.sigma_heading_rad, 1e-4), max(sig_pos, 1.0),
                        max(res.sigma_vel_mps, c['sigma_vel_mps']),
                        None if res.method == 'gps_course' else res.solution.cov_att)

    def _run_segment(self, t, th, dv, dt, gaps, i) -> int:
        """Integrate from sample i up to the next epoch (or the end); returns the next index."""
        n = t.size
        t_next = self._t_epoch_ns + self._epoch_ns
        for q in (self._gps_pos, self._gps_vel):
            if q:
                t_next = min(t_next, max(q[0][0], self._t_major_ns + 1))
        # samples whose stamp reaches t_next, completed to a major boundary
        m = max(int(np.searchsorted(t, t_next, side='left')) + 1 - i, 1)
        pend = self.sd.pending
        m = -(-(m + pend) // self.k) * self.k - pend
        j = min(i + m, n)
        seg_t = t[i:j]
        seg_dt = dt[i:j]
        th_c, dv_c = self._compensated(seg_t, th[i:j], dv[i:j], seg_dt)
        if gaps[i:j].any():
            # samples were lost: widen the attitude/velocity uncertainty by the missing interval
            lost = float(seg_dt[gaps[i:j]].sum())
            Pm = self.kf.P
            Pm[ATT, ATT] += np.eye(3) * (np.radians(1.0) / 3600.0 * lost) ** 2
            Pm[VEL, VEL] += np.eye(3) * (0.01 * lost) ** 2
            self.kf.cov.P = Pm
            # and the vehicle's unseen motion over each gap (lost samples, a restarted primary): one
            # model, here, for the node and the offline tool alike
            for gap_s in seg_dt[gaps[i:j]].tolist():
                widen_for_gap(self, gap_s)
            self.counts['gaps_widened'] += int(gaps[i:j].sum())
        base = self.sd.samples + self.sd.pending
        self._th_epoch = running_sum(self._th_epoch, th_c)
        out = self.sd.run(th_c, dv_c, seg_dt)
        if out.t.size:
            stamps = seg_t[out.sample_index - 1 - base]
            # mean attitude matrix over the epoch: the sensor-error columns of Phi integrate C_nb,
            # which turns by up to 15 deg within an epoch in a bend
            C_m = Rotation.from_quat(out.quat_nb).as_matrix()
            self._c_sum = running_sum(self._c_sum, C_m)
            self._c_count += out.t.size
            if self._sf:
                self._accumulate_sf(C_m, out.sample_index - 1 - base, th_c, dv_c)
            self._record_outputs(stamps, out)
            self._t_major_ns = int(stamps[-1])
            if self._t_major_ns >= t_next:
                self._epoch(self._t_major_ns)
        elif self._sf:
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

    def _record_outputs(self, stamps, out) -> None:
        """Output-grid solutions within this segment, corrected by x(t) = x + (t - t_i) F x."""
        if self._out_ns <= 0 or stamps.size == 0 or stamps[-1] < self._next_out_ns:
            return
        # the first major epoch at or after each output grid time
        grid_end = int(stamps[-1])
        n_grid = (grid_end - self._next_out_ns) // self._out_ns + 1
        grid = self._next_out_ns + self._out_ns * np.arange(n_grid, dtype=np.int64)
        ks = np.unique(np.searchsorted(stamps, grid, side='left'))
        ts = stamps[ks]
        dt = (ts - self._t_epoch_ns) * 1e-9
        x = self.kf.x[None, :] + dt[:, None] * (self._F @ self.kf.x)[None, :]
        q = (Rotation.from_rotvec(x[:, ATT]) * Rotation.from_quat(out.quat_nb[ks])).as_quat()
        sig = np.sqrt(np.maximum(self.kf.cov.diag[:N_STATES], 0.0))
        self._outs.append((ts, lla_remove_error(out.lla[ks], x[:, POS]), out.vel_n[ks] - x[:, VEL], q,
                           np.tile(sig, (ks.size, 1)), self.b_g + x[:, BG], self.b_a + x[:, BA]))
        last = int(ts[-1])
        self._next_out_ns = self._next_out_ns + self._out_ns * ((last - self._next_out_ns)
                                                                // self._out_ns + 1)

    def _epoch(self, t_ns: int) -> None:
        T = (t_ns - self._t_epoch_ns) * 1e-9
        if T <= 0.0:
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
        if self._sf:
            C_f, C_w = self._cf_sum / T, self._cw_sum / T
            self._cf_sum, self._cw_sum = np.zeros((3, 3)), np.zeros((3, 3))
        else:
            C_f = C_w = None
        F, G = system_matrices(lla_m, vel_m, C_mean, f_n, self.noise, C_f, C_w)
        qc = self.noise.qc(self._sf)
        if self._gps_states:
            F, G, qc = augment_gps(F, G, qc, self.cfg['gps_gm_tau_s'], self._gps_gm_sigma)
        Phi, Qd = discretize(F, G, qc, T)
        sig_m = self.noise.gyro_misalignment_sigma
        if sig_m > 0.0:
            # unmodelled gyro misalignment: axis i sees sum_j m_ij dtheta_j (j != i); taken as white
            # per epoch with m_ij ~ N(0, sig_m^2): the attitude uncertainty grows in the turns
            d2 = self._th_epoch ** 2
            var = sig_m ** 2 * (d2.sum() - d2)
            Qd[ATT, ATT] += (C_mean * var[None, :]) @ C_mean.T
        self._th_epoch = np.zeros(3)
        p_prev = self.kf.cov.diag
        self.kf.predict(Phi, Qd)
        x_prior, u = self.damping.propagate(self.kf.x, Phi, T, p_prev)
        self.kf.x = x_prior
        if np.any(u != 0.0):
            self._apply_correction(u)
        self._F = F
        self._t_epoch_ns = t_ns
        # measurements whose stamp has been reached
        flagged, updated = False, False
        for q, kind in ((self._gps_pos, 'pos'), (self._gps_vel, 'vel')):
            while q and q[0][0] <= t_ns:
                ts, val, sig, status = q.popleft()
                if any(a < ts < b for a, b in self._gap_spans):
                    self.counts['gps_in_imu_gap'] += 1   # no SINS state to compare it with
                    continue
                back = (t_ns - ts) * 1e-9
                if back > self.cfg['filter_period_s'] + 1e-9:
                    self.counts['gps_late'] += 1
                if back > 10.0:
                    self.counts['gps_stale_dropped'] += 1
                    continue
                if kind == 'pos':
                    if self._gps_states:
                        # the fix's sigma is the total; its correlated part is a filter state
                        sig = np.sqrt(np.maximum(sig ** 2 - self._gps_gm_sigma ** 2, (0.3 * sig) ** 2))
                    lla_at = lla_add_enu(self.sd.lla, -self.sd.vel_n * back)
                    rep = self.kf.update_position(lla_at, C_nb, val, sig, status)
                else:
                    rep = self.kf.update_velocity(self.sd.vel_n, C_nb, self.sd.omega_ib_b, val, sig,
                                                  status)
                if rep.accepted:
                    updated = True
                    flagged |= rep.flagged
                    self._innov.append((ts, kind, rep.innovation, rep.beta, rep.flagged, rep.nis))
        if updated:
            self.damping.adapt(self.kf.x, self.kf.cov.diag, flagged)
        self._epoch_state = (self.sd.lla, self.sd.vel_n)
        self._lam_trace.append((t_ns, self.damping.current_lambda()))
        self._record_epoch(t_ns)
        self.counts['epochs'] += 1

    def _record_epoch(self, t_ns: int) -> None:
        """Corrected solution and 15-state covariance after the epoch's updates (for NEES)."""
        x = self.kf.x
        q = (Rotation.from_rotvec(x[ATT]) * Rotation.from_quat(self.sd.quat_nb)).as_quat()
        P = self.kf.P
        sf = np.concatenate([self.s_a + x[SA], self.s_g + x[SG]]) if self._sf else np.zeros(6)
        self._epochs.append((t_ns, lla_remove_error(self.sd.lla, x[POS]), self.sd.vel_n - x[VEL], q,
                             self.b_g + x[BG], self.b_a + x[BA], P[:N_STATES, :N_STATES], sf,
                             P[:self.n_nav, :self.n_nav]))

    def _apply_correction(self, u: np.ndarray) -> None:
        lla = lla_remove_error(self.sd.lla, u[POS])
        vel = self.sd.vel_n - u[VEL]
        q = (Rotation.from_rotvec(u[ATT]) * Rotation.from_quat(self.sd.quat_nb)).as_quat()
        self.sd.set_state(lla, vel, q)
        self.b_a = self.b_a + u[BA]
        self.b_g = self.b_g + u[BG]
        if self._sf:
            self.s_a = self.s_a + u[SA]
            self.s_g = self.s_g + u[SG]

    # -- outputs -----------------------------------------------------------------------------------
    def outputs(self, clear: bool = True) -> NavOutputs:
        """Navigation solutions recorded since the last call (``clear``) or since the start."""
        rows = self._outs
        if clear:
            self._outs = []
        if not rows:
            z3 = np.zeros((0, 3))
            return NavOutputs(np.zeros(0, np.int64), z3, z3, np.zeros((0, 4)), np.zeros((0, 15)),
                              z3, z3, None if self.kf is None else self.kf.P)
        cols = [np.concatenate(c) for c in zip(*rows)]
        return NavOutputs(cols[0].astype(np.int64), *cols[1:], P=self.kf.P)

    def lambda_trace(self, clear: bool = True):
        """``(t_ns (m,), Lambda (m, n))`` at every filter epoch (n = 15, or 21 with scale factors)."""
        rows = self._lam_trace
        if clear:
            self._lam_trace = []
        if not rows:
            return np.zeros(0, np.int64), np.zeros((0, self.n_nav))
        return np.array([r[0] for r in rows], np.int64), np.array([r[1] for r in rows])

    def epoch_solutions(self, clear: bool = True) -> dict:
        """At every filter epoch, after its updates: ``t_ns`` (m,), corrected ``lla``, ``vel_n``,
        ``quat_nb``, total ``gyro_bias_b`` / ``accel_bias_b`` estimates and the 15-state covariance
        ``P`` (m, 15, 15) of their errors -- what a NEES against truth needs. Sign convention of the
        error vector ``e`` for ``e^T P^-1 e``: the navigation part is corrected minus true (ENU metres
        by :func:`~limu_damping.core.secondary.error_model.position_error_enu`, m/s, ``psi`` with
        ``C_corr = exp(-[psi x]) C_true``), and the sensor part is **true minus estimated** bias
        (the error states are residual sensor errors): mixing the two conventions inflates the NEES
        through the attitude/bias correlations. Also ``scale_b`` (m, 6): the total accelerometer and
        gyro scale-factor estimates (zeros without the 21-state model), and ``P_nav`` (m, n, n): the
        covariance of all n (15 or 21) model states, same order as the error-state vector."""
        rows = self._epochs
        if clear:
            self._epochs = []
        keys = ('t_ns', 'lla', 'vel_n', 'quat_nb', 'gyro_bias_b', 'accel_bias_b', 'P', 'scale_b',
                'P_nav')
        if not rows:
            return {k: np.zeros((0,)) for k in keys}
        out = {k: np.array(v) for k, v in zip(keys, zip(*rows))}
        out['t_ns'] = out['t_ns'].astype(np.int64)
        return out

    def innovations(self, clear: bool = True) -> list:
        """``(t_ns, kind, innovation (3,), beta (3,), flagged, nis)`` of every GPS update."""
        rows = self._innov
        if clear:
            self._innov = []
        return rows

    def diagnostics(self) -> dict:
        """Status for /diagnostics: mode, Lambda, innovation statistics, counts, alignment."""
        d = {'mode': self.damping.mode, 'coupling': self.cfg['coupling'],
             'lambda': self.damping.current_lambda().tolist(), 'alignment': dict(self.alignment),
             'counts': dict(self.counts)}
        if self.kf is not None:
            d['filter_counts'] = dict(self.kf.counts)
            d['mean_nis_pos'] = self.kf.mean_nis('pos')
            d['mean_nis_vel'] = self.kf.mean_nis('vel')
            # NEES-like online consistency: mean NIS per degree of freedom (1 when consistent)
            nis = [v for v in (d['mean_nis_pos'], d['mean_nis_vel']) if np.isfinite(v)]
            d['nis_per_dof'] = float(np.mean(nis)) / 3.0 if nis else float('nan')
            d['sigma_pos_m'] = np.sqrt(self.kf.cov.diag[POS]).tolist()
            d['gyro_bias_b'] = (self.b_g + self.kf.x[BG]).tolist()
            d['accel_bias_b'] = (self.b_a + self.kf.x[BA]).tolist()
            if self._sf:
                d['accel_scale_b'] = (self.s_a + self.kf.x[SA]).tolist()
                d['gyro_scale_b'] = (self.s_g + self.kf.x[SG]).tolist()
            d['feedback_seq'] = self._feedback_seq
        return d
