"""The primary channels' per-sample arithmetic compiled with numba: integer counts, the adaptive Gram
smoother (:func:`limu_damping.core.primary.gram.kernels.run`), corrected increments and the exact epoch
sums (:mod:`limu_damping.core.primary.epoch_sums`).

The Python/numpy reference of the same operations, in the same order, is
:class:`limu_damping.core.primary.channels.ChannelBank`;
:class:`~limu_damping.core.primary.channels.CompiledChannelBank` calls these. :func:`sample3` is
one sample (the node path), :func:`chunk3` a clean run of samples (batch); epochs stay in Python.

These functions have the smoother loop and the sum layout compiled into them, while numba checks
their cache against this file's time stamp only. :data:`DEPENDENCIES_SHA256` records the sources they
were written against; when those differ (an edit there), the functions are compiled afresh in each
process instead of loaded from a stale cache, and the test suite asks for the digest to be updated
(which edits this file, so the cache is renewed).
"""
from __future__ import annotations

import numpy as np

from limu_damping.core.primary import epoch_sums as _sums
from limu_damping.core.primary.epoch_sums import (
    COUNTS,
    DV,
    DV2,
    DV2_Q,
    DV_Q,
    FRAC,
    FRAC_Q,
    RES2,
    RES2_SCALE,
    SAMPLES,
    WARM,
)
from limu_damping.core.primary.gram import kernels as _gk
from limu_damping.core.primary.jit import njit, sources_digest

__all__ = ['sample3', 'chunk3', 'subtract_comp', 'DEPENDENCIES_SHA256', 'dependencies_digest']

#: sha256 of gram/kernels.py followed by epoch_sums.py (:func:`dependencies_digest`)
DEPENDENCIES_SHA256 = '969a3b3172ce4123f523a21861f8a731483f036dd3d2b54a3726892435868b1c'


def dependencies_digest() -> str:
    """The digest of the sources compiled into these kernels besides this file."""
    return sources_digest(_gk, _sums)


_CACHE = dependencies_digest() == DEPENDENCIES_SHA256


@njit(cache=_CACHE)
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
    acc : (N_SUMS,) int64
        Epoch sums (:mod:`~limu_damping.core.primary.epoch_sums`), incremented.
    q, dt : float
        Angle quantum (rad), sample interval (s).
    active : bool
        The windows are warm (counted in ``acc[WARM]``).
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
            _gk.run(I0, F0, ya, d1, yc1, m1, v1, s1)
        elif a == 1:
            _gk.run(I1, F1, ya, d1, yc1, m1, v1, s1)
        else:
            _gk.run(I2, F2, ya, d1, yc1, m1, v1, s1)
        delta, yc, v = d1[0], yc1[0], v1[0]
        base = q * (float(yc - ax_i[a, 1]) + (delta - ax_f[a, 0])) + frac
        out[a] = base - ax_f[a, 1] * dt
        ax_i[a, 1] = yc
        ax_f[a, 0] = delta
        deg[a] = m1[0]
        acc[COUNTS + a] += cnt
        acc[FRAC + a] += np.int64(np.rint(frac / FRAC_Q))
        acc[DV + a] += np.int64(np.rint(dv[a] / DV_Q))
        acc[RES2 + a] += np.int64(np.rint(v * v * RES2_SCALE))
    acc[DV2] += np.int64(np.rint((dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2]) / DV2_Q))
    if active:
        acc[WARM] += 1
    acc[SAMPLES] += 1


@njit(cache=_CACHE)
def chunk3(I0, F0, I1, F1, I2, F2, dth, dv, q, ax_i, ax_f, starts, bypass, out, seg_yc, seg_de, seg_deg,
           sums, y, de, yc, deg, res, spk):
    """Batch counterpart of :func:`sample3` over a clean run of ``n`` samples, one pass per axis.

    ``dth, dv`` (n, 3); ``starts`` ascending first samples of the epoch segments (``starts[0] = 0``).
    Writes ``out`` (n, 3) the corrected increments before the compensation, ``seg_yc, seg_de,
    seg_deg`` (nseg, 3) cleaned counts, smoothed - cleaned and degree at each segment's last sample,
    updates ``ax_i`` ``[y, yc]`` and ``ax_f[:, 0]`` and adds the per-segment epoch sums to ``sums``
    (nseg, N_SUMS). ``y, de, yc, deg, res, spk`` (n,) are scratch, reused by the three axes (no per-call
    temporaries). With ``bypass`` the smoother is skipped: ``out = dth``, ``yc = y``, ``delta = 0``.
    """
    n = dth.shape[0]
    nseg = starts.size
    N = I0[_gk.I_N]
    c0 = I0[_gk.I_C]                  # the three windows restart together: axis 0 counts warm samples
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
            sums[s, COUNTS + a] += cnt
            sums[s, FRAC + a] += np.int64(np.rint(fr / FRAC_Q))
            sums[s, DV + a] += np.int64(np.rint(dv[i, a] / DV_Q))
            if a == 0:
                d0, d1, d2 = dv[i, 0], dv[i, 1], dv[i, 2]
                sums[s, DV2] += np.int64(np.rint((d0 * d0 + d1 * d1 + d2 * d2) / DV2_Q))
                sums[s, SAMPLES] += 1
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
            _gk.run(I0, F0, y, de, yc, deg, res, spk)
        elif a == 1:
            _gk.run(I1, F1, y, de, yc, deg, res, spk)
        else:
            _gk.run(I2, F2, y, de, yc, deg, res, spk)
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
            sums[s, RES2 + a] += np.int64(np.rint(v * v * RES2_SCALE))
            if a == 0 and c0 + i >= N:
                sums[s, WARM] += 1
        seg_yc[s, a], seg_de[s, a], seg_deg[s, a] = yp, dp, deg[n - 1]
        ax_i[a, 1] = yp
        ax_f[a, 0] = dp


@njit(cache=_CACHE)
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
