"""The Imu message convention at the edge: average rates over the interval ending at the stamp.

One rule, shared by the nodes (one message at a time) and the offline tools (whole arrays), so that
both recover the same increments from the same messages (docs/algorithms.md, Conventions):
``increment_k = rate_k * dt_k`` with ``dt_k = t_k - t_{k-1}`` when that is a plausible sample
interval, else the nominal interval (the first sample, after a lost message or gap, a duplicate or
out-of-order stamp, a backwards jump). The
processors classify such stamps themselves; this rule only keeps every increment finite and of one
sample's size.
"""
from __future__ import annotations

import numpy as np


def sample_intervals_ns(t_ns, nominal_dt_ns: int, gap_ns: int, prev_t_ns: int | None = None):
    """Interval of each sample (int64 ns) by the rule in the module docstring."""
    t_ns = np.asarray(t_ns, np.int64)
    dt = np.empty(t_ns.shape, np.int64)
    if t_ns.size:
        dt[0] = nominal_dt_ns if prev_t_ns is None else t_ns[0] - prev_t_ns
        dt[1:] = np.diff(t_ns)
    bad = (dt <= 0) | (dt > gap_ns)
    dt[bad] = nominal_dt_ns
    return dt


def increments_from_rates(t_ns, rate, nominal_dt_ns: int, gap_ns: int, prev_t_ns: int | None = None):
    """Increments (n, 3) from average rates (n, 3) and stamps; see :func:`sample_intervals_ns`."""
    dt = sample_intervals_ns(t_ns, nominal_dt_ns, gap_ns, prev_t_ns)
    return np.asarray(rate, float) * (dt * 1e-9)[:, None]


def interval_ns(t_ns: int, prev_t_ns: int | None, nominal_dt_ns: int, gap_ns: int) -> int:
    """Scalar form of :func:`sample_intervals_ns` for a node's per-message path."""
    if prev_t_ns is None:
        return nominal_dt_ns
    dt = t_ns - prev_t_ns
    return dt if 0 < dt <= gap_ns else nominal_dt_ns
