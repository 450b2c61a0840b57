"""Bulk numpy encode/decode of ``sensor_msgs/msg/Imu`` CDR records.

An hour of 1 kHz IMU data is 3.6 million messages. Serializing them one by one through rosbags
(``Typestore.serialize_cdr``) runs near 80k msg/s here and deserializing near 55k msg/s, which alone
would cap the bag writer and the offline processing far below their targets. The CDR layout of an
Imu message is fixed once its ``frame_id`` is known, so a whole array of records is a 2-D ``uint8``
array of shape ``(n, record_size)`` whose columns are the fields; numpy builds and splits it in
bulk.

Layout (ROS 2 CDR = OMG XCDR1 plain, alignment measured from the end of the 4-byte encapsulation
header)::

    0   encapsulation  00 01 00 00 (little endian) | 00 00 00 00 (big endian)
    4   header.stamp.sec        int32
    8   header.stamp.nanosec    uint32
    12  header.frame_id         uint32 length L (characters + NUL), L bytes, NUL included
        padding to a multiple of 8 (body offset), then 37 float64:
        orientation (x, y, z, w), orientation_covariance[9], angular_velocity (x, y, z),
        angular_velocity_covariance[9], linear_acceleration (x, y, z),
        linear_acceleration_covariance[9]

The same idea covers every other fixed-layout message the simulator writes:
:func:`encode_stamped_doubles` (header + float64 only: Vector3Stamped, TwistWithCovarianceStamped,
and with a ``child_frame_id`` string Odometry) and :func:`encode_navsatfix`. Clock is built in
:mod:`limu_damping.io.bag` (12 bytes).

The equivalence with rosbags' own serializer is tested (``test/test_imu_cdr.py``) for frame_id
lengths 0..21 and both byte orders.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

IMU_MSGTYPE = 'sensor_msgs/msg/Imu'
_HEADER_LEN = 4          # CDR encapsulation header
_N_DOUBLES = 37          # 4 + 9 + 3 + 9 + 3 + 9
_NS_PER_S = 1_000_000_000

# Slices into the 37 float64 of the payload.
_ORI = slice(0, 4)
_ORI_COV = slice(4, 13)
_GYR = slice(13, 16)
_GYR_COV = slice(16, 25)
_ACC = slice(25, 28)
_ACC_COV = slice(28, 37)


def _doubles_offset(frame_id_nbytes: int) -> int:
    """Byte offset (from the record start) of the first float64 after a frame_id of that size."""
    body = 4 + 4 + 4 + frame_id_nbytes + 1        # sec, nanosec, string length, chars, NUL
    body = (body + 7) // 8 * 8                     # align the doubles to 8 in the body
    return _HEADER_LEN + body


def _strings_prefix(strings: Sequence[str], order: str) -> bytes:
    """Bytes from record offset 12 (after the stamp) to the first float64, for these strings.

    Each string: align 4, uint32 length (characters + NUL), characters, NUL; then align 8 for the
    doubles. Alignment counts from the end of the encapsulation header (record offset 4).
    """
    body = bytearray()
    pos = 8                                        # body offset after sec, nanosec
    for text in strings:
        pad = -pos % 4
        data = text.encode() + b'\0'
        chunk = bytes(pad) + np.array(len(data), dtype=order + 'u4').tobytes() + data
        body += chunk
        pos += len(chunk)
    body += bytes(-pos % 8)
    return bytes(body)


def imu_record_size(frame_id: str) -> int:
    """Size in bytes of one serialized Imu record with this ``frame_id``.

    Parameters
    ----------
    frame_id : str
        Header frame id (UTF-8 encoded in the record).

    Returns
    -------
    int
        Record length including the 4-byte CDR encapsulation header.
    """
    return _doubles_offset(len(frame_id.encode())) + 8 * _N_DOUBLES


@dataclass
class ImuArrays:
    """Whole-array view of a sequence of Imu messages (SI units, message frames).

    Attributes
    ----------
    t_ns : numpy.ndarray, shape (n,), int64
        Header stamps in nanoseconds.
    frame_id : str
        The common header frame id.
    orientation : (n, 4) float64, quaternion x, y, z, w as in the message.
    orientation_covariance, angular_velocity_covariance, linear_acceleration_covariance : (n, 9)
        Row-major 3x3 covariances as in the message.
    angular_velocity : (n, 3) float64, rad/s.
    linear_acceleration : (n, 3) float64, m/s^2.
    """

    t_ns: np.ndarray
    frame_id: str
    orientation: np.ndarray
    orientation_covariance: np.ndarray
    angular_velocity: np.ndarray
    angular_velocity_covariance: np.ndarray
    linear_acceleration: np.ndarray
    linear_acceleration_covariance: np.ndarray

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


def stamp_split(t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split int64 nanoseconds into ROS ``(sec int32, nanosec uint32)`` with 0 <= nanosec < 1e9."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    sec, nsec = np.divmod(t_ns, _NS_PER_S)         # floor division keeps nanosec non-negative
    if sec.size and (sec.min() < np.iinfo(np.int32).min or sec.max() > np.iinfo(np.int32).max):
        raise ValueError('stamp out of the int32 seconds range of builtin_interfaces/Time')
    return sec.astype(np.int32), nsec.astype(np.uint32)


def rows(value, n: int, width: int, default: np.ndarray | None, name: str) -> np.ndarray:
    """Broadcast ``value`` (None, (width,) or (n, width)) to an (n, width) float64 array."""
    if value is None:
        value = default
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape == (width,):
        return np.broadcast_to(arr, (n, width))
    if arr.shape != (n, width):
        raise ValueError(f'{name} must have shape ({width},) or ({n}, {width}), got {arr.shape}')
    return arr


_IDENTITY_QUAT = np.array([0.0, 0.0, 0.0, 1.0])
ZERO9 = np.zeros(9)
_NO_ORIENTATION_COV = np.r_[-1.0, np.zeros(8)]     # REP-145: element 0 = -1 means "no orientation"


def encode_imu(t_ns: np.ndarray, angular_velocity: np.ndarray, linear_acceleration: np.ndarray, *,
               frame_id: str = 'limu_link', orientation=None, orientation_covariance=None,
               angular_velocity_covariance=None, linear_acceleration_covariance=None,
               little_endian: bool = True) -> np.ndarray:
    """Serialize n Imu messages into an ``(n, record_size)`` uint8 array of CDR records.

    Parameters
    ----------
    t_ns : array_like, shape (n,)
        Header stamps, int64 nanoseconds.
    angular_velocity, linear_acceleration : array_like, shape (n, 3)
        rad/s and m/s^2.
    frame_id : str
        Header frame id, common to all records.
    orientation : array_like, shape (4,) or (n, 4), optional
        Quaternion x, y, z, w; default identity.
    orientation_covariance : array_like, shape (9,) or (n, 9), optional
        Default ``[-1, 0, ...]`` (REP-145: no orientation estimate).
    angular_velocity_covariance, linear_acceleration_covariance : array_like, optional
        Shape (9,) or (n, 9).
        Default zeros ("unknown").
    little_endian : bool
        Byte order of the records (CDR_LE or CDR_BE encapsulation).

    Returns
    -------
    numpy.ndarray
        ``uint8`` array; ``records[i].tobytes()`` equals rosbags' ``serialize_cdr`` of message i.
    """
    t_ns = np.asarray(t_ns, dtype=np.int64).reshape(-1)
    n = t_ns.shape[0]
    doubles = np.empty((n, _N_DOUBLES), dtype=np.float64)
    doubles[:, _ORI] = rows(orientation, n, 4, _IDENTITY_QUAT, 'orientation')
    doubles[:, _ORI_COV] = rows(orientation_covariance, n, 9, _NO_ORIENTATION_COV,
                                 'orientation_covariance')
    doubles[:, _GYR] = rows(angular_velocity, n, 3, None, 'angular_velocity')
    doubles[:, _GYR_COV] = rows(angular_velocity_covariance, n, 9, ZERO9,
                                 'angular_velocity_covariance')
    doubles[:, _ACC] = rows(linear_acceleration, n, 3, None, 'linear_acceleration')
    doubles[:, _ACC_COV] = rows(linear_acceleration_covariance, n, 9, ZERO9,
                                 'linear_acceleration_covariance')
    return encode_stamped_doubles(t_ns, frame_id, doubles, little_endian=little_endian)


def encode_stamped_doubles(t_ns: np.ndarray, frame_id: str, doubles: np.ndarray, *,
                           child_frame_id: str | None = None,
                           little_endian: bool = True) -> np.ndarray:
    """CDR records of messages made of a ``std_msgs/Header`` followed by float64 fields only.

    That covers ``sensor_msgs/Imu`` (37 doubles), ``geometry_msgs/Vector3Stamped`` (3) and
    ``geometry_msgs/TwistWithCovarianceStamped`` (6 + 36); with ``child_frame_id`` (a string
    right after the header) also ``nav_msgs/Odometry`` (7 + 36 + 6 + 36).

    Parameters
    ----------
    t_ns : array_like, shape (n,)
        Header stamps, int64 ns.
    frame_id : str
        Common header frame id.
    doubles : array_like, shape (n, k)
        The float64 fields in declaration order.
    little_endian : bool
        Byte order.

    Returns
    -------
    numpy.ndarray
        ``(n, record_size)`` uint8.
    """
    t_ns = np.asarray(t_ns, dtype=np.int64).reshape(-1)
    n = t_ns.shape[0]
    doubles = np.asarray(doubles, dtype=np.float64)
    if doubles.ndim != 2 or doubles.shape[0] != n:
        raise ValueError(f'doubles must have shape ({n}, k), got {doubles.shape}')
    k = doubles.shape[1]
    order = '<' if little_endian else '>'
    strings = [frame_id] if child_frame_id is None else [frame_id, child_frame_id]
    prefix = _strings_prefix(strings, order)
    off = 12 + len(prefix)
    out = np.empty((n, off + 8 * k), dtype=np.uint8)
    out[:, 0] = 0
    out[:, 1] = 1 if little_endian else 0
    out[:, 2:4] = 0
    sec, nsec = stamp_split(t_ns)
    out[:, 4:8] = sec.astype(order + 'i4').view(np.uint8).reshape(n, 4)
    out[:, 8:12] = nsec.astype(order + 'u4').view(np.uint8).reshape(n, 4)
    out[:, 12:off] = np.frombuffer(prefix, np.uint8)      # strings, NULs, padding: constant
    out[:, off:] = doubles.astype(order + 'f8').view(np.uint8).reshape(n, 8 * k)
    return out


def as_record_array(records: np.ndarray | Sequence[bytes]) -> np.ndarray:
    """Stack equal-length records (bytes or a 2-D uint8 array) into an ``(n, size)`` uint8 array."""
    if isinstance(records, np.ndarray):
        if records.ndim != 2 or records.dtype != np.uint8:
            raise ValueError('records must be a 2-D uint8 array')
        return records
    records = list(records)
    if not records:
        return np.zeros((0, 0), dtype=np.uint8)
    size = len(records[0])
    if any(len(r) != size for r in records):
        raise ValueError('records differ in length (several frame_ids?); decode them in groups')
    return np.frombuffer(b''.join(records), dtype=np.uint8).reshape(len(records), size)


def decode_imu(records: np.ndarray | Sequence[bytes]) -> ImuArrays:
    """Deserialize Imu CDR records of a common ``frame_id`` in bulk.

    Parameters
    ----------
    records : (n, size) uint8 array or sequence of n ``bytes`` of equal length
        Serialized messages, each with its 4-byte encapsulation header.

    Returns
    -------
    ImuArrays
        The fields of all records (float64 arrays in native byte order).

    Raises
    ------
    ValueError
        Records of different byte order or frame_id, or a length that does not match the layout
        (not an Imu record, or truncated).
    """
    rec = as_record_array(records)
    if rec.shape[0] == 0:
        empty = np.zeros((0, 9))
        return ImuArrays(np.zeros(0, np.int64), '', np.zeros((0, 4)), empty, np.zeros((0, 3)),
                         empty.copy(), np.zeros((0, 3)), empty.copy())
    t_ns, frame_id, doubles = decode_stamped_doubles(rec, _N_DOUBLES)
    return ImuArrays(
        t_ns=t_ns,
        frame_id=frame_id,
        orientation=doubles[:, _ORI],
        orientation_covariance=doubles[:, _ORI_COV],
        angular_velocity=doubles[:, _GYR],
        angular_velocity_covariance=doubles[:, _GYR_COV],
        linear_acceleration=doubles[:, _ACC],
        linear_acceleration_covariance=doubles[:, _ACC_COV],
    )


def decode_stamped_doubles(records: np.ndarray | Sequence[bytes], n_doubles: int, *,
                           child_frame_id: bool = False) -> tuple[np.ndarray, str, np.ndarray]:
    """Inverse of :func:`encode_stamped_doubles`: ``(t_ns (n,), frame_id, doubles (n, k))``.

    With ``child_frame_id`` the records carry a second string (Odometry); the frame id returned
    is then ``(frame_id, child_frame_id)``.

    Raises
    ------
    ValueError
        Mixed byte orders or frame_ids, or a record size that does not match ``n_doubles``.
    """
    rec = as_record_array(records)
    n = rec.shape[0]
    if n == 0:
        return np.zeros(0, np.int64), '', np.zeros((0, n_doubles))
    if rec.shape[1] < 16:
        raise ValueError(f'record of {rec.shape[1]} bytes is too short')
    flag = rec[:, 1]
    if not (np.all(rec[:, 0] == 0) and np.all(flag == flag[0]) and flag[0] in (0, 1)):
        raise ValueError('records are not plain CDR of one byte order')
    order = '<' if flag[0] else '>'
    head = rec[:, 4:16].copy()                      # copy: contiguous for the views below
    sec = head[:, 0:4].view(order + 'i4').reshape(n).astype(np.int64)
    nsec = head[:, 4:8].view(order + 'u4').reshape(n).astype(np.int64)
    str_len = head[:, 8:12].view(order + 'u4').reshape(n)
    if not np.all(str_len == str_len[0]) or str_len[0] < 1:
        raise ValueError('records have different frame_id lengths; decode them in groups')
    # Parse the strings of the first record, then require the same prefix bytes in every record.
    first = rec[0].tobytes()
    strings, pos = [], 12
    for _ in range(2 if child_frame_id else 1):
        pos += -(pos - 4) % 4
        if pos + 4 > len(first):
            raise ValueError('record is too short for its strings (truncated?)')
        length = int(np.frombuffer(first[pos:pos + 4], order + 'u4')[0])
        if length < 1 or pos + 4 + length > len(first):
            raise ValueError('record string length is invalid (not this message type?)')
        strings.append(first[pos + 4:pos + 4 + length - 1].decode())
        pos += 4 + length
    off = pos + (-(pos - 4) % 8)
    if rec.shape[1] != off + 8 * n_doubles:
        raise ValueError(f'record size {rec.shape[1]} does not match the layout '
                         f'({off + 8 * n_doubles} bytes for frame ids {strings!r})')
    if n > 1 and not np.all(rec[:, 12:off] == rec[0, 12:off]):
        raise ValueError('records have different frame_ids; decode them in groups')
    frame_id = tuple(strings) if child_frame_id else strings[0]
    # one copy (owned, writable): the view is already native float64 when the byte orders agree
    doubles = rec[:, off:].copy().view(order + 'f8').astype(np.float64, copy=False)
    return sec * _NS_PER_S + nsec, frame_id, doubles


def encode_navsatfix(t_ns: np.ndarray, frame_id: str, status: np.ndarray, service: int,
                     lat_lon_alt_deg: np.ndarray, position_covariance: np.ndarray,
                     covariance_type: int, *, little_endian: bool = True) -> np.ndarray:
    """CDR records of ``sensor_msgs/NavSatFix`` in bulk.

    Layout after the header: ``int8 status``, pad, ``uint16 service``, pad to 8, latitude,
    longitude (deg), altitude (m), ``position_covariance[9]`` (float64), ``uint8`` covariance type.

    Parameters
    ----------
    t_ns : (n,) int64 stamps; frame_id : str; status : (n,) int8 NavSatStatus.status;
    service : int NavSatStatus.service; lat_lon_alt_deg : (n, 3) degrees, degrees, metres;
    position_covariance : (n, 9) m^2 (ENU); covariance_type : int; little_endian : bool.

    Returns
    -------
    numpy.ndarray
        ``(n, record_size)`` uint8.
    """
    t_ns = np.asarray(t_ns, dtype=np.int64).reshape(-1)
    n = t_ns.shape[0]
    order = '<' if little_endian else '>'
    prefix = _strings_prefix([frame_id], order)
    p_status, p_service, p_doubles, size = _navsatfix_layout(len(frame_id.encode()))
    out = np.zeros((n, size), dtype=np.uint8)
    out[:, 1] = 1 if little_endian else 0
    sec, nsec = stamp_split(t_ns)
    out[:, 4:8] = sec.astype(order + 'i4').view(np.uint8).reshape(n, 4)
    out[:, 8:12] = nsec.astype(order + 'u4').view(np.uint8).reshape(n, 4)
    head = prefix[:4 + len(frame_id.encode()) + 1]        # string length + chars + NUL
    out[:, 12:12 + len(head)] = np.frombuffer(head, np.uint8)
    out[:, p_status] = np.broadcast_to(np.asarray(status, np.int8), (n,)).view(np.uint8)
    out[:, p_service:p_service + 2] = np.frombuffer(
        np.array(service, order + 'u2').tobytes(), np.uint8)
    doubles = np.empty((n, 12))
    doubles[:, 0:3] = lat_lon_alt_deg
    doubles[:, 3:12] = position_covariance
    out[:, p_doubles:p_doubles + 96] = doubles.astype(order + 'f8').view(np.uint8).reshape(n, 96)
    out[:, -1] = covariance_type
    return out


def _navsatfix_layout(frame_id_nbytes: int) -> tuple[int, int, int, int]:
    """Record offsets of status, service, the first float64, and the record size."""
    body_after_string = 8 + 4 + frame_id_nbytes + 1
    p_status = 4 + body_after_string
    p_service = p_status + 1 + (-(body_after_string + 1) % 2)
    p_doubles = p_service + 2 + (-(p_service + 2 - 4) % 8)
    return p_status, p_service, p_doubles, p_doubles + 8 * 12 + 1


def decode_navsatfix(records: np.ndarray | Sequence[bytes]) -> dict[str, np.ndarray]:
    """Inverse of :func:`encode_navsatfix`: dict of t_ns, frame_id, status, service,
    lat_lon_alt_deg (n, 3), position_covariance (n, 9), covariance_type (n,)."""
    rec = as_record_array(records)
    n = rec.shape[0]
    if n == 0:
        return {'t_ns': np.zeros(0, np.int64), 'frame_id': '', 'status': np.zeros(0, np.int8),
                'service': np.zeros(0, np.uint16), 'lat_lon_alt_deg': np.zeros((0, 3)),
                'position_covariance': np.zeros((0, 9)), 'covariance_type': np.zeros(0, np.uint8)}
    if rec.shape[1] < 16 or not np.all(rec[:, 1] == rec[0, 1]) or rec[0, 1] not in (0, 1):
        raise ValueError('records are not plain CDR of one byte order')
    order = '<' if rec[0, 1] else '>'
    head = rec[:, 4:16].copy()
    str_len = head[:, 8:12].view(order + 'u4').reshape(n)
    if not np.all(str_len == str_len[0]) or str_len[0] < 1:
        raise ValueError('records have different frame_id lengths; decode them in groups')
    nbytes = int(str_len[0]) - 1
    p_status, p_service, p_doubles, size = _navsatfix_layout(nbytes)
    if rec.shape[1] != size:
        raise ValueError(f'record size {rec.shape[1]} does not match the NavSatFix layout ({size})')
    fid = rec[:, 16:16 + nbytes]
    if n > 1 and not np.all(fid == fid[0]):
        raise ValueError('records have different frame_ids; decode them in groups')
    doubles = np.ascontiguousarray(rec[:, p_doubles:p_doubles + 96]).view(order + 'f8')
    doubles = doubles.astype(np.float64)
    return {
        't_ns': head[:, 0:4].view(order + 'i4').reshape(n).astype(np.int64) * _NS_PER_S
        + head[:, 4:8].view(order + 'u4').reshape(n).astype(np.int64),
        'frame_id': fid[0].tobytes().decode(),
        'status': rec[:, p_status].view(np.int8).copy(),
        'service': np.ascontiguousarray(rec[:, p_service:p_service + 2]).view(order + 'u2')
        .reshape(n).astype(np.uint16),
        'lat_lon_alt_deg': doubles[:, 0:3], 'position_covariance': doubles[:, 3:12],
        'covariance_type': rec[:, -1].copy(),
    }
