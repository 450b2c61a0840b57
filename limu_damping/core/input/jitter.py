"""Stamp jitter against the sample period: a flag, since it corrupts the increments silently.

An Imu message carries rates averaged over the interval ending at its stamp, and the input path
turns them into increments as ``rate * (t_k - t_{k-1})`` (:mod:`limu_damping.core.common.imu_stream`).
A driver that stamps on arrival (transport jitter) while the sensor averages over its own fixed
period makes every increment wrong by the relative jitter of its interval: gravity alone then
shows a per-sample specific-force spread of ``g * jitter / period``, so the primary never finds a
stationary epoch (no drift estimation) and the secondary's noise model no longer holds. Measured
on a static 1 kHz run: stamps jittered by +/-5 us keep every epoch stationary, +/-10 us none.

Rule: the released intervals are taken in consecutive windows of :data:`WINDOW_SAMPLES`; a window
whose median absolute deviation from the nominal period exceeds :data:`MAX_FRACTION` of it is
counted (``stamp_jitter``, one per window) and named. The median ignores the few long intervals of
lost samples. The windows are counted over the released samples in order, so a per-message and an
array run give the same count for any split.
"""
from __future__ import annotations

import numpy as np

__all__ = ['StampJitter', 'WINDOW_SAMPLES', 'MAX_FRACTION']

#: released intervals per window
WINDOW_SAMPLES = 256
#: flagged when the median |interval - period| exceeds this fraction of the period (+/-10 us
#: uniform jitter at 1 kHz, the smallest that removed every stationary epoch, gives 0.59 %)
MAX_FRACTION = 0.005


class StampJitter:
    """Counts windows of released intervals that jitter beyond :data:`MAX_FRACTION` of
    ``nominal_dt_ns`` (module docstring). ``counts['stamp_jitter']``: flagged windows;
    ``last_fraction``: the median relative deviation of the last complete window."""

    def __init__(self, nominal_dt_ns: int):
        self.nominal_dt_ns = int(nominal_dt_ns)
        self.counts = {'stamp_jitter': 0}
        self.last_fraction = 0.0
        self._buf: list = []

    def set_period(self, nominal_dt_ns: int) -> None:
        self.nominal_dt_ns = int(nominal_dt_ns)

    def _window(self, dt_ns) -> None:
        dev = np.abs(np.asarray(dt_ns, np.int64) - self.nominal_dt_ns)
        self.last_fraction = float(np.median(dev)) / self.nominal_dt_ns
        if self.last_fraction > MAX_FRACTION:
            self.counts['stamp_jitter'] += 1

    def add_one(self, dt_ns: int) -> None:
        """One released interval (a node's message)."""
        self._buf.append(dt_ns)
        if len(self._buf) == WINDOW_SAMPLES:
            self._window(self._buf)
            self._buf = []

    def add(self, dt_ns) -> None:
        """Released intervals (n,) in order (an array call)."""
        dt = np.asarray(dt_ns, np.int64).reshape(-1)
        k = 0
        if self._buf:
            k = min(WINDOW_SAMPLES - len(self._buf), dt.size)
            self._buf.extend(dt[:k].tolist())
            if len(self._buf) < WINDOW_SAMPLES:
                return
            self._window(self._buf)
            self._buf = []
        n_full = (dt.size - k) // WINDOW_SAMPLES
        if n_full:
            win = dt[k:k + n_full * WINDOW_SAMPLES].reshape(n_full, WINDOW_SAMPLES)
            frac = np.median(np.abs(win - self.nominal_dt_ns), axis=1) / self.nominal_dt_ns
            self.last_fraction = float(frac[-1])
            self.counts['stamp_jitter'] += int(np.count_nonzero(frac > MAX_FRACTION))
        self._buf = dt[k + n_full * WINDOW_SAMPLES:].tolist()

    def describe(self) -> str:
        """The detail of a log line: how much the last window jittered."""
        return (f'IMU intervals deviate a median {100 * self.last_fraction:.2g} % from the '
                f'{self.nominal_dt_ns * 1e-6:g} ms period over {WINDOW_SAMPLES} samples (limit '
                f'{100 * MAX_FRACTION:g} %): increments rate * interval carry that error '
                '(stationarity and drift estimation suffer)')
