"""IMU staging of the secondary processing: input validation and the buffer ahead of the pump.

Stamps and sample intervals: docs/algorithms.md, Conventions.

Samples arrive one at a time (a node) or as arrays (a bag); either way they are checked (finite,
strictly increasing stamps against the newest accepted one) and buffered in stamp order until the
processor may process them (the lag for late GPS, the hold for an un-echoed feedback request). Small
calls go through a list of plain floats (numpy per call costs more than the work); arrays are
checked vectorised. Any chunking yields the same buffer.
"""
from __future__ import annotations

import math

import numpy as np

from limu_damping.core.common.coupling import JUMP_BACK_NS

__all__ = ['ImuStaging', 'SMALL_CALL']

#: calls with at most this many samples take the per-sample path
SMALL_CALL = 16


class ImuStaging:
    """Validated, buffered IMU samples.

    Parameters
    ----------
    minor_per_major : int
        The small-call path hands over once this many samples are staged.
    counts : dict
        The processor's counters (``imu_nonfinite``, ``imu_dropped_bad_dt``).
    on_jump : callable
        Called on a backwards time jump of more than :data:`JUMP_BACK_NS` (the processor resets,
        which clears this buffer); the sample that jumped is then taken as a first one.
    """

    def __init__(self, minor_per_major: int, counts: dict, on_jump):
        self._k = int(minor_per_major)
        self._counts = counts
        self._on_jump = on_jump
        self.clear()

    def clear(self) -> None:
        self.last_in: int | None = None     # newest accepted stamp
        self._stage: list = []
        self.t_ns = np.zeros(0, np.int64)
        self.dtheta_b = np.zeros((0, 3))
        self.dv_b = np.zeros((0, 3))

    def add(self, t_ns, dtheta_b, dv_b) -> bool:
        """Check and buffer samples; True when the buffer should be pumped now."""
        t_ns = np.atleast_1d(np.asarray(t_ns, np.int64))
        th = np.asarray(dtheta_b, float).reshape(-1, 3)
        dv = np.asarray(dv_b, float).reshape(-1, 3)
        counts = self._counts
        if t_ns.size <= SMALL_CALL:
            for k in range(t_ns.size):
                tk = int(t_ns[k])
                if self.last_in is not None and tk < self.last_in - JUMP_BACK_NS:
                    self._on_jump()
                row_t, row_v = th[k].tolist(), dv[k].tolist()
                if not all(map(math.isfinite, row_t + row_v)):
                    counts['imu_nonfinite'] += 1
                    continue
                if self.last_in is not None and tk <= self.last_in:
                    counts['imu_dropped_bad_dt'] += 1
                    continue
                self.last_in = tk
                self._stage.append((tk, row_t, row_v))
            return len(self._stage) >= self._k
        self.unstage()
        last = self.last_in
        if last is not None and t_ns.size and t_ns[0] < last - JUMP_BACK_NS:
            self._on_jump()
            last = None
        # per-sample validity: finite, strictly increasing stamps (against the running maximum)
        ok = np.all(np.isfinite(th), axis=1) & np.all(np.isfinite(dv), axis=1)
        counts['imu_nonfinite'] += int((~ok).sum())
        floor = last if last is not None else int(t_ns[0]) - 1
        running = np.maximum.accumulate(np.where(ok, t_ns, np.iinfo(np.int64).min))
        prev_max = np.maximum(np.concatenate([[floor], running[:-1]]), floor)
        mono = t_ns > prev_max
        counts['imu_dropped_bad_dt'] += int((ok & ~mono).sum())
        ok &= mono
        if ok.any():
            self.last_in = int(t_ns[ok][-1])
        self.t_ns = np.concatenate([self.t_ns, t_ns[ok]])
        self.dtheta_b = np.concatenate([self.dtheta_b, th[ok]])
        self.dv_b = np.concatenate([self.dv_b, dv[ok]])
        return True

    def first_jump(self, t_ns, dtheta_b, dv_b) -> int | None:
        """Index (> 0) of the first sample of an array call that jumps back by more than
        :data:`JUMP_BACK_NS` from the newest stamp accepted before it, as the per-sample path sees
        it (the stamp is tested before the values; the newest accepted stamp is the running maximum
        of the finite ones), or None. The processor splits the call there."""
        t = np.asarray(t_ns, np.int64).reshape(-1)
        if t.size < 2:
            return None
        ok = (np.all(np.isfinite(np.asarray(dtheta_b, float).reshape(-1, 3)), axis=1)
              & np.all(np.isfinite(np.asarray(dv_b, float).reshape(-1, 3)), axis=1))
        low = np.iinfo(np.int64).min
        running = np.maximum.accumulate(np.where(ok, t, low))
        prev = np.concatenate([[low if self.last_in is None else self.last_in], running[:-1]])
        if self.last_in is not None:
            prev = np.maximum(prev, self.last_in)
        back = np.flatnonzero((prev > low) & (t < prev - JUMP_BACK_NS))
        back = back[back > 0]
        return int(back[0]) if back.size else None

    def unstage(self) -> None:
        """Move the small calls' staged samples into the buffer arrays."""
        if self._stage:
            st = self._stage
            self._stage = []
            self.t_ns = np.concatenate([self.t_ns, np.array([r[0] for r in st], np.int64)])
            self.dtheta_b = np.concatenate([self.dtheta_b, np.array([r[1] for r in st])])
            self.dv_b = np.concatenate([self.dv_b, np.array([r[2] for r in st])])

    def take(self, n: int):
        """The first ``n`` buffered samples ``(t_ns, dtheta_b, dv_b)``, removed from the buffer."""
        t, th, dv = self.t_ns[:n], self.dtheta_b[:n], self.dv_b[:n]
        self.t_ns, self.dtheta_b, self.dv_b = self.t_ns[n:], self.dtheta_b[n:], self.dv_b[n:]
        return t, th, dv
