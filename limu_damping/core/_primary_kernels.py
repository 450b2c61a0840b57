"""Compiled per-sample step of the three primary channels (numba): the node's hot path.

:func:`sample3` does for one 3-axis sample what ``PrimaryProcessor._one`` does in Python (integer
counts, the three smoother steps through the same compiled loop as the batch path, corrected
increments, exact integer epoch sums) with the same float operations in the same order, so its
numbers equal the Python and the batch paths bit for bit. Epoch closing stays in Python (once per
epoch). Available when :data:`limu_damping.core._gram_kernels.HAVE_NUMBA`.
"""
from __future__ import annotations

import numpy as np

from ._gram_kernels import HAVE_NUMBA, njit, run

# fixed-point units of the epoch sums: must equal those of limu_damping.core.primary
FRAC_Q = 1e-15
DV_Q = 1e-9
DV2_Q = 1e-15
RES2_SCALE = 2.0 ** 16

__all__ = ['HAVE_NUMBA', 'sample3']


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
def chunk_counts(dth, dv, q, y0, starts, y, frac, sums):
    """Batch counterpart of the first half of :func:`sample3` over a clean run of ``n`` samples.

    ``dth, dv`` (n, 3); ``y0`` (3,) accumulated counts before the run; ``starts`` ascending first
    samples of the epoch segments (``starts[0] = 0``). Writes ``y`` (3, n) accumulated counts and
    ``frac`` (3, n) sub-quantum remainders; adds the per-segment sums of rows 0-9 and 14 to ``sums``
    (nseg, 15).
    """
    n = dth.shape[0]
    nseg = starts.size
    s = 0
    nxt = starts[1] if nseg > 1 else n
    ya0, ya1, ya2 = y0[0], y0[1], y0[2]
    for i in range(n):
        if i == nxt:
            s += 1
            nxt = starts[s + 1] if s + 1 < nseg else n
        for a in range(3):
            x = dth[i, a]
            cf = np.rint(x / q)
            cnt = np.int64(cf)
            fr = x - cf * q
            if a == 0:
                ya0 += cnt
                y[0, i] = ya0
            elif a == 1:
                ya1 += cnt
                y[1, i] = ya1
            else:
                ya2 += cnt
                y[2, i] = ya2
            frac[a, i] = fr
            sums[s, a] += cnt
            sums[s, 3 + a] += np.int64(np.rint(fr / FRAC_Q))
            sums[s, 6 + a] += np.int64(np.rint(dv[i, a] / DV_Q))
        d0, d1, d2 = dv[i, 0], dv[i, 1], dv[i, 2]
        sums[s, 9] += np.int64(np.rint((d0 * d0 + d1 * d1 + d2 * d2) / DV2_Q))
        sums[s, 14] += 1


@njit(cache=True)
def chunk_smoothed(a, q, yc, de, res, frac, yc0, de0, c0, N, starts, base, sums):
    """Batch counterpart of the second half of :func:`sample3` for axis ``a``.

    ``yc, de, res`` (n,) smoother outputs; ``yc0, de0`` their values before the run; ``c0`` the
    smoother's sample count before the run. Writes ``base[a]`` (corrected increment before the
    compensation) and adds the per-segment residual sums (row ``10 + a``) and, for ``a = 0``, the
    warm-window count (row 13) to ``sums``.
    """
    n = yc.size
    nseg = starts.size
    s = 0
    nxt = starts[1] if nseg > 1 else n
    yp, dp = yc0, de0
    for i in range(n):
        if i == nxt:
            s += 1
            nxt = starts[s + 1] if s + 1 < nseg else n
        yi, di = yc[i], de[i]
        base[a, i] = q * (float(yi - yp) + (di - dp)) + frac[a, i]
        yp, dp = yi, di
        v = res[i]
        sums[s, 10 + a] += np.int64(np.rint(v * v * RES2_SCALE))
        if a == 0 and c0 + i >= N:
            sums[s, 13] += 1
