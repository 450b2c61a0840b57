"""Time-ordered queues of the GPS measurements waiting for the IMU to reach their stamps.

The algorithm: docs/algorithms.md, GPS measurements.

Entries are ``(t_ns, value (3,), sigma (3,), status)``: fixes (lla rad, rad, m; ENU sigma m; the
NavSatFix status) and velocities (ENU m/s; sigma m/s; status 0). The epoch filter applies an entry
once the processed IMU reaches its stamp; the aligners take them while aligning.
"""
from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ['GpsQueue']


class GpsQueue:
    """The fix queue :attr:`pos` and the velocity queue :attr:`vel`, each sorted by stamp."""

    def __init__(self, use_velocity: bool):
        self.use_velocity = bool(use_velocity)
        self.pos: deque = deque()
        self.vel: deque = deque()

    def clear(self) -> None:
        self.pos.clear()
        self.vel.clear()

    def add_fixes(self, t_ns, lla, sigma_enu, status=0) -> None:
        t_ns = np.atleast_1d(np.asarray(t_ns, np.int64))
        lla = np.asarray(lla, float).reshape(-1, 3)
        sig = np.broadcast_to(np.asarray(sigma_enu, float), (t_ns.size, 3)) if np.ndim(sigma_enu) < 2 \
            else np.asarray(sigma_enu, float).reshape(-1, 3)
        status = np.broadcast_to(np.asarray(status, int), t_ns.shape)
        for i in range(t_ns.size):
            self.pos.append((int(t_ns[i]), lla[i].copy(), sig[i].copy(), int(status[i])))
        self.pos = deque(sorted(self.pos, key=lambda e: e[0]))

    def add_velocities(self, t_ns, vel_n, sigma) -> bool:
        """False (nothing queued) when GPS velocity is not used."""
        if not self.use_velocity:
            return False
        t_ns = np.atleast_1d(np.asarray(t_ns, np.int64))
        vel = np.asarray(vel_n, float).reshape(-1, 3)
        sig = np.broadcast_to(np.asarray(sigma, float), (t_ns.size, 3)) if np.ndim(sigma) < 2 \
            else np.asarray(sigma, float).reshape(-1, 3)
        for i in range(t_ns.size):
            self.vel.append((int(t_ns[i]), vel[i].copy(), sig[i].copy(), 0))
        self.vel = deque(sorted(self.vel, key=lambda e: e[0]))
        return True

    def next_stamp_ns(self, t_ns: int, after_ns: int) -> int:
        """``t_ns``, or the earliest queued stamp before it (but at least ``after_ns + 1``)."""
        for q in (self.pos, self.vel):
            if q:
                t_ns = min(t_ns, max(q[0][0], after_ns + 1))
        return t_ns

    def drop_until(self, t_end_ns: int, keep_fixes: list | None = None) -> None:
        """Discard the entries up to ``t_end_ns``; the valid fixes' lla go to ``keep_fixes`` if given."""
        while self.pos and self.pos[0][0] <= t_end_ns:
            e = self.pos.popleft()
            if keep_fixes is not None and e[3] >= 0 and np.all(np.isfinite(e[1])):
                keep_fixes.append(e[1])
        while self.vel and self.vel[0][0] <= t_end_ns:
            self.vel.popleft()
