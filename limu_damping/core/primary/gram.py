"""Gram (discrete Chebyshev) polynomial smoothing of an accumulated angle (DESIGN.md 5.2).

Basis: on a window of ``N`` equally spaced samples ``i = 0..N-1`` with ``t = i - (N-1)/2``,
``P_0 = 1, P_1 = t, P_{k+1} = t P_k - beta_k P_{k-1}``, ``beta_k = k^2 (N^2 - k^2) / (4 (4k^2 - 1))``,
norms ``h_0 = N, h_k = beta_k h_{k-1}``, orthonormal ``p_k = P_k / sqrt(h_k)``. The least-squares fit of
degree ``m`` evaluated at ``s`` is the FIR ``y_hat(s) = sum_i w_i y_i`` with
``w_i = sum_{k<=m} p_k(s) p_k(i)``;
``s = N-1`` is the window-end (smoothed) value, ``s = N`` the one-step prediction.

Sliding form. The binomial moments ``S_r = sum_i C(i, r) y_i`` obey the exact recurrence
``S_0 += y_new - y_old``, ``S_r(n+1) = S_r(n) + C(N, r) y_new - S_{r-1}(n+1)`` (r >= 1). With *integer*
``y`` (angle counts; RLG increments are multiples of the pulse weight) it is exact, O(m) per sample, and
its batch form is an integer cumulative sum -- so the streaming and the batch paths give bit-identical
moments. Each fitted value is a fixed rational combination ``sum_r G_r S_r`` of the moments (the
``G_r`` are computed in exact rational arithmetic, rounded once); both paths evaluate it relative to
the newest sample with the same float operations in the same order, so they agree bit for bit.

:class:`AdaptiveSmoother` runs degrees ``m_min..m_max`` side by side on one channel, selects the degree
with the smallest exponentially weighted one-step prediction MSE (decided every ``degree_block``
samples), replaces discordant samples (prediction residual beyond a MAD-scaled threshold) by the
prediction and outputs the smoothed accumulated angle. Smoothing the angle and differencing keeps the
integral of the output within a bounded distance of the input's (the sums telescope), through degree
switches and replacements.
"""
from __future__ import annotations

from fractions import Fraction
from functools import lru_cache
from math import comb

import numpy as np
from scipy.signal import lfilter

from limu_damping.core.primary import kernels as _gk

_MAD_TO_SIGMA = 1.482602218505602
# warm-up spike test (a window restarted after a gap, with the robust scale kept): the increment of a
# sample is compared with the median of the last min(c - 1, WARM_LEN) increments of the window (c real
# samples in it), from WARM_MIN increments on, against WARM_FACTOR x the kept threshold
WARM_LEN = _gk.WARM_LEN
WARM_MIN = _gk.WARM_MIN
WARM_FACTOR = _gk.WARM_FACTOR


# ------------------------------------------------------------------------------------------------
# basis, FIR weights
# ------------------------------------------------------------------------------------------------
def gram_beta(N: int, k: int) -> float:
    """Recurrence coefficient ``beta_k = k^2 (N^2 - k^2) / (4 (4 k^2 - 1))``."""
    return k * k * (N * N - k * k) / (4.0 * (4.0 * k * k - 1.0))


def gram_basis(N: int, m: int, s=None) -> np.ndarray:
    """Orthonormal Gram polynomials ``p_k(s)``, ``k = 0..m``, shape ``(m+1, len(s))``.

    Parameters
    ----------
    N : int
        Window length (``N > m``).
    m : int
        Highest degree.
    s : array_like, optional
        Sample positions (window index, may lie outside ``0..N-1``); default ``0..N``, i.e. the window
        plus the one-step prediction point.
    """
    if not (0 <= m < N):
        raise ValueError(f'need 0 <= m < N, got m={m}, N={N}')
    s = np.arange(N + 1, dtype=float) if s is None else np.atleast_1d(np.asarray(s, dtype=float))
    t = s - (N - 1) / 2.0
    P = np.empty((m + 1, t.size))
    P[0] = 1.0
    h = [float(N)]
    if m >= 1:
        P[1] = t
    for k in range(1, m + 1):
        bk = gram_beta(N, k)
        h.append(h[-1] * bk)
        if k < m:
            P[k + 1] = t * P[k] - bk * P[k - 1]
    return P / np.sqrt(np.array(h))[:, None]


def fir_weights(N: int, m: int, s: float) -> np.ndarray:
    """FIR weights ``w_i`` (oldest sample first) of the degree-``m`` fit evaluated at ``s``.

    ``s = N-1``: window end (equals ``scipy.signal.savgol_coeffs(N, m, pos=N-1, use='dot')``);
    ``s = N``: one-step prediction.
    """
    p = gram_basis(N, m, np.arange(N))
    ps = gram_basis(N, m, [s])[:, 0]
    return ps @ p


def noise_gain(N: int, m: int, s: float) -> float:
    """White-noise variance gain ``sum_i w_i^2 = sum_k p_k(s)^2`` of the fit at ``s``.

    About ``(m+1)^2/N`` at the window end.
    """
    return float(np.sum(gram_basis(N, m, [s])[:, 0] ** 2))


@lru_cache(maxsize=256)       # the three axes' smoothers (and every new processor) share them
def _exact_moment_weights(N: int, m: int, s: int) -> tuple[Fraction, ...]:
    """Rationals ``G_r`` with ``y_hat(s) = sum_{r<=m} G_r S_r`` for binomial moments ``S_r``
    (a tuple: cached, immutable)."""
    t0 = Fraction(-(N - 1), 2)
    # unnormalised P_k at i = 0..m (for the Newton series) and at s, exactly
    pts = list(range(m + 1)) + [s]
    P = [[Fraction(1)] * len(pts)]
    h = [Fraction(N)]
    if m >= 1:
        P.append([t0 + i for i in pts])
    for k in range(1, m + 1):
        bk = Fraction(k * k * (N * N - k * k), 4 * (4 * k * k - 1))
        h.append(h[-1] * bk)
        if k < m:
            P.append([(t0 + i) * P[k][j] - bk * P[k - 1][j] for j, i in enumerate(pts)])
    G = [Fraction(0)] * (m + 1)
    for k in range(m + 1):
        # Newton forward differences at 0: P_k(i) = sum_r D_r C(i, r)  =>  q_k = sum_r D_r S_r
        vals = P[k][:m + 1]
        for r in range(m + 1):
            G[r] += P[k][-1] * vals[0] / h[k]
            vals = [vals[j + 1] - vals[j] for j in range(len(vals) - 1)]
            if not vals:
                break
    return tuple(G)


class MomentWeights:
    """Float moment weights for degrees 0..M at the window end and the prediction point.

    ``end[m]`` and ``pred[m]`` are tuples of ``m+1`` floats; ``binom_N[r] = C(N, r)`` and
    ``binom_N1[r] = C(N, r+1) = sum_i C(i, r)`` (the moment of a constant).
    """

    def __init__(self, N: int, M: int):
        self.N, self.M = N, M
        self.end = [tuple(float(g) for g in _exact_moment_weights(N, m, N - 1)) for m in range(M + 1)]
        self.pred = [tuple(float(g) for g in _exact_moment_weights(N, m, N)) for m in range(M + 1)]
        self.binom_N = [comb(N, r) for r in range(M + 1)]
        self.binom_N1 = [comb(N, r + 1) for r in range(M + 1)]
        self.gain_end = [noise_gain(N, m, N - 1) for m in range(M + 1)]
        self.gain_pred = [noise_gain(N, m, N) for m in range(M + 1)]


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


def combine(G, Sf):
    """``sum_r G_r Sf_r`` accumulated left to right (scalars or arrays: the same float operations)."""
    acc = G[0] * Sf[0]
    for r in range(1, len(G)):
        acc = acc + G[r] * Sf[r]
    return acc


# ------------------------------------------------------------------------------------------------
# adaptive sliding smoother (one channel, integer angle counts)
# ------------------------------------------------------------------------------------------------
_TWO64 = 1 << 64
_TWO63 = 1 << 63


def _wrap64(v: int) -> int:
    """Python int reduced to the signed 64-bit range (matches numpy int64 wrap-around)."""
    return ((v + _TWO63) % _TWO64) - _TWO63


class AdaptiveSmootherNumpy:
    """Sliding Gram smoother of an integer accumulated-angle stream with adaptive degree and spike rejection.

    Pure Python/numpy reference (and the fallback when numba is missing): :class:`AdaptiveSmoother` is
    the compiled form of the same loop where numba is available, bit-identical to this class.

    Feed cleaned-or-not accumulated angle counts ``y_k`` (int). Per sample it returns the window-end fit
    relative to the (cleaned) sample, ``delta_k = y_s(k) - y_clean(k)`` (float counts), so the smoothed
    angle is ``y_clean + delta``. :meth:`step` (one sample, pure Python) and :meth:`run` (whole arrays,
    vectorised) give identical numbers and may be interleaved.

    Parameters
    ----------
    N : int
        Window length (samples).
    degree_min, degree_max : int
        Degree range; all are fitted side by side.
    degree_block : int
        Samples per degree decision.
    degree_memory_blocks : float
        Time constant (in blocks) of the exponentially weighted prediction MSE.
    spike_k : float
        Discordance threshold in MAD-sigmas of the one-step residual.
    spike_floor : float
        Threshold floor (counts) -- keeps quantization steps from being called spikes.
    spike_max_run : int
        At most this many consecutive discordant samples are replaced; further ones are accepted as
        real (a step or the onset of motion must not be smoothed away).
    mad_block : int
        Samples per MAD scale estimate; the threshold of a block comes from the previous block. No
        sample is rejected before the first block is complete.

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

    def __init__(self, N: int, degree_min: int = 1, degree_max: int = 3, degree_block: int = 32,
                 degree_memory_blocks: float = 8.0, spike_k: float = 8.0, spike_floor: float = 3.0,
                 spike_max_run: int = 3, mad_block: int = 4096):
        if not (0 <= degree_min <= degree_max < N):
            raise ValueError('need 0 <= degree_min <= degree_max < N')
        if degree_max > 4:
            raise ValueError('degree_max > 4 risks int64 overflow of the moments')
        if degree_block < 1 or mad_block < degree_block or mad_block % degree_block:
            raise ValueError('mad_block must be a positive multiple of degree_block')
        self.N, self.m_min, self.m_max = int(N), int(degree_min), int(degree_max)
        self.B, self.L_mad = int(degree_block), int(mad_block)
        self.lam = float(np.exp(-1.0 / degree_memory_blocks))
        self.one_minus_lam = 1.0 - self.lam
        self.spike_k, self.spike_floor, self.max_run = float(spike_k), float(spike_floor), int(spike_max_run)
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
            from collections import deque
            self.hist = deque([y] * N, maxlen=N)
            self.S = [_wrap64(y * w.binom_N1[r]) for r in range(self.m_max + 1)]
            self.y_last = y
            self.c = 1
            if N == 1:
                self._refresh(y)
            return 0.0, y, self.m_sel, 0.0, False
        spike = False
        residual = 0.0
        if self.c >= N:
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
            self.S = [_wrap64(s) for s in S]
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
            Sf.append(float(v if -_TWO63 <= v < _TWO63 else _wrap64(v)))
        for d in self.degrees:
            self.dpred[d] = combine(w.pred[d], Sf)
        return combine(w.end[self.m_sel], Sf)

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
        S_init = [np.int64(_wrap64(s)) for s in self.S]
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
        deg, E, acc, blk_pos = self._blocks(v, L)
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
        from collections import deque
        self.hist = deque(ext[-N:].tolist(), maxlen=N)
        self.y_last = int(Y[-1])
        for d in degs:
            self.dpred[d] = float(pred[d][-1])
        self.m_sel = int(deg[-1])
        self.E, self.blk_acc, self.blk_pos = E, acc, blk_pos
        self.mad_buf, self.thr = mad_buf, thr_end
        self.c += L
        self.last_residual = float(v_sel[-1])
        if deg[0] == deg[-1] and np.all(deg == deg[0]):
            delta = _combine_into(w.end[int(deg[0])], Sf)
        else:
            delta = _select(deg, degs, {d: _combine_into(w.end[d], Sf) for d in degs})
        return {'delta': delta, 'y_clean': Y, 'degree': deg.astype(np.int8), 'residual': v_sel,
                'spike': replaced}, L

    def _blocks(self, v: dict, L: int):
        """Block-wise EW MSE and the degree in use after each sample (exactly as :meth:`step`)."""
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
        return deg, E, acc, blk_pos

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


# ------------------------------------------------------------------------------------------------
# compiled form (numba): one exact per-sample loop for streaming and batch
# ------------------------------------------------------------------------------------------------
class AdaptiveSmootherKernel(AdaptiveSmootherNumpy):
    """:class:`AdaptiveSmootherNumpy` with its state in two flat arrays and its loop compiled.

    Same parameters, attributes and results (bit for bit); :meth:`step` and :meth:`run` call one
    compiled per-sample function (:mod:`limu_damping.core.primary.kernels`), so they agree by
    construction. Requires numba (``_gram_kernels.HAVE_NUMBA``).
    """

    def _init_state(self) -> None:
        K = _gk
        w = self.w
        self._I = np.zeros(K.I_HIST + self.N, dtype=np.int64)
        self._F = np.zeros(K.F_MAD + self.L_mad)
        I, F = self._I, self._F
        I[K.I_N], I[K.I_MMIN], I[K.I_MMAX] = self.N, self.m_min, self.m_max
        I[K.I_B], I[K.I_LMAD], I[K.I_MAXRUN] = self.B, self.L_mad, self.max_run
        for r in range(self.m_max + 1):
            I[K.I_BINOM_N + r] = _wrap64(w.binom_N[r])
            I[K.I_BINOM_N1 + r] = _wrap64(w.binom_N1[r])
        F[K.F_LAM], F[K.F_OML] = self.lam, self.one_minus_lam
        F[K.F_SPIKEK], F[K.F_FLOOR] = self.spike_k, self.spike_floor
        for m in range(self.m_max + 1):
            F[K.F_GEND + m * K.R_SLOTS:K.F_GEND + m * K.R_SLOTS + m + 1] = w.end[m]
            F[K.F_GPRED + m * K.R_SLOTS:K.F_GPRED + m * K.R_SLOTS + m + 1] = w.pred[m]
        self._step_fn, self._run_fn = _gk.step, _gk.run
        self.reset()

    def reset(self, keep_scale: bool = False) -> None:
        """Empty the window (next sample restarts the warm-up); counters are kept.

        ``keep_scale``: keep the discordance threshold and the MAD buffer (see the reference class).
        """
        K, I, F = _gk, self._I, self._F
        keep = keep_scale and I[K.I_THRVALID] != 0
        for k in (K.I_C, K.I_YLAST, K.I_BLKPOS, K.I_CONSEC, K.I_HEAD, K.I_EVALID):
            I[k] = 0
        if not keep:
            I[K.I_MADLEN] = I[K.I_THRVALID] = 0
            F[K.F_THR] = 0.0
        I[K.I_MSEL] = self.m_max
        I[K.I_S:K.I_S + K.R_SLOTS] = 0
        F[K.F_LASTRES] = 0.0
        F[K.F_DPRED:K.F_GEND] = 0.0                     # dpred, blk_acc, E

    # state views with the names of the reference class
    c = property(lambda self: int(self._I[_gk.I_C]))
    m_sel = property(lambda self: int(self._I[_gk.I_MSEL]))
    last_residual = property(lambda self: float(self._F[_gk.F_LASTRES]))
    n_spikes = property(lambda self: int(self._I[_gk.I_NSPIKES]),
                        lambda self, v: self._I.__setitem__(_gk.I_NSPIKES, v))
    n_accepted = property(lambda self: int(self._I[_gk.I_NACC]),
                          lambda self, v: self._I.__setitem__(_gk.I_NACC, v))

    @property
    def E(self):
        """EW prediction MSE per degree (list indexed by degree), None before the first block."""
        if not self._I[_gk.I_EVALID]:
            return None
        return self._F[_gk.F_E:_gk.F_E + self.m_max + 1].tolist()

    @property
    def thr(self):
        """Current discordance threshold (counts), None before the first MAD block."""
        return float(self._F[_gk.F_THR]) if self._I[_gk.I_THRVALID] else None

    def mse(self) -> float:
        """Exponentially weighted one-step prediction MSE of the degree in use (counts^2), nan if none."""
        E = self.E
        return float('nan') if E is None else E[self.m_sel]

    def step(self, y: int):
        """Process one sample; returns ``(delta, y_clean, degree, residual, spike)``."""
        d, yc, m, v, s = self._step_fn(self._I, self._F, int(y))
        return d, int(yc), int(m), v, bool(s)

    def run(self, y, segment: int = 65536) -> dict:
        """Process an array of counts; returns arrays ``delta, y_clean, degree, residual, spike``.

        Bit-identical to calling :meth:`step` on every element (``segment`` is ignored).
        """
        y = np.ascontiguousarray(y, dtype=np.int64)
        n = y.size
        out = {'delta': np.empty(n), 'y_clean': np.empty(n, dtype=np.int64),
               'degree': np.empty(n, dtype=np.int8), 'residual': np.empty(n),
               'spike': np.empty(n, dtype=bool)}
        self._run_fn(self._I, self._F, y, out['delta'], out['y_clean'], out['degree'], out['residual'],
                     out['spike'])
        return out


AdaptiveSmoother = AdaptiveSmootherKernel if _gk.HAVE_NUMBA else AdaptiveSmootherNumpy
