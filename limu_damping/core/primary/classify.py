"""Input checks and stamp classification of the primary level (:mod:`limu_damping.core.primary.processor`;
docs/algorithms.md, Input checks).

A sample is rejected (and counted by reason, :data:`REJECT_REASONS`) when a field is not finite, when
an increment is beyond what motion can produce (a corrupt record), or when its stamp repeats or steps
back by less than ``jump_ns`` (out of order). An accepted sample is *normal*, starts a *gap* (its stamp
is more than ``gap_ns`` after the last accepted one: the smoothing windows resynchronise) or a *reset*
(its stamp is more than ``jump_ns`` behind the last one: a looped bag, the processor starts afresh).
:func:`classify_sample` (one sample, the node path) and :func:`classify_block` (arrays) apply the same
rules in the same order; :func:`classify_clean` is the compiled one-pass check of the usual case that
:func:`classify_block` tries first (its numpy path is the reference).
"""
from __future__ import annotations

import math

import numpy as np

from limu_damping.core.primary import jit

REJECT_REASONS = ('nonfinite', 'out_of_range', 'duplicate', 'out_of_order')
# a sample beyond these is a corrupt record, not motion (10^4 rad/s or ~10^5 g at 1 kHz)
MAX_DTHETA_RAD = 10.0
MAX_DV_M_S = 1000.0

#: classification of an accepted sample (``kind``); :func:`classify_sample` returns REJECTED too
KIND_NORMAL, KIND_RESET, KIND_GAP = 0, 1, 2
REJECTED = -1


def classify_sample(t: int, th_row: list, dv_row: list, t_last, gap_ns: int, jump_ns: int,
                    counts: dict) -> int:
    """Kind of one sample (``REJECTED`` or ``KIND_*``); a rejection is added to ``counts``.

    Parameters
    ----------
    t : int
        Stamp (ns).
    th_row, dv_row : list of 3 float
        Angle (rad) and velocity (m/s) increments.
    t_last : int or None
        Last accepted stamp (ns), None before the first.
    gap_ns, jump_ns : int
        A step forward beyond ``gap_ns`` is a gap; a step back beyond ``jump_ns`` a reset.
    counts : dict
        Rejections per reason, incremented.
    """
    if not all(map(math.isfinite, th_row + dv_row)):
        counts['nonfinite'] += 1
        return REJECTED
    if max(map(abs, th_row)) > MAX_DTHETA_RAD or max(map(abs, dv_row)) > MAX_DV_M_S:
        counts['out_of_range'] += 1
        return REJECTED
    if t_last is not None:
        if t == t_last:
            counts['duplicate'] += 1
            return REJECTED
        if t < t_last:
            if t >= t_last - jump_ns:
                counts['out_of_order'] += 1
                return REJECTED
            return KIND_RESET
        if t - t_last > gap_ns:
            return KIND_GAP
    return KIND_NORMAL


def classify_block(t_ns, dth, dv, t_last, gap_ns: int, jump_ns: int, counts: dict):
    """Accept mask (``None``: all accepted) and per-sample kind (``KIND_*``) of arrays ``t_ns``
    (n,), ``dth, dv`` (n, 3): the rules of :func:`classify_sample` over a block (a stamp is
    compared with the latest accepted one before it); the arguments as there."""
    n = t_ns.size
    kind = np.zeros(n, dtype=np.int8)
    if jit.HAVE_NUMBA:
        # the usual case (all sane, stamps increasing) in one compiled pass; else the numpy path
        if classify_clean(np.ascontiguousarray(t_ns), np.ascontiguousarray(dth),
                              np.ascontiguousarray(dv), MAX_DTHETA_RAD, MAX_DV_M_S,
                              0 if t_last is None else t_last, t_last is not None, gap_ns, kind):
            return None, kind                  # None: every sample accepted
    keep = np.zeros(n, dtype=bool)
    # row maxima of |x| by column sweeps (np.maximum propagates NaN; reductions along axis 1
    # of an (n, 3) array are slow)
    a_th, a_dv = np.abs(dth), np.abs(dv)
    m_th = np.maximum(np.maximum(a_th[:, 0], a_th[:, 1]), a_th[:, 2])
    m_dv = np.maximum(np.maximum(a_dv[:, 0], a_dv[:, 1]), a_dv[:, 2])
    finite = np.isfinite(m_th) & np.isfinite(m_dv)
    counts['nonfinite'] += int(n - np.count_nonzero(finite))
    sane = (m_th <= MAX_DTHETA_RAD) & (m_dv <= MAX_DV_M_S)          # False for NaN
    counts['out_of_range'] += int(np.count_nonzero(finite & ~sane))
    finite &= sane
    if finite.all():
        # the usual case: clean, strictly increasing stamps continuing the last one
        d = np.diff(t_ns)
        if (t_last is None or t_ns[0] > t_last) and (d > 0).all():
            keep[:] = True
            kind[1:][d > gap_ns] = 2
            if t_last is not None and t_ns[0] - t_last > gap_ns:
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
        back = np.flatnonzero(tr < prev_max - jump_ns)
        stop = back[0] if back.size else tr.size
        ok = tr[:stop] > prev_max[:stop]
        keep[rows[:stop][ok]] = True
        dup = tr[:stop] == prev_max[:stop]
        counts['duplicate'] += int(dup.sum())
        counts['out_of_order'] += int((~ok & ~dup).sum())
        acc_rows = rows[:stop][ok]
        if acc_rows.size:
            gaps = (tr[:stop][ok] - prev_max[:stop][ok]) > gap_ns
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


@jit.njit(cache=True)
def classify_clean(t_ns, dth, dv, max_dth, max_dv, t_last, has_last, gap_ns, kind):
    """The usual case of :func:`classify_block` in one pass: every ``|dth| <= max_dth`` and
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
