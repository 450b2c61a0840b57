"""Compiled per-sample loops (numba): the adaptive Gram smoother and the primary channels around it.

:class:`~limu_damping.core.primary.gram.AdaptiveSmoother` keeps its whole state in two flat arrays, ``I``
(int64) and ``F`` (float64), laid out below. :func:`step` (one sample) is :func:`run` (an array) on a
one-element array, so streaming and batch are bit-identical by construction. The operations
are those of :class:`~limu_damping.core.primary.gram.AdaptiveSmootherNumpy` (the pure-numpy reference and
fallback) in the same order: int64 moments (wrap-around modulo 2^64 is harmless, only small
window-relative values are converted to float), left-to-right moment combinations, block-wise
exponentially weighted MSE, MAD threshold from the median of the previous block. No fast-math: IEEE
results equal the Python ones.

``HAVE_NUMBA`` is False when numba is not importable or ``LIMU_DAMPING_NO_NUMBA=1`` is set; the
callers then use the numpy reference. Compiled code is cached in ``__pycache__`` (``cache=True``):
the first import on a machine compiles (about 20-30 s on this loaded 2-core machine), later processes
load the cache (about 0.5 s, done when a ``PrimaryProcessor`` is constructed).

:func:`sample3` and :func:`chunk3` do the per-sample arithmetic of
:class:`~limu_damping.core.primary.processor.PrimaryProcessor` (integer counts, corrected increments, exact
integer epoch sums) with the float operations of its Python path; epochs stay in Python.
"""
from __future__ import annotations

import os

import numpy as np

_MAD_TO_SIGMA = 1.482602218505602
R_SLOTS = 5                       # moments 0..4 (degree_max <= 4)
# warm-up spike test after a gap (limu_damping.core.primary.gram.AdaptiveSmootherNumpy notes): median of the
# last min(c - 1, WARM_LEN) increments, from WARM_MIN increments on, threshold x WARM_FACTOR
WARM_LEN = 15
WARM_MIN = 3
WARM_FACTOR = 2.0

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
    an even length (``(max(s[:h]) + s[h]) / 2``, as before).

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


# ------------------------------------------------------------------------------------------------
# the three primary channels around the smoother (limu_damping.core.primary.processor). Kept in this file on
# purpose: numba's cache is invalidated per source file, and sample3 inlines run -- in two files an
# edit of run would leave a stale compiled sample3 (streaming != batch).
# ------------------------------------------------------------------------------------------------
# fixed-point units of the epoch sums: must equal those of limu_damping.core.primary.processor
FRAC_Q = 1e-15
DV_Q = 1e-9
DV2_Q = 1e-15
RES2_SCALE = 2.0 ** 16

@njit(cache=True)
def sample3(I0, F0, I1, F1, I2, F2, th, dv, ax_i, ax_f, acc, q, dt, active, out, deg):
    """One accepted 3-axis sample.

    Parameters
    ----------
    I0, F0, I1, F1, I2, F2 : ndarray
        State arrays of the three smoothers (``AdaptiveSmootherKernel._I``, ``._F``).
    th, dv : (3,) float64
        Angle (rad) and velocity (m/s) increments.
    ax_i : (3, 2) int64
        Per axis ``[y, yc]``: accumulated raw counts, last cleaned counts (updated).
    ax_f : (3, 2) float64
        Per axis ``[delta, comp]``: last smoothed-minus-cleaned (counts), compensation rate (rad/s).
    acc : (15,) int64
        Epoch sums, incremented.
    q, dt : float
        Angle quantum (rad), sample interval (s).
    active : bool
        The windows are warm (counted in ``acc[13]``).
    out : (3,) float64
        Corrected increments (written).
    deg : (3,) int64
        Degree in use per axis (written).
    """
    ya = np.empty(1, dtype=np.int64)
    d1 = np.empty(1)
    yc1 = np.empty(1, dtype=np.int64)
    m1 = np.empty(1, dtype=np.int8)
    v1 = np.empty(1)
    s1 = np.empty(1, dtype=np.bool_)
    for a in range(3):
        cf = np.rint(th[a] / q)
        cnt = np.int64(cf)
        frac = th[a] - cf * q
        y = ax_i[a, 0] + cnt
        ax_i[a, 0] = y
        ya[0] = y
        if a == 0:
            run(I0, F0, ya, d1, yc1, m1, v1, s1)
        elif a == 1:
            run(I1, F1, ya, d1, yc1, m1, v1, s1)
        else:
            run(I2, F2, ya, d1, yc1, m1, v1, s1)
        delta, yc, v = d1[0], yc1[0], v1[0]
        base = q * (float(yc - ax_i[a, 1]) + (delta - ax_f[a, 0])) + frac
        out[a] = base - ax_f[a, 1] * dt
        ax_i[a, 1] = yc
        ax_f[a, 0] = delta
        deg[a] = m1[0]
        acc[a] += cnt
        acc[3 + a] += np.int64(np.rint(frac / FRAC_Q))
        acc[6 + a] += np.int64(np.rint(dv[a] / DV_Q))
        acc[10 + a] += np.int64(np.rint(v * v * RES2_SCALE))
    acc[9] += np.int64(np.rint((dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2]) / DV2_Q))
    if active:
        acc[13] += 1
    acc[14] += 1


@njit(cache=True)
def chunk3(I0, F0, I1, F1, I2, F2, dth, dv, q, ax_i, ax_f, starts, bypass, out, seg_yc, seg_de, seg_deg,
           sums, y, de, yc, deg, res, spk):
    """Batch counterpart of :func:`sample3` over a clean run of ``n`` samples, one pass per axis.

    ``dth, dv`` (n, 3); ``starts`` ascending first samples of the epoch segments (``starts[0] = 0``).
    Writes ``out`` (n, 3) the corrected increments before the compensation, ``seg_yc, seg_de,
    seg_deg`` (nseg, 3) cleaned counts, smoothed - cleaned and degree at each segment's last sample,
    updates ``ax_i`` ``[y, yc]`` and ``ax_f[:, 0]`` and adds the per-segment epoch sums to ``sums``
    (nseg, 15). ``y, de, yc, deg, res, spk`` (n,) are scratch, reused by the three axes (no per-call
    temporaries). With ``bypass`` the smoother is skipped: ``out = dth``, ``yc = y``, ``delta = 0``.
    """
    n = dth.shape[0]
    nseg = starts.size
    N = I0[I_N]
    c0 = I0[I_C]                  # the three windows restart together: axis 0 counts warm samples
    for a in range(3):
        # integer counts; the sub-quantum remainder is parked in out[:, a] until the base is formed
        s = 0
        nxt = starts[1] if nseg > 1 else n
        ya = ax_i[a, 0]
        for i in range(n):
            if i == nxt:
                s += 1
                nxt = starts[s + 1] if s + 1 < nseg else n
            x = dth[i, a]
            cf = np.rint(x / q)
            cnt = np.int64(cf)
            fr = x - cf * q
            ya += cnt
            y[i] = ya
            out[i, a] = fr
            sums[s, a] += cnt
            sums[s, 3 + a] += np.int64(np.rint(fr / FRAC_Q))
            sums[s, 6 + a] += np.int64(np.rint(dv[i, a] / DV_Q))
            if a == 0:
                d0, d1, d2 = dv[i, 0], dv[i, 1], dv[i, 2]
                sums[s, 9] += np.int64(np.rint((d0 * d0 + d1 * d1 + d2 * d2) / DV2_Q))
                sums[s, 14] += 1
        ax_i[a, 0] = ya
        if bypass:
            for i in range(n):
                out[i, a] = dth[i, a]
            for k in range(nseg):
                e = starts[k + 1] - 1 if k + 1 < nseg else n - 1
                seg_yc[k, a] = y[e]
                seg_de[k, a] = 0.0
                seg_deg[k, a] = 0
            ax_i[a, 1] = y[n - 1]
            ax_f[a, 0] = 0.0
            continue
        if a == 0:
            run(I0, F0, y, de, yc, deg, res, spk)
        elif a == 1:
            run(I1, F1, y, de, yc, deg, res, spk)
        else:
            run(I2, F2, y, de, yc, deg, res, spk)
        s = 0
        nxt = starts[1] if nseg > 1 else n
        yp, dp = ax_i[a, 1], ax_f[a, 0]
        for i in range(n):
            if i == nxt:
                seg_yc[s, a], seg_de[s, a], seg_deg[s, a] = yp, dp, deg[i - 1]
                s += 1
                nxt = starts[s + 1] if s + 1 < nseg else n
            yi, di = yc[i], de[i]
            out[i, a] = q * (float(yi - yp) + (di - dp)) + out[i, a]
            yp, dp = yi, di
            v = res[i]
            sums[s, 10 + a] += np.int64(np.rint(v * v * RES2_SCALE))
            if a == 0 and c0 + i >= N:
                sums[s, 13] += 1
        seg_yc[s, a], seg_de[s, a], seg_deg[s, a] = yp, dp, deg[n - 1]
        ax_i[a, 1] = yp
        ax_f[a, 0] = dp


@njit(cache=True)
def subtract_comp(out, t_ns, t_prev, starts, comp_seg):
    """``out[i, a] -= comp_seg[s, a] * dt_i`` with ``s`` the epoch segment of sample ``i`` (first
    samples ``starts``) and ``dt_i = (t_i - t_{i-1}) * 1e-9`` (``t_{-1} = t_prev``): the compensation
    of a run in one pass, the float operations of ``base - comp * np.diff(t, prepend=t_prev) * 1e-9``.
    """
    n = t_ns.size
    nseg = starts.size
    s = 0
    nxt = starts[1] if nseg > 1 else n
    tp = t_prev
    c0, c1, c2 = comp_seg[0, 0], comp_seg[0, 1], comp_seg[0, 2]
    for i in range(n):
        if i == nxt:
            s += 1
            nxt = starts[s + 1] if s + 1 < nseg else n
            c0, c1, c2 = comp_seg[s, 0], comp_seg[s, 1], comp_seg[s, 2]
        ti = t_ns[i]
        dt = float(ti - tp) * 1e-9
        tp = ti
        out[i, 0] = out[i, 0] - c0 * dt
        out[i, 1] = out[i, 1] - c1 * dt
        out[i, 2] = out[i, 2] - c2 * dt


@njit(cache=True)
def classify_clean(t_ns, dth, dv, max_dth, max_dv, t_last, has_last, gap_ns, kind):
    """The usual case of ``PrimaryProcessor._classify`` in one pass: every ``|dth| <= max_dth`` and
    ``|dv| <= max_dv`` (False for NaN and inf) and the stamps strictly increasing after ``t_last``
    (when ``has_last``). Then marks gaps (step ``> gap_ns``) with 2 in ``kind`` (zeros on entry) and
    returns True; otherwise returns False and leaves ``kind`` untouched (the caller's numpy path
    classifies and counts the bad samples).
    """
    n = t_ns.size
    for i in range(n):
        for a in range(3):
            if not (abs(dth[i, a]) <= max_dth) or not (abs(dv[i, a]) <= max_dv):
                return False
        if i > 0:
            if not (t_ns[i] - t_ns[i - 1] > 0):
                return False
        elif has_last and not (t_ns[0] > t_last):
            return False
    if n > 0 and has_last and t_ns[0] - t_last > gap_ns:
        kind[0] = 2
    for i in range(1, n):
        if t_ns[i] - t_ns[i - 1] > gap_ns:
            kind[i] = 2
    return True
