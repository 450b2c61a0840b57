"""Compiled per-sample loop of the adaptive Gram smoother (numba), one exact loop for both paths.

:class:`~limu_damping.core.gram.AdaptiveSmoother` keeps its whole state in two flat arrays, ``I``
(int64) and ``F`` (float64), laid out below. :func:`step` (one sample) and :func:`run` (an array) both
call the same :func:`_step`, so streaming and batch are bit-identical by construction. The operations
are those of :class:`~limu_damping.core.gram.AdaptiveSmootherNumpy` (the pure-numpy reference and
fallback) in the same order: int64 moments (wrap-around modulo 2^64 is harmless, only small
window-relative values are converted to float), left-to-right moment combinations, block-wise
exponentially weighted MSE, MAD threshold from the median of the previous block. No fast-math: IEEE
results equal the Python ones.

``HAVE_NUMBA`` is False when numba is not importable or ``LIMU_DAMPING_NO_NUMBA=1`` is set; the
callers then use the numpy reference. Compiled code is cached in ``__pycache__`` (``cache=True``).
"""
from __future__ import annotations

import os

import numpy as np

_MAD_TO_SIGMA = 1.482602218505602
R_SLOTS = 5                       # moments 0..4 (degree_max <= 4)

# I (int64) layout
I_N, I_MMIN, I_MMAX, I_B, I_LMAD, I_MAXRUN = 0, 1, 2, 3, 4, 5
I_C, I_YLAST, I_MSEL, I_BLKPOS, I_CONSEC, I_HEAD = 6, 7, 8, 9, 10, 11
I_NSPIKES, I_NACC, I_MADLEN, I_EVALID, I_THRVALID = 12, 13, 14, 15, 16
I_BINOM_N = 17
I_BINOM_N1 = I_BINOM_N + R_SLOTS
I_S = I_BINOM_N1 + R_SLOTS
I_HIST = I_S + R_SLOTS            # N slots: ring buffer of the window, I[I_HIST + head] is the oldest
# F (float64) layout
F_LAM, F_OML, F_SPIKEK, F_FLOOR, F_THR, F_LASTRES = 0, 1, 2, 3, 4, 5
F_DPRED = 6
F_BLKACC = F_DPRED + R_SLOTS
F_E = F_BLKACC + R_SLOTS
F_GEND = F_E + R_SLOTS            # R_SLOTS x R_SLOTS, row m = window-end weights of degree m
F_GPRED = F_GEND + R_SLOTS * R_SLOTS
F_MAD = F_GPRED + R_SLOTS * R_SLOTS   # L_mad slots


def _disabled() -> bool:
    return os.environ.get('LIMU_DAMPING_NO_NUMBA', '') not in ('', '0')


try:
    if _disabled():
        raise ImportError('disabled by LIMU_DAMPING_NO_NUMBA')
    from numba import njit
    HAVE_NUMBA = True
except ImportError:          # a ROS machine without numba: the numpy reference is used instead
    HAVE_NUMBA = False

    def njit(*args, **kwargs):
        """Identity decorator (the functions are not called without numba)."""
        if args and callable(args[0]):
            return args[0]
        return lambda f: f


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
def _median_of(a):
    """``numpy.median`` of a full buffer: the middle value, or the mean of the two middle values for
    an even length (selection, not a full sort: the same order statistics)."""
    L = a.size
    h = L // 2
    s = np.partition(a, h)
    if L % 2 == 1:
        return s[h]
    return (np.max(s[:h]) + s[h]) / 2.0


@njit(cache=True)
def run(I, F, y, delta, y_clean, degree, residual, spike):
    """Every element of ``y`` (int64) in turn, as one sample after the other; fills the outputs.

    The small state is copied into locals (scalars and fresh arrays the compiler knows do not alias
    the outputs) and written back at the end, the window and the MAD buffer are used in place; the loop body is written out in full (a helper taking the
    state arrays would cost atomic reference counts per sample).
    """
    N, mmin, mmax = I[I_N], I[I_MMIN], I[I_MMAX]
    B, L_mad, max_run = I[I_B], I[I_LMAD], I[I_MAXRUN]
    c, y_last, m_sel, blk_pos = I[I_C], I[I_YLAST], I[I_MSEL], I[I_BLKPOS]
    consec, head, n_spk, n_acc = I[I_CONSEC], I[I_HEAD], I[I_NSPIKES], I[I_NACC]
    madlen, e_valid, thr_valid = I[I_MADLEN], I[I_EVALID], I[I_THRVALID]
    lam, oml, spike_k, floor = F[F_LAM], F[F_OML], F[F_SPIKEK], F[F_FLOOR]
    thr, last_res = F[F_THR], F[F_LASTRES]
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
                g = m_sel * R_SLOTS
                dlt = _combine(m_sel, Ge[g], Ge[g + 1], Ge[g + 2], Ge[g + 3], Ge[g + 4],
                               s0, s1, s2, s3, s4)
        delta[i] = dlt
        y_clean[i] = yi
        degree[i] = m_sel
        residual[i] = res
        spike[i] = spk
    I[I_C], I[I_YLAST], I[I_MSEL], I[I_BLKPOS] = c, y_last, m_sel, blk_pos
    I[I_CONSEC], I[I_HEAD], I[I_NSPIKES], I[I_NACC] = consec, head, n_spk, n_acc
    I[I_MADLEN], I[I_EVALID], I[I_THRVALID] = madlen, e_valid, thr_valid
    F[F_THR], F[F_LASTRES] = thr, last_res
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
