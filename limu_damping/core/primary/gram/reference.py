"""The adaptive sliding Gram smoother in Python/numpy: the reference of the compiled loop
(:mod:`limu_damping.core.primary.gram.kernels`) and the fallback without numba (docs/algorithms.md, Gram
smoothing).

:class:`AdaptiveSmootherNumpy` runs degrees ``m_min..m_max`` side by side on one channel, selects the
degree with the smallest exponentially weighted one-step prediction MSE (decided every
``degree_block_samples`` samples), replaces discordant samples (prediction residual beyond a MAD-scaled
threshold) by the prediction and outputs the smoothed accumulated angle. Smoothing the angle and
differencing keeps the integral of the output within a bounded distance of the input's (the sums
telescope), through degree switches and replacements.

With *integer* ``y`` (angle counts; RLG increments are multiples of the pulse weight) the moment
recurrence (:mod:`~limu_damping.core.primary.gram.basis`) is exact, O(m) per sample, and its batch form
is an integer cumulative sum -- so the streaming (:meth:`AdaptiveSmootherNumpy.step`) and the batch
(:meth:`AdaptiveSmootherNumpy.run`) paths give bit-identical moments; both evaluate every fit relative to
the newest sample with the same float operations in the same order.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from limu_damping.core.primary.gram import kernels as _gk
from limu_damping.core.primary.gram.basis import MomentWeights, combine
from limu_damping.params.primary import SmoothingConfig

__all__ = ['AdaptiveSmootherNumpy', 'WARM_LEN', 'WARM_MIN', 'WARM_FACTOR', 'wrap64']

_MAD_TO_SIGMA = 1.482602218505602
# warm-up spike test (a window restarted after a gap, with the robust scale kept): the increment of a
# sample is compared with the median of the last min(c - 1, WARM_LEN) increments of the window (c real
# samples in it), from WARM_MIN increments on, against WARM_FACTOR x the kept threshold
WARM_LEN = _gk.WARM_LEN
WARM_MIN = _gk.WARM_MIN
WARM_FACTOR = _gk.WARM_FACTOR


def lfilter(b, a, x, axis=-1, zi=None):
    """``scipy.signal.lfilter``, imported on first use: scipy.signal (and the scipy.stats it pulls
    in) is about a third of the package's import time, and only the numpy reference calls it."""
    from scipy.signal import lfilter as scipy_lfilter
    return scipy_lfilter(b, a, x, axis=axis, zi=zi)


def _combine_into(G, Sf):
    """:func:`combine` for arrays with in-place accumulation (the same float operations)."""
    acc = G[0] * Sf[0]
    tmp = np.empty_like(acc)
    for r in range(1, len(G)):
        np.multiply(Sf[r], G[r], out=tmp)
        acc += tmp
    return acc


def _block_sums(x: np.ndarray) -> np.ndarray:
    """Row sums of ``x`` (nb, B) accumulated left to right, as a per-sample loop does (column sweeps:
    much faster than ``cumsum(axis=1)`` on short rows)."""
    acc = x[:, 0].copy()
    for j in range(1, x.shape[1]):
        acc += x[:, j]
    return acc


def _select(deg, degs, arrays):
    """Per-sample pick ``arrays[deg[i]][i]`` (a plain view when the degree is constant)."""
    if deg[0] == deg[-1] and np.all(deg == deg[0]):
        return arrays[int(deg[0])]
    return np.choose(np.searchsorted(degs, deg), [arrays[d] for d in degs])


_TWO64 = 1 << 64
_TWO63 = 1 << 63


def wrap64(v: int) -> int:
    """Python int reduced to the signed 64-bit range (matches numpy int64 wrap-around)."""
    return ((v + _TWO63) % _TWO64) - _TWO63


class AdaptiveSmootherNumpy:
    """Sliding Gram smoother of an integer accumulated-angle stream with adaptive degree and spike rejection.

    Over the size guide on purpose: the per-sample form (:meth:`step`) and the vectorised batch form
    (:meth:`run` and its helpers) work on one state and must give the same numbers bit for bit, so
    they are kept together to be read and changed together.

    Pure Python/numpy reference (and the fallback when numba is missing):
    :class:`~limu_damping.core.primary.gram.compiled.AdaptiveSmootherKernel` is the compiled form of the
    same loop, bit-identical to this class.

    Feed cleaned-or-not accumulated angle counts ``y_k`` (int). Per sample it returns the window-end fit
    relative to the (cleaned) sample, ``delta_k = y_s(k) - y_clean(k)`` (float counts), so the smoothed
    angle is ``y_clean + delta``. :meth:`step` (one sample, pure Python) and :meth:`run` (whole arrays,
    vectorised) give identical numbers and may be interleaved.

    Parameters
    ----------
    smoothing : SmoothingConfig
        ``window_length`` N (samples); ``degree_min..degree_max``, all fitted side by side;
        ``degree_block_samples`` per degree decision; ``degree_memory_blocks``, the time constant (in
        blocks) of the exponentially weighted prediction MSE; ``spike_threshold_mad``, the discordance
        threshold in MAD-sigmas of the one-step residual; ``spike_floor_pulses``, its floor (counts),
        which keeps quantization steps from being called spikes; ``spike_max_run``: at most this many
        consecutive discordant samples are replaced, further ones are accepted as real (a step or the
        onset of motion must not be smoothed away); ``mad_block_samples`` per MAD scale estimate: the
        threshold of a block comes from the previous block, and no sample is rejected before the
        first block is complete.

    Notes
    -----
    Warm-up: after :meth:`reset` the window is pre-filled with the first sample; the output is the
    raw sample until ``N`` real samples are in (``delta = 0``) and predictions start at sample ``N``.
    After ``reset(keep_scale=True)`` (a gap: the same sensor, so the same residual scale) the window
    restarts but the threshold and the MAD buffer are kept, and a warm-up test rejects spikes from the
    ``WARM_MIN + 2``-th sample on: a sample whose increment differs from the median of the window's
    last ``min(c - 1, WARM_LEN)`` increments by more than ``WARM_FACTOR`` times the threshold is
    replaced by that median (the same run limit; counted; its residual is not part of the scale
    estimate). The first ``WARM_MIN + 1`` samples cannot be tested: the first has no increment
    inside the window, and a median of fewer than three increments is not robust to one spike among
    them. ``WARM_FACTOR = 2``: against a median the residual of angle-quantization noise has about
    sqrt(2 (1 + pi / (2 L))) (<= 1.75 for L >= 3 increments) times the full-window residual scale.
    """

    def __init__(self, smoothing: SmoothingConfig):
        N, degree_min, degree_max = smoothing.window_length, smoothing.degree_min, smoothing.degree_max
        degree_block, mad_block = smoothing.degree_block_samples, smoothing.mad_block_samples
        if not (0 <= degree_min <= degree_max < N):
            raise ValueError('need 0 <= degree_min <= degree_max < N')
        if degree_max > 4:
            raise ValueError('degree_max > 4 risks int64 overflow of the moments')
        if degree_block < 1 or mad_block < degree_block or mad_block % degree_block:
            raise ValueError('mad_block_samples must be a positive multiple of degree_block_samples')
        self.N, self.m_min, self.m_max = int(N), int(degree_min), int(degree_max)
        self.B, self.L_mad = int(degree_block), int(mad_block)
        self.lam = float(np.exp(-1.0 / smoothing.degree_memory_blocks))
        self.one_minus_lam = 1.0 - self.lam
        self.spike_k = float(smoothing.spike_threshold_mad)
        self.spike_floor = float(smoothing.spike_floor_pulses)
        self.max_run = int(smoothing.spike_max_run)
        self.slow_k = int(smoothing.slow_pulses_per_window)
        # a degree switch's jump (old fit - new fit) decays by this factor per sample: over ~N samples
        self.blend_rho = float(np.exp(-1.0 / self.N))
        self.w = MomentWeights(self.N, self.m_max)
        self.degrees = list(range(self.m_min, self.m_max + 1))
        self._init_state()

    def _init_state(self) -> None:
        self.n_spikes = 0
        self.n_accepted = 0
        self.thr = None
        self.reset()

    def reset(self, keep_scale: bool = False) -> None:
        """Empty the window (next sample restarts the warm-up); counters are kept.

        ``keep_scale``: keep the discordance threshold and the MAD buffer (a gap in the same sensor's
        stream), so spikes are tested during the warm-up too (class notes).
        """
        if keep_scale and self.thr is not None:
            thr, buf = self.thr, self.mad_buf
        else:
            thr, buf = None, []
        self.c = 0
        self.hist = None
        self.S = [0] * (self.m_max + 1)
        self.y_last = 0
        self.dpred = [0.0] * (self.m_max + 1)
        self.m_sel = self.m_max
        self.m_out = self.m_max          # the degree of the last output fit
        self.slow = False                # the output is the moving average (a slow staircase)
        self.blend_offset = 0.0                # switch blend offset (counts) in the last output
        self.blk_pos = 0
        self.blk_acc = [0.0] * (self.m_max + 1)
        self.E = None
        self.mad_buf = buf
        self.thr = thr
        self.consec = 0
        self.last_residual = 0.0

    @property
    def warm(self) -> bool:
        """True once the window holds N real samples (smoothed output)."""
        return self.c >= self.N

    def mse(self) -> float:
        """Exponentially weighted one-step prediction MSE of the degree in use (counts^2), nan if none."""
        return float('nan') if self.E is None else self.E[self.m_sel]

    # -- streaming ---------------------------------------------------------------------------
    def step(self, y: int):
        """Process one sample; returns ``(delta, y_clean, degree, residual, spike)``."""
        y = int(y)
        N, w = self.N, self.w
        if self.c == 0:
            self.hist = deque([y] * N, maxlen=N)
            self.S = [wrap64(y * w.binom_N1[r]) for r in range(self.m_max + 1)]
            self.y_last = y
            self.c = 1
            if N == 1:
                self._refresh(y)
            return 0.0, y, self.m_sel, 0.0, False
        spike = False
        residual = 0.0
        if self.c >= N:
            net = abs(self.y_last - self.hist[0])
            if self.slow and net >= 2 * self.slow_k:
                self.slow = False
            m = self.m_sel
            dy = y - self.y_last
            v = dy - self.dpred[m]
            if self.thr is not None and abs(v) > self.thr:
                if self.consec < self.max_run:
                    y = self.y_last + int(round(self.dpred[m]))
                    dy = y - self.y_last
                    spike = True
                    self.n_spikes += 1
                else:
                    self.n_accepted += 1
                self.consec += 1
            else:
                self.consec = 0
            acc = self.blk_acc
            for d in self.degrees:
                vd = dy - self.dpred[d]
                acc[d] = acc[d] + vd * vd
            residual = dy - self.dpred[m]
            self.blk_pos += 1
            if self.blk_pos == self.B:
                self._end_block()
                if not self.slow and net < self.slow_k:
                    self.slow = True
            self.mad_buf.append(abs(residual))
            if len(self.mad_buf) == self.L_mad:
                self.thr = self._threshold(float(np.median(np.array(self.mad_buf))))
                self.mad_buf = []
        elif self.thr is not None and self.c > WARM_MIN:
            # warm-up after a gap, with the kept scale: the median of the recent increments predicts
            h = self.hist
            L = min(self.c - 1, WARM_LEN)
            inc = sorted(h[-1 - j] - h[-2 - j] for j in range(L))
            med = float(inc[L // 2]) if L % 2 else (inc[L // 2 - 1] + inc[L // 2]) / 2.0
            if abs(float(y - self.y_last) - med) > WARM_FACTOR * self.thr:
                if self.consec < self.max_run:
                    y = self.y_last + int(round(med))
                    spike = True
                    self.n_spikes += 1
                else:
                    self.n_accepted += 1
                self.consec += 1
            else:
                self.consec = 0
        # slide the window
        y_old = self.hist[0]
        self.hist.append(y)
        S = self.S
        S[0] = S[0] + y - y_old
        for r in range(1, self.m_max + 1):
            S[r] = S[r] + w.binom_N[r] * y - S[r - 1]
        if self.c % 4096 == 0:
            self.S = [wrap64(s) for s in S]
        self.y_last = y
        self.c += 1
        self.last_residual = residual
        delta = self._refresh(y) if self.c >= N else 0.0
        return delta, y, self.m_sel, residual, spike

    def _refresh(self, y: int) -> float:
        w = self.w
        Sf = []
        for S_r, c_r in zip(self.S, w.binom_N1):
            v = S_r - y * c_r
            Sf.append(float(v if -_TWO63 <= v < _TWO63 else wrap64(v)))
        for d in self.degrees:
            self.dpred[d] = combine(w.pred[d], Sf)
        m_fit = 0 if self.slow else self.m_sel
        fit = combine(w.end[m_fit], Sf)
        jump = 0.0
        if self.m_out != m_fit:
            jump = combine(w.end[self.m_out], Sf) - fit
            self.m_out = m_fit
        self.blend_offset = jump + self.blend_rho * self.blend_offset
        return fit + self.blend_offset

    def _end_block(self) -> None:
        inv_B = 1.0 / self.B
        if self.E is None:
            self.E = [0.0] * (self.m_max + 1)
            for d in self.degrees:
                self.E[d] = self.blk_acc[d] * inv_B
        else:
            for d in self.degrees:
                self.E[d] = self.lam * self.E[d] + self.one_minus_lam * (self.blk_acc[d] * inv_B)
        best = self.degrees[0]
        for d in self.degrees[1:]:
            if self.E[d] < self.E[best]:
                best = d
        self.m_sel = best
        self.blk_acc = [0.0] * (self.m_max + 1)
        self.blk_pos = 0

    def _threshold(self, med: float) -> float:
        return max(self.spike_k * _MAD_TO_SIGMA * med, self.spike_floor)

    # -- batch -------------------------------------------------------------------------------
    def run(self, y, segment: int = 65536) -> dict:
        """Process an array of counts; returns arrays ``delta, y_clean, degree, residual, spike``.

        Bit-identical to calling :meth:`step` on every element. Vectorised over segments of up to
        ``segment`` samples; a replaced spike re-runs its segment (spikes are rare).
        """
        y = np.asarray(y, dtype=np.int64)
        n = y.size
        out = {'delta': np.zeros(n), 'y_clean': y.copy(), 'degree': np.zeros(n, dtype=np.int8),
               'residual': np.zeros(n), 'spike': np.zeros(n, dtype=bool)}
        j = 0
        while j < n and self.c < self.N:               # warm-up: a few hundred samples, scalar path
            d, yc, m, v, s = self.step(int(y[j]))
            out['delta'][j], out['y_clean'][j], out['degree'][j] = d, yc, m
            out['residual'][j], out['spike'][j] = v, s
            j += 1
        seg = segment
        while j < n:
            L = min(seg, n - j)
            res, done = self._segment(y[j:j + L])
            for k, v in res.items():
                out[k][j:j + done] = v
            j += done
            if done < L:
                # a spike to replace at j: the scalar path handles it exactly, then carry on with a
                # short segment (spikes come in bursts) growing back to the full length
                d, yc, m, v, s = self.step(int(y[j]))
                out['delta'][j], out['y_clean'][j], out['degree'][j] = d, yc, m
                out['residual'][j], out['spike'][j] = v, s
                j += 1
                seg = 2048
            else:
                seg = min(2 * seg, segment)
        return out

    def _segment(self, Y0: np.ndarray) -> dict:
        N, w = self.N, self.w
        L = Y0.size
        Y = Y0.copy()
        hist = np.fromiter(self.hist, dtype=np.int64, count=N)
        S_init = [np.int64(wrap64(s)) for s in self.S]
        degs = self.degrees
        ext = np.concatenate((hist, Y))
        R = self.m_max + 1
        # moments by the exact integer recurrence (int64 wrap-around is harmless: only the small
        # window-relative values below are converted, and they are exact modulo 2^64)
        S = [None] * R
        X = Y - ext[:L]
        X[0] += S_init[0]
        S[0] = np.cumsum(X, out=X)
        for r in range(1, R):
            X = np.int64(w.binom_N[r]) * Y
            X -= S[r - 1]
            X[0] += S_init[r]
            S[r] = np.cumsum(X, out=X)
        Sf = []
        for r in range(R):
            T = Y * np.int64(w.binom_N1[r])
            np.subtract(S[r], T, out=T)
            Sf.append(T.astype(float))
        pred = {d: _combine_into(w.pred[d], Sf) for d in degs}
        dy = np.empty(L)
        dy[0] = float(int(Y[0]) - self.y_last)
        dy[1:] = Y[1:] - Y[:-1]                       # int64 difference, then exact to float
        v = {}
        for d in degs:
            vd = np.empty(L)
            vd[0] = dy[0] - self.dpred[d]
            np.subtract(dy[1:], pred[d][:-1], out=vd[1:])
            v[d] = vd
        deg, E, acc, blk_pos, closes = self._blocks(v, L)
        slow = self._slow_states(np.abs(ext[N - 1:N - 1 + L] - ext[:L]), closes)
        deg_prev = np.concatenate(([self.m_sel], deg[:-1]))
        v_sel = _select(deg_prev, degs, v)
        disc, mad_buf, thr_end = self._thresholds(np.abs(v_sel), L)
        k = self._first_replacement(disc)
        if k is not None:
            # everything before k is final: commit it, and let the caller replace sample k
            if k == 0:
                return {}, 0
            res, _ = self._segment(Y0[:k])
            return res, k
        replaced = np.zeros(L, dtype=bool)
        # commit the state
        disc_run = self._consec_after(disc)
        self.n_spikes += int(replaced.sum())
        self.n_accepted += int((disc & ~replaced).sum())
        self.consec = disc_run
        for r in range(self.m_max + 1):
            self.S[r] = int(S[r][-1])
        self.hist = deque(ext[-N:].tolist(), maxlen=N)
        self.y_last = int(Y[-1])
        for d in degs:
            self.dpred[d] = float(pred[d][-1])
        self.m_sel = int(deg[-1])
        self.E, self.blk_acc, self.blk_pos = E, acc, blk_pos
        self.mad_buf, self.thr = mad_buf, thr_end
        self.c += L
        self.last_residual = float(v_sel[-1])
        m_fit = np.where(slow, 0, deg)
        jump = np.zeros(L)
        if m_fit[0] == m_fit[-1] and np.all(m_fit == m_fit[0]) and int(m_fit[0]) == self.m_out:
            fit = _combine_into(w.end[int(m_fit[0])], Sf)
        else:
            fit_degs = sorted(set(degs) | {0})
            fits = {d: _combine_into(w.end[d], Sf) for d in fit_degs}
            fit = _select(m_fit, fit_degs, fits)
            deg_out = np.concatenate(([self.m_out], m_fit[:-1]))
            sw = deg_out != m_fit
            jump[sw] = _select(deg_out, fit_degs, fits)[sw] - fit[sw]
        # offset_k = jump_k + rho offset_{k-1}, the operations of the per-sample path
        rho = self.blend_rho
        offset = lfilter([1.0], [1.0, -rho], jump, zi=[rho * self.blend_offset])[0]
        delta = fit + offset
        self.m_out, self.blend_offset, self.slow = int(m_fit[-1]), float(offset[-1]), bool(slow[-1])
        return {'delta': delta, 'y_clean': Y, 'degree': deg.astype(np.int8), 'residual': v_sel,
                'spike': replaced}, L

    def _blocks(self, v: dict, L: int):
        """Block-wise EW MSE and the degree in use after each sample (exactly as :meth:`step`), and
        the blocks' last samples."""
        B, degs = self.B, self.degrees
        p0 = self.blk_pos
        first = min(B - p0, L)                      # samples completing the current block
        nfull = (L - first) // B
        tail0 = first + nfull * B
        v2 = {d: v[d] * v[d] for d in degs}
        E = None if self.E is None else list(self.E)
        m_cur = self.m_sel
        deg = np.empty(L, dtype=np.int64)
        inv_B = 1.0 / B
        lam, oml = self.lam, self.one_minus_lam
        nd = len(degs)
        closes_first = p0 + first == B
        nb = nfull + int(closes_first)
        start = 0
        if nb:
            ms = np.empty((nd, nb))                    # block mean squares, (degree, block)
            if closes_first:
                for i, d in enumerate(degs):
                    ms[i, 0] = np.cumsum(np.concatenate(([self.blk_acc[d]], v2[d][:first])))[-1]
            if nfull:
                for i, d in enumerate(degs):
                    ms[i, int(closes_first):] = _block_sums(v2[d][first:tail0].reshape(nfull, B))
            ms *= inv_B
            Eb = np.empty_like(ms)
            if E is None:
                Eb[:, 0] = ms[:, 0]
                E = [0.0] * (self.m_max + 1)
            else:
                Eb[:, 0] = lam * np.array([E[d] for d in degs]) + oml * ms[:, 0]
            if nb > 1:
                # E_b = lam E_{b-1} + (1-lam) ms_b: lfilter evaluates exactly this expression per step
                Eb[:, 1:] = lfilter([oml], [1.0, -lam], ms[:, 1:], axis=1, zi=lam * Eb[:, :1])[0]
            best = np.asarray(degs)[np.argmin(Eb, axis=0)]
            prev = np.concatenate(([m_cur], best[:-1]))
            # the degree in use: prev[i] inside block i, best[i] from its last sample on
            if closes_first:
                deg[:first] = prev[0]
            if nfull:
                deg[first:tail0].reshape(nfull, B)[:] = prev[int(closes_first):, None]
                deg[first + B - 1:tail0:B] = best[int(closes_first):]
            if closes_first:
                deg[first - 1] = best[0]
            m_cur = int(best[-1])
            for i, d in enumerate(degs):
                E[d] = float(Eb[i, -1])
            start = tail0
        deg[start:] = m_cur
        if not nb:
            closes = np.zeros(0, dtype=np.int64)
        elif closes_first:
            closes = first - 1 + B * np.arange(nb)
        else:
            closes = first + B - 1 + B * np.arange(nb)
        acc = [0.0] * (self.m_max + 1)
        if nb:
            lo = tail0
            blk_pos = L - tail0
        else:
            lo = 0
            blk_pos = p0 + L
        for d in degs:
            seg = v2[d][lo:]
            a0 = 0.0 if nb else self.blk_acc[d]
            acc[d] = float(np.cumsum(np.concatenate(([a0], seg)))[-1]) if seg.size else a0
        return deg, E, acc, blk_pos, closes

    def _slow_states(self, net: np.ndarray, closes: np.ndarray) -> np.ndarray:
        """The slow-staircase state in force at each sample, as :meth:`step` decides it: ``net`` the
        net pulses of the window before each sample (``ext[i:i + N]``), ``closes`` the samples that
        end a block. Left at any sample with ``net >= 2 slow_k``, entered at a block end with
        ``net < slow_k`` (hysteresis: no flicker at the border); in force from that sample on."""
        L = net.size
        slow = np.empty(L, dtype=bool)
        st, lo, k = self.slow, 0, self.slow_k
        while lo < L:
            if st:
                hit = np.flatnonzero(net[lo:] >= 2 * k)
            else:
                c = closes[closes >= lo]
                hit = c[net[c] < k] - lo
            j = lo + int(hit[0]) if hit.size else L
            slow[lo:j] = st
            if j < L:
                st = not st
            lo = j
        return slow

    def _thresholds(self, a: np.ndarray, L: int):
        """Discordance mask of ``a = |residual|`` against the block thresholds, the final MAD buffer
        and threshold (no detection before the first MAD block is complete)."""
        disc = np.zeros(L, dtype=bool)
        buf = self.mad_buf
        need = self.L_mad - len(buf)
        cur = self.thr
        if L < need:
            if cur is not None:
                disc[:] = a > cur
            return disc, buf + a.tolist(), cur
        # the block completed by this segment
        if cur is not None:
            disc[:need] = a[:need] > cur
        cur = self._threshold(float(np.median(np.concatenate((np.array(buf, dtype=float), a[:need])))))
        pos = need
        nb = (L - pos) // self.L_mad
        if nb:
            # whole blocks: medians along rows (the same order statistics as one block at a time)
            meds = np.median(a[pos:pos + nb * self.L_mad].reshape(nb, self.L_mad), axis=1)
            for i in range(nb):
                lo = pos + i * self.L_mad
                disc[lo:lo + self.L_mad] = a[lo:lo + self.L_mad] > cur
                cur = self._threshold(float(meds[i]))
            pos += nb * self.L_mad
        disc[pos:] = a[pos:] > cur
        return disc, a[pos:].tolist(), cur

    def _first_replacement(self, disc: np.ndarray):
        """First discordant sample whose preceding discordant run is shorter than the limit."""
        idx = np.flatnonzero(disc)
        if idx.size == 0:
            return None
        for k in idx:
            k = int(k)
            if k == 0:
                run = self.consec
            elif not disc[k - 1]:
                run = 0
            else:
                ok = np.flatnonzero(~disc[:k])
                run = self.consec + k if ok.size == 0 else k - 1 - int(ok[-1])
            if run < self.max_run:
                return k
        return None

    def _consec_after(self, disc: np.ndarray) -> int:
        if disc.all():
            return self.consec + disc.size
        return int(np.flatnonzero(~disc[::-1])[0])
