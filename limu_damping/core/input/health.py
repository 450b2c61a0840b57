"""Input checks the processors do not make themselves: pure Python/numpy, no rclpy.

The processors already reject and count non-finite and out-of-range samples, duplicated and
out-of-order stamps, backwards jumps (reset) and gaps (:mod:`limu_damping.core.primary.classify`,
``SecondaryProcessor.add_imu``); the primary's smoother replaces spikes. This module adds the
checks of the nodes' input path (:class:`~limu_damping.core.input.path.ImuInputPath` puts the IMU
ones together, per message for the nodes and over arrays for ``limu-damping process`` and the
``faults`` runner):

* :class:`ImuInputCheck` -- message fields: an oversized or unexpected ``frame_id`` (rejected), NaN
  or negative covariances and a non-finite orientation (flagged; the node publishes its own or
  sanitized values, :func:`sanitize_covariance`); values: a saturated axis (|rate| at full scale) and
  a stuck gyro axis (the same non-zero increment for ``stuck_window_s``) -- rejected, so the core sees
  a gap instead of wrong data.
* :class:`StampGuard` -- every stamp is checked against the established timeline: a sample stamped
  far ahead or behind is held, and dropped as a corrupt stamp when the stream continues on the old
  timeline, however many such samples come in a row; a new timeline (a gap, a clock or bag jump
  back, which resets the filters) is taken only after ``stamp_confirm_samples`` consecutive
  samples agree on it (the rule in the class docstring).
* :class:`GpsInputCheck` -- NO_FIX, non-finite or out-of-range fixes (rejected), NaN/negative
  variances (fallback sigma, flagged), an unexpected or oversized frame_id (rejected), fixes out of
  order, and an outage (no valid fix for ``gps_outage_s`` of IMU time); per message, and over
  recorded streams (:meth:`GpsInputCheck.check_stream`, arrival = log-time order).

Every check returns the names of the faults it saw (:data:`FAULT_TEXT` keys); the nodes count them,
log them once per burst and name them in /diagnostics (:func:`diagnostic_level`).
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from limu_damping.params.input_health import default_values, to_core
from limu_damping.params.secondary import SECONDARY_SPECS

__all__ = ['ImuInputCheck', 'StampGuard', 'GpsInputCheck', 'FAULT_TEXT', 'ERROR_KINDS',
           'FALLBACK_SIGMA_ENU_M', 'FALLBACK_SIGMA_VEL_MPS', 'diagnostic_level', 'diagnostic_message',
           'sanitize_covariance', 'DEFAULT_CONFIG']

def _table_defaults() -> dict:
    """The input checks' SI config from the parameter tables' defaults (their one source), at
    1 kHz, with the secondary's body frame among the frames /gps/vel must not be in."""
    values = default_values(gps=True)
    values['body_frame_id'] = next(s.default for s in SECONDARY_SPECS if s.name == 'body_frame_id')
    return {**to_core(values, nominal_dt_s=1e-3), 'imu_lag_s': 0.0}


#: what a bare check takes for a key its config leaves out
DEFAULT_CONFIG = _table_defaults()

#: GPS sigmas used when a message carries no usable covariance: horizontal, vertical (m); velocity (m/s)
FALLBACK_SIGMA_ENU_M = (5.0, 5.0, 8.0)
FALLBACK_SIGMA_VEL_MPS = 0.2

#: what each fault name means (the nodes' /diagnostics messages and logs use the names)
FAULT_TEXT = {
    # processors' own counters
    'nonfinite': 'NaN/Inf IMU sample rejected',
    'out_of_range': 'IMU sample beyond any physical range rejected',
    'duplicate': 'duplicated IMU stamp rejected',
    'out_of_order': 'out-of-order IMU stamp rejected',
    'time_jump': 'backwards time jump: filters reset',
    'gap': 'gap in the IMU stream: window resynchronised',
    'spike': 'discordant gyro sample (spike) replaced',
    'imu_nonfinite': 'NaN/Inf IMU sample rejected',
    'imu_dropped_bad_dt': 'zero/negative IMU interval rejected',
    'imu_gaps': 'gap in the IMU stream: uncertainty widened',
    'resets': 'backwards time jump: navigation reset',
    'divergences': 'navigation diverged (physical limits or GPS innovations): aligning again',
    'gps_late': 'GPS message older than the processed IMU (applied late)',
    'gps_stale_dropped': 'GPS message too old: dropped',
    'gps_outlier': 'GPS fix rejected or down-weighted by the robust update',
    'gps_reacquired': 'GPS re-acquired after a run of rejections',
    # this module
    'wrong_frame_id': 'message with an unexpected frame_id rejected',
    'oversized_message': 'oversized message rejected',
    'bad_covariance': 'NaN/negative covariance in the input (replaced)',
    'nonfinite_orientation': 'NaN/Inf orientation in the input (not forwarded)',
    'saturated': 'axis at full scale (saturated): sample rejected',
    'stuck_axis': 'gyro axis stuck at a constant value: samples rejected',
    'stamp_outlier': 'sample with a stamp inconsistent with the timeline dropped',
    'stamp_jitter': 'IMU stamps jitter against the sample period: increments (rate * interval) noisy',
    'gps_no_fix': 'GPS fix with status NO_FIX ignored',
    'gps_nonfinite': 'GPS fix with NaN/Inf position ignored',
    'gps_out_of_range': 'GPS fix with an impossible position ignored',
    'gps_bad_covariance': 'GPS covariance NaN/negative: fallback sigma used',
    'gps_wrong_frame_id': 'GPS message with an unexpected frame_id rejected',
    'gps_out_of_order': 'GPS fix older than the previous one',
    'gps_latency_applied': "GPS message behind the IMU by the stream's sustained latency "
                           '(within gps_max_latency_s): applied late',
    'gps_outage': 'no valid GPS fix (outage): inertial only',
    'gps_vel_invalid': 'GPS velocity with NaN/Inf ignored',
    'gps_vel_wrong_frame': 'GPS velocity not in an ENU frame (a body or unexpected frame_id) rejected',
    # node-level
    'internal_error': 'message dropped after an internal error',
    'malformed_message': 'malformed (undecodable) message dropped',
    'nonfinite_output': 'non-finite output withheld',
}
#: faults reported at level ERROR (the rest WARN): data are being lost or the sensor is broken
ERROR_KINDS = frozenset({'internal_error', 'nonfinite_output', 'saturated', 'stuck_axis', 'resets',
                         'time_jump', 'divergences'})


def diagnostic_level(kinds) -> str:
    """'ERROR' if any of ``kinds`` is an :data:`ERROR_KINDS` fault, 'WARN' if any, else 'OK'."""
    kinds = list(kinds)
    if any(k in ERROR_KINDS for k in kinds):
        return 'ERROR'
    return 'WARN' if kinds else 'OK'


def diagnostic_message(kinds) -> str:
    """``'input faults: stuck_axis, gap'`` (names sorted as given; '' when none)."""
    kinds = list(kinds)
    return ('input faults: ' + ', '.join(kinds)) if kinds else ''


def sanitize_covariance(cov, size: int = 9, unknown_first: float = 0.0) -> list:
    """``cov`` if finite with a non-negative diagonal (REP-145 ``-1`` in element 0 = 'not provided'
    kept), else all zeros ('unknown') with ``unknown_first`` in element 0."""
    try:
        c = np.asarray(cov, float).reshape(size)
    except (TypeError, ValueError):
        c = None
    if c is not None and _cov_ok(c):
        return c.tolist()
    out = [0.0] * size
    out[0] = float(unknown_first)
    return out


def _cov_ok(c: np.ndarray) -> bool:
    if not np.all(np.isfinite(c)):
        return False
    n = int(round(math.sqrt(c.size)))
    d = c.reshape(n, n).diagonal()
    if d[0] == -1.0:                 # REP-145: not provided
        return True
    return bool(np.all(d >= 0.0))


def _cov_ok_rows(c: np.ndarray) -> np.ndarray:
    """:func:`_cov_ok` per row of an (n, 9) array."""
    d = c[:, [0, 4, 8]]
    return np.isfinite(c).all(axis=1) & ((d[:, 0] == -1.0) | (d >= 0.0).all(axis=1))


def field_faults(n: int, orientation=None, orientation_covariance=None,
                 angular_velocity_covariance=None, linear_acceleration_covariance=None):
    """Per message of ``n``: ``(bad_cov, q_bad)``, any covariance that :func:`sanitize_covariance`
    would replace, and a non-finite orientation (arrays left out count as good). Row by row, so
    it may be formed block by block (:meth:`ImuInputCheck.check_fields_arrays` ``faults``)."""
    bad_cov = np.zeros(n, bool)
    for cov in (orientation_covariance, angular_velocity_covariance,
                linear_acceleration_covariance):
        if cov is not None:
            bad_cov |= ~_cov_ok_rows(np.asarray(cov, float).reshape(n, 9))
    q_bad = (np.zeros(n, bool) if orientation is None
             else ~np.isfinite(np.asarray(orientation, float).reshape(n, 4)).all(axis=1))
    return bad_cov, q_bad


class ImuInputCheck:
    """Field and value checks of one IMU stream (see the module docstring).

    Parameters
    ----------
    cfg : dict
        Keys of :data:`DEFAULT_CONFIG` (missing ones take the defaults).

    Attributes
    ----------
    counts : dict
        Faults seen, by name.
    """

    def __init__(self, cfg: dict | None = None):
        c = {**DEFAULT_CONFIG, **(cfg or {})}
        self.cfg = c
        self.frame_id = str(c['expected_frame_id'])
        self.max_len = int(c['max_frame_id_length'])
        self.w_max = float(c['gyro_full_scale_rad_s'])
        self.f_max = float(c['accel_full_scale_mps2'])
        self.n_stuck = (int(math.ceil(c['stuck_window_s'] / c['nominal_dt_s']))
                        if c['stuck_window_s'] > 0 else 0)
        self.counts: dict[str, int] = {}
        self._last = [math.nan] * 3          # last gyro rate per axis and its run length
        self._run = [0, 0, 0]

    def _count(self, kind: str, n: int = 1) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + int(n)

    def set_nominal_dt(self, nominal_dt_s: float) -> None:
        """The sample interval the stuck window is counted in (the measured rate)."""
        c = self.cfg
        self.n_stuck = (int(math.ceil(c['stuck_window_s'] / nominal_dt_s))
                        if c['stuck_window_s'] > 0 else 0)

    # -- message fields ------------------------------------------------------------------------
    def check_fields(self, frame_id: str, orientation=None, orientation_covariance=None,
                     angular_velocity_covariance=None, linear_acceleration_covariance=None):
        """``(accept, kinds)`` for one message's non-data fields. Rejected: oversized or unexpected
        frame_id; flagged only: bad covariance, non-finite orientation (the data are still valid)."""
        kinds = []
        if len(frame_id) > self.max_len:
            kinds.append('oversized_message')
        elif not self.frame_id:
            self.frame_id = frame_id                  # latch the first one
        elif frame_id != self.frame_id:
            kinds.append('wrong_frame_id')
        accept = not kinds
        if accept:
            for cov in (orientation_covariance, angular_velocity_covariance,
                        linear_acceleration_covariance):
                if cov is not None and not _cov_ok(np.asarray(cov, float)):
                    kinds.append('bad_covariance')
                    break
            if orientation is not None and not all(map(math.isfinite, orientation)):
                kinds.append('nonfinite_orientation')
        for k in kinds:
            self._count(k)
        return accept, kinds

    def check_fields_arrays(self, frame_ids, frame_index, orientation=None,
                            orientation_covariance=None, angular_velocity_covariance=None,
                            linear_acceleration_covariance=None, faults=None) -> np.ndarray:
        """Array form of :meth:`check_fields` over ``n`` messages in arrival order: the accept mask
        (n,), with the same decisions and counts as calling :meth:`check_fields` per message.

        Parameters
        ----------
        frame_ids : sequence of str
            The distinct frame_id strings.
        frame_index : (n,) int
            Each message's frame_id as an index into ``frame_ids``.
        orientation : (n, 4) float, optional
            Quaternions (flagged when not finite).
        orientation_covariance, angular_velocity_covariance, linear_acceleration_covariance : (n, 9)
            Row-major covariances (flagged when :func:`sanitize_covariance` would replace them).
        faults : (n, 2) bool, optional
            Instead of the four arrays above: their :func:`field_faults` (bad covariance,
            non-finite orientation), formed block by block by a reader that keeps only these.
        """
        code = np.asarray(frame_index, np.int64).reshape(-1)
        n = code.size
        if n == 0:
            return np.zeros(0, bool)
        oversized = np.array([len(f) > self.max_len for f in frame_ids], bool)
        big = oversized[code]
        self._count('oversized_message', int(big.sum()))
        if not self.frame_id:
            ok_idx = np.flatnonzero(~big)
            if ok_idx.size:
                self.frame_id = str(frame_ids[int(code[ok_idx[0]])])   # latch the first one
        expected = np.array([f == self.frame_id for f in frame_ids], bool)
        accept = expected[code] & ~big
        self._count('wrong_frame_id', int((~big & ~accept).sum()))
        if faults is None:
            bad_cov, q_bad = field_faults(n, orientation, orientation_covariance,
                                          angular_velocity_covariance, linear_acceleration_covariance)
        else:
            faults = np.asarray(faults, bool).reshape(n, 2)
            bad_cov, q_bad = faults[:, 0], faults[:, 1]
        self._count('bad_covariance', int((bad_cov & accept).sum()))
        if faults is not None or orientation is not None:
            self._count('nonfinite_orientation', int((q_bad & accept).sum()))
        self.counts = {k: v for k, v in self.counts.items() if v}
        return accept

    # -- values ---------------------------------------------------------------------------------
    def check_values(self, rate_b, accel_b):
        """Per-sample accept mask for rates (n, 3) rad/s and specific forces (n, 3) m/s^2, and the
        fault name per rejected sample (``''`` for accepted). Saturated: any axis at or beyond full
        scale. Stuck: a gyro axis with the same non-zero value for ``stuck_window_s`` or longer (a
        quantized gyro legitimately repeats zero counts at rest; a non-zero constant count does not
        last). Gives the same result for any split of the stream into calls."""
        w = np.asarray(rate_b, float).reshape(-1, 3)
        f = np.asarray(accel_b, float).reshape(-1, 3)
        n = w.shape[0]
        if n <= 8:
            res = [self.check_one(w[i].tolist(), f[i].tolist()) for i in range(n)]
            return np.array([r == '' for r in res], bool), res
        sat, stuck = self.value_masks(w, f)
        reasons = np.where(sat, 'saturated', np.where(stuck, 'stuck_axis', ''))
        return reasons == '', reasons.tolist()

    def value_masks(self, rate_b, accel_b):
        """``(saturated, stuck)`` bool masks (n,) of :meth:`check_values` (stuck only where not
        saturated), counted; the array path's form (no per-sample strings)."""
        w = np.asarray(rate_b, float).reshape(-1, 3)
        f = np.asarray(accel_b, float).reshape(-1, 3)
        n = w.shape[0]
        if n == 0:
            return np.zeros(0, bool), np.zeros(0, bool)
        with np.errstate(invalid='ignore'):
            aw, af = np.abs(w), np.abs(f)
            sat = (((aw >= self.w_max) & (aw < np.inf)).any(axis=1)
                   | ((af >= self.f_max) & (af < np.inf)).any(axis=1))
        stuck = np.zeros(n, bool)
        for a in range(3):
            x = w[:, a]
            eq = np.empty(n, bool)
            eq[0] = x[0] == self._last[a]
            eq[1:] = x[1:] == x[:-1]
            i = np.arange(n)
            last_new = np.maximum.accumulate(np.where(~eq, i, -1))
            run = np.where(last_new >= 0, i - last_new + 1, self._run[a] + i + 1)
            if self.n_stuck:
                stuck |= (run >= self.n_stuck) & (x != 0.0)
            self._last[a] = float(x[-1])
            self._run[a] = int(run[-1])
        stuck &= ~sat
        self._count('saturated', int(sat.sum()))
        self._count('stuck_axis', int(stuck.sum()))
        self.counts = {k: v for k, v in self.counts.items() if v}
        return sat, stuck

    def check_one(self, w, f) -> str:
        """Scalar form of :meth:`check_values` for one sample (3 + 3 floats): the fault name or ''."""
        # per-message path of the nodes: unrolled float operations, no generators or lists
        x0, x1, x2 = w
        last, run, n = self._last, self._run, self.n_stuck
        if x0 == last[0]:
            run[0] += 1
        else:
            last[0] = x0
            run[0] = 1
        if x1 == last[1]:
            run[1] += 1
        else:
            last[1] = x1
            run[1] = 1
        if x2 == last[2]:
            run[2] += 1
        else:
            last[2] = x2
            run[2] = 1
        wm, fm = self.w_max, self.f_max
        f0, f1, f2 = f
        if not (-wm < x0 < wm and -wm < x1 < wm and -wm < x2 < wm
                and -fm < f0 < fm and -fm < f1 < fm and -fm < f2 < fm):
            # at full scale, or not finite (left to the processors, counted there as nonfinite)
            if any(wm <= abs(v) < math.inf for v in w) or any(fm <= abs(v) < math.inf for v in f):
                self._count('saturated')
                return 'saturated'
        if n and ((run[0] >= n and x0 != 0.0) or (run[1] >= n and x1 != 0.0)
                  or (run[2] >= n and x2 != 0.0)):
            self._count('stuck_axis')
            return 'stuck_axis'
        return ''


class StampGuard:
    """Stamps checked against the established timeline (module docstring).

    The rule: the first sample establishes the timeline. A sample is *consistent* with it when its
    stamp is at most ``stamp_hold_s`` ahead of, and at most ``jump_back_s`` behind, the latest
    released stamp; it is then released at once. An inconsistent sample is held as the start of a
    candidate timeline, which grows while each next sample steps forward from the previous
    candidate by more than 0 and at most ``stamp_hold_s``. The candidate becomes the timeline (all
    its samples released, in order: a real gap, or a clock/bag jump back) once it holds
    ``stamp_confirm_samples`` samples. A sample consistent with the established timeline drops
    the candidates (corrupt stamps, ``stamp_outlier`` each), however many; a sample that agrees
    with neither drops a lone candidate and starts a new one (a longer candidate keeps its place,
    the sample is dropped). At the end of the data an unconfirmed candidate is dropped. Streams
    without jumps pass with no delay. :meth:`push` is the per-message form, :meth:`filter` the array
    form (same decisions).
    """

    def __init__(self, cfg: dict | None = None):
        c = {**DEFAULT_CONFIG, **(cfg or {})}
        self.fwd_ns = int(round(c['stamp_hold_s'] * 1e9))
        self.back_ns = int(round(c['jump_back_s'] * 1e9))
        self.confirm_n = max(1, int(c['stamp_confirm_samples']))
        self.t_ref: int | None = None
        self.held: list = []              # the candidate timeline: [(t_ns, item)]
        self.counts = {'stamp_outlier': 0}

    def _jump(self, t: int, ref: int | None) -> bool:
        return ref is not None and (t - ref > self.fwd_ns or ref - t > self.back_ns)

    def passes(self, t_ns: int) -> bool:
        """The usual case, without allocation: nothing held and ``t_ns`` no jump from the last
        released stamp; then the sample is released (as :meth:`push` would) and True returned."""
        ref = self.t_ref
        if not self.held and ref is not None and -self.back_ns <= t_ns - ref <= self.fwd_ns:
            if t_ns > ref:
                self.t_ref = t_ns
            return True
        return False

    def push(self, t_ns: int, item=None) -> list:
        """Released ``(t_ns, item)`` pairs (0, 1 or ``stamp_confirm_samples``) after receiving
        ``(t_ns, item)``."""
        t = int(t_ns)
        held = self.held
        if not self._jump(t, self.t_ref):
            if held:                                  # back on the timeline: corrupt stamps
                self.counts['stamp_outlier'] += len(held)
                held.clear()
            self.t_ref = t if self.t_ref is None else max(self.t_ref, t)
            return [(t, item)]
        if held and not 0 < t - held[-1][0] <= self.fwd_ns:
            self.counts['stamp_outlier'] += 1
            if len(held) > 1:
                return []                             # this one agrees with nothing: dropped
            held.clear()                              # a lone candidate: replaced by this one
        held.append((t, item))
        if len(held) < self.confirm_n:
            return []
        out = list(held)                              # sustained agreement: the new timeline
        held.clear()
        self.t_ref = out[-1][0]
        return out

    def flush(self) -> list:
        """End of data: an unconfirmed candidate timeline is dropped (counted); returns []."""
        self.counts['stamp_outlier'] += len(self.held)
        self.held.clear()
        return []

    def filter(self, t_ns, final: bool = True) -> np.ndarray:
        """Keep mask over ``t_ns`` (the same decisions as :meth:`push` per sample; ``final`` ends the
        data: :meth:`flush`). Python steps only around jumps."""
        t = np.asarray(t_ns, np.int64)
        n = t.size
        keep = np.zeros(n, bool)
        k = 0
        while k < n:
            if not self.held and self.t_ref is not None:
                # released without delay up to the first jump against the running maximum
                ref = np.maximum.accumulate(np.concatenate([[self.t_ref], t[k:]]))[:-1]
                d = t[k:] - ref
                j = np.flatnonzero((d > self.fwd_ns) | (d < -self.back_ns))
                stop = k + int(j[0]) if j.size else n
                if stop > k:
                    keep[k:stop] = True
                    self.t_ref = int(max(self.t_ref, t[k:stop].max()))
                    k = stop
                    continue
            for _, i in self.push(int(t[k]), k):
                keep[i] = True
            k += 1
        if final:
            self.flush()
        return keep


class GpsInputCheck:
    """Checks of GPS fix/velocity messages and the outage monitor (module docstring)."""

    def __init__(self, cfg: dict | None = None):
        c = {**DEFAULT_CONFIG, **(cfg or {})}
        self.frame_id = str(c['gps_expected_frame_id'])
        self.max_len = int(c['max_frame_id_length'])
        self.outage_ns = int(round(c['gps_outage_s'] * 1e9))
        self.late_ns = int(round((c['gps_max_late_s'] + c['imu_lag_s']) * 1e9))
        self.max_latency_ns = int(round(c['gps_max_latency_s'] * 1e9))
        n = int(c['gps_latency_messages'])
        # per stream (fixes, velocities): the recorded-stream form checks one stream after the other
        self.lateness_ns = {'fix': deque(maxlen=n), 'vel': deque(maxlen=n)}
        self.latency_ns = {'fix': 0, 'vel': 0}
        self.vel_frame_id = str(c['gps_vel_expected_frame_id'])
        self.vel_body_frames = frozenset(c['gps_vel_body_frame_ids'])
        self.counts: dict[str, int] = {}
        self.t_last_fix: int | None = None
        self.t_first_imu: int | None = None
        self.in_outage = False
        self.outages = 0

    def _count(self, kind: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1

    def _frame(self, frame_id: str, kinds: list) -> bool:
        if len(frame_id) > self.max_len:
            kinds.append('oversized_message')
            return False
        if not self.frame_id:
            self.frame_id = frame_id
        elif frame_id != self.frame_id:
            kinds.append('gps_wrong_frame_id')
            return False
        return True

    def _late(self, t_ns, newest_imu_ns, kinds: list, stream: str) -> bool:
        """A message this much older than the IMU already received is dropped: the processor would
        apply it at the current epoch with the position moved back along the velocity only (no
        curvature, the velocity itself not corrected), which in a turn is an error of metres.

        A receiver (or logger) whose every message trails the IMU by about the same time is not
        late message by message: the stream's sustained latency, the smallest lateness of its last
        ``gps_latency_messages`` messages (fixes and velocities each on their own), capped at
        ``gps_max_latency_s``, is added to the threshold once that many have been seen, so a
        constant 0.8 s delay costs the first few messages (dropped, ``gps_late``) and not the whole
        run. The smallest, because one message delayed further leaves it unchanged and is still
        dropped. Those accepted beyond the base threshold are counted as ``gps_latency_applied``."""
        if newest_imu_ns is None or t_ns is None:
            return False
        lateness = int(newest_imu_ns) - int(t_ns)
        recent = self.lateness_ns[stream]
        recent.append(lateness)
        if len(recent) == recent.maxlen:
            self.latency_ns[stream] = min(max(min(recent), 0), self.max_latency_ns)
        if lateness > self.late_ns + self.latency_ns[stream]:
            kinds.append('gps_late')
            return True
        if lateness > self.late_ns:
            kinds.append('gps_latency_applied')
        return False

    def check_fix(self, t_ns: int, lla, pos_var_enu, status: int, frame_id: str = '',
                  fallback_sigma=FALLBACK_SIGMA_ENU_M, newest_imu_ns: int | None = None):
        """``(accept, sigma_enu (3,), kinds)`` for one fix; ``lla`` rad/rad/m, ``pos_var_enu`` the
        covariance diagonal (m^2), ``status`` NavSatStatus (-1 NO_FIX); ``newest_imu_ns``: the newest
        IMU stamp received (late check, ``gps_max_late_s`` beyond ``imu_lag_s``)."""
        kinds: list = []
        sigma = np.asarray(fallback_sigma, float)
        ok = self._frame(frame_id, kinds)
        # what the fix is comes before when it came: a NaN fix is named nonfinite however late it
        # arrives (which depends on the receiving node's load, live)
        if ok:
            lla = np.asarray(lla, float)
            if int(status) < 0:
                kinds.append('gps_no_fix')
                ok = False
            elif not np.all(np.isfinite(lla)):
                kinds.append('gps_nonfinite')
                ok = False
            elif abs(lla[0]) > math.pi / 2 or abs(lla[1]) > 2 * math.pi or abs(lla[2]) > 1e6:
                kinds.append('gps_out_of_range')
                ok = False
        if ok and self._late(t_ns, newest_imu_ns, kinds, 'fix'):
            ok = False
            if self.t_last_fix is not None and int(t_ns) < self.t_last_fix:
                kinds.append('gps_out_of_order')
        if ok:
            var = np.asarray(pos_var_enu, float).reshape(3)
            good = np.isfinite(var) & (var > 0)
            if not good.all():
                kinds.append('gps_bad_covariance')
            sigma = np.where(good, np.sqrt(np.where(good, var, 1.0)), sigma)
            if self.t_last_fix is not None and int(t_ns) < self.t_last_fix:
                kinds.append('gps_out_of_order')
            else:
                self.t_last_fix = int(t_ns)
            if self.in_outage:
                self.in_outage = False
        for k in kinds:
            self._count(k)
        return ok, sigma, kinds

    def check_vel(self, vel_n, vel_var, frame_id: str | None = None, fallback_sigma=FALLBACK_SIGMA_VEL_MPS,
                  t_ns: int | None = None, newest_imu_ns: int | None = None):
        """``(accept, sigma (3,), kinds)`` for one velocity message (ENU m/s, variances (m/s)^2);
        ``frame_id`` None skips the frame checks. The velocity must be ENU: a body frame_id (or one
        other than ``gps_vel_frame_id`` when set) is rejected (``gps_vel_wrong_frame``); the
        antenna's frame is fine (drivers stamp their ENU velocity with it). ``t_ns`` and
        ``newest_imu_ns`` as in :meth:`check_fix`."""
        kinds: list = []
        vel = np.asarray(vel_n, float)
        ok = True
        if self._late(t_ns, newest_imu_ns, kinds, 'vel'):
            ok = False
        elif frame_id is not None and len(frame_id) > self.max_len:
            kinds.append('oversized_message')
            ok = False
        elif frame_id is not None and (frame_id != self.vel_frame_id if self.vel_frame_id
                                       else frame_id in self.vel_body_frames):
            kinds.append('gps_vel_wrong_frame')
            ok = False
        elif not np.all(np.isfinite(vel)):
            kinds.append('gps_vel_invalid')
            ok = False
        var = np.asarray(vel_var, float).reshape(3)
        good = np.isfinite(var) & (var > 0)
        if ok and not good.all():
            kinds.append('gps_bad_covariance')
        sigma = np.where(good, np.sqrt(np.where(good, var, 1.0)), float(fallback_sigma))
        for k in kinds:
            self._count(k)
        return ok, sigma, kinds

    def on_imu(self, t_ns: int) -> list:
        """IMU time advanced to ``t_ns``: ``['gps_outage']`` when an outage starts (once)."""
        t = int(t_ns)
        if self.t_first_imu is None:
            self.t_first_imu = t
        ref = self.t_last_fix if self.t_last_fix is not None else self.t_first_imu
        if not self.in_outage and t - ref > self.outage_ns:
            self.in_outage = True
            self.outages += 1
            self._count('gps_outage')
            return ['gps_outage']
        return []

    def on_imu_arrays(self, t_ns) -> list:
        """:meth:`on_imu` over the IMU stamps ``t_ns`` processed between two GPS messages (the
        reference stamp cannot change in between, so one comparison per sample)."""
        t = np.asarray(t_ns, np.int64).reshape(-1)
        if t.size == 0:
            return []
        if self.t_first_imu is None:
            self.t_first_imu = int(t[0])
        if self.in_outage:
            return []
        ref = self.t_last_fix if self.t_last_fix is not None else self.t_first_imu
        if np.any(t - ref > self.outage_ns):
            self.in_outage = True
            self.outages += 1
            self._count('gps_outage')
            return ['gps_outage']
        return []

    def check_stream(self, imu_t_ns, imu_arrival_ns, fix: dict | None, vel: dict | None = None,
                     fallback_sigma=FALLBACK_SIGMA_ENU_M, fallback_sigma_vel=FALLBACK_SIGMA_VEL_MPS):
        """The node's per-message checks over recorded streams: accept masks and sigmas of every
        fix and velocity message, with the same decisions and counts as the node.

        Arrival order is the record (log) time order of the messages: a GPS message logged at
        ``L`` arrives after every IMU sample released at a log time ``<= L`` (``imu_arrival_ns``,
        non-decreasing; a tie puts the IMU first), so its ``newest_imu_ns`` (late check) is the
        stamp of the last such sample, and the outage monitor sees the IMU stamps in between.
        Live, lateness is relative to the secondary node's own progress, which trails a replay by
        the chain's latency (up to the replayer's flow-control lead at rate 0, 3 s): a message late
        by less than that + ``imu_lag_s`` + ``gps_max_late_s`` may be accepted live and dropped
        here.

        Parameters
        ----------
        imu_t_ns, imu_arrival_ns : (m,) int64
            Stamps of the IMU samples the secondary node processes, in processing order, and the
            log time of the message whose arrival released each.
        fix : dict or None
            ``t_ns``, ``log_ns``, ``lla`` (n, 3) rad/rad/m, ``pos_var_enu`` (n, 3) m^2, ``status``,
            ``frame_id`` (n str).
        vel : dict or None
            ``t_ns``, ``log_ns``, ``vel_n`` (k, 3) m/s, ``vel_var`` (k, 3), ``frame_id`` (k str).

        Returns
        -------
        dict
            ``fix_ok`` (n,) bool, ``fix_sigma`` (n, 3) m, ``vel_ok`` (k,), ``vel_sigma`` (k, 3) m/s.
        """
        imu_t = np.asarray(imu_t_ns, np.int64).reshape(-1)
        arr = np.asarray(imu_arrival_ns, np.int64).reshape(-1)

        def newest(pos):
            return int(imu_t[pos - 1]) if pos > 0 else None

        out = {}
        if fix is not None:
            n = len(fix['t_ns'])
            ok, sig = np.zeros(n, bool), np.zeros((n, 3))
            order = np.argsort(np.asarray(fix['log_ns'], np.int64), kind='stable')
            pos = np.searchsorted(arr, np.asarray(fix['log_ns'], np.int64)[order], side='right')
            done = 0
            for k, p in zip(order.tolist(), pos.tolist()):
                self.on_imu_arrays(imu_t[done:p])
                done = max(done, p)
                ok[k], sig[k], _ = self.check_fix(int(fix['t_ns'][k]), fix['lla'][k],
                                                  fix['pos_var_enu'][k], int(fix['status'][k]),
                                                  fix['frame_id'][k], fallback_sigma,
                                                  newest_imu_ns=newest(p))
            self.on_imu_arrays(imu_t[done:])
            out['fix_ok'], out['fix_sigma'] = ok, sig
        else:
            self.on_imu_arrays(imu_t)
        if vel is not None:
            k_n = len(vel['t_ns'])
            ok, sig = np.zeros(k_n, bool), np.zeros((k_n, 3))
            pos = np.searchsorted(arr, np.asarray(vel['log_ns'], np.int64), side='right')
            for k in range(k_n):
                ok[k], sig[k], _ = self.check_vel(vel['vel_n'][k], vel['vel_var'][k],
                                                  vel['frame_id'][k], fallback_sigma_vel,
                                                  t_ns=int(vel['t_ns'][k]),
                                                  newest_imu_ns=newest(int(pos[k])))
            out['vel_ok'], out['vel_sigma'] = ok, sig
        return out

    def outage_s(self, t_ns: int) -> float:
        """Seconds without a valid fix at IMU time ``t_ns`` (0 when not in an outage)."""
        if not self.in_outage:
            return 0.0
        ref = self.t_last_fix if self.t_last_fix is not None else self.t_first_imu
        return (int(t_ns) - ref) * 1e-9
