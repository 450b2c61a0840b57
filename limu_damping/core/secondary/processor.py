"""SecondaryProcessor: SINS + robust error-state filter + closed-loop damping + integrated feedback.

The algorithm: docs/algorithms.md, Strapdown mechanization; Error-state model; Damping; Tight coupling.

Data flow (all times int64 ns of the IMU/GPS stamps; an IMU sample covers (t_{k-1}, t_k])::

    add_gps_fix / add_gps_vel  -> GpsQueue (time-ordered)
    add_imu(t_ns, dtheta_b, dv_b) -> ImuStaging (checks, buffer)
        -> the pump: as far as the lag and the coupling hold allow (CouplingLedger)
        -> alignment (AlignmentSupervisor), or the initial state from parameters
        -> EpochFilter: bias compensation (what the primary did not already apply) and, with
           ``scale_factor_states``, scale-factor compensation ``(inc - b dt) / (1 + s)``; the
           strapdown (two-speed, K samples per major update); IMU gaps widen the covariance
           (gap_model); at each filter epoch (every ``filter_period_s`` and at every GPS stamp, on a
           major boundary): covariance predict, damping, the GPS updates whose stamp has been reached
        -> NavOutputSampler at ``output_period_s``: the nav solution corrected by the current
           estimate, ``Y - x(t)`` with ``x(t) = x + (t - t_i) F x`` between epochs
        -> EvaluationRecorder (``record=True``): per-epoch solutions, Lambda, innovations

The IMU is processed up to ``imu_lag_s`` behind the newest IMU stamp so that GPS messages that arrive
late (live nodes) are still applied at their own stamp in time order; batch callers add the GPS first
(or use lag 0). A GPS stamp older than the processed IMU is applied at the current epoch with the SINS
extrapolated back by the velocity (counted as ``gps_late``).

Divergence (:mod:`limu_damping.core.secondary.divergence`: physical limits, the NIS over a window)
drops the navigation and aligns again from scratch (``counts['divergences']``).
Alignment: :mod:`limu_damping.core.secondary.alignment_supervisor`; an IMU gap longer than
``realign_gap_s`` while moving drops the navigation state, keeps the sensor errors and aligns again
(``counts['realigns']``); the feedback exchange goes on untouched (no request while aligning).
Integrated processing (``coupling``): ``loose`` subtracts the sensor-error estimates inside the SINS;
``tight`` also sends them to the primary level, by the protocol of
:mod:`limu_damping.core.common.coupling` (:attr:`SecondaryProcessor.coupling` is this end of it).
A backwards time jump of more than :data:`JUMP_BACK_NS` (looped bag) resets the processor.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from limu_damping.core.common.coupling import JUMP_BACK_NS, CouplingLedger, FeedbackEcho, FeedbackRequest
from limu_damping.core.secondary.alignment import euler_from_quat
from limu_damping.core.secondary.alignment_supervisor import ALIGNMENTS, MOTION_SPEED_MPS, AlignmentSupervisor
from limu_damping.core.secondary.damping import MODES, Damping
from limu_damping.core.secondary.epoch_filter import EpochFilter
from limu_damping.core.secondary.error_model import BA, BG, POS, SA, SG, NoiseModel
from limu_damping.core.secondary.gps_queue import GpsQueue
from limu_damping.core.secondary.recorders import EvaluationRecorder, NavOutputs, NavOutputSampler
from limu_damping.core.secondary.staging import SMALL_CALL, ImuStaging
from limu_damping.params.secondary import SecondaryConfig, secondary_config

__all__ = ['SecondaryProcessor', 'NavOutputs', 'JUMP_BACK_NS', 'ALIGNMENTS', 'MOTION_SPEED_MPS']


class SecondaryProcessor:
    """The secondary-processing loop (module docstring).

    Parameters
    ----------
    config : SecondaryConfig, optional
        From :func:`limu_damping.params.secondary.secondary_config`; None: its defaults.
    record : bool
        Keep the evaluation records (:meth:`epoch_solutions`, :meth:`lambda_trace`,
        :meth:`innovations`); off for a node, which would only accumulate them.
    """

    def __init__(self, config: SecondaryConfig | None = None, *, record: bool = False):
        self.config = config if config is not None else secondary_config()
        c = self.config
        if c.coupling.mode not in ('loose', 'tight'):
            raise ValueError(f"coupling {c.coupling.mode!r} is not 'loose' or 'tight'")
        self.noise = NoiseModel.from_config(c.noise)
        self.n_nav = EpochFilter.n_states(c)
        d = c.damping
        self.damping = Damping(d.mode, list(d.lambdas), t_ref_s=c.timing.filter_period_s,
                               lambda_min=d.lambda_min, lambda_max=d.lambda_max, s0=d.s0,
                               m_process=d.m_process, mean_reversion=d.mean_reversion,
                               skip_ratio=d.skip_ratio, n_states=self.n_nav)
        self._lag_ns = int(round(c.timing.imu_lag_s * 1e9))
        self.counts = {'imu': 0, 'imu_dropped_bad_dt': 0, 'imu_nonfinite': 0, 'imu_gaps': 0,
                       'resets': 0, 'epochs': 0, 'gps_late': 0, 'gps_stale_dropped': 0, 'gps_in_imu_gap': 0,
                       'late_echo_fixups': 0, 'feedback_timeouts': 0, 'echo_skipped_jump': 0,
                       'gaps_widened': 0, 'realigns': 0, 'alignment_restarts': 0, 'divergences': 0,
                       'alignment_gaps_bridged': 0}
        self.gps = GpsQueue(c.gps.use_velocity)
        self.coupling = CouplingLedger(c.coupling, self.counts)
        self.staging = ImuStaging(c.timing.minor_per_major, self.counts, self.reset)
        self.sampler = NavOutputSampler(int(round(c.timing.output_period_s * 1e9)))
        self.recorder = EvaluationRecorder() if record else None
        self.filter = EpochFilter(c, self.noise, self.damping, self.gps, self.counts, self.sampler,
                                  self.recorder)
        self.supervisor = AlignmentSupervisor(c, self.noise, self.gps, self.counts)
        self._t_last_ns: int | None = None
        #: every start of the navigation (first alignment, re-alignments, starts after a reset)
        self.alignment_log: list[dict] = []

    # -- state seen from outside ------------------------------------------------------------------
    @property
    def sd(self):
        """The strapdown (None while aligning)."""
        return self.filter.sd

    @property
    def kf(self):
        """The error-state filter (None while aligning)."""
        return self.filter.kf

    @property
    def b_g(self) -> np.ndarray:
        """Total gyro-drift estimate applied (SINS + primary), rad/s."""
        return self.filter.b_g

    @property
    def b_a(self) -> np.ndarray:
        return self.filter.b_a

    @property
    def alignment(self) -> dict:
        """Alignment status: which aligner, its window and sigmas."""
        return self.supervisor.status

    # -- inputs -----------------------------------------------------------------------------------
    def add_gps_fix(self, t_ns, lla, sigma_enu, status=0) -> None:
        """Queue GPS fixes: ``t_ns`` (m,), ``lla`` (m, 3) rad/m, ``sigma_enu`` (m, 3) m, ``status`` (m,)."""
        self.gps.add_fixes(t_ns, lla, sigma_enu, status)
        self._pump()

    def add_gps_vel(self, t_ns, vel_n, sigma) -> None:
        """Queue GPS velocities: ``t_ns`` (m,), ``vel_n`` (m, 3) ENU m/s, ``sigma`` (m, 3) or scalar."""
        if self.gps.add_velocities(t_ns, vel_n, sigma):
            self._pump()

    def add_imu(self, t_ns, dtheta_b, dv_b) -> None:
        """Add IMU samples (arrays (n,), (n, 3), (n, 3); n = 1 for a node). Bad samples (non-finite,
        duplicated or out-of-order stamps) are dropped and counted; a backwards time jump of more
        than 1 s resets the processor. Any chunking gives the same numbers; a few samples may wait
        for a major interval to fill (:meth:`flush` processes them). A jump back inside an array
        call resets at that sample, as per sample."""
        t = np.atleast_1d(np.asarray(t_ns, np.int64))
        if t.size > SMALL_CALL:                 # smaller calls are checked sample by sample
            cut = self.staging.first_jump(t, dtheta_b, dv_b)
            if cut is not None:
                th = np.asarray(dtheta_b, float).reshape(-1, 3)
                dv = np.asarray(dv_b, float).reshape(-1, 3)
                self.add_imu(t[:cut], th[:cut], dv[:cut])
                self.add_imu(t[cut:], th[cut:], dv[cut:])
                return
        if self.staging.add(t, dtheta_b, dv_b):
            self.flush()

    def flush(self) -> None:
        """Process every staged sample now (end of data, or before reading outputs live)."""
        self.staging.unstage()
        self._pump()

    def add_primary_echo(self, seq: int, t_from_ns: int, gyro_drift_b, accel_bias_b) -> None:
        """Tight coupling: the primary applied these totals to its samples from ``t_from_ns`` on."""
        g, a = np.asarray(gyro_drift_b, float), np.asarray(accel_bias_b, float)
        t_from_ns = int(t_from_ns)
        t_last = self._t_last_ns
        if self.coupling.is_jump_echo(t_from_ns, g, a, t_last):
            # reconciling it would rotate the previous pass by the whole jump
            self.counts['echo_skipped_jump'] += 1
            return
        if t_last is not None and self.sd is not None and t_from_ns <= t_last:
            # samples (t_from, t_last] were processed assuming the previous value: reconcile
            old_g, old_a = self.coupling.applied_at(t_from_ns)
            if np.any(g != old_g) or np.any(a != old_a):
                self.filter.reconcile_echo(g - old_g, a - old_a, (t_last - t_from_ns) * 1e-9)
                self.counts['late_echo_fixups'] += 1
        self.coupling.record_echo(seq, t_from_ns, g, a)
        self._pump()

    def add_echo(self, echo: FeedbackEcho, session: str) -> int:
        """Tight coupling: an echo of the primary (with its previous step, fed first when it is not
        known yet: :meth:`CouplingLedger.steps_to_feed`) for this secondary's ``session``; returns
        the number of steps recorded."""
        steps = self.coupling.steps_to_feed(echo)
        for st in steps:
            self.add_primary_echo(st.seq_for(session), st.t_from_ns, st.gyro_drift_b, st.accel_bias_b)
        return len(steps)

    def feedback_request(self) -> FeedbackRequest | None:
        """Tight coupling: a new cumulative request when one is due (else None)."""
        if self.sd is None or self._t_last_ns is None:
            return None
        sigma_g = np.sqrt(np.maximum(np.diag(self.kf.P)[BG], 0.0))
        return self.coupling.request(self._t_last_ns, self.b_g + self.kf.x[BG], self.b_a + self.kf.x[BA],
                                     sigma_g)

    def set_damping_mode(self, mode: str) -> None:
        """Change the damping mode at run time (``ros2 param set``), between samples: used from the
        next filter epoch. The estimate ``x`` is kept, so the corrected solution ``Y - x`` does not
        jump (open loop -> full applies the accumulated estimate to the SINS at that epoch)."""
        if mode not in MODES:
            raise ValueError(f"damping mode {mode!r} is not one of {', '.join(MODES)}")
        self.damping.mode = mode
        self.config = dataclasses.replace(self.config,
                                          damping=dataclasses.replace(self.config.damping, mode=mode))

    def reset(self) -> None:
        """Forget the navigation state (backwards time jump: looped bag); with tight coupling the
        ledger assumes what the reset primary applies (:meth:`CouplingLedger.reset`)."""
        self.counts['resets'] += 1
        self.gps.clear()
        self.coupling.reset()
        self.filter.clear()
        self.staging.clear()
        self.sampler.clear()
        if self.recorder is not None:
            self.recorder.clear()
        self.supervisor.renew()
        self._t_last_ns = None

    # -- the processing pump ------------------------------------------------------------------------
    def _processable(self) -> int:
        """Number of buffered IMU samples that may be processed now."""
        in_t = self.staging.t_ns
        if in_t.size == 0:
            return 0
        limit = self.coupling.hold_limit(int(in_t[0]), int(in_t[-1]), in_t[-1] - self._lag_ns)
        if limit is None:
            return 0
        return int(np.searchsorted(in_t, limit, side='right'))

    def _pump(self) -> None:
        n = self._processable()
        if n == 0:
            return
        c = self.config
        t, th, dv = self.staging.take(n)
        prev = self._t_last_ns
        dt_ns = np.diff(np.concatenate([[prev if prev is not None else
                                         t[0] - int(c.timing.nominal_dt_s * 1e9)], t]))
        self._t_last_ns = int(t[-1])
        dt = dt_ns * 1e-9
        self.counts['imu'] += n
        gaps = dt > c.timing.max_gap_s
        if gaps.any():
            self.counts['imu_gaps'] += int(gaps.sum())
            # a gap sample's increments cover one nominal interval (imu_stream rule), its dt the
            # whole gap: hold its specific force over the gap, or gravity alone is integrated over
            # it (-g * gap of vertical velocity: 100 m/s after a 10 s restart of the primary)
            dv = dv.copy()
            dv[gaps] *= (dt[gaps] / c.timing.nominal_dt_s)[:, None]
            before = np.concatenate([[t[0] if prev is None else prev], t[:-1]])
            self.filter.gap_spans.extend(zip(before[gaps].tolist(), t[gaps].tolist()))
        # gaps too long for the filter to bridge in motion: re-align there (auto / in_motion)
        rg = c.alignment.realign_gap_s
        long_gaps = (np.flatnonzero(dt > rg) if rg > 0.0 and c.alignment.kind in ('auto', 'in_motion')
                     else np.zeros(0, np.int64))
        i = 0
        while i < n:
            if self.sd is None:
                used, start = self.supervisor.align(t[i:], th[i:], dv[i:], dt[i:], gaps[i:],
                                                    self._compensate)
                if start is not None:
                    self.filter.start(start, self.supervisor.take_kept())
                    self.alignment_log.append(start_entry(self.alignment, start))
                    self.sampler.start(start.t_ns)
                i += used
                continue
            if long_gaps.size and long_gaps[0] == i:
                long_gaps = long_gaps[1:]
                if self.filter.speed() > MOTION_SPEED_MPS:
                    self._begin_realign(int(t[i]))
                    continue
            end = int(long_gaps[0]) if long_gaps.size else n
            if end < i:
                long_gaps = long_gaps[1:]
                continue
            if end == n:
                i = self.filter.run_segment(t, th, dv, dt, gaps, i, self.coupling)
            else:
                i = self.filter.run_segment(t[:end], th[:end], dv[:end], dt[:end], gaps[:end], i,
                                            self.coupling)
            if self.filter.diverged:
                self._on_divergence(int(t[i - 1]), self.filter.diverged)

    def _compensate(self, t, th, dv, dt):
        return self.filter.compensated(t, th, dv, dt, self.coupling)

    def _begin_realign(self, t_ns: int) -> None:
        """An IMU gap in motion too long for the filter to bridge: drop the navigation state, keep
        the sensor errors (estimates and covariance) and align again (in motion, or at a standstill)."""
        keep = self.filter.sensor_state()
        self.counts['realigns'] += 1
        self.filter.drop_navigation(keep)
        self.sampler.start(None)
        self.supervisor.renew('imu_gap', kept=keep)
        self.supervisor.status['gap_end_s'] = int(t_ns) * 1e-9

    def _on_divergence(self, t_ns: int, reason: str) -> None:
        """The navigation diverged (:mod:`~limu_damping.core.secondary.divergence`): drop it with
        the sensor-error estimates, which diverged with it, and align again from scratch."""
        self.counts['divergences'] += 1
        self.filter.clear()
        self.sampler.start(None)
        self.supervisor.renew(f'divergence: {reason}')
        self.supervisor.status['diverged_at_s'] = int(t_ns) * 1e-9

    # -- outputs -----------------------------------------------------------------------------------
    def outputs(self, clear: bool = True) -> NavOutputs:
        """Navigation solutions recorded since the last call (``clear``) or since the start."""
        return self.sampler.outputs(None if self.kf is None else self.kf.P, clear)

    def newest_output(self):
        """The newest navigation solution on the output grid, without taking it from
        :meth:`outputs`: ``(t_ns, lla (3,), vel_n (3,), quat_nb (4,), sigma (15,))`` or None."""
        return self.sampler.newest()

    def _recorder(self) -> EvaluationRecorder:
        if self.recorder is None:
            raise RuntimeError('evaluation records are off: build SecondaryProcessor(..., record=True)')
        return self.recorder

    def lambda_trace(self, clear: bool = True):
        """``(t_ns (m,), Lambda (m, n))`` at every filter epoch (n = 15, or 21 with scale factors)."""
        return self._recorder().lambda_trace(self.n_nav, clear)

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
        return self._recorder().epoch_solutions(clear)

    def innovations(self, clear: bool = True) -> list:
        """``(t_ns, kind, innovation (3,), beta (3,), flagged, nis)`` of every GPS update."""
        return self._recorder().innovations(clear)

    def diagnostics(self) -> dict:
        """Status for /diagnostics: mode, Lambda, innovation statistics, counts, alignment."""
        d = {'mode': self.damping.mode, 'coupling': self.config.coupling.mode,
             'lambda': self.damping.current_lambda().tolist(), 'alignment': dict(self.alignment),
             'counts': dict(self.counts)}
        if self.damping.mode == 'adaptive':
            d['adaptive'] = self.damping.stats()
        d['gps_noise'] = self.filter.gps_noise.stats()
        kf = self.kf
        if kf is not None:
            d['filter_counts'] = dict(kf.counts)
            d['mean_nis_pos'] = kf.mean_nis('pos')
            d['mean_nis_vel'] = kf.mean_nis('vel')
            # NEES-like online consistency: mean NIS per degree of freedom (1 when consistent)
            nis = [v for v in (d['mean_nis_pos'], d['mean_nis_vel']) if np.isfinite(v)]
            d['nis_per_dof'] = float(np.mean(nis)) / 3.0 if nis else float('nan')
            d['sigma_pos_m'] = np.sqrt(kf.cov.diag[POS]).tolist()
            d['gyro_bias_b'] = (self.b_g + kf.x[BG]).tolist()
            d['accel_bias_b'] = (self.b_a + kf.x[BA]).tolist()
            if self.filter.sf:
                d['accel_scale_b'] = (self.filter.s_a + kf.x[SA]).tolist()
                d['gyro_scale_b'] = (self.filter.s_g + kf.x[SG]).tolist()
            d['feedback_seq'] = self.coupling.seq
        return d


def start_entry(status: dict, start) -> dict:
    """One :attr:`SecondaryProcessor.alignment_log` entry: the alignment status plus the start's
    time, position and attitude with sigmas (REP-103: roll about x forward, pitch about y left,
    positive nose down, heading clockwise from North), in s, deg and m."""
    roll, pitch, yaw = np.degrees(euler_from_quat(np.asarray(start.quat_nb, float)))
    entry = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in status.items()}
    entry.update({'t_s': start.t_ns * 1e-9, 'lat_deg': float(np.degrees(start.lla[0])),
                  'lon_deg': float(np.degrees(start.lla[1])), 'alt_m': float(start.lla[2]),
                  'roll_deg': float(roll), 'pitch_deg': float(pitch),
                  'heading_deg': float((90.0 - yaw) % 360.0),
                  'sigma_tilt_deg': float(np.degrees(start.sigma_tilt)),
                  'sigma_heading_deg': float(np.degrees(start.sigma_heading))})
    if entry.get('state') == 'parameters':
        entry['method'] = 'parameters'
    return entry
