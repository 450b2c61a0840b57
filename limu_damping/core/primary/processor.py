"""Primary processing of the three gyro channels (DESIGN.md 5.2, paper Fig. 1).

Per sample: input checks -> integer angle counts -> adaptive Gram smoothing of the accumulated angle
(:class:`~limu_damping.core.primary.gram.AdaptiveSmoother`) -> drift compensation. Per epoch (``epoch_s``):
stationarity detection -> per-axis :class:`~limu_damping.core.primary.drift_filter.DriftFilter` with the
Earth-rate invariant -> new compensation (``K_omega``).

Corrected increment of axis ``a`` at sample ``k``::

    dtheta_out = q * ((y_k - y_{k-1}) + (delta_k - delta_{k-1})) + frac_k - c_a * dt_k

``y`` = cleaned angle counts, ``delta`` = smoothed minus cleaned angle (counts), ``frac`` = the part of
the raw increment below one quantum ``q`` (passed through, so nothing is lost), ``c_a`` = compensation
rate applied so far. Sums of output increments telescope: the output angle stays within the smoothing
error of the raw angle minus the compensation (bounded, not accumulating). ``dv_b`` is passed through
unchanged. :meth:`PrimaryProcessor.process` gives identical numbers for any split of the input into
calls (one sample or 10^6).

Layout: this module is the façade (construction, state resets, :meth:`PrimaryProcessor.process`,
runtime setters, diagnostics); :mod:`~limu_damping.core.primary.classify` checks and classifies the input
samples, :mod:`~limu_damping.core.primary.channels` does the per-sample channel arithmetic (compiled
and reference forms) and :mod:`~limu_damping.core.primary.epoch` the per-epoch work (stationarity,
alignment, drift filters).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from limu_damping.core.common import earth
from limu_damping.core.common.robust.update import RobustScheme
from limu_damping.core.primary import kernels as _pk
from limu_damping.core.primary.channels import ChannelMixin, _Axis, _warm_up_kernels
from limu_damping.core.primary.classify import (
    KIND_GAP,
    KIND_RESET,
    REJECT_REASONS,
    REJECTED,
    classify_block,
    classify_sample,
)
from limu_damping.core.primary.drift_filter import DriftFilter, DriftModel
from limu_damping.core.primary.epoch import N_SUMS, DriftEpoch, EpochMixin, bench_C_nb, coarse_alignment
from limu_damping.core.primary.gram import AdaptiveSmoother, AdaptiveSmootherKernel, fir_weights

__all__ = ['PrimaryProcessor', 'PrimaryOutput', 'DriftEpoch', 'REJECT_REASONS', 'bench_C_nb',
           'coarse_alignment']

_CHUNK = 1 << 16           # samples per internal batch (bounded memory; larger is not faster)
_SCALAR_MAX = 8            # calls with at most this many samples take the per-sample path


@dataclass
class PrimaryOutput:
    """Accepted samples of one :meth:`PrimaryProcessor.process` call."""

    t_ns: np.ndarray
    dtheta_b: np.ndarray
    dv_b: np.ndarray
    drift_events: list = field(default_factory=list)
    n_rejected: int = 0


class PrimaryProcessor(ChannelMixin, EpochMixin):
    """Three-channel primary processing: smoothing, spike rejection, drift estimation and damping.

    Parameters
    ----------
    cfg : dict
        SI config from :func:`limu_damping.params.primary.to_core`.
    """

    # the compiled smoother where numba is available; a subclass may set AdaptiveSmootherNumpy to run
    # the pure-numpy reference path (same numbers: tested)
    _smoother_cls = AdaptiveSmoother

    def __init__(self, cfg: dict):
        self.cfg = dict(cfg)
        c = self.cfg
        self.q = float(c['angle_quantum'])
        self.bypass = bool(c['smoothing_bypass'])
        self.epoch_ns = int(round(c['epoch_s'] * 1e9))
        self.dt_nom_ns = int(round(1e9 / c['imu_rate_hz']))
        self.gap_ns = int(round(c['gap_factor'] * 1e9 / c['imu_rate_hz']))
        self.jump_ns = int(round(c['time_jump_back_s'] * 1e9))
        self.g = float(earth.gravity_magnitude(c['latitude'], 0.0))
        self.omega_ie_n = earth.omega_ie_n(c['latitude'])
        self._sm_kw = dict(N=c['window_length'], degree_min=c['degree_min'], degree_max=c['degree_max'],
                           degree_block=c['degree_block'], degree_memory_blocks=c['degree_memory_blocks'],
                           spike_k=c['spike_k'], spike_floor=c['spike_floor'],
                           spike_max_run=c['spike_max_run'], mad_block=c['mad_block'])
        N, M = c['window_length'], c['degree_max']
        # variance gain of one output increment (difference of consecutive window-end fits)
        self._inc_gain = []
        for m in range(M + 1):
            w = fir_weights(N, m, N - 1)
            d = np.concatenate((w, [0.0])) - np.concatenate(([0.0], w))
            self._inc_gain.append(float(np.sum(d ** 2)))
        self.counts = dict.fromkeys(REJECT_REASONS, 0)
        self.n_resets = 0
        self.n_gaps = 0
        self.n_samples = 0
        self.n_epochs = 0
        self._spikes_prev = np.zeros(3, dtype=np.int64)
        self._accepted_prev = np.zeros(3, dtype=np.int64)
        self.C_nb = None
        self._omega_axis = None          # cached C_nb^T omega_ie^n once the attitude is known
        if c['attitude_source'] == 'parameters':
            self.C_nb = bench_C_nb(c['heading'], c['roll'], c['pitch'])
        self._reset_state()

    # ---------------------------------------------------------------------------------------------
    def _reset_state(self) -> None:
        c = self.cfg
        if hasattr(self, 'sm'):
            self._spikes_prev += [s.n_spikes for s in self.sm]
            self._accepted_prev += [s.n_accepted for s in self.sm]
        self.sm = [self._smoother_cls(**self._sm_kw) for _ in range(3)]
        model = DriftModel(c['arw'], c['gm_sigma'], c['gm_tau'], c['initial_sigma'], c['gauss_markov'])
        rob = dict(c=c['robust_c'], chi2_gate=c['robust_chi2_gate'],
                   max_rejections=c['robust_max_rejections'], mad_window=c['robust_mad_window'])
        self.df = [DriftFilter(model, c['K_omega'], RobustScheme(c['robust_kind'], **rob), c['cov_form'])
                   for _ in range(3)]
        self._ax_i = np.zeros((3, 2), dtype=np.int64)
        self._ax_f = np.zeros((3, 2))
        self.ax = [_Axis(self._ax_i, self._ax_f, a) for a in range(3)]
        # compiled per-sample step (numba): the smoothers' state arrays and scratch outputs
        self._kern = None
        if _pk.HAVE_NUMBA and all(isinstance(s, AdaptiveSmootherKernel) for s in self.sm):
            self._kern = [x for s in self.sm for x in (s._I, s._F)]
            self._acc_k = np.zeros(N_SUMS, dtype=np.int64)     # sums not yet folded into self.acc
            self._out3 = np.zeros(3)
            self._deg3 = np.zeros(3, dtype=np.int64)
            _warm_up_kernels(self)
        self._scratch = None
        self.t_last = None            # last accepted stamp
        self.t0 = None                # origin of this run
        self.t_epoch_start = None
        self.next_epoch = None
        self.epoch_clean = False      # no gap/reset inside the current epoch
        self._zero_epoch_acc()
        # tight coupling: drift compensated on the secondary level's request (rad/s per axis),
        # included in ``comp`` (the output) but not in the own filter's view (``C``)
        self._ext = np.zeros(3)
        self.stationary = False
        self.last_event = None
        if self.cfg['attitude_source'] == 'self_alignment':
            self.C_nb = None
            self._omega_axis = None
            self._align = [0.0, np.zeros(3), np.zeros(3)]      # time, sum dtheta, sum dv

    def process(self, t_ns, dtheta_b, dv_b) -> PrimaryOutput:
        """Process ``n >= 1`` samples; returns the accepted ones, corrected, and the epochs closed.

        Parameters
        ----------
        t_ns : (n,) int64
            End stamps of the sample intervals.
        dtheta_b, dv_b : (n, 3) float
            Angle (rad) and velocity (m/s) increments over each interval.
        """
        # reshape(-1) / (-1, 3): the same as atleast_1d / atleast_2d for valid input, cheaper per call
        t_ns = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        dth = np.asarray(dtheta_b, dtype=float).reshape(-1, 3)
        dv = np.asarray(dv_b, dtype=float).reshape(-1, 3)
        n = t_ns.size
        if dth.shape[0] != n or dv.shape[0] != n:
            raise ValueError('t_ns, dtheta_b and dv_b must have the same length')
        if n <= _SCALAR_MAX:
            return self._process_scalar(t_ns, dth, dv)
        # outputs written in place, block by block (bounded scratch): the result does not depend on
        # how the input is split
        dst = (np.empty(n, np.int64), np.empty((n, 3)), np.empty((n, 3)))
        events = []
        m = 0
        for j in range(0, n, _CHUNK):
            tb, thb, dvb = t_ns[j:j + _CHUNK], dth[j:j + _CHUNK], dv[j:j + _CHUNK]
            if tb.size <= _SCALAR_MAX:                  # a short tail: the per-sample path, as a call
                o = self._process_scalar(tb, thb, dvb)
                k = o.t_ns.size
                dst[0][m:m + k], dst[1][m:m + k], dst[2][m:m + k] = o.t_ns, o.dtheta_b, o.dv_b
                events += o.drift_events
                m += k
            else:
                m = self._process_block(tb, thb, dvb, dst, m, events)
        if m < n:
            dst = tuple(x[:m].copy() for x in dst)
        return PrimaryOutput(dst[0], dst[1], dst[2], events, n - m)

    def _process_block(self, t_ns, dth, dv, dst, m: int, events: list) -> int:
        """At most ``_CHUNK`` samples: the accepted ones, corrected, go to ``dst`` (``t, dtheta,
        dv`` arrays) from row ``m`` on; returns the next free row."""
        keep, kind = self._classify(t_ns, dth, dv)
        if keep is None and not kind.any():
            # the usual case: every sample accepted, no reset or gap: one contiguous clean run
            k = t_ns.size
            self._run(t_ns, dth, dv, events, dst[1][m:m + k])
            dst[0][m:m + k] = t_ns                      # copies: never a view of the caller's buffers
            dst[2][m:m + k] = dv
            self.n_samples += k
            return m + k
        if keep is None:
            keep = np.ones(t_ns.size, dtype=bool)
        idx = np.flatnonzero(keep)
        # split at resets and gaps (rare): each piece is a clean run
        cuts = np.flatnonzero(kind[idx] > 0)
        bounds = np.concatenate(([0], cuts, [idx.size]))
        for a, b in zip(bounds[:-1], bounds[1:]):
            if a == b:
                continue
            first = idx[a]
            if kind[first] == KIND_RESET:
                self.n_resets += 1
                self._reset_state()
            elif kind[first] == KIND_GAP:
                self.n_gaps += 1
                self._resync()
            sel = idx[a:b]
            if idx[b - 1] - idx[a] == b - 1 - a:
                sel = slice(int(idx[a]), int(idx[b - 1]) + 1)     # contiguous (the usual case): views
            k = b - a
            self._run(t_ns[sel], dth[sel], dv[sel], events, dst[1][m:m + k])
            dst[0][m:m + k] = t_ns[sel]                 # copies: never a view of the caller's buffers
            dst[2][m:m + k] = dv[sel]
            m += k
        self.n_samples += idx.size
        return m

    def _process_scalar(self, t_ns, dth, dv) -> PrimaryOutput:
        """Per-sample path for small calls (a node at 1 kHz): the same operations as :meth:`_run`."""
        events = []
        rows, outs = [], []
        dth, dv = np.ascontiguousarray(dth), np.ascontiguousarray(dv)   # one compiled signature
        for i in range(t_ns.size):
            th_row = dth[i].tolist()
            dv_row = dv[i].tolist()
            t = int(t_ns[i])
            kind = classify_sample(t, th_row, dv_row, self.t_last, self.gap_ns, self.jump_ns, self.counts)
            if kind == REJECTED:
                continue
            if kind == KIND_RESET:
                self.n_resets += 1
                self._reset_state()
            elif kind == KIND_GAP:
                self.n_gaps += 1
                self._resync()
            if self._kern is not None and not self.bypass:
                outs.append(self._one_compiled(t, dth[i], dv[i], events))
            else:
                outs.append(self._one(t, th_row, dv_row, events))
            rows.append(i)
        self.n_samples += len(rows)
        if len(rows) == t_ns.size:
            return PrimaryOutput(t_ns, np.array(outs), dv, events, 0)
        if rows:
            return PrimaryOutput(t_ns[rows], np.array(outs), dv[rows], events, t_ns.size - len(rows))
        return PrimaryOutput(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)), events, t_ns.size)

    def _classify(self, t_ns, dth, dv):
        """Accept mask (``None``: all accepted) and per-sample kind: 0 normal, 1 reset (time jump
        back), 2 gap (resync); rejections counted
        (:func:`~limu_damping.core.primary.classify.classify_block`)."""
        return classify_block(t_ns, dth, dv, self.t_last, self.gap_ns, self.jump_ns, self.counts)

    def _resync(self) -> None:
        """A gap: restart the smoothing windows and the stationary references, keep the estimates.

        The windows keep their spike threshold (the residual scale is the sensor's, not the
        window's): spikes are rejected during the warm-up too, from the fifth sample after the gap.
        """
        for s in self.sm:
            s.reset(keep_scale=True)
        for f in self.df:
            f.restart_reference()
        self.epoch_clean = False


    # ---------------------------------------------------------------------------------------------
    def smoothing_variance(self) -> np.ndarray:
        """Variance (rad^2) of one corrected increment per axis, for the output covariance."""
        out = np.empty(3)
        for a, sm in enumerate(self.sm):
            if self.bypass or not sm.warm or sm.E is None:
                out[a] = self.q ** 2 / 6.0            # difference of two independent quantization errors
            else:
                m = sm.m_sel
                var_y = sm.E[m] / (1.0 + sm.w.gain_pred[m])
                out[a] = self.q ** 2 * var_y * self._inc_gain[m]
        return out

    def set_bypass(self, bypass: bool) -> None:
        """Switch smoothing off/on at run time (e.g. ``ros2 param set``).

        The output angle keeps a constant offset of at most one smoothing error across a switch (no
        jump accumulates); re-enabling restarts the windows (warm-up).
        """
        bypass = bool(bypass)
        if bypass == self.bypass:
            return
        self.bypass = bypass
        for st, sm in zip(self.ax, self.sm):
            st.yc, st.delta = st.y, 0.0
            sm.reset()

    def set_K_omega(self, K_omega: float) -> None:
        """Change the damping coefficient at run time (``ros2 param set``), between samples.

        The drift filters use it from the next epoch close on: the compensation already applied is
        kept (``0`` holds it: open loop from then on, the residual estimate grows instead), so the
        output does not jump. Kept over a reset.
        """
        k = float(K_omega)
        if not 0.0 <= k <= 1.0:
            raise ValueError(f'K_omega must lie in [0, 1], got {k!r}')
        self.cfg['K_omega'] = k
        for f in self.df:
            f.K_omega = k

    def apply_external_drift(self, delta_drift_b) -> None:
        """Integrated mode: compensate an extra drift (rad/s, per axis) from the next sample on.

        The extra compensation is applied to the output only: the own drift filter keeps estimating
        from the channel without it (its measurement excludes the external part, its compensation and
        residual are untouched), so its K_omega damping cannot undo the correction, nothing is counted
        twice, and the own estimate (/limu/drift) is the same as without the request. The total
        applied is :attr:`external_drift_b` (zero again after a reset).
        """
        d = np.asarray(delta_drift_b, dtype=float).reshape(3)
        for a in range(3):
            self.ax[a].comp += float(d[a])
            self._ext[a] += float(d[a])

    @property
    def external_drift_b(self) -> np.ndarray:
        """Total external drift compensation applied (rad/s per axis) since the last reset."""
        return self._ext.copy()

    def status(self) -> dict:
        """Diagnostics: degree, residual RMS, spikes, drift and sigma, stationary flag, rejections."""
        q = self.q
        return {
            'degree': [s.m_sel for s in self.sm],
            'residual_rms_rad': [q * float(np.sqrt(s.E[s.m_sel])) if s.E is not None else float('nan')
                                 for s in self.sm],
            'spikes': (self._spikes_prev + [s.n_spikes for s in self.sm]).tolist(),
            'discordant_accepted': (self._accepted_prev + [s.n_accepted for s in self.sm]).tolist(),
            'drift_rad_s': [f.drift for f in self.df],
            'drift_sigma_rad_s': [f.sigma for f in self.df],
            'compensation_rad_s': [s.comp for s in self.ax],
            'external_drift_rad_s': self._ext.tolist(),
            'stationary': self.stationary,
            'attitude_known': self.C_nb is not None,
            'attitude_source': self.cfg['attitude_source'],
            'smoothing_bypass': self.bypass,
            'rejected': dict(self.counts),
            'resets': self.n_resets,
            'gaps': self.n_gaps,
            'samples': self.n_samples,
            'epochs': self.n_epochs,
        }
