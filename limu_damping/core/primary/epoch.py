"""The epoch clock of the primary level: the run's time origin, the last accepted stamp, the epoch grid
and the exact sums of the epoch in progress (:mod:`limu_damping.core.primary.epoch_sums`).

Epochs end at the first accepted stamp at or after each boundary of the grid ``t_epoch0 + j * epoch_ns``;
the grid opens one nominal interval before the first sample of a run. An epoch is *clean* when no gap
fell inside it (the Earth-rate invariant needs an unbroken reference).
"""
from __future__ import annotations

import numpy as np

from limu_damping.core.primary.epoch_sums import N_SUMS

__all__ = ['EpochClock', 'next_boundary']


def next_boundary(nxt: int, t_end: int, epoch_ns: int) -> int:
    """The first epoch boundary after ``t_end`` on the grid ``nxt + j * epoch_ns``."""
    nxt += epoch_ns
    if nxt <= t_end:
        nxt += ((t_end - nxt) // epoch_ns + 1) * epoch_ns
    return nxt


class EpochClock:
    """Origin, last stamp and epoch grid of a run, and the integer sums of the open epoch.

    Parameters
    ----------
    epoch_s : float
        Epoch length (s).
    nominal_dt_ns : int
        Nominal sample interval (ns): the interval assumed before the first sample of a run.
    """

    def __init__(self, epoch_s: float, nominal_dt_ns: int):
        self.epoch_ns = int(round(epoch_s * 1e9))
        self.nominal_dt_ns = int(nominal_dt_ns)
        self.reset()

    def reset(self) -> None:
        """A new run: no origin, no grid, empty sums."""
        self.t_last = None            # last accepted stamp
        self.t0 = None                # origin of this run
        self.t_epoch_start = None
        self.next_epoch = None
        self.clean = False            # no gap inside the open epoch
        self.sums = [0] * N_SUMS      # exact integer sums (Python ints)

    def previous_stamp(self, t: int) -> int:
        """The stamp before accepted sample ``t``: the last one, or one nominal interval back for the
        first sample of a run, which also opens the epoch grid."""
        if self.t0 is None:
            self.t0 = t
            self.t_epoch_start = t - self.nominal_dt_ns
            self.next_epoch = self.t_epoch_start + self.epoch_ns
            self.clean = True
        return self.t_last if self.t_last is not None and t > self.t_last else t - self.nominal_dt_ns

    def gap(self) -> None:
        """A gap in the input: the open epoch is not clean."""
        self.clean = False

    def add(self, sums: np.ndarray) -> None:
        """Add one segment's sums (int64 row) to the open epoch."""
        acc = self.sums
        for i, v in enumerate(sums.tolist()):
            acc[i] += v

    def take_sums(self) -> list:
        """The open epoch's sums; the next epoch starts from zero."""
        E = self.sums
        self.sums = [0] * N_SUMS
        return E

    def advance(self, t_end: int) -> None:
        """The epoch ending at stamp ``t_end`` is closed: the next one starts there."""
        self.t_epoch_start = t_end
        self.next_epoch = next_boundary(self.next_epoch, t_end, self.epoch_ns)
        self.clean = True

    def segments(self, t: np.ndarray) -> list:
        """Epoch segments ``(a0, b, closes)`` of a run: each ends at the first stamp >= the next
        epoch boundary.

        The stamps of a run increase strictly, so the segment ends are the distinct first indices at
        or after every grid point ``next_epoch + j * epoch_ns`` up to the last stamp (a grid point
        skipped by a long interval maps to the same index): one ``searchsorted`` for the whole run.
        """
        n = t.size
        nxt, E = self.next_epoch, self.epoch_ns
        last = int(t[-1])
        if last < nxt:
            return [(0, n, False)]
        J = (last - nxt) // E + 1                      # grid points <= the last stamp
        if J > n + 2:                                  # a long jump ahead: the loop, bounded memory
            return self.segments_loop(t)
        ends = np.unique(np.searchsorted(t, nxt + E * np.arange(J, dtype=np.int64), side='left'))
        segs = []
        a0 = 0
        for k in ends.tolist():
            segs.append((a0, k + 1, True))
            a0 = k + 1
        if a0 < n:
            segs.append((a0, n, False))
        return segs

    def segments_loop(self, t: np.ndarray) -> list:
        """:meth:`segments` one boundary at a time (the reference; any stamps)."""
        n = t.size
        segs = []
        a0 = 0
        nxt = self.next_epoch
        while a0 < n:
            k = int(np.searchsorted(t[a0:], nxt, side='left')) + a0
            segs.append((a0, min(k, n - 1) + 1, k < n))
            if k >= n:
                break
            nxt = next_boundary(nxt, int(t[k]), self.epoch_ns)
            a0 = k + 1
        return segs
