"""The reference trajectory ``evaluate`` compares the navigation with, and its interpolation.

Three sources (docs/evaluation.md):

* the simulator's truth (``/limu/truth/odometry`` with the simulator parameters in the bag's
  metadata: ENU about the simulated start point, which the metadata gives);
* a topic of the bag (``--reference-topic``): ``sensor_msgs/NavSatFix`` (position only) or
  ``nav_msgs/Odometry`` (pose ENU/FLU per REP-103, twist in the child (body) frame). An Odometry
  pose is about an origin the message does not carry: ``--reference-origin``, or the bag's metadata
  when it says (the simulator's start point for its truth topic, the processing's navigation origin
  for ``/limu/nav/odometry``); otherwise a one-line error asks for it;
* a file (``--reference-file``): the generic reference CSV or a KF-GINS ``.nav`` file
  (:mod:`limu_damping.io.text`).

:class:`ReferenceTrack` interpolates the reference at the evaluated stamps: position linearly in ENU
about the reference's first point (then back to latitude, longitude, height), velocity linearly,
attitude by spherical linear interpolation (``scipy`` ``Slerp``). A stamp is evaluated only inside
the reference's time span and not inside a hole of the reference longer than
:data:`MAX_HOLE_PERIODS` of its median interval (interpolating across it would invent the motion).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from limu_damping.core.common import earth
from limu_damping.io.bag import BagError, BagReader
from limu_damping.io.text.series import ReferenceSeries
from limu_damping.offline.process import PROCESSING_KEY, SIMULATOR_KEY, read_custom_json
from limu_damping.params.exit_codes import BadInputError

__all__ = ['ReferenceTrack', 'ReferenceError', 'simulator_origin', 'reference_from_topic',
           'reference_from_file', 'simulator_truth_reference', 'parse_origin', 'MAX_HOLE_PERIODS',
           'TRUTH_ODOMETRY_TOPIC', 'REFERENCE_FORMATS', 'ReferenceOptions', 'load_reference']

MAX_HOLE_PERIODS = 3.0
TRUTH_ODOMETRY_TOPIC = '/limu/truth/odometry'
REFERENCE_FORMATS = ('csv', 'kf-gins')


class ReferenceError(BadInputError):
    """The reference cannot be used as given (bad input: exit 2); one line says why and what to
    give."""


def simulator_origin(reader: BagReader) -> np.ndarray | None:
    """The simulated start point (rad, rad, m) from the bag's simulator metadata, or None."""
    sim = read_custom_json(reader, SIMULATOR_KEY)
    if not sim or 'lat0_deg' not in sim:
        return None
    return np.array([np.radians(sim['lat0_deg']), np.radians(sim['lon0_deg']),
                     float(sim.get('alt0_m', 0.0))])


def parse_origin(text: str | None) -> np.ndarray | None:
    """``'LAT,LON,H'`` (deg, deg, m) as (rad, rad, m); None for None."""
    if text is None:
        return None
    try:
        lat, lon, h = (float(x) for x in str(text).split(','))
    except ValueError:
        raise ReferenceError(f'--reference-origin expects LAT,LON,H in degrees and metres, got '
                             f'{text!r}') from None
    if not (abs(lat) <= 90.0 and abs(lon) <= 360.0 and np.isfinite(h)):
        raise ReferenceError(f'--reference-origin {text!r} is out of range')
    return np.array([np.radians(lat), np.radians(lon), h])


def _odometry_origin(reader: BagReader, topic: str, origin) -> np.ndarray:
    if origin is not None:
        return np.asarray(origin, float)
    if topic == TRUTH_ODOMETRY_TOPIC:
        o = simulator_origin(reader)
        if o is not None:
            return o
    proc = read_custom_json(reader, PROCESSING_KEY)
    if topic == proc.get('secondary', {}).get('odometry_topic') and proc.get('nav_origin_lla'):
        return np.asarray(proc['nav_origin_lla'], float)
    raise ReferenceError(f'the ENU origin of {topic!r} is not in the bag: give --reference-origin '
                         'LAT,LON,H (degrees, metres)')


def reference_from_topic(reader: BagReader, topic: str, origin=None) -> ReferenceSeries:
    """The reference on ``topic`` of the bag (NavSatFix or Odometry; module docstring)."""
    info = reader.topics.get(topic)
    if info is None:
        raise ReferenceError(f'bag {reader.path} has no topic {topic!r} '
                             f'(topics: {", ".join(sorted(reader.topics))})')
    if info.msgtype == 'sensor_msgs/msg/NavSatFix':
        fix = reader.read_navsatfix(topic)
        ok = (fix['status'] >= 0) & np.all(np.isfinite(fix['lla']), axis=1)
        order = np.argsort(fix['t_ns'][ok], kind='stable')
        return ReferenceSeries(fix['t_ns'][ok][order], fix['lla'][ok][order],
                               source=f'topic {topic} (NavSatFix: position only)')
    if info.msgtype == 'nav_msgs/msg/Odometry':
        lla0 = _odometry_origin(reader, topic, origin)
        od = reader.read_odometry(topic)
        order = np.argsort(od['t_ns'], kind='stable')
        od = {k: v[order] for k, v in od.items()}
        rot = Rotation.from_quat(od['quat_nb'])
        lla = np.asarray(earth.enu_to_lla(od['pos_n'], lla0)).reshape(-1, 3)
        return ReferenceSeries(od['t_ns'], lla, rot.apply(od['vel_b']).reshape(-1, 3),
                               rot.as_quat().reshape(-1, 4),
                               source=f'topic {topic} (Odometry, ENU origin '
                                      f'{np.degrees(lla0[0]):.7f}, {np.degrees(lla0[1]):.7f}, '
                                      f'{lla0[2]:.3f} m)')
    raise ReferenceError(f'reference topic {topic!r} is {info.msgtype}; give a '
                         'sensor_msgs/msg/NavSatFix or nav_msgs/msg/Odometry topic')


def simulator_truth_reference(reader: BagReader) -> ReferenceSeries | None:
    """The simulator's truth trajectory, or None without truth or a simulator origin."""
    if TRUTH_ODOMETRY_TOPIC not in reader.topics or simulator_origin(reader) is None:
        return None
    ref = reference_from_topic(reader, TRUTH_ODOMETRY_TOPIC)
    ref.source = 'simulator truth (/limu/truth/odometry)'
    return ref


def reference_from_file(path, fmt: str = 'csv', *, nav_frame=None, body_frame=None,
                        time_offset_s: float = 0.0) -> ReferenceSeries:
    """A reference file of format ``fmt`` (``csv`` or ``kf-gins``)."""
    from limu_damping.io.text import csv_format, kfgins
    offset = int(round(time_offset_s * 1e9))
    if fmt == 'csv':
        return csv_format.read_reference_csv(path, nav_frame, body_frame, offset)
    if fmt == 'kf-gins':
        return kfgins.read_nav(path, offset)
    raise ReferenceError(f'unknown reference format {fmt!r} '
                         f'(known: {", ".join(REFERENCE_FORMATS)})')


class ReferenceTrack:
    """A :class:`ReferenceSeries` interpolated at arbitrary stamps (module docstring)."""

    def __init__(self, ref: ReferenceSeries):
        if len(ref) < 2:
            raise ReferenceError(f'the reference ({ref.source}) has {len(ref)} sample(s); at least '
                                 'two are needed to interpolate')
        self.ref = ref
        self.t = np.asarray(ref.t_ns, np.int64)
        self.lla0 = np.asarray(ref.lla[0], float)
        self.pos = np.asarray(earth.lla_to_enu(ref.lla, self.lla0)).reshape(-1, 3)
        self._slerp = (None if ref.quat_nb is None
                       else Slerp(self.t.astype(float), Rotation.from_quat(ref.quat_nb)))
        d = np.diff(self.t)
        self.period_ns = float(np.median(d))
        self._holes = [(int(self.t[i]), int(self.t[i + 1]))
                       for i in np.flatnonzero(d > MAX_HOLE_PERIODS * self.period_ns)]

    @property
    def has_velocity(self) -> bool:
        return self.ref.vel_enu is not None

    @property
    def has_attitude(self) -> bool:
        return self.ref.quat_nb is not None

    def covers(self, t_ns) -> np.ndarray:
        """Stamps inside the reference's span and outside its holes."""
        t_ns = np.asarray(t_ns, np.int64)
        ok = (t_ns >= self.t[0]) & (t_ns <= self.t[-1])
        for a, b in self._holes:
            ok &= ~((t_ns > a) & (t_ns < b))
        return ok

    @staticmethod
    def _interp(t_ns, t_ref, y):
        return np.stack([np.interp(t_ns, t_ref, y[:, j]) for j in range(y.shape[1])], axis=1)

    def at(self, t_ns):
        """``(lla, vel_enu or None, quat_nb or None)`` at ``t_ns`` (inside :meth:`covers`)."""
        t_ns = np.asarray(t_ns, np.int64)
        pos = self._interp(t_ns, self.t, self.pos)
        lla = np.asarray(earth.enu_to_lla(pos, self.lla0)).reshape(-1, 3)
        vel = None if self.ref.vel_enu is None else self._interp(t_ns, self.t, self.ref.vel_enu)
        quat = None if self._slerp is None else self._slerp(t_ns.astype(float)).as_quat()
        return lla, vel, quat


@dataclass(frozen=True)
class ReferenceOptions:
    """How ``evaluate`` / ``report`` were told to find the reference (all optional)."""

    topic: str | None = None
    file: str | None = None
    file_format: str = 'csv'
    origin: str | None = None                 # 'LAT,LON,H' (deg, deg, m) of an Odometry topic
    nav_frame: str | None = None              # a CSV file's frames, when its lines lack them
    body_frame: str | None = None
    time_offset_s: float = 0.0                # added to the file's times

    @property
    def given(self) -> bool:
        return self.topic is not None or self.file is not None


def load_reference(reader: BagReader, options: ReferenceOptions = ReferenceOptions()
                   ) -> ReferenceSeries | None:
    """The reference chosen by ``options``: the file, else the topic, else the simulator's truth
    (None when the bag has none)."""
    o = options
    if o.file is not None and o.topic is not None:
        raise ReferenceError('give --reference-topic or --reference-file, not both')
    if o.file is not None:
        if not Path(o.file).is_file():
            raise ReferenceError(f'reference file {o.file} does not exist')
        return reference_from_file(o.file, o.file_format, nav_frame=o.nav_frame,
                                   body_frame=o.body_frame, time_offset_s=o.time_offset_s)
    if o.topic is not None:
        return reference_from_topic(reader, o.topic, parse_origin(o.origin))
    try:
        return simulator_truth_reference(reader)
    except BagError:
        return None
