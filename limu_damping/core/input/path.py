"""The processing nodes' IMU input path as one pure object, per message and over arrays.

Between a node's subscription and its processor every IMU message goes through the same steps:
the field checks (frame_id, oversized, covariances, orientation), the value checks (saturated or
stuck axis) of :class:`~limu_damping.core.input.health.ImuInputCheck`, the one-sample look-ahead of
:class:`~limu_damping.core.input.health.StampGuard`, the interval rule of
:mod:`limu_damping.core.common.imu_stream` (``dt`` from the previous *released* stamp), and the
jitter of those intervals (:class:`~limu_damping.core.input.jitter.StampJitter`, a flag). A
message rejected by a check, or dropped as a corrupt stamp, is lost: the next released sample's
interval spans it.

:class:`ImuInputPath` holds those objects and gives the steps twice: :meth:`ImuInputPath.push`, one
message (the nodes), and :meth:`ImuInputPath.process`, whole arrays (``limu-damping process``, the
fault suite), with the same decisions, counts and intervals for any split of the stream (tested in
``test/test_offline_input_checks.py``). :func:`primary_published` is what the primary node
publishes for its processor's outputs (the secondary node's input).

The GPS checks are :class:`~limu_damping.core.input.health.GpsInputCheck` (``check_fix`` /
``check_vel`` / ``on_imu`` per message, ``check_stream`` over recorded streams).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from limu_damping.core.common.imu_stream import interval_ns, sample_intervals_ns
from limu_damping.core.input.calibration import KnownCalibration
from limu_damping.core.input.health import ImuInputCheck, StampGuard
from limu_damping.core.input.jitter import StampJitter

__all__ = ['ImuInputPath', 'Released', 'primary_published', 'match_subsequence']

#: first look-ahead of the array guard (samples); doubled per clean stretch
_RUN0 = 8192
#: samples per call of the value checks (their scratch is ~20 arrays of this length)
_VALUE_BLOCK = 1 << 18


@dataclass
class Released:
    """Samples an input path hands to the processor, in order.

    Attributes
    ----------
    t_ns : (m,) int64
        Stamps.
    dt_ns : (m,) int64
        Intervals by the interval rule (increment = rate * dt).
    rate_b, accel_b : (m, 3) float
        Rates (rad/s) and specific forces (m/s^2) as received, less the known calibration
        (:class:`~limu_damping.core.input.calibration.KnownCalibration`).
    index : (m,) int64
        Position of each sample in the call's input (-1: a sample held over from the previous call).
    arrival : (m,) int64
        Position in the call's input of the message whose arrival released it (itself, or the next
        accepted message for a sample held by the stamp guard).
    """

    t_ns: np.ndarray
    dt_ns: np.ndarray
    rate_b: np.ndarray
    accel_b: np.ndarray
    index: np.ndarray
    arrival: np.ndarray

    def __len__(self) -> int:
        return int(self.t_ns.size)

    def increments(self) -> tuple[np.ndarray, np.ndarray]:
        """``(dtheta_b, dv_b)``: rate * dt with the node's IEEE operations (dt = dt_ns * 1e-9)."""
        dt = (self.dt_ns * 1e-9)[:, None]
        return self.rate_b * dt, self.accel_b * dt


class ImuInputPath:
    """Field checks, value checks, stamp guard and interval rule of one node's IMU input.

    Parameters
    ----------
    cfg : dict
        :data:`~limu_damping.core.input.health.DEFAULT_CONFIG` keys
        (:func:`limu_damping.params.input_health.to_core`).
    nominal_dt_ns, gap_ns : int
        The interval rule's nominal interval and largest plausible interval.

    Attributes
    ----------
    health : ImuInputCheck
    guard : StampGuard
    prev_t_ns : int or None
        Stamp of the last released sample.
    """

    def __init__(self, cfg: dict, nominal_dt_ns: int, gap_ns: int):
        self.health = ImuInputCheck(cfg)
        self.calibration = KnownCalibration(**{k: cfg[k] for k in KnownCalibration.CONFIG_KEYS
                                               if k in cfg})
        self.guard = StampGuard(cfg)
        self.jitter = StampJitter(nominal_dt_ns)
        self.nominal_dt_ns = int(nominal_dt_ns)
        self.gap_ns = int(gap_ns)
        self.prev_t_ns: int | None = None
        self._call = 0                      # array calls so far (tags held samples)

    def set_rate(self, nominal_dt_ns: int, gap_ns: int) -> None:
        """The measured rate (before the first sample): the interval rule and the stuck-axis
        window in samples follow it; the field checks' state (the latched frame_id) is kept."""
        self.nominal_dt_ns, self.gap_ns = int(nominal_dt_ns), int(gap_ns)
        self.health.set_nominal_dt(self.nominal_dt_ns * 1e-9)
        self.jitter.set_period(self.nominal_dt_ns)

    def finish(self) -> None:
        """End of the data (a bag's end): samples still held as an unconfirmed candidate timeline
        are dropped and counted (``stamp_outlier``), so that nothing is lost uncounted."""
        self.guard.flush()

    @property
    def counts(self) -> dict:
        """Faults seen, by name (field/value checks, ``stamp_outlier``, ``stamp_jitter``)."""
        return {**self.health.counts, **self.guard.counts, **self.jitter.counts}

    # -- one message (the nodes) --------------------------------------------------------------------
    def check_fields(self, frame_id: str, orientation=None, orientation_covariance=None,
                     angular_velocity_covariance=None, linear_acceleration_covariance=None):
        """``(accept, kinds)`` of :meth:`ImuInputCheck.check_fields` for one message."""
        return self.health.check_fields(frame_id, orientation, orientation_covariance,
                                        angular_velocity_covariance, linear_acceleration_covariance)

    def push(self, t_ns: int, rate_b, accel_b, item=None):
        """One message whose fields passed: ``(fault, released)``.

        ``fault`` is ``''``, a value fault (``'saturated'``, ``'stuck_axis'``: the message is lost)
        or ``'stamp_outlier'`` (a held sample was dropped); ``released`` is a tuple of
        ``(t_ns, dt_ns, item, rate_b, accel_b)`` to process in order (none, one, or the held
        samples of a confirmed new timeline).
        """
        reason = self.health.check_one(rate_b, accel_b)
        if reason:
            return reason, ()
        g = self.guard
        cal = self.calibration
        if g.passes(t_ns):                      # the usual case: no jump, nothing held
            dt = interval_ns(t_ns, self.prev_t_ns, self.nominal_dt_ns, self.gap_ns)
            self.prev_t_ns = t_ns
            self.jitter.add_one(dt)
            return '', ((t_ns, dt, item, *cal.apply(rate_b, accel_b)),)
        n_out = g.counts['stamp_outlier']
        out = []
        for t, (it, w, a) in g.push(t_ns, (item, rate_b, accel_b)):
            dt = interval_ns(t, self.prev_t_ns, self.nominal_dt_ns, self.gap_ns)
            self.prev_t_ns = t
            self.jitter.add_one(dt)
            out.append((t, dt, it, *cal.apply(w, a)))
        return ('stamp_outlier' if g.counts['stamp_outlier'] != n_out else ''), tuple(out)

    # -- arrays (a bag, the fault suite) ----------------------------------------------------------
    def process(self, t_ns, rate_b, accel_b, accept=None) -> Released:
        """The messages ``t_ns`` (n,), ``rate_b``, ``accel_b`` (n, 3) in arrival order, those with
        ``accept`` False already rejected by the field checks (:meth:`check_fields_arrays`): the
        released samples, as :meth:`push` per message would give them (state carries over calls;
        a sample held at the end stays held, as in a node)."""
        t = np.asarray(t_ns, np.int64).reshape(-1)
        w = np.asarray(rate_b, float).reshape(-1, 3)
        a = np.asarray(accel_b, float).reshape(-1, 3)
        self._call += 1
        pos = np.arange(t.size) if accept is None else np.flatnonzero(accept)
        if accept is not None:
            t, w, a = t[pos], w[pos], a[pos]
        bad = np.zeros(t.size, bool)
        for lo in range(0, t.size, _VALUE_BLOCK):       # bounded scratch (split-invariant)
            sat, stuck = self.health.value_masks(w[lo:lo + _VALUE_BLOCK], a[lo:lo + _VALUE_BLOCK])
            bad[lo:lo + _VALUE_BLOCK] = sat | stuck
        if bad.any():
            pos = pos[~bad]
            t, w, a = t[~bad], w[~bad], a[~bad]
        keep, arrival, carried, carried_at = self._guard_arrays(t, w, a)
        if keep.all():                      # the usual case: no copies of the rows
            rt, rw, ra, index, arr = t, w, a, pos, pos[arrival]
        else:
            kp = np.flatnonzero(keep)
            rt, rw, ra = t[kp], w[kp], a[kp]
            index, arr = pos[kp], pos[arrival[kp]]
        if carried:
            # held over from earlier calls, released by a sample of this one (they come first)
            nc = len(carried)
            rt = np.concatenate([[c[0] for c in carried], rt])
            rw = np.vstack([np.array([c[1] for c in carried]).reshape(nc, 3), rw])
            ra = np.vstack([np.array([c[2] for c in carried]).reshape(nc, 3), ra])
            index = np.concatenate([np.full(nc, -1), index])
            arr = np.concatenate([np.full(nc, pos[int(carried_at)]), arr])
        dt = sample_intervals_ns(rt, self.nominal_dt_ns, self.gap_ns, self.prev_t_ns)
        self.jitter.add(dt)
        if rt.size:
            self.prev_t_ns = int(rt[-1])
        rw, ra = self.calibration.apply(rw, ra)
        return Released(rt, dt, rw, ra, index.astype(np.int64), arr.astype(np.int64))

    def check_fields_arrays(self, frame_ids, frame_index, orientation=None,
                            orientation_covariance=None, angular_velocity_covariance=None,
                            linear_acceleration_covariance=None, faults=None) -> np.ndarray:
        """Accept mask of :meth:`ImuInputCheck.check_fields_arrays` (for :meth:`process`)."""
        return self.health.check_fields_arrays(frame_ids, frame_index, orientation,
                                               orientation_covariance, angular_velocity_covariance,
                                               linear_acceleration_covariance, faults)

    def _guard_arrays(self, t, w, a):
        """:class:`StampGuard` over ``t``: keep mask, arrival position of each kept sample, the
        samples held over from earlier calls that this call released (``[(t, w, a)]``) and the
        position of the sample that released them. Numpy over the stretches without a jump,
        :meth:`StampGuard.push` around jumps."""
        g = self.guard
        n = t.size
        keep = np.zeros(n, bool)
        arrival = np.arange(n)
        carried, carried_at = [], 0
        fwd, back = g.fwd_ns, g.back_ns
        k = 0
        while k < n:
            if not g.held and g.t_ref is not None:
                stop, ref = k, g.t_ref
                look = _RUN0
                while stop < n:
                    seg = t[stop:stop + look]
                    run = np.maximum.accumulate(np.concatenate([[ref], seg]))
                    d = seg - run[:-1]
                    j = np.flatnonzero((d > fwd) | (d < -back))
                    if j.size:
                        ref = int(run[int(j[0])])
                        stop += int(j[0])
                        break
                    ref = int(run[-1])
                    stop += seg.size
                    look = min(2 * look, 1 << 20)
                if stop > k:
                    keep[k:stop] = True
                    g.t_ref = ref
                    k = stop
                    continue
            for tt, (tag, wr, ar) in g.push(int(t[k]), ((self._call, k), w[k], a[k])):
                if tag[0] == self._call:
                    keep[tag[1]] = True
                    arrival[tag[1]] = k
                else:
                    carried.append((tt, wr, ar))    # held at the end of an earlier call
                    carried_at = k
            k += 1
        return keep, arrival, carried, carried_at


def match_subsequence(t_in, t_out) -> np.ndarray:
    """Position in ``t_in`` of each of ``t_out``, a subsequence of it (a processor's accepted
    samples): the first match in order (a duplicated stamp maps to its first, accepted, copy)."""
    t_in = np.asarray(t_in, np.int64)
    t_out = np.asarray(t_out, np.int64)
    if t_out.size == t_in.size:
        return np.arange(t_in.size)
    if t_in.size < 2 or np.all(np.diff(t_in) > 0):
        return np.searchsorted(t_in, t_out)
    pos = np.empty(t_out.size, np.int64)
    src = t_in.tolist()
    j = 0
    for i, t in enumerate(t_out.tolist()):
        while src[j] != t:
            j += 1
        pos[i] = j
        j += 1
    return pos


def primary_published(out_t_ns, out_dtheta_b, released: Released):
    """What the primary node publishes for its processor's outputs ``out_t_ns``, ``out_dtheta_b``
    from the input ``released``: rate = corrected increment / the sample's own interval, the
    specific force forwarded unchanged, a non-finite rate withheld (``_publish_corrected``).

    Returns ``(t_ns, rate_b, accel_b, source, n_withheld)``; ``source`` is each published sample's
    position in ``released``.
    """
    out_t = np.asarray(out_t_ns, np.int64)
    src = match_subsequence(released.t_ns, out_t)
    rate = np.asarray(out_dtheta_b, float).reshape(-1, 3) / (released.dt_ns[src] * 1e-9)[:, None]
    good = np.isfinite(rate).all(axis=1)
    n_bad = int(good.size - np.count_nonzero(good))
    if n_bad:
        out_t, rate, src = out_t[good], rate[good], src[good]
    return out_t, rate, released.accel_b[src], src, n_bad
