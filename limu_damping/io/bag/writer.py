"""Writing rosbag2 (MCAP) bags: :class:`BagWriter` (bulk Imu records, typed low-rate messages).

High-rate Imu streams go through the numpy CDR codec (:mod:`limu_damping.io.cdr.imu_bulk`) and bulk MCAP
records (:mod:`limu_damping.io.bag.mcap_fast`); low-rate topics use rosbags' per-message serializer.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from rosbags.rosbag2 import StoragePlugin

from limu_damping.io.bag import mcap_fast
from limu_damping.io.bag.topics import (
    _T,
    GPS_FRAME,
    IMU_FRAME,
    NAVSAT_COVARIANCE_TYPE_DIAGONAL_KNOWN,
    NAVSAT_SERVICE_GPS,
    TOPICS,
    TYPESTORE,
    WORLD_FRAME,
    BagError,
    OutputRefusedError,
    _cov_rows,
    _header,
    _one_line,
)
from limu_damping.io.cdr import imu_bulk
from limu_damping.params.exit_codes import WriteFailedError

__all__ = ['BagWriter', 'check_output_dir']

#: Imu messages encoded and written per call of the bulk writer (about 5 MB of records)
IMU_BLOCK = 1 << 14


class BagWriter:
    """Write a rosbag2 bag (MCAP storage, ``metadata.yaml``) from whole arrays, atomically.

    Parameters
    ----------
    path : str or Path
        Output directory (the bag). It must not exist unless ``overwrite``.
    overwrite : bool
        Replace an existing ``path`` when the new bag is complete. Only a directory that looks like a
        bag (has a ``metadata.yaml`` or ``*.mcap``/``*.db3``) or is empty is replaced; anything else
        is refused.
    chunk_bytes : int
        MCAP chunk size (uncompressed).
    compress : bool
        zstd-compress the MCAP chunks (rosbags "storage" compression; ``ros2 bag`` reads it).

    The output is checked here, before any work (exists, parent missing or not writable:
    :class:`~limu_damping.io.bag.topics.OutputRefusedError`). The bag is written to a hidden
    sibling (``.NAME.partial-PID/NAME``) and renamed to ``path`` by :meth:`close`; an exception in
    the ``with`` block (Ctrl-C, a failed write) removes the sibling instead (:meth:`abort`), so an
    interrupted or failed run leaves nothing that looks complete and an existing ``path`` untouched.
    A write that fails (disk full) raises :class:`~limu_damping.params.exit_codes.WriteFailedError`
    naming the path.
    """

    def __init__(self, path: str | Path, *, overwrite: bool = False,
                 chunk_bytes: int = 4 * 2**20, compress: bool = False) -> None:
        self.path = Path(path)
        self.overwrite = bool(overwrite)
        check_output_dir(self.path, overwrite=self.overwrite)
        self._tmp_root = self.path.parent / f'.{self.path.name}.partial-{os.getpid()}'
        self._tmp_path = self._tmp_root / self.path.name
        self._writer = mcap_fast.BulkWriter(self._tmp_path, version=9,
                                            storage_plugin=StoragePlugin.MCAP)
        self._chunk_bytes = int(chunk_bytes)
        if compress:
            from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._conns: dict[str, Any] = {}
        self._open = False

    # context management ------------------------------------------------------------------------
    def open(self) -> 'BagWriter':
        """Create the temporary bag directory and storage file."""
        try:
            if self._tmp_root.exists():
                shutil.rmtree(self._tmp_root)          # left by an earlier, killed run of this pid
            self._tmp_root.mkdir()
            self._writer.open()
        except Exception as exc:  # noqa: BLE001 - e.g. the directory appeared meanwhile
            shutil.rmtree(self._tmp_root, ignore_errors=True)
            raise BagError(f'cannot create bag {self.path}: {_one_line(exc)}') from None
        self._writer.storage.chunk_bytes = self._chunk_bytes
        self._open = True
        return self

    def close(self) -> None:
        """Write the MCAP summary and ``metadata.yaml``, then move the bag to :attr:`path`."""
        if not self._open:
            return
        self._open = False
        try:
            self._writer.close()
            if self.path.exists() or self.path.is_symlink():
                if not self.overwrite:
                    raise OutputRefusedError(f'output {self.path} appeared while writing; the new '
                                             'bag is not kept')
                _check_replaceable(self.path)
                old = self._tmp_root / (self.path.name + '.old')
                os.replace(self.path, old)             # the old bag goes only once the new is whole
            os.replace(self._tmp_path, self.path)
        except OSError as exc:
            shutil.rmtree(self._tmp_root, ignore_errors=True)
            raise WriteFailedError(f'cannot write bag {self.path}: {_os_reason(exc)}') from None
        except BaseException:
            shutil.rmtree(self._tmp_root, ignore_errors=True)
            raise
        shutil.rmtree(self._tmp_root, ignore_errors=True)

    def abort(self) -> None:
        """Discard the bag being written (nothing is left at :attr:`path` from this writer)."""
        if self._open:
            self._open = False
            try:
                self._writer.close()
            except Exception:  # noqa: BLE001,S110 - discarded anyway (e.g. the disk is full)
                pass
        shutil.rmtree(self._tmp_root, ignore_errors=True)

    def __enter__(self) -> 'BagWriter':
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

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
        conn = self.connection(topic, msgtype)
        try:
            self._writer.write(conn, int(t_ns), data)
        except OSError as exc:
            raise WriteFailedError(f'cannot write bag {self.path}: {_os_reason(exc)}') from None

    def write_records(self, topic: str, t_ns: np.ndarray, records: np.ndarray,
                      msgtype: str | None = None) -> None:
        """Equal-size pre-serialized records ``(n, size)`` uint8 at bag times ``t_ns`` (bulk)."""
        conn = self.connection(topic, msgtype)
        try:
            self._writer.write_many(conn, np.asarray(t_ns, np.int64), records)
        except OSError as exc:
            raise WriteFailedError(f'cannot write bag {self.path}: {_os_reason(exc)}') from None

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
        The records are encoded and written :data:`IMU_BLOCK` at a time: the file is the same as
        from one call (the chunks fill in the same order), and the temporaries stay a few MB instead
        of ~3 GB per hour of data, which the kernel would have to hand out as fresh zeroed pages.
        """
        t_ns = np.asarray(t_ns, np.int64).reshape(-1)
        n = t_ns.size
        if n <= IMU_BLOCK:
            rec = imu_bulk.encode_imu(t_ns, angular_velocity, linear_acceleration, frame_id=frame_id,
                                     angular_velocity_covariance=angular_velocity_covariance,
                                     linear_acceleration_covariance=linear_acceleration_covariance)
            self.write_records(topic, t_ns, rec, imu_bulk.IMU_MSGTYPE)
            return
        # shapes checked on the whole arrays, so a mismatch is named as for one call
        w = imu_bulk.rows(angular_velocity, n, 3, None, 'angular_velocity')
        f = imu_bulk.rows(linear_acceleration, n, 3, None, 'linear_acceleration')
        covs = [imu_bulk.rows(c, n, 9, imu_bulk.ZERO9, name) for c, name in
                ((angular_velocity_covariance, 'angular_velocity_covariance'),
                 (linear_acceleration_covariance, 'linear_acceleration_covariance'))]
        for a in range(0, n, IMU_BLOCK):
            b = min(n, a + IMU_BLOCK)
            rec = imu_bulk.encode_imu(t_ns[a:b], w[a:b], f[a:b], frame_id=frame_id,
                                     angular_velocity_covariance=covs[0][a:b],
                                     linear_acceleration_covariance=covs[1][a:b])
            self.write_records(topic, t_ns[a:b], rec, imu_bulk.IMU_MSGTYPE)

    def write_imu_increments(self, t_ns, dtheta_b, dv_b, dt_s: float, **kw) -> None:
        """Imu messages from increments: rates = increment / ``dt_s`` (nominal sample interval)."""
        self.write_imu(t_ns, np.asarray(dtheta_b) / dt_s, np.asarray(dv_b) / dt_s, **kw)

    def write_navsatfix(self, t_ns, lla, sigma_enu, status=None, *, topic='/gps/fix',
                        frame_id=GPS_FRAME) -> None:
        """NavSatFix: ``lla`` (rad, rad, m) written in degrees; covariance diag(sigma_enu^2)."""
        lla = np.asarray(lla, np.float64).reshape(-1, 3)
        lla_deg = np.c_[np.degrees(lla[:, 0]), np.degrees(lla[:, 1]), lla[:, 2]]
        self.write_navsatfix_deg(t_ns, lla_deg, sigma_enu, status, topic=topic, frame_id=frame_id)

    def write_navsatfix_deg(self, t_ns, lat_lon_alt_deg, sigma_enu, status=None, *,
                            topic='/gps/fix', frame_id=GPS_FRAME) -> None:
        """NavSatFix from (deg, deg, m) as the message holds them (no radian round trip: an
        imported fix keeps its bits); covariance diag(sigma_enu^2)."""
        t_ns = np.asarray(t_ns, np.int64)
        n = t_ns.size
        lla_deg = np.asarray(lat_lon_alt_deg, np.float64).reshape(n, 3)
        sigma = _cov_rows(sigma_enu, n, 3, 'sigma_enu')
        status = np.zeros(n, np.int8) if status is None else np.broadcast_to(status, (n,))
        cov = np.zeros((n, 9))
        cov[:, [0, 4, 8]] = sigma ** 2
        rec = imu_bulk.encode_navsatfix(t_ns, frame_id, np.asarray(status, np.int8),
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
        self.write_records(topic, t_ns, imu_bulk.encode_stamped_doubles(t_ns, frame_id, doubles),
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
        self.write_records(topic, t_ns, imu_bulk.encode_stamped_doubles(
            t_ns, frame_id, doubles, child_frame_id=child_frame_id), 'nav_msgs/msg/Odometry')

    def write_vector3(self, t_ns, xyz, *, topic: str, frame_id=IMU_FRAME) -> None:
        """Vector3Stamped messages (e.g. drift in rad/s, angle in rad)."""
        t_ns = np.asarray(t_ns, np.int64)
        xyz = np.asarray(xyz, np.float64).reshape(t_ns.size, 3)
        self.write_records(topic, t_ns, imu_bulk.encode_stamped_doubles(t_ns, frame_id, xyz),
                           'geometry_msgs/msg/Vector3Stamped')

    def write_clock(self, t_ns) -> None:
        """rosgraph_msgs/Clock messages at each ``t_ns``."""
        t_ns = np.asarray(t_ns, np.int64).reshape(-1)
        sec, nsec = imu_bulk.stamp_split(t_ns)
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


def check_output_dir(path: str | Path, *, overwrite: bool = False, what: str = 'output') -> Path:
    """Refuse an output directory before any work: it exists (unless ``overwrite``, and then only
    a bag or an empty folder), its parent is missing or not writable
    (:class:`~limu_damping.io.bag.topics.OutputRefusedError`, one line naming ``path``)."""
    path = Path(path)
    if path.exists() or path.is_symlink():
        if not overwrite:
            raise OutputRefusedError(f'{what} {path} exists; not overwriting (use --overwrite)')
        _check_replaceable(path)
    parent = path.parent
    if not parent.is_dir():
        raise OutputRefusedError(f'parent directory {parent} of {what} {path} does not exist')
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputRefusedError(f'{what} {path}: directory {parent} is not writable')
    return path


def _os_reason(exc: OSError) -> str:
    return exc.strerror or _one_line(exc)


def _check_replaceable(path: Path) -> None:
    """Refuse to replace what is not a bag (a file, a link, a folder with other content)."""
    if path.is_symlink() or path.is_file():
        raise OutputRefusedError(f'output {path} exists and is not a bag directory; not replacing it')
    entries = list(path.iterdir())
    looks_like_bag = (path / 'metadata.yaml').exists() or any(
        e.suffix in ('.mcap', '.db3') for e in entries)
    if entries and not looks_like_bag:
        raise OutputRefusedError(f'output {path} exists and does not look like a bag; not replacing it')
