"""Primary processing of the three gyro channels (DESIGN.md 5.2, paper Fig. 1).

Per sample: input checks -> integer angle counts -> adaptive Gram smoothing of the accumulated angle
(:class:`~limu_damping.core.gram.AdaptiveSmoother`) -> drift compensation. Per epoch (``epoch_s``):
stationarity detection -> per-axis :class:`~limu_damping.core.drift_filter.DriftFilter` with the
Earth-rate invariant -> new compensation (``K_omega``).

Corrected increment of axis ``a`` at sample ``k``::

    dtheta_out = q * ((y_k - y_{k-1}) + (delta_k - delta_{k-1})) + frac_k - c_a * dt_k

``y`` = cleaned angle counts, ``delta`` = smoothed minus cleaned angle (counts), ``frac`` = the part of
the raw increment below one quantum ``q`` (passed through, so nothing is lost), ``c_a`` = compensation
rate applied so far. Sums of output increments telescope: the output angle stays within the smoothing
error of the raw angle minus the compensation (bounded, not accumulating). ``dv_b`` is passed through
unchanged. :meth:`PrimaryProcessor.process` gives identical numbers for any split of the input into
calls (one sample or 10^6).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import math

import numpy as np
from scipy.spatial.transform import Rotation

from . import earth
from .drift_filter import DriftFilter, DriftModel
from . import _gram_kernels as _pk
from .gram import AdaptiveSmoother, AdaptiveSmootherKernel, fir_weights
from .robust_update import RobustScheme

REJECT_REASONS = ('nonfinite', 'out_of_range', 'duplicate', 'out_of_order')
# a sample beyond these is a corrupt record, not motion (10^4 rad/s or ~10^5 g at 1 kHz)
_MAX_DTHETA = 10.0
_MAX_DV = 1000.0

# fixed-point units of the exact epoch sums (int64): sub-quantum remainder (rad), velocity increment
# (m/s), its square, squared one-step residual (counts^2)
_FRAC_Q = _pk.FRAC_Q            # defined with the compiled loops that use them too
_DV_Q = _pk.DV_Q
_DV2_Q = _pk.DV2_Q
_RES2_SCALE = _pk.RES2_SCALE
_NC = 15
_CHUNK = 1 << 16           # samples per internal batch (bounded memory; larger is not faster)
_SCALAR_MAX = 8            # calls with at most this many samples take the per-sample path


def _next_boundary(nxt: int, t_end: int, epoch_ns: int) -> int:
    """The first epoch boundary after ``t_end`` on the grid ``nxt + j * epoch_ns``."""
    nxt += epoch_ns
    if nxt <= t_end:
        nxt += ((t_end - nxt) // epoch_ns + 1) * epoch_ns
    return nxt


@dataclass
class DriftEpoch:
    """Drift estimate at the end of one epoch (what /limu/drift publishes)."""

    t_ns: int
    drift_b: np.ndarray          # total drift estimate, rad/s (compensation applied + residual)
    sigma_b: np.ndarray          # its standard deviation, rad/s
    stationary: bool
    updated: bool                # the invariant was used at this epoch
    omega_axis_b: np.ndarray     # Earth rate projected on the axes (nan before alignment)


@dataclass
class PrimaryOutput:
    """Accepted samples of one :meth:`PrimaryProcessor.process` call."""

    t_ns: np.ndarray
    dtheta_b: np.ndarray
    dv_b: np.ndarray
    drift_events: list = field(default_factory=list)
    n_rejected: int = 0


def bench_C_nb(heading: float, roll: float, pitch: float) -> np.ndarray:
    """``C_nb`` (ENU <- FLU) of a bench with heading (clockwise from North), roll and pitch (rad)."""
    yaw = np.pi / 2 - heading
    return Rotation.from_euler('ZYX', [yaw, pitch, roll]).as_matrix()


def coarse_alignment(f_b: np.ndarray, omega_b: np.ndarray, lat: float) -> np.ndarray:
    """``C_nb`` from mean specific force and rate on a stationary base (levelling + gyrocompassing).

    The specific force is matched exactly (levelling); the Earth rate fixes heading. A horizontal gyro
    drift ``d`` tilts the estimated heading by ~``d / (Omega cos lat)`` and is absorbed into it.
    """
    g = earth.gravity_magnitude(lat, 0.0)
    a = np.array([[0.0, 0.0, g], earth.omega_ie_n(lat)])
    b = np.array([f_b, omega_b])
    rot, _ = Rotation.align_vectors(a, b, weights=[np.inf, 1.0])
    return rot.as_matrix()


class _Axis:
    """Per-axis streaming state; ``y, yc, delta, comp`` live in shared arrays (row ``a`` of ``ax_i``
    ``[y, yc]`` and ``ax_f`` ``[delta, comp]``) that the compiled per-sample step updates in place."""

    def __init__(self, ax_i: np.ndarray, ax_f: np.ndarray, a: int):
        self._i, self._f, self._a = ax_i, ax_f, a
        self.F_int = 0        # sum of sub-quantum remainders, units of _FRAC_Q
        self.C = 0.0          # integral of the applied compensation (rad)

    # accumulated raw counts, last cleaned counts, last smoothed - cleaned, compensation rate (rad/s)
    y = property(lambda s: int(s._i[s._a, 0]), lambda s, v: s._i.__setitem__((s._a, 0), v))
    yc = property(lambda s: int(s._i[s._a, 1]), lambda s, v: s._i.__setitem__((s._a, 1), v))
    delta = property(lambda s: float(s._f[s._a, 0]), lambda s, v: s._f.__setitem__((s._a, 0), v))
    comp = property(lambda s: float(s._f[s._a, 1]), lambda s, v: s._f.__setitem__((s._a, 1), v))


_KERNELS_WARM = False


def _warm_up_kernels(proc) -> None:
    """Load (or compile, the first time on a machine) the compiled kernels once per process, at
    construction rather than at the first sample a node receives. Runs on copies of the state."""
    global _KERNELS_WARM
    if _KERNELS_WARM:
        return
    k = [x.copy() for x in proc._kern]
    z3 = np.zeros(3)
    _pk.sample3(k[0], k[1], k[2], k[3], k[4], k[5], z3, z3, proc._ax_i.copy(), proc._ax_f.copy(),
                np.zeros(_NC, dtype=np.int64), proc.q, 1e-3, False, np.zeros(3),
                np.zeros(3, dtype=np.int64))
    proc.sm[0].__class__(**proc._sm_kw).run(np.zeros(2, dtype=np.int64))
    z2 = np.zeros((2, 3))
    sc = (np.zeros(2, np.int64), np.zeros(2), np.zeros(2, np.int64), np.zeros(2, np.int8), np.zeros(2),
          np.zeros(2, np.bool_))
    _pk.chunk3(k[0], k[1], k[2], k[3], k[4], k[5], z2, z2, proc.q, proc._ax_i.copy(), proc._ax_f.copy(),
               np.zeros(1, np.int64), False, np.zeros((2, 3)), np.zeros((1, 3), np.int64), np.zeros((1, 3)),
               np.zeros((1, 3), np.int64), np.zeros((1, _NC), np.int64), *sc)
    _pk.subtract_comp(np.zeros((2, 3)), np.arange(1, 3, dtype=np.int64), 0, np.zeros(1, np.int64),
                      np.zeros((1, 3)))
    _pk.classify_clean(np.zeros(2, dtype=np.int64), np.zeros((2, 3)), np.zeros((2, 3)), 1.0, 1.0, 0, False,
                       1, np.zeros(2, dtype=np.int8))
    _KERNELS_WARM = True


class PrimaryProcessor:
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
        self.counts = {r: 0 for r in REJECT_REASONS}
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
            self._acc_k = np.zeros(_NC, dtype=np.int64)     # sums not yet folded into self.acc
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

    def _fold_acc(self) -> None:
        """Add the compiled path's pending epoch sums to ``self.acc`` (integers: order-free)."""
        k = self._acc_k
        if k[_NC - 1]:
            acc = self.acc
            for i, v in enumerate(k.tolist()):
                acc[i] += v
            k[:] = 0

    def _zero_epoch_acc(self) -> None:
        self.acc = [0] * _NC             # exact integer epoch sums (Python ints)
        self.e_n = 0
        self.e_act = 0
        self.e_dth = np.zeros(3)
        self.e_dv = np.zeros(3)
        self.e_res2 = np.zeros(3)

    @property
    def omega_axis_b(self) -> np.ndarray:
        """Earth rate in body axes (rad/s), nan until the attitude is known."""
        if self.C_nb is None:
            return np.full(3, np.nan)
        return self.C_nb.T @ self.omega_ie_n

    # ---------------------------------------------------------------------------------------------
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
            if kind[first] == 1:
                self.n_resets += 1
                self._reset_state()
            elif kind[first] == 2:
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
            if not all(map(math.isfinite, th_row + dv_row)):
                self.counts['nonfinite'] += 1
                continue
            if max(map(abs, th_row)) > _MAX_DTHETA or max(map(abs, dv_row)) > _MAX_DV:
                self.counts['out_of_range'] += 1
                continue
            t = int(t_ns[i])
            t_last = self.t_last
            if t_last is not None:
                if t == t_last:
                    self.counts['duplicate'] += 1
                    continue
                if t < t_last:
                    if t >= t_last - self.jump_ns:
                        self.counts['out_of_order'] += 1
                        continue
                    self.n_resets += 1
                    self._reset_state()
                elif t - t_last > self.gap_ns:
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

    def _one_compiled(self, t: int, dth, dv, events) -> list:
        """:meth:`_one` through the compiled step (same numbers)."""
        if self.t0 is None:
            self.t0 = t
            self.t_epoch_start = t - self.dt_nom_ns
            self.next_epoch = self.t_epoch_start + self.epoch_ns
            self.epoch_clean = True
        prev = self.t_last if self.t_last is not None and t > self.t_last else t - self.dt_nom_ns
        sm0 = self.sm[0]
        k = self._kern
        _pk.sample3(k[0], k[1], k[2], k[3], k[4], k[5], dth, dv, self._ax_i, self._ax_f, self._acc_k,
                    self.q, (t - prev) * 1e-9, sm0.c >= sm0.N, self._out3, self._deg3)
        self.t_last = t
        if t >= self.next_epoch:
            for st in self.ax:
                st._yc_arr, st._de_arr = (st.yc,), (st.delta,)
            self._close_epoch(t, 0, events, self._deg3.tolist())
        return self._out3.tolist()

    def _one(self, t: int, dth, dv, events) -> list:
        if self.t0 is None:
            self.t0 = t
            self.t_epoch_start = t - self.dt_nom_ns
            self.next_epoch = self.t_epoch_start + self.epoch_ns
            self.epoch_clean = True
        prev = self.t_last if self.t_last is not None and t > self.t_last else t - self.dt_nom_ns
        dt = (t - prev) * 1e-9
        q = self.q
        acc = self.acc
        out = [0.0, 0.0, 0.0]
        degs = [0, 0, 0]
        bypass = self.bypass
        active = (not bypass) and self.sm[0].c >= self.sm[0].N
        for a in range(3):
            st = self.ax[a]
            cnt = round(dth[a] / q)
            frac = dth[a] - float(cnt) * q
            st.y += cnt
            if bypass:
                delta, yc, m, v = 0.0, st.y, 0, 0.0
                base = dth[a]
            else:
                delta, yc, m, v, _spike = self.sm[a].step(st.y)
                base = q * (float(yc - st.yc) + (delta - st.delta)) + frac
            out[a] = base - st.comp * dt
            st.yc, st.delta = yc, delta
            st._yc_arr, st._de_arr = (yc,), (delta,)
            degs[a] = m
            acc[a] += cnt
            acc[3 + a] += round(frac / _FRAC_Q)
            acc[6 + a] += round(dv[a] / _DV_Q)
            acc[10 + a] += round(v * v * _RES2_SCALE)
        acc[9] += round((dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2]) / _DV2_Q)
        acc[13] += int(active)
        acc[14] += 1
        self.t_last = t
        if t >= self.next_epoch:
            self._close_epoch(t, 0, events, degs)
        return out

    def _classify(self, t_ns, dth, dv):
        """Accept mask (``None``: all accepted) and per-sample kind: 0 normal, 1 reset (time jump
        back), 2 gap (resync)."""
        n = t_ns.size
        kind = np.zeros(n, dtype=np.int8)
        if _pk.HAVE_NUMBA:
            # the usual case (all sane, stamps increasing) in one compiled pass; else the numpy path
            t_last = self.t_last
            if _pk.classify_clean(np.ascontiguousarray(t_ns), np.ascontiguousarray(dth),
                                  np.ascontiguousarray(dv), _MAX_DTHETA, _MAX_DV,
                                  0 if t_last is None else t_last, t_last is not None, self.gap_ns, kind):
                return None, kind                  # None: every sample accepted
        keep = np.zeros(n, dtype=bool)
        # row maxima of |x| by column sweeps (np.maximum propagates NaN; reductions along axis 1
        # of an (n, 3) array are slow)
        a_th, a_dv = np.abs(dth), np.abs(dv)
        m_th = np.maximum(np.maximum(a_th[:, 0], a_th[:, 1]), a_th[:, 2])
        m_dv = np.maximum(np.maximum(a_dv[:, 0], a_dv[:, 1]), a_dv[:, 2])
        finite = np.isfinite(m_th) & np.isfinite(m_dv)
        self.counts['nonfinite'] += int(n - np.count_nonzero(finite))
        sane = (m_th <= _MAX_DTHETA) & (m_dv <= _MAX_DV)          # False for NaN
        self.counts['out_of_range'] += int(np.count_nonzero(finite & ~sane))
        finite &= sane
        t_last = self.t_last
        if finite.all():
            # the usual case: clean, strictly increasing stamps continuing the last one
            d = np.diff(t_ns)
            if (t_last is None or t_ns[0] > t_last) and (d > 0).all():
                keep[:] = True
                kind[1:][d > self.gap_ns] = 2
                if t_last is not None and t_ns[0] - t_last > self.gap_ns:
                    kind[0] = 2
                return keep, kind
        j = 0
        fi = np.flatnonzero(finite)
        while j < fi.size:
            rows = fi[j:]
            tr = t_ns[rows]
            if t_last is None:
                keep[rows[0]] = True
                t_last = int(tr[0])
                j += 1
                continue
            prev_max = np.maximum.accumulate(np.concatenate(([t_last], tr)))[:-1]
            back = np.flatnonzero(tr < prev_max - self.jump_ns)
            stop = back[0] if back.size else tr.size
            ok = tr[:stop] > prev_max[:stop]
            keep[rows[:stop][ok]] = True
            dup = tr[:stop] == prev_max[:stop]
            self.counts['duplicate'] += int(dup.sum())
            self.counts['out_of_order'] += int((~ok & ~dup).sum())
            acc_rows = rows[:stop][ok]
            if acc_rows.size:
                gaps = (tr[:stop][ok] - prev_max[:stop][ok]) > self.gap_ns
                kind[acc_rows[gaps]] = 2
                t_last = int(tr[:stop][ok][-1])
            if back.size:
                r = rows[stop]
                keep[r] = True
                kind[r] = 1
                t_last = int(t_ns[r])
                j += stop + 1
            else:
                j = fi.size
        return keep, kind

    def _resync(self) -> None:
        """A gap: restart the smoothing windows and the stationary references, keep the estimates."""
        for s in self.sm:
            s.reset()
        for f in self.df:
            f.restart_reference()
        self.epoch_clean = False

    # ---------------------------------------------------------------------------------------------
    def _segments(self, t) -> list:
        """Epoch segments ``(a0, b, closes)`` of a run: each ends at the first stamp >= the next
        epoch boundary.

        The stamps of a run increase strictly, so the segment ends are the distinct first indices at
        or after every grid point ``next_epoch + j * epoch_ns`` up to the last stamp (a grid point
        skipped by a long interval maps to the same index): one ``searchsorted`` for the whole run.
        """
        n = t.size
        nxt, E = self.next_epoch, self.epoch_ns
        last = int(t[-1])
        if last < nxt:
            return [(0, n, False)]
        J = (last - nxt) // E + 1                      # grid points <= the last stamp
        if J > n + 2:                                  # a long jump ahead: the loop, bounded memory
            return self._segments_loop(t)
        ends = np.unique(np.searchsorted(t, nxt + E * np.arange(J, dtype=np.int64), side='left'))
        segs = []
        a0 = 0
        for k in ends.tolist():
            segs.append((a0, k + 1, True))
            a0 = k + 1
        if a0 < n:
            segs.append((a0, n, False))
        return segs

    def _segments_loop(self, t) -> list:
        """:meth:`_segments` one boundary at a time (the reference; any stamps)."""
        n = t.size
        segs = []
        a0 = 0
        nxt = self.next_epoch
        while a0 < n:
            k = int(np.searchsorted(t[a0:], nxt, side='left')) + a0
            segs.append((a0, min(k, n - 1) + 1, k < n))
            if k >= n:
                break
            nxt = _next_boundary(nxt, int(t[k]), self.epoch_ns)
            a0 = k + 1
        return segs

    def _run_compiled(self, t, dth, dv, events, out) -> np.ndarray:
        """:meth:`_run` with the per-sample arithmetic in compiled loops (same numbers)."""
        n = t.size
        if self.t0 is None:
            self.t0 = int(t[0])
            self.t_epoch_start = int(t[0]) - self.dt_nom_ns
            self.next_epoch = self.t_epoch_start + self.epoch_ns
            self.epoch_clean = True
        prev = self.t_last if self.t_last is not None and t[0] > self.t_last else int(t[0]) - self.dt_nom_ns
        segs = self._segments(t)
        nseg = len(segs)
        starts = np.array([sg[0] for sg in segs], dtype=np.int64)
        sums = np.zeros((nseg, _NC), dtype=np.int64)
        seg_yc = np.empty((nseg, 3), dtype=np.int64)
        seg_de = np.empty((nseg, 3))
        seg_deg = np.empty((nseg, 3), dtype=np.int64)
        sc = self._scratch
        if sc is None or sc[0].size < n:
            # per-axis scratch of the fused kernel, kept between calls (at most _CHUNK samples)
            m = max(n, 1024)
            sc = self._scratch = (np.empty(m, np.int64), np.empty(m), np.empty(m, np.int64),
                                  np.empty(m, np.int8), np.empty(m), np.empty(m, np.bool_))
        k = self._kern
        # counts, smoothing and increments in one compiled pass per axis; out = increments before the
        # compensation, which is subtracted per epoch segment below (it changes at each epoch)
        _pk.chunk3(k[0], k[1], k[2], k[3], k[4], k[5], np.ascontiguousarray(dth), np.ascontiguousarray(dv),
                   self.q, self._ax_i, self._ax_f, starts, self.bypass, out, seg_yc, seg_de, seg_deg, sums,
                   *(x[:n] for x in sc))
        for a in range(3):
            # _close_epoch indexes these by segment (its ``k``)
            self.ax[a]._yc_arr, self.ax[a]._de_arr = seg_yc[:, a], seg_de[:, a]
        self._fold_acc()
        comp_seg = np.empty((nseg, 3))          # compensation in force in each segment
        for s, ((a0, b, closes), S) in enumerate(zip(segs, sums)):
            comp_seg[s] = self._ax_f[:, 1]
            if s == 0:                  # sums pending from before this call
                acc = self.acc
                for i, v in enumerate(S.tolist()):
                    acc[i] += v
            else:                       # the previous segment closed its epoch: the sums start at 0
                self.acc = S.tolist()
            if closes:
                self._close_epoch(int(t[b - 1]), s, events, seg_deg[s])
        _pk.subtract_comp(out, t, prev, starts, comp_seg)
        self.t_last = int(t[-1])
        return out

    def _run(self, t, dth, dv, events, out) -> np.ndarray:
        """A clean run of accepted samples (no reset/gap inside except possibly at its first sample);
        the corrected increments are written to ``out`` (n, 3)."""
        if self._kern is not None:
            return self._run_compiled(t, dth, dv, events, out)
        dst = out
        n = t.size
        if self.t0 is None:
            self.t0 = int(t[0])
            self.t_epoch_start = int(t[0]) - self.dt_nom_ns
            self.next_epoch = self.t_epoch_start + self.epoch_ns
            self.epoch_clean = True
        prev = self.t_last if self.t_last is not None and t[0] > self.t_last else int(t[0]) - self.dt_nom_ns
        dt = np.diff(np.concatenate(([prev], t))) * 1e-9
        q = self.q
        dthT = np.ascontiguousarray(dth.T)             # (3, n): per-axis contiguous rows
        dvT = np.ascontiguousarray(dv.T)
        cntf = np.rint(dthT / q)
        frac = dthT - cntf * q
        cnt = cntf.astype(np.int64)
        # epoch sums in int64 fixed point: exact, so any split of the input gives identical sums
        I = np.empty((_NC, n), dtype=np.int64)
        I[0:3] = cnt
        I[3:6] = np.rint(frac / _FRAC_Q)
        I[6:9] = np.rint(dvT / _DV_Q)
        I[9] = np.rint((dvT[0] * dvT[0] + dvT[1] * dvT[1] + dvT[2] * dvT[2]) / _DV2_Q)
        I[14] = 1
        base = np.empty((3, n))
        degree = [None] * 3
        for a in range(3):
            st = self.ax[a]
            y = st.y + np.cumsum(cnt[a])
            st.y = int(y[-1])
            if self.bypass:
                base[a] = dthT[a]
                yc, de = y, np.zeros(n)
                I[10 + a] = 0
                degree[a] = np.zeros(n, dtype=np.int64)
                I[13] = 0
            else:
                c0 = self.sm[a].c
                r = self.sm[a].run(y) if n > 16 else self._step_many(self.sm[a], y)
                yc, de = r['y_clean'], r['delta']
                v = r['residual']                       # 0 where not active (warm-up)
                I[10 + a] = np.rint(v * v * _RES2_SCALE)
                if a == 0:                             # the three windows restart together
                    I[13] = (c0 + np.arange(n)) >= self.sm[a].N
                degree[a] = r['degree']
                dyc = np.diff(np.concatenate(([st.yc], yc))).astype(float)
                dde = np.diff(np.concatenate(([st.delta], de)))
                base[a] = q * (dyc + dde) + frac[a]
            st._yc_arr, st._de_arr = yc, de
            st.yc, st.delta = int(yc[-1]), float(de[-1])
        segs = self._segments(t)              # epoch segments [a0, b)
        sums = np.add.reduceat(I, [sg[0] for sg in segs], axis=1).T
        out = np.empty((3, n))
        for (a0, b, closes), S in zip(segs, sums):
            for a in range(3):
                out[a, a0:b] = base[a, a0:b] - self.ax[a].comp * dt[a0:b]
            acc = self.acc
            for i, v in enumerate(S.tolist()):
                acc[i] += v
            if closes:
                self._close_epoch(int(t[b - 1]), b - 1, events, [d[b - 1] for d in degree])
        dst[...] = out.T
        out = dst
        self.t_last = int(t[-1])
        return out

    @staticmethod
    def _step_many(sm, y):
        res = [sm.step(int(v)) for v in y]
        return {'delta': np.array([r[0] for r in res]), 'y_clean': np.array([r[1] for r in res], np.int64),
                'degree': np.array([r[2] for r in res]), 'residual': np.array([r[3] for r in res])}

    def _close_epoch(self, t_end: int, k: int, events, degree_k) -> None:
        c = self.cfg
        T = (t_end - self.t_epoch_start) * 1e-9
        if self._kern is not None:
            self._fold_acc()
        E = self.acc                                   # exact integer sums (Python ints)
        self.acc = [0] * _NC
        n = E[14]
        q = self.q
        ax = self.ax
        ax[0].F_int += E[3]
        ax[1].F_int += E[4]
        ax[2].F_int += E[5]
        # scalar Python arithmetic, written out for the three axes (a handful of numbers per epoch;
        # the operations and their order are those of sum() over the axes)
        d0, d1, d2 = q * E[0] + E[3] * _FRAC_Q, q * E[1] + E[4] * _FRAC_Q, q * E[2] + E[5] * _FRAC_Q
        v0, v1, v2 = E[6] * _DV_Q, E[7] * _DV_Q, E[8] * _DV_Q
        self.e_n, self.e_act = n, E[13]
        self.e_res2 = [E[10] / _RES2_SCALE, E[11] / _RES2_SCALE, E[12] / _RES2_SCALE]
        self.e_dth, self.e_dv = [d0, d1, d2], [v0, v1, v2]
        rate = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) / T
        dt_mean = T / n
        mean_sq = (v0 / n) ** 2 + (v1 / n) ** 2 + (v2 / n) ** 2
        var = (E[9] * _DV2_Q / n - mean_sq) / dt_mean ** 2
        f_mean = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2) / T
        stationary = bool(rate < c['stat_max_rate'] and math.sqrt(max(var, 0.0)) < c['stat_max_accel_std']
                          and abs(f_mean - self.g) < c['stat_max_gravity_dev'])
        t_s = (t_end - self.t0) * 1e-9
        # invariant_until_s > 0: the invariant is used only in that calibration window, then the
        # estimate is held (the free-run test of the drift estimate itself).
        in_window = c.get('invariant_until_s', 0.0) <= 0.0 or t_s <= c['invariant_until_s']
        use = stationary and self.epoch_clean and in_window
        if c['attitude_source'] == 'self_alignment' and self.C_nb is None:
            if use:
                self._align[0] += T
                self._align[1] = self._align[1] + np.array(self.e_dth)
                self._align[2] = self._align[2] + np.array(self.e_dv)
                if self._align[0] >= c['alignment_s']:
                    Ta = self._align[0]
                    self.C_nb = coarse_alignment(self._align[2] / Ta, self._align[1] / Ta, c['latitude'])
            else:
                self._align = [0.0, np.zeros(3), np.zeros(3)]
        om_b = self._omega_axis if self._omega_axis is not None else self.omega_axis_b
        if self.C_nb is not None:
            self._omega_axis = om_b
        om_list = om_b.tolist()
        updated = False
        # Python floats read once and written back once (numpy scalar access costs more than the
        # arithmetic here); the same values as reading ``st.comp`` / ``self._ext[a]`` per axis
        comp, ext = self._ax_f[:, 1].tolist(), self._ext.tolist()
        yc_k = [self.ax[a]._yc_arr[k] for a in range(3)]
        de_k = [self.ax[a]._de_arr[k] for a in range(3)]
        deg = degree_k.tolist() if isinstance(degree_k, np.ndarray) else [int(m) for m in degree_k]
        # variance of the smoothed angle at the epoch end (rad^2), per axis: the epoch's residual MSE
        # / (1 + prediction gain) estimates the per-sample noise; times the window-end gain ~(m+1)^2/N
        # it is the smoothed-angle error. Raw quantization when the window is not warm.
        floor = c['angle_noise_floor'] ** 2
        n_act = self.e_act
        raw = self.bypass or n_act < n // 2 or n_act < 32
        drift, sigma = [0.0] * 3, [0.0] * 3
        try:
            for a in range(3):
                st, f = ax[a], self.df[a]
                # own compensation integral over this epoch: the external part is left out so that
                # the filter neither sees it as a drift change nor damps it away (exactly once)
                st.C += (comp[a] - ext[a]) * T
                theta_c = q * (float(yc_k[a]) + float(de_k[a])) + st.F_int * _FRAC_Q - st.C
                if raw:
                    R = q ** 2 / 12.0 + floor
                else:
                    m, w = deg[a], self.sm[a].w
                    R = q ** 2 * ((self.e_res2[a] / n_act) / (1.0 + w.gain_pred[m])) * w.gain_end[m] + floor
                comp[a] += f.epoch(t_s, theta_c, use, om_list[a], R)
                updated = updated or f.last is not None
                drift[a], sigma[a] = f.drift, f.sigma
        finally:
            self._ax_f[:, 1] = comp
        self.stationary = stationary
        ds = np.array((drift, sigma))
        ev = DriftEpoch(t_end, ds[0], ds[1], stationary, updated, om_b)
        events.append(ev)
        self.last_event = ev
        self.n_epochs += 1
        self.t_epoch_start = t_end
        self.next_epoch = _next_boundary(self.next_epoch, t_end, self.epoch_ns)
        self.epoch_clean = True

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
