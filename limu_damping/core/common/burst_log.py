"""Log a recurring fault once per burst instead of once per message (no log flood at 1 kHz)."""
from __future__ import annotations

import time
from dataclasses import dataclass


@dataclass
class _Burst:
    first: float
    last: float
    suppressed: int = 0
    total: int = 0


class BurstLog:
    """The first event of a burst is logged; repeats are counted until ``quiet_s`` pass without one.

    The next burst's first line reports how many were suppressed in the previous one. ``counts``
    holds the total per kind (for diagnostics); :meth:`recent` lists kinds seen lately.
    """

    def __init__(self, logger, quiet_s: float = 2.0, clock=time.monotonic) -> None:
        self.logger = logger
        self.quiet_s = float(quiet_s)
        self.clock = clock
        self._bursts: dict[str, _Burst] = {}

    def event(self, kind: str, text: str, level: str = 'warn') -> bool:
        """Record one event; returns True when it was logged."""
        now = self.clock()
        b = self._bursts.get(kind)
        if b is not None and now - b.last <= self.quiet_s:
            b.suppressed += 1
            b.total += 1
            b.last = now
            return False
        extra = ''
        if b is not None and b.suppressed:
            extra = f' ({b.suppressed} more in the previous burst)'
        total = (b.total if b is not None else 0) + 1
        self._bursts[kind] = _Burst(first=now, last=now, total=total)
        # one call site per severity: rclpy refuses a call site whose severity changes between
        # calls ('Logger severity cannot be changed between calls'), which took a node down when
        # an error-level event followed a warn-level one
        if level == 'error':
            self.logger.error(text + extra)
        elif level == 'info':
            self.logger.info(text + extra)
        else:
            self.logger.warn(text + extra)
        return True

    @property
    def counts(self) -> dict[str, int]:
        return {k: b.total for k, b in self._bursts.items()}

    def recent(self, window_s: float = 10.0) -> list[str]:
        """Kinds with an event in the last ``window_s`` seconds."""
        now = self.clock()
        return sorted(k for k, b in self._bursts.items() if now - b.last <= window_s)
