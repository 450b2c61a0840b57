"""The IMU rate from the stamps (docs/reliability.md, IMU rate).

A configured rate only names what the stamps already say, so it is measured: the median of the
first :data:`PROBE_INTERVALS` positive intervals. ``0`` (auto, the default) takes the measured rate;
a configured rate that disagrees with it by more than :data:`RATE_TOLERANCE` is bad input (an IMU
at 100 Hz under a 1 kHz setting made every interval a gap). Used alike by the primary node (on its
first messages) and by ``limu-damping process`` (on the bag's first stamps in arrival order).
"""
from __future__ import annotations

import numpy as np

from limu_damping.params.exit_codes import BadInputError
from limu_damping.params.primary import PROVISIONAL_RATE_HZ

__all__ = ['PROBE_INTERVALS', 'RATE_TOLERANCE', 'PROVISIONAL_RATE_HZ', 'RateProbe',
           'probe_stamps', 'measure_rate_hz', 'resolve_rate_hz']

#: positive stamp intervals measured before the rate is decided
PROBE_INTERVALS = 64
#: ... or this much stamp time, or this many stamps, whichever comes first
PROBE_SPAN_NS = 200_000_000
PROBE_MAX_STAMPS = 4 * PROBE_INTERVALS
#: largest relative disagreement of a configured rate with the measured one
RATE_TOLERANCE = 0.10


class RateProbe:
    """The first stamps of a stream, one at a time (the node): :meth:`add` says when enough are
    seen (:data:`PROBE_INTERVALS` positive intervals, :data:`PROBE_SPAN_NS` of stamp time or
    :data:`PROBE_MAX_STAMPS` stamps); :func:`probe_stamps` is the same rule over an array."""

    def __init__(self) -> None:
        self.t_ns: list[int] = []
        self.n_positive = 0

    def add(self, t_ns: int) -> bool:
        """Add one stamp; True once the probe is complete."""
        t = int(t_ns)
        if self.t_ns and t > self.t_ns[-1]:
            self.n_positive += 1
        self.t_ns.append(t)
        return (self.n_positive >= PROBE_INTERVALS or len(self.t_ns) >= PROBE_MAX_STAMPS
                or (self.n_positive >= 2 and 0 < t - self.t_ns[0] and t - self.t_ns[0] >= PROBE_SPAN_NS))


def probe_stamps(t_ns) -> np.ndarray:
    """The prefix of ``t_ns`` that a :class:`RateProbe` fed in order gathers (all of it if the
    probe never completes)."""
    t = np.asarray(t_ns, np.int64).reshape(-1)
    probe = RateProbe()
    for k in range(min(t.size, PROBE_MAX_STAMPS)):
        if probe.add(int(t[k])):
            return t[:k + 1]
    return t[:PROBE_MAX_STAMPS]


def measure_rate_hz(t_ns) -> tuple[float, float] | None:
    """``(rate_hz, median_interval_s)``: the median of the positive intervals of the stamps
    ``t_ns`` (a probe, in arrival order), or None with fewer than 2 of them."""
    t = np.asarray(t_ns, np.int64).reshape(-1)
    d = np.diff(t)
    d = d[d > 0]
    if d.size < 2:
        return None
    med_ns = float(np.median(d))
    return 1e9 / med_ns, med_ns * 1e-9


def resolve_rate_hz(configured_hz: float, t_ns, name: str = 'imu_rate_hz') -> tuple[float, str]:
    """``(rate_hz, report)``: the measured rate when ``configured_hz`` is 0 (auto), else the
    configured one after checking it against the stamps; ``report`` is one line saying which and
    why. Raises :class:`~limu_damping.params.exit_codes.BadInputError` naming ``name`` when the two
    disagree by more than :data:`RATE_TOLERANCE`, or when auto has too few stamps."""
    m = measure_rate_hz(t_ns)
    if m is None:
        if configured_hz > 0:
            return float(configured_hz), f'{name} {configured_hz:g} Hz (configured; too few stamps to check)'
        raise BadInputError(f"parameter '{name}' = 0 (auto): fewer than 3 increasing IMU stamps to "
                            'measure the rate from; set the rate')
    rate, med_s = m
    if configured_hz <= 0:
        return rate, f'{name} {rate:.6g} Hz (auto: median interval {med_s * 1e3:.6g} ms)'
    off = abs(configured_hz - rate) / rate
    if off > RATE_TOLERANCE:
        raise BadInputError(
            f"parameter '{name}' = {configured_hz:g} Hz disagrees with the stamps: median interval "
            f'{med_s * 1e3:.6g} ms ({rate:.6g} Hz), {off:.0%} off (more than '
            f'{RATE_TOLERANCE:.0%}); set it to 0 (auto) or {rate:.6g}')
    return float(configured_hz), (f'{name} {configured_hz:g} Hz (configured; stamps: median '
                                  f'interval {med_s * 1e3:.6g} ms)')
