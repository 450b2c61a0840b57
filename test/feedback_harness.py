"""Test harness: the primary's side of the tight-coupling rule over a block of samples.

The primary node applies feedback per sample (``PrimaryFeedback.before_sample``); the tests feed the
core in blocks, so a block is split at the pending request's ``t_apply_ns`` -- the first sample at or
after it gets the new totals. Shared by test_tight_coupling.py and test_motion_alignment.py.
"""
from __future__ import annotations

import numpy as np


def primary_block_with_feedback(prim, pf, t, th, dv) -> list:
    """Run ``prim`` (a :class:`~limu_damping.core.primary.processor.PrimaryProcessor`) over one block with the
    feedback of ``pf`` (:class:`~limu_damping.core.common.coupling.PrimaryFeedback`).

    Returns ``[(applied, out), ...]`` per part of the block, in order: ``applied`` is
    ``(t_from_ns, applied totals)`` when a correction took effect at the part's first sample (at
    most once per block), else None; ``out`` the primary's output for the part.
    """
    cut = t.size
    if pf.newest is not None and (pf.newest[0], pf.newest[1].seq) != pf.applied_id:
        cut = int(np.searchsorted(t, pf.newest[1].t_apply_ns, side='left'))
    parts = []
    for lo, hi in ((0, cut), (cut, t.size)):
        if hi <= lo:
            continue
        applied = None
        delta = pf.before_sample(int(t[lo]))
        if delta is not None:
            prim.apply_external_drift(delta)
            applied = (int(t[lo]), pf.applied_g.copy())
        parts.append((applied, prim.process(t[lo:hi], th[lo:hi], dv[lo:hi])))
    return parts
