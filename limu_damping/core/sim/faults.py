"""Fault injection between the simulator (or a bag) and the nodes. Pure numpy.

A :class:`Fault` names one entry of :data:`FAULTS` with a start time and a duration (seconds from
the first IMU stamp of the stream). It is applied at three levels:

* :func:`apply_imu` -- IMU arrays ``(t_ns, dtheta_b, dv_b)``: values (NaN/Inf, spikes, a stuck or
  saturated gyro axis) and stamps (zero/negative/huge intervals, duplicated and reordered samples, a
  backwards time jump, gaps). Rows may be added (duplicates) or removed (gaps).
* :func:`apply_gps` -- GPS arrays (:class:`GpsStream`): NO_FIX, NaN position, a 100 m jump, a step,
  an outage, NaN/negative variances, and the *arrival* time of each message relative to the IMU
  (late, out of order), which the caller uses to interleave the two streams.
* :func:`imu_message_mask` + :func:`mutate_imu_fields` -- the fields only messages have (frame_id,
  orientation, covariance arrays, an oversized frame_id) as a dict of plain values; and
  :func:`malformed_cdr` -- a truncated serialized record for a topic.

:func:`combine` applies several faults in order. Each function returns new arrays (the inputs are
not modified), and the same fault on the same input always gives the same output (the jitter is drawn with a
fixed seed).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

__all__ = ['Fault', 'FaultSpec', 'FAULTS', 'GpsStream', 'apply_imu', 'apply_gps', 'combine',
           'imu_message_mask', 'mutate_imu_fields', 'malformed_cdr', 'OVERSIZED_FRAME_ID_BYTES',
           'GYRO_FULL_SCALE_RAD_S']

_NS = 1_000_000_000
#: full scale of the simulated gyro (rad/s): what a saturated axis reads (400 deg/s)
GYRO_FULL_SCALE_RAD_S = np.radians(400.0)
#: the largest stamp a header holds (int32 seconds), ns
MAX_HEADER_STAMP_NS = (2 ** 31 - 1) * _NS
#: length of the frame_id of an oversized message (1 MiB)
OVERSIZED_FRAME_ID_BYTES = 1 << 20


@dataclass(frozen=True)
class FaultSpec:
    """One kind of fault: where it acts, its default window and magnitude, and what it does."""

    name: str
    target: str            # 'imu' (arrays), 'imu_msg' (message fields), 'gps', 'wire' (serialized)
    duration_s: float      # default duration of the window (0: one sample / one fix)
    magnitude: float       # default size (units in ``description``)
    description: str


_F = FaultSpec
FAULTS: dict[str, FaultSpec] = {f.name: f for f in [
    _F('imu_nan', 'imu', 0.5, 0.0, 'NaN in one IMU field per sample (cycling gyro x,y,z, accel x,y,z)'),
    _F('imu_inf', 'imu', 0.5, 0.0, '+/-Inf in one IMU field per sample (cycling the six channels)'),
    _F('dt_zero', 'imu', 0.1, 0.0, 'stamp counter frozen: every sample in the window repeats the stamp '
                                    'of the first (zero interval, new data)'),
    _F('dt_negative', 'imu', 1.0, 0.5, 'every 50th sample stamped magnitude ms before its predecessor '
                                        '(negative interval)'),
    _F('dt_huge', 'imu', 0.0, 1e5, 'one sample stamped magnitude s in the future (huge interval), '
                                    'then normal stamps'),
    _F('duplicate', 'imu', 0.5, 0.0, 'every sample in the window sent twice (same stamp, same data)'),
    _F('reorder', 'imu', 1.0, 10.0, 'every magnitude-th pair of consecutive samples swapped'),
    _F('stamp_garbage', 'imu', 1.0, 0.0, 'two consecutive corrupt stamps (0, then the largest a header '
                                         'holds) every 100 ms: garbage that agrees with itself'),
    _F('stamp_jitter', 'imu', 20.0, 0.2, 'stamps in the window jittered uniformly by +/-magnitude ms '
                                          '(fixed seed), rates still averaged over the sensor period'),
    _F('time_jump_back', 'imu', 10.0, 5.0, 'stamps in the window shifted magnitude s back (clock jump '
                                           'back; forward again at the end)'),
    _F('gap_10ms', 'imu', 0.01, 0.0, 'samples of the window lost (10 ms)'),
    _F('gap_1s', 'imu', 1.0, 0.0, 'samples of the window lost (1 s)'),
    _F('gap_60s', 'imu', 60.0, 0.0, 'samples of the window lost (60 s)'),
    _F('spike', 'imu', 0.0, 2e-3, 'one spike of magnitude rad on gyro z (2 rad/s over 1 ms)'),
    _F('spike_burst', 'imu', 1.0, 2e-3, 'ten spikes of magnitude rad on gyro z, one per 100 ms'),
    _F('accel_bias_step', 'imu', 20.0, 30.0, 'magnitude m/s^2 added to accelerometer x over the window '
                                             '(the navigation diverges: detected, re-aligned)'),
    _F('stuck_axis', 'imu', 5.0, 0.0, 'gyro z holds its last non-zero increment over the window'),
    _F('saturated_axis', 'imu', 0.5, 0.0, 'gyro z reads +full scale (400 deg/s) over the window'),
    _F('wrong_frame_id', 'imu_msg', 1.0, 0.0, "IMU messages with frame_id 'wrong_frame'"),
    _F('imu_cov_nan', 'imu_msg', 1.0, 0.0, 'IMU covariance arrays full of NaN'),
    _F('imu_cov_negative', 'imu_msg', 1.0, 0.0, 'IMU covariance arrays with negative variances'),
    _F('imu_orientation_nan', 'imu_msg', 1.0, 0.0, 'IMU orientation quaternion of NaN'),
    _F('oversized', 'imu_msg', 1.0, 0.0, 'one IMU message per 100 ms with a 1 MiB frame_id'),
    _F('malformed', 'wire', 1.0, 0.0, 'one truncated serialized IMU record per 100 ms on the topic'),
    _F('gps_no_fix', 'gps', 10.0, 0.0, 'fixes with status NO_FIX (position still filled)'),
    _F('gps_nan', 'gps', 10.0, 0.0, 'fixes with NaN latitude/longitude/altitude (one field each)'),
    _F('gps_jump_100m', 'gps', 0.0, 100.0, 'one fix displaced magnitude m north'),
    _F('gps_step_20s', 'gps', 20.0, 20.0, 'fixes displaced magnitude m east for 20 s'),
    _F('gps_outage_300s', 'gps', 300.0, 0.0, 'no GPS message for 300 s'),
    _F('gps_late', 'gps', 30.0, 2.0, 'GPS messages arrive magnitude s after the IMU of their stamp'),
    _F('gps_out_of_order', 'gps', 30.0, 0.0, 'every second GPS fix arrives after the next one'),
    _F('gps_cov_nan', 'gps', 10.0, 0.0, 'fix and velocity covariances of NaN'),
    _F('gps_cov_negative', 'gps', 10.0, 0.0, 'fix and velocity covariances with negative variances'),
]}


@dataclass(frozen=True)
class Fault:
    """One fault: a :data:`FAULTS` name, the window ``[start_s, start_s + duration_s)`` in seconds
    from the first IMU stamp, and optional ``magnitude`` / ``axis`` overriding the defaults."""

    name: str
    start_s: float
    duration_s: float | None = None
    magnitude: float | None = None
    axis: int = 2

    def __post_init__(self):
        if self.name not in FAULTS:
            raise ValueError(f'unknown fault {self.name!r} (known: {", ".join(FAULTS)})')
        if self.duration_s is not None and self.duration_s < 0:
            raise ValueError(f'fault {self.name}: duration_s must be >= 0, got {self.duration_s}')
        if not 0 <= self.axis <= 2:
            raise ValueError(f'fault {self.name}: axis must be 0, 1 or 2, got {self.axis}')

    @property
    def spec(self) -> FaultSpec:
        return FAULTS[self.name]

    @property
    def target(self) -> str:
        return self.spec.target

    @property
    def dur(self) -> float:
        return self.spec.duration_s if self.duration_s is None else float(self.duration_s)

    @property
    def mag(self) -> float:
        return self.spec.magnitude if self.magnitude is None else float(self.magnitude)

    @property
    def end_s(self) -> float:
        return self.start_s + self.dur

    def window_ns(self, t0_ns: int) -> tuple[int, int]:
        """``[start, end)`` in absolute ns for a stream starting at ``t0_ns``."""
        a = int(t0_ns) + int(round(self.start_s * _NS))
        return a, a + int(round(self.dur * _NS))


def _in_window(t_ns, fault: Fault, t0_ns: int) -> np.ndarray:
    """Samples inside the window; a zero-duration window selects the first sample at/after start."""
    a, b = fault.window_ns(t0_ns)
    t_ns = np.asarray(t_ns)
    if b > a:
        return (t_ns >= a) & (t_ns < b)
    m = np.zeros(t_ns.shape, bool)
    k = int(np.searchsorted(t_ns, a, side='left'))
    if k < t_ns.size:
        m[k] = True
    return m


# ------------------------------------------------------------------------------------------ IMU

def apply_imu(t_ns, dtheta_b, dv_b, fault: Fault, t0_ns: int | None = None, wall_ns=None):
    """IMU arrays with ``fault`` applied: ``(t_ns, dtheta_b, dv_b)`` (new arrays), and ``wall_ns``
    (when given) with the same rows added, removed or swapped but its values unchanged.

    Parameters
    ----------
    t_ns : (n,) int64
        Sample end stamps (strictly increasing for the stamp faults' window arithmetic).
    dtheta_b, dv_b : (n, 3) float
        Angle (rad) and velocity (m/s) increments.
    fault : Fault
        An ``'imu'`` fault (others return the arrays unchanged, copied).
    t0_ns : int, optional
        Origin of the fault's times (default ``t_ns[0]``).
    wall_ns : (n,) int64, optional
        When each sample reaches the node (the original stamps): a stamp fault changes ``t_ns`` only.
    """
    if wall_ns is not None:
        # the wall clock rides along as a 4th column of dv (exact: ns < 2^53)
        extra = np.column_stack([np.asarray(dv_b, float).reshape(-1, 3), np.asarray(wall_ns, float)])
        t, th, wl = _apply_imu(t_ns, dtheta_b, extra, fault, t0_ns)
        return t, th, wl[:, :3].copy(), np.rint(wl[:, 3]).astype(np.int64)
    return _apply_imu(t_ns, dtheta_b, np.asarray(dv_b, float).reshape(-1, 3), fault, t0_ns)


def _apply_imu(t_ns, dtheta_b, dv_b, fault: Fault, t0_ns):
    t = np.array(t_ns, dtype=np.int64)
    th = np.array(dtheta_b, dtype=float).reshape(-1, 3)
    dv = np.array(dv_b, dtype=float)            # (n, 3), or (n, 4) with the wall clock
    if fault.target != 'imu' or t.size == 0:
        return t, th, dv
    t0 = int(t[0]) if t0_ns is None else int(t0_ns)
    w = _in_window(t, fault, t0)
    idx = np.flatnonzero(w)
    name, ax, mag = fault.name, fault.axis, fault.mag
    dt_nom = int(np.median(np.diff(t[:min(t.size, 1001)]))) if t.size > 1 else 1_000_000
    if idx.size == 0:
        return t, th, dv
    if name in ('imu_nan', 'imu_inf'):
        for j, k in enumerate(idx):
            ch = j % 6
            val = np.nan if name == 'imu_nan' else (np.inf if j % 2 == 0 else -np.inf)
            if ch < 3:
                th[k, ch] = val
            else:
                dv[k, ch - 3] = val
    elif name == 'dt_zero':
        t[idx] = t[idx[0]]
    elif name == 'dt_negative':
        for k in idx[::50]:
            if k > 0:
                t[k] = t[k - 1] - int(round(mag * 1e6))
    elif name == 'dt_huge':
        t[idx[0]] = t[idx[0]] + int(round(mag * _NS))
    elif name == 'duplicate':
        rep = np.ones(t.size, np.int64)
        rep[idx] = 2
        t, th, dv = np.repeat(t, rep), np.repeat(th, rep, axis=0), np.repeat(dv, rep, axis=0)
    elif name == 'reorder':
        step = max(int(mag), 2)
        for k in idx[::step]:
            if k + 1 < t.size and w[k + 1]:
                for arr in (t, th, dv):
                    arr[[k, k + 1]] = arr[[k + 1, k]]
    elif name == 'stamp_garbage':
        period = max(int(round(0.1 * _NS / dt_nom)), 2)
        for k in idx[::period]:
            t[k] = 0
            if k + 1 < t.size:
                t[k + 1] = MAX_HEADER_STAMP_NS
    elif name == 'stamp_jitter':
        jit_ns = int(round(mag * 1e6))
        t[idx] += np.random.default_rng(idx.size).integers(-jit_ns, jit_ns + 1, idx.size)
    elif name == 'time_jump_back':
        t[idx] -= int(round(mag * _NS))
    elif name in ('gap_10ms', 'gap_1s', 'gap_60s'):
        keep = ~w
        t, th, dv = t[keep], th[keep], dv[keep]
    elif name == 'spike':
        th[idx[0], ax] += mag
    elif name == 'spike_burst':
        period = int(round(0.1 * _NS / dt_nom))
        for k in idx[::max(period, 1)][:10]:
            th[k, ax] += mag
    elif name == 'accel_bias_step':
        dv[idx, 0] += mag * dt_nom * 1e-9
    elif name == 'stuck_axis':
        prior = th[:idx[0] + 1, ax]
        nz = np.flatnonzero(prior != 0.0)
        val = prior[nz[-1]] if nz.size else 2 * np.finfo(float).eps   # a held register
        th[idx, ax] = val
    elif name == 'saturated_axis':
        th[idx, ax] = GYRO_FULL_SCALE_RAD_S * dt_nom * 1e-9
    return t, th, dv


# ------------------------------------------------------------------------------------------ GPS

@dataclass
class GpsStream:
    """GPS messages as arrays: fix ``t_ns`` (m,), ``lla`` (m, 3) rad/m, ``pos_var_enu`` (m, 3) m^2,
    ``status`` (m,) NavSatStatus, velocity ``vel_n`` (m, 3) ENU m/s, ``vel_var`` (m, 3) (m/s)^2
    (same stamps), ``arrival_ns`` (m,): when the message reaches the node, as the stamp of the IMU
    sample after which it arrives (``t_ns`` = on time), and ``has_vel`` (m,) bool."""

    t_ns: np.ndarray
    lla: np.ndarray
    pos_var_enu: np.ndarray
    status: np.ndarray
    vel_n: np.ndarray
    vel_var: np.ndarray
    arrival_ns: np.ndarray = None
    has_vel: np.ndarray = None

    def __post_init__(self):
        self.t_ns = np.asarray(self.t_ns, np.int64)
        if self.arrival_ns is None:
            self.arrival_ns = self.t_ns.copy()
        if self.has_vel is None:
            self.has_vel = np.ones(self.t_ns.size, bool)

    @classmethod
    def from_simulator(cls, gps) -> 'GpsStream':
        """From :class:`limu_damping.core.sim.simulator` GPS arrays (sigmas -> variances)."""
        return cls(np.array(gps.t_ns, np.int64), np.array(gps.lla, float),
                   np.array(gps.sigma_pos_enu, float) ** 2, np.array(gps.status, np.int64),
                   np.array(gps.vel_n, float), np.broadcast_to(np.asarray(gps.sigma_vel, float) ** 2,
                                                               (len(gps.t_ns), 3)).copy())

    def copy(self) -> 'GpsStream':
        return GpsStream(*(np.array(getattr(self, f)) for f in
                           ('t_ns', 'lla', 'pos_var_enu', 'status', 'vel_n', 'vel_var', 'arrival_ns',
                            'has_vel')))

    def select(self, keep) -> 'GpsStream':
        keep = np.asarray(keep)
        return GpsStream(*(np.array(getattr(self, f))[keep] for f in
                           ('t_ns', 'lla', 'pos_var_enu', 'status', 'vel_n', 'vel_var', 'arrival_ns',
                            'has_vel')))


def _north_east_rad(lla, d_north_m: float, d_east_m: float):
    """Latitude/longitude offsets (rad) of a displacement (spherical approximation, < 1e-3 relative)."""
    r = 6378137.0 + lla[..., 2]
    return d_north_m / r, d_east_m / (r * np.cos(lla[..., 0]))


def apply_gps(gps: GpsStream, fault: Fault, t0_ns: int) -> GpsStream:
    """GPS stream with a ``'gps'`` fault applied (others: a copy). ``t0_ns``: origin of the times."""
    g = gps.copy()
    if fault.target != 'gps' or g.t_ns.size == 0:
        return g
    w = _in_window(g.t_ns, fault, t0_ns)
    idx = np.flatnonzero(w)
    name, mag = fault.name, fault.mag
    if name == 'gps_no_fix':
        g.status[idx] = -1                      # NavSatStatus.STATUS_NO_FIX
        g.has_vel[idx] = False
    elif name == 'gps_nan':
        for j, k in enumerate(idx):
            g.lla[k, j % 3] = np.nan
    elif name in ('gps_jump_100m', 'gps_step_20s'):
        sel = idx[:1] if name == 'gps_jump_100m' else idx
        dn, de = (mag, 0.0) if name == 'gps_jump_100m' else (0.0, mag)
        dlat, dlon = _north_east_rad(g.lla[sel], dn, de)
        g.lla[sel, 0] += dlat
        g.lla[sel, 1] += dlon
    elif name == 'gps_outage_300s':
        return g.select(~w)
    elif name == 'gps_late':
        g.arrival_ns[idx] += int(round(mag * _NS))
    elif name == 'gps_out_of_order':
        # fix k (every second one) arrives just after fix k+1
        for k in idx[::2]:
            if k + 1 < g.t_ns.size:
                g.arrival_ns[k] = g.arrival_ns[k + 1] + 1
    elif name == 'gps_cov_nan':
        g.pos_var_enu[idx] = np.nan
        g.vel_var[idx] = np.nan
    elif name == 'gps_cov_negative':
        g.pos_var_enu[idx] = -np.abs(g.pos_var_enu[idx]) - 1.0
        g.vel_var[idx] = -np.abs(g.vel_var[idx]) - 0.01
    return g


# ------------------------------------------------------------------------------ message fields

def imu_message_mask(t_ns, fault: Fault, t0_ns: int | None = None) -> np.ndarray:
    """Which IMU messages an ``'imu_msg'`` / ``'wire'`` fault mutates (bool per sample)."""
    t = np.asarray(t_ns, np.int64)
    if fault.target not in ('imu_msg', 'wire') or t.size == 0:
        return np.zeros(t.size, bool)
    t0 = int(t[0]) if t0_ns is None else int(t0_ns)
    w = _in_window(t, fault, t0)
    if fault.name in ('oversized', 'malformed'):
        idx = np.flatnonzero(w)
        dt = int(np.median(np.diff(t[:min(t.size, 1001)]))) if t.size > 1 else 1_000_000
        sel = np.zeros_like(w)
        sel[idx[::max(int(round(0.1 * _NS / dt)), 1)]] = True
        return sel
    return w


def mutate_imu_fields(fields: dict, fault: Fault) -> dict:
    """A copy of an Imu message's non-array fields with an ``'imu_msg'`` fault applied.

    ``fields`` keys: ``frame_id`` (str), ``orientation`` (4,) xyzw, ``orientation_covariance``,
    ``angular_velocity_covariance``, ``linear_acceleration_covariance`` (9,) row-major.
    """
    f = {k: (np.array(v, float) if k != 'frame_id' else v) for k, v in fields.items()}
    name = fault.name
    if name == 'wrong_frame_id':
        f['frame_id'] = 'wrong_frame'
    elif name == 'imu_cov_nan':
        for k in ('orientation_covariance', 'angular_velocity_covariance',
                  'linear_acceleration_covariance'):
            f[k] = np.full(9, np.nan)
    elif name == 'imu_cov_negative':
        for k in ('angular_velocity_covariance', 'linear_acceleration_covariance'):
            c = np.zeros(9)
            c[[0, 4, 8]] = -1e-6
            f[k] = c
    elif name == 'imu_orientation_nan':
        f['orientation'] = np.full(4, np.nan)
    elif name == 'oversized':
        f['frame_id'] = 'x' * OVERSIZED_FRAME_ID_BYTES
    return f


def malformed_cdr(record: bytes, k: int = 0) -> bytes:
    """A malformed serialized record: ``record`` truncated (alternately to its 4-byte CDR header and
    to half its length, by ``k``), as a broken publisher or a corrupted transport would send it."""
    record = bytes(record)
    return record[:4] if k % 2 == 0 else record[:len(record) // 2]


# ------------------------------------------------------------------------------------ combined

@dataclass
class FaultedStreams:
    """IMU arrays, the IMU message-field mask per fault, and the GPS stream after all faults."""

    t_ns: np.ndarray
    dtheta_b: np.ndarray
    dv_b: np.ndarray
    gps: GpsStream
    msg_faults: list = field(default_factory=list)      # [(Fault, mask over the final samples)]
    wall_ns: np.ndarray | None = None                   # arrival of each sample (see apply_imu)


def combine(t_ns, dtheta_b, dv_b, gps: GpsStream, faults, t0_ns: int | None = None,
            wall_ns=None) -> FaultedStreams:
    """Apply several faults in order (IMU stamp/value faults, then message masks, then GPS).

    Message masks are computed on the final IMU stamps, so they stay aligned with the samples when
    an earlier fault adds or removes rows.
    """
    t0 = int(np.asarray(t_ns)[0]) if t0_ns is None else int(t0_ns)
    t, th, dv = np.asarray(t_ns, np.int64), np.asarray(dtheta_b, float), np.asarray(dv_b, float)
    wall = None if wall_ns is None else np.asarray(wall_ns, np.int64)
    for f in faults:
        if f.target == 'imu':
            if wall is None:
                t, th, dv = apply_imu(t, th, dv, f, t0)
            else:
                t, th, dv, wall = apply_imu(t, th, dv, f, t0, wall_ns=wall)
    g = gps
    for f in faults:
        if f.target == 'gps':
            g = apply_gps(g, f, t0)
    if not any(f.target == 'gps' for f in faults):
        g = gps.copy()
    msgs = [(f, imu_message_mask(t, f, t0)) for f in faults if f.target in ('imu_msg', 'wire')]
    return FaultedStreams(np.array(t), np.array(th), np.array(dv), g, msgs,
                          None if wall is None else np.array(wall))


def default_fault(name: str, start_s: float) -> Fault:
    """The fault ``name`` with its default duration and magnitude, starting at ``start_s``."""
    return Fault(name, start_s)


def shifted(fault: Fault, start_s: float) -> Fault:
    """``fault`` moved to ``start_s``."""
    return replace(fault, start_s=start_s)
