"""Per-message ``sensor_msgs/msg/Imu`` on the wire: read and patch the CDR bytes, no rclpy message.

rclpy turns every received message into Python objects (header, Time, Quaternion, two Vector3 and
three float64[9] arrays, each through checking setters) and every published one back: measured here
~54 us to deserialize and ~16 us to build + ~16 us to serialize one Imu, against ~1 us for
``struct`` on the bytes. The nodes on the 1 kHz path subscribe with ``raw=True`` and use this
module; a message it cannot read (big-endian encapsulation, a length that does not match the
layout) returns ``None`` and the node falls back to rclpy's own deserialization.

Layout (little-endian CDR, see :mod:`limu_damping.io.cdr.imu_bulk`): encapsulation (4 bytes), stamp
sec/nanosec, frame_id (uint32 length incl. NUL, characters, NUL), padding to 8 (counted from the
end of the encapsulation), then 37 float64: orientation (4), orientation_covariance (9),
angular_velocity (3), angular_velocity_covariance (9), linear_acceleration (3),
linear_acceleration_covariance (9).
"""
from __future__ import annotations

import struct

from limu_damping.io.cdr.imu_bulk import imu_record_size

_NS = 1_000_000_000
_STAMP = struct.Struct('<iII')          # sec, nanosec, frame_id length (characters + NUL)
_DOUBLES = struct.Struct('<37d')
_GYRO_AND_COV = struct.Struct('<12d')   # angular_velocity (3) + angular_velocity_covariance (9)
_GYRO_INDEX = 13                        # first of the angular_velocity doubles
_ACCEL_INDEX = 25                       # first of the linear_acceleration doubles
_N_BYTES_DOUBLES = 37 * 8
# byte spans (from the first double) of the fields the input checks read: orientation and its
# covariance (doubles 0-12), angular_velocity_covariance (16-24), linear_acceleration_covariance (28-36)
_CHECKED_SPANS = ((0, 13 * 8), (16 * 8, 25 * 8), (28 * 8, 37 * 8))
# indices of the covariance diagonals (and orientation_covariance[0] at 4) among the 37 doubles
_DIAGONALS = (8, 12, 16, 20, 24, 28, 32, 36)


class ImuView:
    """Fields of one serialized Imu (the bytes are kept for :meth:`with_gyro`).

    Attributes
    ----------
    t_ns : int
        Header stamp, int64 ns.
    frame_id_raw : bytes
        ``header.frame_id`` as bytes, without the NUL (decode only when needed).
    gyro : tuple of 3 float
        angular_velocity x, y, z (rad/s).
    accel : tuple of 3 float
        linear_acceleration x, y, z (m/s^2).
    """

    __slots__ = ('data', 'pad', 'offset', 't_ns', 'frame_id_raw', 'gyro', 'accel')

    def __init__(self, data: bytes, pad: int, offset: int, t_ns: int, frame_id_raw: bytes,
                 values) -> None:
        self.data = data
        self.pad = pad
        self.offset = offset
        self.t_ns = t_ns
        self.frame_id_raw = frame_id_raw
        self.gyro = values[_GYRO_INDEX:_GYRO_INDEX + 3]
        self.accel = values[_ACCEL_INDEX:_ACCEL_INDEX + 3]

    def checked_fields_key(self) -> bytes:
        """The bytes of the fields the input checks read (orientation, its covariance and both data
        covariances): equal to the last good message's key means there is nothing to check."""
        data, o = self.data, self.offset
        (a0, a1), (b0, b1), (c0, c1) = _CHECKED_SPANS
        return data[o + a0:o + a1] + data[o + b0:o + b1] + data[o + c0:o + c1]

    def doubles(self) -> tuple:
        """The 37 float64 of the message body, in layout order (module docstring)."""
        return _DOUBLES.unpack_from(self.data, self.offset)

    def checked_fields(self, values=None) -> tuple:
        """``(orientation xyzw, orientation_covariance, angular_velocity_covariance,
        linear_acceleration_covariance)`` as tuples (from :meth:`doubles` or the given ``values``)."""
        v = self.doubles() if values is None else values
        return v[0:4], v[4:13], v[16:25], v[28:37]

    def fields_plainly_valid(self, values=None) -> bool:
        """Every double finite, every covariance diagonal >= 0 and orientation_covariance[0] >= 0 or
        -1 (REP-145: no orientation): the usual message, with nothing for the input checks to report.
        False means the full check (:meth:`~limu_damping.core.input.health.ImuInputCheck.check_fields`)
        has to look."""
        v = self.doubles() if values is None else values
        s = sum(v)
        return (s - s == 0.0 and min(v[i] for i in _DIAGONALS) >= 0.0
                and (v[4] >= 0.0 or v[4] == -1.0))

    def with_gyro(self, rate_xyz, cov_diag_xyz) -> bytes:
        """The same message with angular_velocity = ``rate_xyz`` and angular_velocity_covariance =
        diag(``cov_diag_xyz``); every other field (header, orientation, accelerometer) unchanged.
        The alignment padding is zeroed (serializers may leave it uninitialised)."""
        buf = bytearray(self.data)
        buf[self.pad:self.offset] = bytes(self.offset - self.pad)
        c0, c1, c2 = cov_diag_xyz
        _GYRO_AND_COV.pack_into(buf, self.offset + 8 * _GYRO_INDEX, rate_xyz[0], rate_xyz[1],
                                rate_xyz[2], c0, 0.0, 0.0, 0.0, c1, 0.0, 0.0, 0.0, c2)
        return bytes(buf)


def parse(data: bytes) -> ImuView | None:
    """:class:`ImuView` of a serialized Imu, or None when the bytes are not the little-endian
    layout (the caller then deserializes through rclpy)."""
    n = len(data)
    if n < 16 or data[0] != 0 or data[1] != 1:          # CDR_LE encapsulation only
        return None
    sec, nsec, length = _STAMP.unpack_from(data, 4)
    if length < 1:
        return None
    body = 12 + length                                   # after sec, nanosec, length, chars + NUL
    offset = 4 + body + (-body % 8)
    if n != offset + _N_BYTES_DOUBLES or nsec >= _NS:
        return None
    return ImuView(data, 4 + body, offset, sec * _NS + nsec, data[16:16 + length - 1],
                   _DOUBLES.unpack_from(data, offset))


#: larger Imu records are refused as oversized (a normal one is about 330 bytes)
MAX_IMU_BYTES = 4096


def oversized(frame_id: str, max_bytes: int = MAX_IMU_BYTES) -> bool:
    """Whether an Imu record with this ``frame_id`` is over ``max_bytes`` (refused by :func:`decode`)."""
    return imu_record_size(frame_id) > max_bytes


def decode(data: bytes, max_bytes: int = MAX_IMU_BYTES):
    """One raw Imu record as a subscriber callback takes it.

    Returns ``(view, msg, fault, detail)``: an :class:`ImuView` for the little-endian layout; else
    the message decoded by rclpy; else neither, with ``fault`` ``'oversized_message'`` or
    ``'malformed_message'`` and a detail for the log.
    """
    if len(data) > max_bytes:
        return None, None, 'oversized_message', f'IMU record of {len(data)} bytes'
    view = parse(data)
    if view is not None:
        return view, None, '', ''
    from rclpy.serialization import deserialize_message  # only for the rare other layout
    from sensor_msgs.msg import Imu
    try:
        return None, deserialize_message(data, Imu), '', ''
    except Exception as exc:  # noqa: BLE001 - a truncated/garbled record
        return None, None, 'malformed_message', f'IMU record of {len(data)} bytes: {exc}'
