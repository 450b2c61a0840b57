"""Reading rosbag2 bags: :class:`BagReader` (metadata, message iteration, whole arrays per topic).

Imu topics are decoded in bulk by the numpy CDR codec (:mod:`limu_damping.io.cdr.imu_bulk`) from MCAP
records read directly (:mod:`limu_damping.io.bag.mcap_fast`); other topics through rosbags.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np
from rosbags.rosbag2 import Reader

from limu_damping.io.bag import mcap_fast
from limu_damping.io.bag.topics import TYPESTORE, BagError, InputBagError, _one_line, stamp_ns
from limu_damping.io.cdr import imu_bulk

__all__ = ['BagReader', 'TopicInfo']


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
        Missing directory or metadata.yaml (:class:`InputBagError`, bad input), unknown storage,
        damaged or truncated file (one line).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise InputBagError(f'cannot read bag {self.path}: not a directory')
        if not (self.path / 'metadata.yaml').is_file():
            raise InputBagError(f'cannot read bag {self.path}: metadata.yaml is missing')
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
            return ts, imu_bulk.as_record_array(raws)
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

    def iter_records(self, topic: str, reuse_buffer: bool = False
                     ) -> Iterator[tuple[np.ndarray, np.ndarray | list[bytes]]]:
        """``(log_t_ns, records)`` of one topic in blocks, in file order: ``(m, size)`` uint8 arrays
        one MCAP chunk at a time (constant memory), or one block of :meth:`read_records` when the
        bulk path does not apply. Raises :class:`~limu_damping.io.bag.mcap_fast.NotBulk` when the
        records change size after the first block (then use :meth:`read_records`). With
        ``reuse_buffer`` a block's records are overwritten by the next block (decode each first)."""
        pairs = self._bulk_channels(topic)
        if pairs is not None:
            st, cid = pairs[0]
            started = False
            try:
                for log_t, rec in mcap_fast.iter_channel_records(st, cid, reuse_buffer):
                    started = True
                    yield log_t, rec
                return
            except mcap_fast.NotBulk:
                if started:
                    raise
            except BagError:
                raise
            except Exception as exc:  # noqa: BLE001 - damaged data: one line naming the bag
                raise BagError(f'cannot read bag {self.path}: {_one_line(exc)}') from None
        yield self.read_records(topic)

    def iter_imu(self, topic: str = '/limu/imu/raw') -> Iterator[imu_bulk.ImuArrays]:
        """Imu messages of ``topic`` as arrays, one block per MCAP chunk (constant memory).

        Blocks come in file order, which is time order for bags written in time order (this
        package's); :meth:`read_imu` sorts when they are not. Falls back to one block decoded
        from rosbags' per-message reader when the bulk path does not apply.
        """
        self._check_type(topic, imu_bulk.IMU_MSGTYPE)
        pairs = self._bulk_channels(topic)
        if pairs is not None:
            st, cid = pairs[0]
            try:
                for _, rec in mcap_fast.iter_channel_records(st, cid):
                    yield imu_bulk.decode_imu(rec)
                return
            except mcap_fast.NotBulk:
                pass                        # nothing yielded yet: records differ at chunk 1
            except BagError:
                raise
            except Exception as exc:  # noqa: BLE001 - damaged data: one line naming the bag
                raise BagError(f'cannot read bag {self.path}: {_one_line(exc)}') from None
        _, rec = self.read_records(topic)
        yield _decode_imu_mixed(rec) if isinstance(rec, list) else imu_bulk.decode_imu(rec)

    def read_imu(self, topic: str = '/limu/imu/raw') -> imu_bulk.ImuArrays:
        """All Imu messages of ``topic`` as arrays (bulk CDR decode), sorted by stamp.

        Memory: the output arrays (38 float64 per message, ~1.1 GB per hour at 1 kHz) plus one
        MCAP chunk; use :meth:`iter_imu` to stream.
        """
        self._check_type(topic, imu_bulk.IMU_MSGTYPE)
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
        result = imu_bulk.ImuArrays(t_ns=t_ns, frame_id=frame_id or '', **out)
        if n > 1 and np.any(np.diff(t_ns) < 0):
            order = np.argsort(t_ns, kind='stable')
            result = imu_bulk.ImuArrays(t_ns=t_ns[order], frame_id=result.frame_id,
                                       **{k: v[order] for k, v in out.items()})
        return result

    def read_navsatfix(self, topic: str = '/gps/fix') -> dict[str, np.ndarray]:
        """NavSatFix as arrays: t_ns, lla (rad, rad, m), lat_lon_alt_deg (as the messages hold it),
        position_covariance (n, 9, ENU m^2), covariance_type, status."""
        self._check_type(topic, 'sensor_msgs/msg/NavSatFix')
        _, rec = self.read_records(topic)
        if not isinstance(rec, list):
            try:
                d = imu_bulk.decode_navsatfix(rec)
                lla = np.c_[np.radians(d['lat_lon_alt_deg'][:, 0]),
                            np.radians(d['lat_lon_alt_deg'][:, 1]), d['lat_lon_alt_deg'][:, 2]]
                return {'t_ns': d['t_ns'], 'lla': lla.reshape(-1, 3),
                        'lat_lon_alt_deg': d['lat_lon_alt_deg'].reshape(-1, 3),
                        'position_covariance': d['position_covariance'],
                        'covariance_type': d['covariance_type'], 'status': d['status']}
            except ValueError:
                pass                                  # several frame_ids: per message
        msgs = [m for _, _, m in self.messages([topic])]
        return {
            't_ns': np.array([stamp_ns(m.header.stamp) for m in msgs], np.int64),
            'lla': np.array([[np.radians(m.latitude), np.radians(m.longitude), m.altitude]
                             for m in msgs]).reshape(-1, 3),
            'lat_lon_alt_deg': np.array([[m.latitude, m.longitude, m.altitude]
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
                return imu_bulk.decode_stamped_doubles(rec, k, child_frame_id=child_frame_id)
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


def _decode_imu_mixed(raws: list[bytes]) -> imu_bulk.ImuArrays:
    """Decode Imu records of several frame_ids one message at a time group; frame_id = the first."""
    parts = [imu_bulk.decode_imu([r]) for r in raws]
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
    return imu_bulk.ImuArrays(cat('t_ns'), parts[0].frame_id, cat('orientation'),
                             cat('orientation_covariance'), cat('angular_velocity'),
                             cat('angular_velocity_covariance'), cat('linear_acceleration'),
                             cat('linear_acceleration_covariance'))
