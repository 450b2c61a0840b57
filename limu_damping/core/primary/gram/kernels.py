"""The adaptive Gram smoother's per-sample loop compiled with numba (docs/algorithms.md, Gram smoothing).

:class:`~limu_damping.core.primary.gram.compiled.AdaptiveSmootherKernel` keeps its whole state in two
flat arrays, ``I`` (int64) and ``F`` (float64), laid out below. :func:`step` (one sample) is :func:`run`
(an array) on a one-element array, so streaming and batch are bit-identical by construction. The
operations are those of :class:`~limu_damping.core.primary.gram.reference.AdaptiveSmootherNumpy` (the
reference) in the same order: int64 moments (wrap-around modulo 2^64 is harmless, only small
window-relative values are converted to float), left-to-right moment combinations, block-wise
exponentially weighted MSE, MAD threshold from the median of the previous block.

The channel loops of :mod:`limu_damping.core.primary.channel_kernels` compile :func:`run` into
themselves: they record the digest of this file and must be told of an edit here.
"""
from __future__ import annotations

import numpy as np

from limu_damping.core.primary.jit import njit

_MAD_TO_SIGMA = 1.482602218505602
R_SLOTS = 5                       # moments 0..4 (degree_max <= 4)
# warm-up spike test after a gap (AdaptiveSmootherNumpy notes): median of the
# last min(c - 1, WARM_LEN) increments, from WARM_MIN increments on, threshold x WARM_FACTOR
WARM_LEN = 15
WARM_MIN = 3
WARM_FACTOR = 2.0

# I (int64) layout
I_N, I_MMIN, I_MMAX, I_B, I_LMAD, I_MAXRUN = 0, 1, 2, 3, 4, 5
I_C, I_YLAST, I_MSEL, I_BLKPOS, I_CONSEC, I_HEAD = 6, 7, 8, 9, 10, 11
I_NSPIKES, I_NACC, I_MADLEN, I_EVALID, I_THRVALID, I_MOUT = 12, 13, 14, 15, 16, 17
I_SLOWK, I_SLOW = 18, 19          # slow_pulses_per_window; 1 while the output is the moving average
I_BINOM_N = 20
I_BINOM_N1 = I_BINOM_N + R_SLOTS
I_S = I_BINOM_N1 + R_SLOTS
I_HIST = I_S + R_SLOTS            # N slots: ring buffer of the window, I[I_HIST + head] is the oldest
# F (float64) layout
F_LAM, F_OML, F_SPIKEK, F_FLOOR, F_THR, F_LASTRES = 0, 1, 2, 3, 4, 5
F_BLEND_RHO, F_OFS = 6, 7          # switch blend: decay per sample, offset now (counts)
F_DPRED = 8
F_BLKACC = F_DPRED + R_SLOTS
F_E = F_BLKACC + R_SLOTS
F_GEND = F_E + R_SLOTS            # R_SLOTS x R_SLOTS, row m = window-end weights of degree m
F_GPRED = F_GEND + R_SLOTS * R_SLOTS
F_MAD = F_GPRED + R_SLOTS * R_SLOTS   # L_mad slots


@njit(cache=True)
def _combine(m, g0, g1, g2, g3, g4, s0, s1, s2, s3, s4):
    """``sum_{r<=m} g_r s_r`` left to right (scalars only: no reference counting in the loop)."""
    acc = g0 * s0
    if m >= 1:
        acc = acc + g1 * s1
    if m >= 2:
        acc = acc + g2 * s2
    if m >= 3:
        acc = acc + g3 * s3
    if m >= 4:
        acc = acc + g4 * s4
    return acc


@njit(cache=True)
def _select(w, k):
    """The ``k``-th smallest of ``w`` (Wirth's selection, Hoare partitioning: fine with ties),
    partially ordering ``w`` in place so that every ``w[:k] <= w[k]``."""
    lo, hi = 0, w.size - 1
    while lo < hi:
        x = w[k]
        i, j = lo, hi
        while True:
            while w[i] < x:
                i += 1
            while x < w[j]:
                j -= 1
            if i <= j:
                t = w[i]
                w[i] = w[j]
                w[j] = t
                i += 1
                j -= 1
            if i > j:
                break
        if j < k:
            lo = i
        if k < i:
            hi = j
    return w[k]


_MED_BUCKETS = 4096


@njit(cache=True)
def _median_of(a):
    """``numpy.median`` of a full buffer: the middle value, or the mean of the two middle values for
    an even length (``(max(s[:h]) + s[h]) / 2``, the ``np.partition`` formula).

    Order statistics are unique values, so the algorithm does not change the result. For the
    non-negative finite values of the MAD buffer the IEEE bit patterns order like the values: one
    histogram pass over the bit patterns finds the bucket(s) of the middle rank(s), and only their
    few elements are selected (about 3x faster than ``np.partition`` on 4096 values, which is
    branch-bound). Any other content (NaN, negative) takes ``np.partition``.
    """
    L = a.size
    h = L // 2
    odd = L % 2 == 1
    w = a.copy()
    u = w.view(np.int64)
    umin, umax = u[0], u[0]
    ok = True
    for i in range(L):
        v = u[i]
        if v < 0 or v > 0x7FF0000000000000:       # sign bit set, or NaN
            ok = False
            break
        if v < umin:
            umin = v
        if v > umax:
            umax = v
    if not ok:
        s = np.partition(a, h)
        if odd:
            return s[h]
        return (np.max(s[:h]) + s[h]) / 2.0
    span = umax - umin
    shift = 0
    while (span >> shift) >= _MED_BUCKETS:
        shift += 1
    hist = np.zeros(_MED_BUCKETS, dtype=np.int64)
    for i in range(L):
        hist[(u[i] - umin) >> shift] += 1
    r1 = h if odd else h - 1                   # lower middle rank
    b1, b2, below, cum = -1, -1, 0, 0
    for b in range(_MED_BUCKETS):
        c = hist[b]
        if b1 < 0 and cum + c > r1:
            b1, below = b, cum
        if cum + c > h:
            b2 = b
            break
        cum += c
    g = np.empty(L)
    k = 0
    for i in range(L):
        bb = (u[i] - umin) >> shift
        if bb >= b1 and bb <= b2:
            g[k] = w[i]
            k += 1
    g = g[:k]
    r2 = h - below
    x = _select(g, r2)
    if odd:
        return x
    m = g[0]
    for i in range(1, r2):                     # every g[:r2] <= g[r2]: the lower middle value
        if g[i] > m:
            m = g[i]
    return (m + x) / 2.0


@njit(cache=True)
def run(I, F, y, delta, y_clean, degree, residual, spike):
    """Every element of ``y`` (int64) in turn, as one sample after the other; fills the outputs.

    The small state is copied into locals (scalars and fresh arrays the compiler knows do not alias
    the outputs) and written back at the end; the window and the MAD buffer are used in place. The
    loop body is written out in full: a helper taking the state arrays would cost atomic reference
    counts per sample.
    """
    N, mmin, mmax = I[I_N], I[I_MMIN], I[I_MMAX]
    B, L_mad, max_run = I[I_B], I[I_LMAD], I[I_MAXRUN]
    slow_k, slow = I[I_SLOWK], I[I_SLOW]
    c, y_last, m_sel, blk_pos = I[I_C], I[I_YLAST], I[I_MSEL], I[I_BLKPOS]
    consec, head, n_spk, n_acc = I[I_CONSEC], I[I_HEAD], I[I_NSPIKES], I[I_NACC]
    madlen, e_valid, thr_valid, m_out = I[I_MADLEN], I[I_EVALID], I[I_THRVALID], I[I_MOUT]
    lam, oml, spike_k, floor = F[F_LAM], F[F_OML], F[F_SPIKEK], F[F_FLOOR]
    thr, last_res = F[F_THR], F[F_LASTRES]
    rho, ofs = F[F_BLEND_RHO], F[F_OFS]
    S = I[I_S:I_S + R_SLOTS].copy()
    bN = I[I_BINOM_N:I_BINOM_N + R_SLOTS].copy()
    bN1 = I[I_BINOM_N1:I_BINOM_N1 + R_SLOTS].copy()
    hist = I[I_HIST:I_HIST + N]                   # views: large, written in place
    dpred = F[F_DPRED:F_DPRED + R_SLOTS].copy()
    blk = F[F_BLKACC:F_BLKACC + R_SLOTS].copy()
    E = F[F_E:F_E + R_SLOTS].copy()
    Ge = F[F_GEND:F_GEND + R_SLOTS * R_SLOTS].copy()
    Gp = F[F_GPRED:F_GPRED + R_SLOTS * R_SLOTS].copy()
    mad = F[F_MAD:F_MAD + L_mad]
    inv_B = 1.0 / B
    for i in range(y.size):
        yi = y[i]
        spk = False
        res = 0.0
        dlt = 0.0
        first = c == 0
        if first:
            # first sample after a reset: the window is pre-filled with it
            for j in range(N):
                hist[j] = yi
            head = 0
            for r in range(mmax + 1):
                S[r] = yi * bN1[r]
            y_last = yi
            c = 1
            refresh = N == 1
        else:
            if c >= N:
                # a slow staircase (the window before this sample, newest y_last, oldest
                # hist[head], spans few net pulses) outputs the moving average: entered at a block
                # end below slow_k, left at any sample at 2 slow_k or more
                net = abs(y_last - hist[head])
                if slow != 0 and net >= 2 * slow_k:
                    slow = 0
                m = m_sel
                dy = yi - y_last
                v = float(dy) - dpred[m]
                if thr_valid != 0 and abs(v) > thr:
                    if consec < max_run:
                        # discordant: replaced by the prediction (rounded half to even, as round())
                        yi = y_last + np.int64(np.rint(dpred[m]))
                        dy = yi - y_last
                        spk = True
                        n_spk += 1
                    else:
                        n_acc += 1
                    consec += 1
                else:
                    consec = 0
                dyf = float(dy)
                for d in range(mmin, mmax + 1):
                    vd = dyf - dpred[d]
                    blk[d] = blk[d] + vd * vd
                res = dyf - dpred[m]
                blk_pos += 1
                if blk_pos == B:
                    if e_valid == 0:
                        for d in range(mmin, mmax + 1):
                            E[d] = blk[d] * inv_B
                        e_valid = 1
                    else:
                        for d in range(mmin, mmax + 1):
                            E[d] = lam * E[d] + oml * (blk[d] * inv_B)
                    best = mmin
                    for d in range(mmin + 1, mmax + 1):
                        if E[d] < E[best]:
                            best = d
                    m_sel = best
                    if slow == 0 and net < slow_k:
                        slow = 1
                    for d in range(R_SLOTS):
                        blk[d] = 0.0
                    blk_pos = 0
                mad[madlen] = abs(res)
                madlen += 1
                if madlen == L_mad:
                    med = _median_of(mad)
                    thr = max(spike_k * _MAD_TO_SIGMA * med, floor)
                    thr_valid = 1
                    madlen = 0
            elif thr_valid != 0 and c > WARM_MIN:
                # warm-up after a gap with the kept scale: the median of the window's last L
                # increments (ring buffer, newest at head - 1) predicts; insertion sort of <= 15
                L = min(c - 1, WARM_LEN)
                winc = np.empty(WARM_LEN, dtype=np.int64)      # here: no cost per call elsewhere
                i1 = head - 1 if head > 0 else N - 1
                for j in range(L):
                    i0 = i1 - 1 if i1 > 0 else N - 1
                    x = hist[i1] - hist[i0]
                    k = j
                    while k > 0 and winc[k - 1] > x:
                        winc[k] = winc[k - 1]
                        k -= 1
                    winc[k] = x
                    i1 = i0
                h2 = L // 2
                if L % 2 == 1:
                    med = float(winc[h2])
                else:
                    med = (winc[h2 - 1] + winc[h2]) / 2.0
                if abs(float(yi - y_last) - med) > WARM_FACTOR * thr:
                    if consec < max_run:
                        yi = y_last + np.int64(np.rint(med))
                        spk = True
                        n_spk += 1
                    else:
                        n_acc += 1
                    consec += 1
                else:
                    consec = 0
            # slide the window (ring buffer: the oldest sample is replaced by the newest)
            y_old = hist[head]
            hist[head] = yi
            head += 1
            if head == N:
                head = 0
            S[0] = S[0] + yi - y_old
            for r in range(1, mmax + 1):
                S[r] = S[r] + bN[r] * yi - S[r - 1]
            y_last = yi
            c += 1
            last_res = res
            refresh = c >= N
        if refresh:
            # moments relative to the newest sample (small: exact in float), then every prediction
            # and the window-end fit of the degree now in use
            s0 = float(S[0] - yi * bN1[0])
            s1 = float(S[1] - yi * bN1[1]) if mmax >= 1 else 0.0
            s2 = float(S[2] - yi * bN1[2]) if mmax >= 2 else 0.0
            s3 = float(S[3] - yi * bN1[3]) if mmax >= 3 else 0.0
            s4 = float(S[4] - yi * bN1[4]) if mmax >= 4 else 0.0
            for d in range(mmin, mmax + 1):
                g = d * R_SLOTS
                dpred[d] = _combine(d, Gp[g], Gp[g + 1], Gp[g + 2], Gp[g + 3], Gp[g + 4],
                                    s0, s1, s2, s3, s4)
            if not first:
                m_fit = 0 if slow != 0 else m_sel
                g = m_fit * R_SLOTS
                dlt = _combine(m_fit, Ge[g], Ge[g + 1], Ge[g + 2], Ge[g + 3], Ge[g + 4],
                               s0, s1, s2, s3, s4)
                # a degree switch keeps the output angle continuous: the old fit minus the new one
                # joins the offset, which decays over about a window
                jump = 0.0
                if m_out != m_fit:
                    g = m_out * R_SLOTS
                    jump = _combine(m_out, Ge[g], Ge[g + 1], Ge[g + 2], Ge[g + 3], Ge[g + 4],
                                    s0, s1, s2, s3, s4) - dlt
                    m_out = m_fit
                ofs = jump + rho * ofs
                dlt = dlt + ofs
        delta[i] = dlt
        y_clean[i] = yi
        degree[i] = m_sel
        residual[i] = res
        spike[i] = spk
    I[I_C], I[I_YLAST], I[I_MSEL], I[I_BLKPOS] = c, y_last, m_sel, blk_pos
    I[I_CONSEC], I[I_HEAD], I[I_NSPIKES], I[I_NACC] = consec, head, n_spk, n_acc
    I[I_MADLEN], I[I_EVALID], I[I_THRVALID], I[I_MOUT] = madlen, e_valid, thr_valid, m_out
    I[I_SLOW] = slow
    F[F_THR], F[F_LASTRES], F[F_OFS] = thr, last_res, ofs
    I[I_S:I_S + R_SLOTS] = S
    F[F_DPRED:F_DPRED + R_SLOTS] = dpred
    F[F_BLKACC:F_BLKACC + R_SLOTS] = blk
    F[F_E:F_E + R_SLOTS] = E


@njit(cache=True)
def step(I, F, y):
    """One sample (the streaming path): :func:`run` on a one-element array."""
    ya = np.empty(1, dtype=np.int64)
    ya[0] = y
    d = np.empty(1)
    yc = np.empty(1, dtype=np.int64)
    m = np.empty(1, dtype=np.int8)
    v = np.empty(1)
    s = np.empty(1, dtype=np.bool_)
    run(I, F, ya, d, yc, m, v, s)
    return d[0], yc[0], m[0], v[0], s[0]
