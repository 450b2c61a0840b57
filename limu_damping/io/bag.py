"""rosbag2 (MCAP) bags through rosbags: the topic table, a bulk writer and a whole-array reader.

No ROS graph is needed: bags are written and read with ``rosbags`` (typestore ``ROS2_JAZZY``), and
``ros2 bag info/play`` and Foxglove open them. High-rate Imu streams go through the numpy CDR codec
(:mod:`limu_damping.io.imu_cdr`) and bulk MCAP records (:mod:`limu_damping.io.mcap_fast`); low-rate
topics use rosbags' per-message serializer.

Units at this edge: NavSatFix carries degrees and metres (REP-145 / sensor_msgs), everything else
SI; arrays going in and coming out use the project convention (``lla`` in rad, rad, m).
"""
from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Sequence

import numpy as np
from rosbags.rosbag2 import Reader, StoragePlugin
from rosbags.typesys import Stores, get_typestore

from limu_damping.io import imu_cdr, mcap_fast

#: Default topic names (all are node parameters) and their message types.
TOPICS: dict[str, str] = {
    '/limu/imu/raw': 'sensor_msgs/msg/Imu',
    '/limu/imu/corrected': 'sensor_msgs/msg/Imu',
    '/limu/drift': 'geometry_msgs/msg/Vector3Stamped',
    '/gps/fix': 'sensor_msgs/msg/NavSatFix',
    '/gps/vel': 'geometry_msgs/msg/TwistWithCovarianceStamped',
    '/limu/truth/odometry': 'nav_msgs/msg/Odometry',
    '/limu/truth/drift': 'geometry_msgs/msg/Vector3Stamped',
    '/limu/truth/accel_bias': 'geometry_msgs/msg/Vector3Stamped',
    '/limu/truth/angle': 'geometry_msgs/msg/Vector3Stamped',
    '/limu/nav/odometry': 'nav_msgs/msg/Odometry',
    '/limu/nav/fix': 'sensor_msgs/msg/NavSatFix',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/clock': 'rosgraph_msgs/msg/Clock',
}

#: Topics the simulator publishes (node and ``limu-damping simulate`` alike).
SIMULATOR_TOPICS = ('/limu/imu/raw', '/gps/fix', '/gps/vel', '/limu/truth/odometry',
                    '/limu/truth/drift', '/limu/truth/accel_bias', '/limu/truth/angle', '/clock')

IMU_FRAME = 'limu_link'
WORLD_FRAME = 'enu'
GPS_FRAME = 'gps'

NAVSAT_COVARIANCE_TYPE_DIAGONAL_KNOWN = 2
NAVSAT_SERVICE_GPS = 1

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
_T = TYPESTORE.types


class BagError(ValueError):
    """A bag cannot be written or read; the message says why in one line."""


def stamp(t_ns: int):
    """rosbags ``builtin_interfaces/msg/Time`` from int64 nanoseconds (floor semantics)."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return _T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec)


def stamp_ns(time_msg) -> int:
    """int64 nanoseconds of a ``builtin_interfaces/msg/Time`` (rosbags or rclpy)."""
    return int(time_msg.sec) * 1_000_000_000 + int(time_msg.nanosec)


def _header(t_ns: int, frame_id: str):
    return _T['std_msgs/msg/Header'](stamp=stamp(t_ns), frame_id=frame_id)


def _vec3(v):
    return _T['geometry_msgs/msg/Vector3'](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _cov_rows(value, n: int, width: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape in ((), (width,)):
        return np.broadcast_to(arr, (n, width))
    if arr.shape != (n, width):
        raise ValueError(f'{name} must have shape ({width},) or ({n}, {width}), got {arr.shape}')
    return arr


# --------------------------------------------------------------------------------------- writing

class BagWriter:
    """Write a rosbag2 bag (MCAP storage, ``metadata.yaml``) from whole arrays.

    Parameters
    ----------
    path : str or Path
        Output directory (the bag). It must not exist unless ``overwrite``.
    overwrite : bool
        Remove an existing ``path`` first. Only a directory that looks like a bag (has a
        ``metadata.yaml`` or ``*.mcap``/``*.db3``) or is empty is removed; anything else is refused.
    chunk_bytes : int
        MCAP chunk size (uncompressed).
    compress : bool
        zstd-compress the MCAP chunks (rosbags "storage" compression; ``ros2 bag`` reads it).

    Use as a context manager; the bag is finalized (summary, metadata.yaml) on exit, also after an
    exception so that what was written stays readable.
    """

    def __init__(self, path: str | Path, *, overwrite: bool = False,
                 chunk_bytes: int = 4 * 2**20, compress: bool = False) -> None:
        self.path = Path(path)
        if self.path.exists() or self.path.is_symlink():
            if not overwrite:
                raise BagError(f'output {self.path} exists; not overwriting (use --overwrite)')
            _remove_bag_dir(self.path)
        if not self.path.parent.is_dir():
            raise BagError(f'parent directory {self.path.parent} does not exist')
        self._writer = mcap_fast.BulkWriter(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._chunk_bytes = int(chunk_bytes)
        if compress:
            from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._conns: dict[str, Any] = {}
        self._open = False

    # context management ------------------------------------------------------------------------
    def open(self) -> 'BagWriter':
        """Create the bag directory and storage file."""
        try:
            self._writer.open()
        except Exception as exc:  # noqa: BLE001 - e.g. the directory appeared meanwhile
            raise BagError(f'cannot create bag {self.path}: {_one_line(exc)}') from None
        self._writer.storage.chunk_bytes = self._chunk_bytes
        self._open = True
        return self

    def close(self) -> None:
        """Write the MCAP summary and ``metadata.yaml``."""
        if self._open:
            self._open = False
            self._writer.close()

    def __enter__(self) -> 'BagWriter':
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # low level ---------------------------------------------------------------------------------
    def set_custom_data(self, key: str, value: str) -> None:
        """A string in metadata.yaml ``custom_data`` (e.g. the parameters that made the bag)."""
        self._writer.set_custom_data(key, str(value))

    def connection(self, topic: str, msgtype: str | None = None):
        """The rosbags connection of ``topic`` (created on first use; type from :data:`TOPICS`)."""
        conn = self._conns.get(topic)
        if conn is None:
            if msgtype is None:
                if topic not in TOPICS:
                    raise BagError(f'unknown topic {topic!r}: give its message type')
                msgtype = TOPICS[topic]
            conn = self._writer.add_connection(topic, msgtype, typestore=TYPESTORE)
            self._conns[topic] = conn
        elif msgtype is not None and conn.msgtype != msgtype:
            raise BagError(f'topic {topic!r} already has type {conn.msgtype}, not {msgtype}')
        return conn

    def write_raw(self, topic: str, t_ns: int, data: bytes, msgtype: str | None = None) -> None:
        """One pre-serialized CDR message at bag time ``t_ns``."""
        self._writer.write(self.connection(topic, msgtype), int(t_ns), data)

    def write_records(self, topic: str, t_ns: np.ndarray, records: np.ndarray,
                      msgtype: str | None = None) -> None:
        """Equal-size pre-serialized records ``(n, size)`` uint8 at bag times ``t_ns`` (bulk)."""
        self._writer.write_many(self.connection(topic, msgtype), np.asarray(t_ns, np.int64),
                                records)

    def write_msg(self, topic: str, t_ns: int, msg: Any) -> None:
        """One rosbags message object (its type from the object)."""
        msgtype = msg.__msgtype__
        self.write_raw(topic, t_ns, bytes(TYPESTORE.serialize_cdr(msg, msgtype)), msgtype)

    # typed bulk writers ------------------------------------------------------------------------
    def write_imu(self, t_ns, angular_velocity, linear_acceleration, *, topic='/limu/imu/raw',
                  frame_id=IMU_FRAME, angular_velocity_covariance=None,
                  linear_acceleration_covariance=None) -> None:
        """Imu messages stamped ``t_ns`` (header = bag time), rates in rad/s and m/s^2.

        Orientation is identity with ``orientation_covariance[0] = -1`` (REP-145: not provided).
        """
        rec = imu_cdr.encode_imu(t_ns, angular_velocity, linear_acceleration, frame_id=frame_id,
                                 angular_velocity_covariance=angular_velocity_covariance,
                                 linear_acceleration_covariance=linear_acceleration_covariance)
        self.write_records(topic, t_ns, rec, imu_cdr.IMU_MSGTYPE)

    def write_imu_increments(self, t_ns, dtheta_b, dv_b, dt_s: float, **kw) -> None:
        """Imu messages from increments: rates = increment / ``dt_s`` (nominal sample interval)."""
        self.write_imu(t_ns, np.asarray(dtheta_b) / dt_s, np.asarray(dv_b) / dt_s, **kw)

    def write_navsatfix(self, t_ns, lla, sigma_enu, status=None, *, topic='/gps/fix',
                        frame_id=GPS_FRAME) -> None:
        """NavSatFix: ``lla`` (rad, rad, m) written in degrees; covariance diag(sigma_enu^2)."""
        t_ns = np.asarray(t_ns, np.int64)
        n = t_ns.size
        lla = np.asarray(lla, np.float64).reshape(n, 3)
        sigma = _cov_rows(sigma_enu, n, 3, 'sigma_enu')
        status = np.zeros(n, np.int8) if status is None else np.broadcast_to(status, (n,))
        cov = np.zeros((n, 9))
        cov[:, [0, 4, 8]] = sigma ** 2
        lla_deg = np.c_[np.degrees(lla[:, 0]), np.degrees(lla[:, 1]), lla[:, 2]]
        rec = imu_cdr.encode_navsatfix(t_ns, frame_id, np.asarray(status, np.int8),
                                       NAVSAT_SERVICE_GPS, lla_deg, cov,
                                       NAVSAT_COVARIANCE_TYPE_DIAGONAL_KNOWN)
        self.write_records(topic, t_ns, rec, 'sensor_msgs/msg/NavSatFix')

    def write_twist_cov(self, t_ns, vel_n, sigma_vel, *, topic='/gps/vel',
                        frame_id=WORLD_FRAME) -> None:
        """TwistWithCovarianceStamped with linear = ``vel_n`` (ENU, m/s), angular = 0.

        The angular part is not measured: its variances are set to 1e12 (rad/s)^2 ("unknown").
        """
        t_ns = np.asarray(t_ns, np.int64)
        n = t_ns.size
        vel_n = np.asarray(vel_n, np.float64).reshape(n, 3)
        sigma = _cov_rows(sigma_vel, n, 3, 'sigma_vel')
        doubles = np.zeros((n, 42))
        doubles[:, 0:3] = vel_n                       # twist.linear; twist.angular stays 0
        doubles[:, 6 + 0] = sigma[:, 0] ** 2          # covariance (6x6 row-major) diagonal
        doubles[:, 6 + 7] = sigma[:, 1] ** 2
        doubles[:, 6 + 14] = sigma[:, 2] ** 2
        doubles[:, 6 + 21] = doubles[:, 6 + 28] = doubles[:, 6 + 35] = 1e12
        self.write_records(topic, t_ns, imu_cdr.encode_stamped_doubles(t_ns, frame_id, doubles),
                           'geometry_msgs/msg/TwistWithCovarianceStamped')

    def write_odometry(self, t_ns, pos_n, quat_nb, vel_b, omega_b, *, topic='/limu/truth/odometry',
                       frame_id=WORLD_FRAME, child_frame_id=IMU_FRAME, pose_covariance=None,
                       twist_covariance=None) -> None:
        """Odometry: pose = ENU position (m) and ``quat_nb`` (xyzw); twist in the body frame."""
        t_ns = np.asarray(t_ns, np.int64)
        n = t_ns.size
        pos_n, quat_nb = _cov_rows(pos_n, n, 3, 'pos_n'), _cov_rows(quat_nb, n, 4, 'quat_nb')
        vel_b, omega_b = _cov_rows(vel_b, n, 3, 'vel_b'), _cov_rows(omega_b, n, 3, 'omega_b')
        pc = _cov_rows(np.zeros(36) if pose_covariance is None else pose_covariance, n, 36,
                       'pose_covariance')
        tc = _cov_rows(np.zeros(36) if twist_covariance is None else twist_covariance, n, 36,
                       'twist_covariance')
        doubles = np.empty((n, 85))
        doubles[:, 0:3], doubles[:, 3:7], doubles[:, 7:43] = pos_n, quat_nb, pc
        doubles[:, 43:46], doubles[:, 46:49], doubles[:, 49:85] = vel_b, omega_b, tc
        self.write_records(topic, t_ns, imu_cdr.encode_stamped_doubles(
            t_ns, frame_id, doubles, child_frame_id=child_frame_id), 'nav_msgs/msg/Odometry')

    def write_vector3(self, t_ns, xyz, *, topic: str, frame_id=IMU_FRAME) -> None:
        """Vector3Stamped messages (e.g. drift in rad/s, angle in rad)."""
        t_ns = np.asarray(t_ns, np.int64)
        xyz = np.asarray(xyz, np.float64).reshape(t_ns.size, 3)
        self.write_records(topic, t_ns, imu_cdr.encode_stamped_doubles(t_ns, frame_id, xyz),
                           'geometry_msgs/msg/Vector3Stamped')

    def write_clock(self, t_ns) -> None:
        """rosgraph_msgs/Clock messages at each ``t_ns``."""
        t_ns = np.asarray(t_ns, np.int64).reshape(-1)
        sec, nsec = imu_cdr.stamp_split(t_ns)
        rec = np.zeros((t_ns.size, 12), np.uint8)    # CDR_LE header, int32 sec, uint32 nanosec
        rec[:, 1] = 1
        rec[:, 4:8] = sec.astype('<i4').view(np.uint8).reshape(-1, 4)
        rec[:, 8:12] = nsec.astype('<u4').view(np.uint8).reshape(-1, 4)
        self.write_records('/clock', t_ns, rec, 'rosgraph_msgs/msg/Clock')

    def write_diagnostics(self, t_ns: int, statuses: Sequence[Mapping[str, Any]], *,
                          topic='/diagnostics') -> None:
        """One DiagnosticArray; each status a mapping with name, level (0..3), message, values."""
        DA = _T['diagnostic_msgs/msg/DiagnosticArray']
        DS, KV = _T['diagnostic_msgs/msg/DiagnosticStatus'], _T['diagnostic_msgs/msg/KeyValue']
        status_msgs = [DS(level=int(s.get('level', 0)), name=str(s['name']),
                          message=str(s.get('message', '')),
                          hardware_id=str(s.get('hardware_id', '')),
                          values=[KV(key=str(k), value=str(v)) for k, v in
                                  dict(s.get('values', {})).items()])
                       for s in statuses]
        self.write_msg(topic, t_ns, DA(header=_header(t_ns, ''), status=status_msgs))


def _remove_bag_dir(path: Path) -> None:
    """Remove an existing output for ``overwrite``, refusing to delete what is not a bag."""
    if path.is_symlink() or path.is_file():
        raise BagError(f'output {path} exists and is not a bag directory; not removing it')
    entries = list(path.iterdir())
    looks_like_bag = (path / 'metadata.yaml').exists() or any(
        e.suffix in ('.mcap', '.db3') for e in entries)
    if entries and not looks_like_bag:
        raise BagError(f'output {path} exists and does not look like a bag; not removing it')
    shutil.rmtree(path)


# --------------------------------------------------------------------------------------- reading

@dataclass
class TopicInfo:
    """A topic of a bag: message type and message count."""

    name: str
    msgtype: str
    count: int


class BagReader:
    """Read a rosbag2 bag: metadata, generic message iteration, and whole arrays per topic.

    Parameters
    ----------
    path : str or Path
        Bag directory (with ``metadata.yaml``).

    Raises
    ------
    BagError
        Missing directory or metadata.yaml, unknown storage, damaged or truncated file (one line).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise BagError(f'cannot read bag {self.path}: not a directory')
        if not (self.path / 'metadata.yaml').is_file():
            raise BagError(f'cannot read bag {self.path}: metadata.yaml is missing')
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except Exception as exc:  # noqa: BLE001 - rosbags raises several types; say it in one line
            raise BagError(f'cannot read bag {self.path}: {_one_line(exc)}') from None

    def close(self) -> None:
        """Close the files."""
        self._reader.close()

    def __enter__(self) -> 'BagReader':
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # metadata ----------------------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Topic name -> :class:`TopicInfo`."""
        out: dict[str, TopicInfo] = {}
        for c in self._reader.connections:
            info = out.get(c.topic)
            if info is None:
                out[c.topic] = TopicInfo(c.topic, c.msgtype, c.msgcount)
            else:
                info.count += c.msgcount
        return out

    @property
    def custom_data(self) -> dict[str, str]:
        """metadata.yaml ``custom_data`` (empty if none)."""
        import yaml
        try:
            doc = yaml.safe_load((self.path / 'metadata.yaml').read_text())
            return dict(doc['rosbag2_bagfile_information'].get('custom_data') or {})
        except (OSError, KeyError, TypeError, yaml.YAMLError):
            return {}

    @property
    def start_ns(self) -> int:
        """Earliest message time (ns)."""
        return int(self._reader.start_time)

    @property
    def end_ns(self) -> int:
        """Latest message time (ns), inclusive."""
        return int(self._reader.end_time) - 1

    @property
    def message_count(self) -> int:
        """Total number of messages."""
        return int(self._reader.message_count)

    def _conns(self, topics: Iterable[str] | None):
        if topics is None:
            return list(self._reader.connections)
        topics = set(topics)
        unknown = topics - set(self.topics)
        if unknown:
            raise BagError(f'bag {self.path} has no topic {sorted(unknown)[0]!r} '
                           f'(topics: {", ".join(sorted(self.topics))})')
        return [c for c in self._reader.connections if c.topic in topics]

    # generic iteration -------------------------------------------------------------------------
    def raw_messages(self, topics: Iterable[str] | None = None,
                     start_ns: int | None = None, stop_ns: int | None = None
                     ) -> Iterator[tuple[str, str, int, bytes]]:
        """Yield ``(topic, msgtype, log_t_ns, cdr_bytes)`` in log-time order."""
        conns = self._conns(topics)
        try:
            for conn, t, raw in self._reader.messages(connections=conns, start=start_ns,
                                                       stop=stop_ns):
                yield conn.topic, conn.msgtype, t, raw
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001 - damaged data: one line naming the bag
            raise BagError(f'cannot read bag {self.path}: {_one_line(exc)}') from None

    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 stop_ns: int | None = None) -> Iterator[tuple[str, int, Any]]:
        """Yield ``(topic, log_t_ns, msg)`` with rosbags message objects, in log-time order."""
        for topic, msgtype, t, raw in self.raw_messages(topics, start_ns, stop_ns):
            yield topic, t, TYPESTORE.deserialize_cdr(raw, msgtype)

    def read_raw(self, topic: str) -> tuple[np.ndarray, list[bytes]]:
        """Log times and raw CDR bytes of one topic (per message)."""
        ts, raws = [], []
        for _, _, t, raw in self.raw_messages([topic]):
            ts.append(t)
            raws.append(raw)
        return np.array(ts, np.int64), raws

    def read_records(self, topic: str) -> tuple[np.ndarray, np.ndarray | list[bytes]]:
        """Log times and records of one topic: an ``(n, size)`` uint8 array when all records have
        one size (the bulk path for MCAP files), else a list of bytes."""
        conns = self._conns([topic])
        fast = self._fast_records(conns)
        if fast is not None:
            return fast
        ts, raws = self.read_raw(topic)
        if raws and all(len(r) == len(raws[0]) for r in raws):
            return ts, imu_cdr.as_record_array(raws)
        return ts, raws

    def _fast_records(self, conns):
        """Bulk path through the MCAP chunk index, or None when it does not apply."""
        storage = getattr(self._reader, 'storage', None)
        storages = getattr(storage, 'storages', None)
        if (len(conns) != 1 or not storages or not mcap_fast.fast_path_available()
                or self._reader.compression_mode == 'message'):
            return None
        parts = []
        try:
            for st in storages:
                if not hasattr(st, 'chunks'):
                    return None         # not MCAP (sqlite3): per-message path
                ids = [c.id for c in st.connections
                       if c.topic == conns[0].topic and c.msgtype == conns[0].msgtype]
                for cid in ids:
                    part = mcap_fast.read_channel_records(st, cid)
                    if part is None:
                        return None
                    parts.append(part)
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001
            raise BagError(f'cannot read bag {self.path}: {_one_line(exc)}') from None
        parts = [p for p in parts if p[0].size]
        if not parts:
            return np.zeros(0, np.int64), np.zeros((0, 0), np.uint8)
        if len({p[1].shape[1] for p in parts}) != 1:
            return None
        if len(parts) == 1:
            return parts[0]
        ts = np.concatenate([p[0] for p in parts])
        rec = np.concatenate([p[1] for p in parts])
        order = np.argsort(ts, kind='stable')
        return ts[order], rec[order]

    # typed whole-array readers -----------------------------------------------------------------
    def _bulk_channels(self, topic: str):
        """``(mcap_reader, channel_id)`` of ``topic`` for the chunk-wise bulk path, or None."""
        storage = getattr(self._reader, 'storage', None)
        storages = getattr(storage, 'storages', None)
        if (not storages or not mcap_fast.fast_path_available()
                or self._reader.compression_mode == 'message'):
            return None
        conns = self._conns([topic])
        pairs = []
        for st in storages:
            if not hasattr(st, 'chunks'):
                return None                 # not MCAP (sqlite3): per-message path
            pairs += [(st, c.id) for c in st.connections
                      if any(c.topic == k.topic and c.msgtype == k.msgtype for k in conns)]
        # One channel in one file keeps file order = time order; more need a global sort.
        return pairs if len(pairs) == 1 else None

    def iter_imu(self, topic: str = '/limu/imu/raw') -> Iterator[imu_cdr.ImuArrays]:
        """Imu messages of ``topic`` as arrays, one block per MCAP chunk (constant memory).

        Blocks come in file order, which is time order for bags written in time order (this
        package's); :meth:`read_imu` sorts when they are not. Falls back to one block decoded
        from rosbags' per-message reader when the bulk path does not apply.
        """
        self._check_type(topic, imu_cdr.IMU_MSGTYPE)
        pairs = self._bulk_channels(topic)
        if pairs is not None:
            st, cid = pairs[0]
            try:
                for _, rec in mcap_fast.iter_channel_records(st, cid):
                    yield imu_cdr.decode_imu(rec)
                return
            except mcap_fast.NotBulk:
                pass                        # nothing yielded yet: records differ at chunk 1
            except BagError:
                raise
            except Exception as exc:  # noqa: BLE001 - damaged data: one line naming the bag
                raise BagError(f'cannot read bag {self.path}: {_one_line(exc)}') from None
        _, rec = self.read_records(topic)
        yield _decode_imu_mixed(rec) if isinstance(rec, list) else imu_cdr.decode_imu(rec)

    def read_imu(self, topic: str = '/limu/imu/raw') -> imu_cdr.ImuArrays:
        """All Imu messages of ``topic`` as arrays (bulk CDR decode), sorted by stamp.

        Memory: the output arrays (38 float64 per message, ~1.1 GB per hour at 1 kHz) plus one
        MCAP chunk; use :meth:`iter_imu` to stream.
        """
        self._check_type(topic, imu_cdr.IMU_MSGTYPE)
        n = self.topics[topic].count
        names = ('orientation', 'orientation_covariance', 'angular_velocity',
                 'angular_velocity_covariance', 'linear_acceleration',
                 'linear_acceleration_covariance')
        widths = (4, 9, 3, 9, 3, 9)
        out = {k: np.empty((n, w)) for k, w in zip(names, widths)}
        t_ns = np.empty(n, np.int64)
        frame_id, i = None, 0
        for block in self.iter_imu(topic):
            m = len(block)
            if m == 0:
                continue
            if i + m > n:
                raise BagError(f'bag {self.path}: more {topic} messages than metadata counts')
            t_ns[i:i + m] = block.t_ns
            for k in names:
                out[k][i:i + m] = getattr(block, k)
            frame_id = block.frame_id if frame_id is None else frame_id
            i += m
        if i != n:
            raise BagError(f'bag {self.path}: {topic} has {i} messages, metadata says {n}')
        result = imu_cdr.ImuArrays(t_ns=t_ns, frame_id=frame_id or '', **out)
        if n > 1 and np.any(np.diff(t_ns) < 0):
            order = np.argsort(t_ns, kind='stable')
            result = imu_cdr.ImuArrays(t_ns=t_ns[order], frame_id=result.frame_id,
                                       **{k: v[order] for k, v in out.items()})
        return result

    def read_navsatfix(self, topic: str = '/gps/fix') -> dict[str, np.ndarray]:
        """NavSatFix as arrays: t_ns, lla (rad, rad, m), position_covariance (n, 9, ENU m^2),
        covariance_type, status."""
        self._check_type(topic, 'sensor_msgs/msg/NavSatFix')
        _, rec = self.read_records(topic)
        if not isinstance(rec, list):
            try:
                d = imu_cdr.decode_navsatfix(rec)
                lla = np.c_[np.radians(d['lat_lon_alt_deg'][:, 0]),
                            np.radians(d['lat_lon_alt_deg'][:, 1]), d['lat_lon_alt_deg'][:, 2]]
                return {'t_ns': d['t_ns'], 'lla': lla.reshape(-1, 3),
                        'position_covariance': d['position_covariance'],
                        'covariance_type': d['covariance_type'], 'status': d['status']}
            except ValueError:
                pass                                  # several frame_ids: per message
        msgs = [m for _, _, m in self.messages([topic])]
        return {
            't_ns': np.array([stamp_ns(m.header.stamp) for m in msgs], np.int64),
            'lla': np.array([[np.radians(m.latitude), np.radians(m.longitude), m.altitude]
                             for m in msgs]).reshape(-1, 3),
            'position_covariance': np.array([m.position_covariance for m in msgs]).reshape(-1, 9),
            'covariance_type': np.array([m.position_covariance_type for m in msgs], np.uint8),
            'status': np.array([m.status.status for m in msgs], np.int8),
        }

    def read_twist_cov(self, topic: str = '/gps/vel') -> dict[str, np.ndarray]:
        """TwistWithCovarianceStamped as arrays: t_ns, linear (n, 3), angular (n, 3),
        covariance (n, 36)."""
        self._check_type(topic, 'geometry_msgs/msg/TwistWithCovarianceStamped')
        t_ns, _, d = self._stamped_doubles(topic, 42, lambda m: (
            m.header.stamp, [getattr(m.twist.twist.linear, a) for a in 'xyz']
            + [getattr(m.twist.twist.angular, a) for a in 'xyz'] + list(m.twist.covariance)))
        return {'t_ns': t_ns, 'linear': d[:, 0:3], 'angular': d[:, 3:6],
                'covariance': d[:, 6:42]}

    def read_odometry(self, topic: str = '/limu/truth/odometry') -> dict[str, np.ndarray]:
        """Odometry as arrays: t_ns, pos_n (n, 3), quat_nb (n, 4 xyzw), vel_b, omega_b,
        pose_covariance, twist_covariance (n, 36)."""
        self._check_type(topic, 'nav_msgs/msg/Odometry')

        def fields(m):
            pp, tw = m.pose.pose, m.twist.twist
            return m.header.stamp, ([pp.position.x, pp.position.y, pp.position.z,
                                     pp.orientation.x, pp.orientation.y, pp.orientation.z,
                                     pp.orientation.w] + list(m.pose.covariance)
                                    + [tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.x,
                                       tw.angular.y, tw.angular.z] + list(m.twist.covariance))
        t_ns, _, d = self._stamped_doubles(topic, 85, fields, child_frame_id=True)
        return {'t_ns': t_ns, 'pos_n': d[:, 0:3], 'quat_nb': d[:, 3:7], 'vel_b': d[:, 43:46],
                'omega_b': d[:, 46:49], 'pose_covariance': d[:, 7:43],
                'twist_covariance': d[:, 49:85]}

    def read_vector3(self, topic: str) -> dict[str, np.ndarray]:
        """Vector3Stamped as arrays: t_ns, xyz (n, 3)."""
        self._check_type(topic, 'geometry_msgs/msg/Vector3Stamped')
        t_ns, _, d = self._stamped_doubles(topic, 3, lambda m: (
            m.header.stamp, [m.vector.x, m.vector.y, m.vector.z]))
        return {'t_ns': t_ns, 'xyz': d}

    def _stamped_doubles(self, topic: str, k: int, fields, child_frame_id: bool = False):
        """Header + k float64 topics: bulk decode, or per message through rosbags if mixed."""
        _, rec = self.read_records(topic)
        if not isinstance(rec, list):
            try:
                return imu_cdr.decode_stamped_doubles(rec, k, child_frame_id=child_frame_id)
            except ValueError:
                pass                                  # e.g. several frame_ids: per message
        rows = [fields(m) for _, _, m in self.messages([topic])]
        return (np.array([stamp_ns(st) for st, _ in rows], np.int64), '',
                np.array([v for _, v in rows], np.float64).reshape(-1, k))

    def read_clock(self, topic: str = '/clock') -> np.ndarray:
        """Clock times (ns)."""
        self._check_type(topic, 'rosgraph_msgs/msg/Clock')
        return np.array([stamp_ns(m.clock) for _, _, m in self.messages([topic])], np.int64)

    def _check_type(self, topic: str, msgtype: str) -> None:
        info = self.topics.get(topic)
        if info is None:
            raise BagError(f'bag {self.path} has no topic {topic!r} '
                           f'(topics: {", ".join(sorted(self.topics))})')
        if info.msgtype != msgtype:
            raise BagError(f'topic {topic!r} in {self.path} is {info.msgtype}, not {msgtype}')


def _xyz(vs) -> np.ndarray:
    return np.array([[v.x, v.y, v.z] for v in vs], np.float64).reshape(-1, 3)


def _decode_imu_mixed(raws: list[bytes]) -> imu_cdr.ImuArrays:
    """Decode Imu records of several frame_ids one message at a time group; frame_id = the first."""
    parts = [imu_cdr.decode_imu([r]) for r in raws]
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
    return imu_cdr.ImuArrays(cat('t_ns'), parts[0].frame_id, cat('orientation'),
                             cat('orientation_covariance'), cat('angular_velocity'),
                             cat('angular_velocity_covariance'), cat('linear_acceleration'),
                             cat('linear_acceleration_covariance'))


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return (text[0] if text else type(exc).__name__)


# ------------------------------------------------------------------------ simulator truth content

def truth_odometry_arrays(truth, lla0, prev_t_ns: int, prev_angle_b) -> dict[str, np.ndarray]:
    """Content of /limu/truth/odometry from a simulator ``Truth`` block (shared by node and bag).

    Pose: ENU position about ``lla0`` (m) and ``quat_nb``. Twist in the body frame: ``vel_b =
    C_bn vel_n``; ``omega_b`` = the average true omega_ib^b (Earth rate included) over the
    interval since the previous truth sample, from the increments of ``angle_b`` (``prev_t_ns`` and
    ``prev_angle_b`` are the previous sample's stamp and angle, 0 and zeros at the start).
    """
    from scipy.spatial.transform import Rotation

    from limu_damping.core.earth import lla_to_enu

    n = truth.t_ns.shape[0]
    if n == 0:
        z = np.zeros((0, 3))
        return {'pos_n': z, 'quat_nb': np.zeros((0, 4)), 'vel_b': z, 'omega_b': z}
    pos_n = np.asarray(lla_to_enu(truth.lla, lla0)).reshape(n, 3)
    vel_b = Rotation.from_quat(truth.quat_nb).inv().apply(truth.vel_n).reshape(n, 3)
    t = np.concatenate([[prev_t_ns], truth.t_ns]).astype(np.int64)
    ang = np.vstack([np.reshape(prev_angle_b, (1, 3)), truth.angle_b])
    omega_b = np.diff(ang, axis=0) / (np.diff(t)[:, None] * 1e-9)
    return {'pos_n': pos_n, 'quat_nb': np.asarray(truth.quat_nb).reshape(n, 4), 'vel_b': vel_b,
            'omega_b': omega_b}
