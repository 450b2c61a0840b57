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
def _median(F, L):
    """``numpy.median`` of the MAD buffer: the middle value, or the mean of the two middle values
    for even ``L`` (selection, not a full sort: the same order statistics)."""
    h = L // 2
    s = np.partition(F[F_MAD:F_MAD + L], h)
    if L % 2 == 1:
        return s[h]
    return (np.max(s[:h]) + s[h]) / 2.0


@njit(cache=True)
def run(I, F, y, delta, y_clean, degree, residual, spike):
    """Every element of ``y`` (int64) in turn, as one sample after the other; fills the outputs.

    The loop body is written out in full (helpers take scalars only): passing the state arrays to
    a helper per sample would cost atomic reference counts that dominate the loop.
    """
    N, mmin, mmax = I[I_N], I[I_MMIN], I[I_MMAX]
    R = F_GPRED
    for i in range(y.size):
        yi = y[i]
        spk = False
        res = 0.0
        dlt = 0.0
        first = False
        if I[I_C] == 0:
            # first sample after a reset: the window is pre-filled with it
            for j in range(N):
                I[I_HIST + j] = yi
            I[I_HEAD] = 0
            for r in range(mmax + 1):
                I[I_S + r] = yi * I[I_BINOM_N1 + r]
            I[I_YLAST] = yi
            I[I_C] = 1
            refresh = N == 1
            first = True
        else:
            if I[I_C] >= N:
                m = I[I_MSEL]
                y_last = I[I_YLAST]
                dy = yi - y_last
                v = float(dy) - F[F_DPRED + m]
                if I[I_THRVALID] != 0 and abs(v) > F[F_THR]:
                    if I[I_CONSEC] < I[I_MAXRUN]:
                        # discordant: replaced by the prediction (rounded half to even, as round())
                        yi = y_last + np.int64(np.rint(F[F_DPRED + m]))
                        dy = yi - y_last
                        spk = True
                        I[I_NSPIKES] += 1
                    else:
                        I[I_NACC] += 1
                    I[I_CONSEC] += 1
                else:
                    I[I_CONSEC] = 0
                dyf = float(dy)
                for d in range(mmin, mmax + 1):
                    vd = dyf - F[F_DPRED + d]
                    F[F_BLKACC + d] = F[F_BLKACC + d] + vd * vd
                res = dyf - F[F_DPRED + m]
                I[I_BLKPOS] += 1
                if I[I_BLKPOS] == I[I_B]:
                    inv_B = 1.0 / I[I_B]
                    if I[I_EVALID] == 0:
                        for d in range(mmin, mmax + 1):
                            F[F_E + d] = F[F_BLKACC + d] * inv_B
                        I[I_EVALID] = 1
                    else:
                        lam, oml = F[F_LAM], F[F_OML]
                        for d in range(mmin, mmax + 1):
                            F[F_E + d] = lam * F[F_E + d] + oml * (F[F_BLKACC + d] * inv_B)
                    best = mmin
                    for d in range(mmin + 1, mmax + 1):
                        if F[F_E + d] < F[F_E + best]:
                            best = d
                    I[I_MSEL] = best
                    for d in range(R_SLOTS):
                        F[F_BLKACC + d] = 0.0
                    I[I_BLKPOS] = 0
                k = I[I_MADLEN]
                F[F_MAD + k] = abs(res)
                k += 1
                if k == I[I_LMAD]:
                    med = _median(F, k)
                    F[F_THR] = max(F[F_SPIKEK] * _MAD_TO_SIGMA * med, F[F_FLOOR])
                    I[I_THRVALID] = 1
                    k = 0
                I[I_MADLEN] = k
            # slide the window (ring buffer: the oldest sample is replaced by the newest)
            head = I[I_HEAD]
            y_old = I[I_HIST + head]
            I[I_HIST + head] = yi
            head += 1
            I[I_HEAD] = 0 if head == N else head
            I[I_S] = I[I_S] + yi - y_old
            for r in range(1, mmax + 1):
                I[I_S + r] = I[I_S + r] + I[I_BINOM_N + r] * yi - I[I_S + r - 1]
            I[I_YLAST] = yi
            I[I_C] += 1
            F[F_LASTRES] = res
            refresh = I[I_C] >= N
        if refresh:
            # moments relative to the newest sample (small: exact in float), then every prediction
            # and the window-end fit of the degree now in use
            s0 = float(I[I_S] - yi * I[I_BINOM_N1])
            s1 = float(I[I_S + 1] - yi * I[I_BINOM_N1 + 1]) if mmax >= 1 else 0.0
            s2 = float(I[I_S + 2] - yi * I[I_BINOM_N1 + 2]) if mmax >= 2 else 0.0
            s3 = float(I[I_S + 3] - yi * I[I_BINOM_N1 + 3]) if mmax >= 3 else 0.0
            s4 = float(I[I_S + 4] - yi * I[I_BINOM_N1 + 4]) if mmax >= 4 else 0.0
            for d in range(mmin, mmax + 1):
                g = R + d * R_SLOTS
                F[F_DPRED + d] = _combine(d, F[g], F[g + 1], F[g + 2], F[g + 3], F[g + 4],
                                          s0, s1, s2, s3, s4)
            if not first:
                m = I[I_MSEL]
                g = F_GEND + m * R_SLOTS
                dlt = _combine(m, F[g], F[g + 1], F[g + 2], F[g + 3], F[g + 4], s0, s1, s2, s3, s4)
        delta[i] = dlt
        y_clean[i] = yi
        degree[i] = I[I_MSEL]
        residual[i] = res
        spike[i] = spk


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
