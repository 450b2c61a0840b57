"""Order-fixed running sums: the same bits whatever the chunking of the input.

``acc + x.sum(axis=0)`` depends on where a stream is cut (numpy sums a chunk pairwise, then adds
it), so a node fed one sample at a time and a batch tool fed whole arrays drift apart in the last
bits, and a robust filter's accept/reject decisions can amplify that. :func:`running_sum` adds the
rows one after the other onto ``acc`` (``np.cumsum`` is sequential by definition), so cutting the
stream anywhere gives the same result.
"""
from __future__ import annotations

import numpy as np

__all__ = ['running_sum']


def running_sum(acc, rows) -> np.ndarray:
    """``(((acc + rows[0]) + rows[1]) + ...)``: ``acc`` of shape S, ``rows`` of shape (n, *S)."""
    acc = np.asarray(acc, float)
    rows = np.asarray(rows, float)
    if rows.shape[0] == 0:
        return acc.copy()
    return np.cumsum(np.concatenate([acc[None], rows]), axis=0)[-1]
