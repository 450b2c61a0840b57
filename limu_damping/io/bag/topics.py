"""The bag format of limu_damping: topic table, frames, message constants, stamps, errors.

Shared by :mod:`limu_damping.io.bag.writer` and :mod:`limu_damping.io.bag.reader` (and the nodes,
which publish the same content). Units at this edge: NavSatFix carries degrees and metres
(REP-145 / sensor_msgs), everything else SI; arrays use the project convention (``lla`` in rad,
rad, m).
"""
from __future__ import annotations

import numpy as np
from rosbags.typesys import Stores, get_typestore

from limu_damping.params.exit_codes import BadInputError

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


class OutputRefusedError(BagError, BadInputError):
    """An output path refused before any work (exists, parent missing or not writable, the input)."""


class InputTopicError(BagError, BadInputError):
    """An input bag lacks a topic, or the topic has another message type than the one needed."""


class InputBagError(BagError, BadInputError):
    """An input bag is missing (no folder, no metadata.yaml), or the input bag a processed bag
    references is gone or is not the bag that was processed."""


def stamp(t_ns: int):
    """Rosbags ``builtin_interfaces/msg/Time`` from int64 nanoseconds (floor semantics)."""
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

    from limu_damping.core.common.earth import lla_to_enu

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
