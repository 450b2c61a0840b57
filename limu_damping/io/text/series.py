"""What the text readers return and the writers take: IMU, GNSS and reference series in the
package's frames (body FLU, navigation ENU; :mod:`limu_damping.core.common.frames` converts at
the reader), times as int64 nanoseconds.

The IMU series keeps what the file held per sensor, an average rate or an increment over the
interval ending at the stamp; :meth:`ImuSeries.rates` turns it into the bag's form (average rates,
the Imu message convention) with the same interval rule the nodes and ``process`` use to turn rates
back into increments (:mod:`limu_damping.core.common.imu_stream`), so an increment survives the
round trip to within one rounding.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from limu_damping.core.common.imu_stream import sample_intervals_ns

__all__ = ['ImuSeries', 'GnssSeries', 'ReferenceSeries', 'SENSOR_KINDS']

SENSOR_KINDS = ('rate', 'increment')


@dataclass
class ImuSeries:
    """IMU samples in body FLU.

    Attributes
    ----------
    t_ns : (n,) int64
        Stamps, strictly increasing: the end of each sample's interval.
    gyro_b, accel_b : (n, 3) float
        rad/s and m/s^2 (kind 'rate', averages over the interval) or rad and m/s (kind 'increment').
    gyro_kind, accel_kind : str
        'rate' or 'increment'.
    """

    t_ns: np.ndarray
    gyro_b: np.ndarray
    accel_b: np.ndarray
    gyro_kind: str = 'rate'
    accel_kind: str = 'rate'

    def __len__(self) -> int:
        return int(self.t_ns.size)

    def median_interval_ns(self) -> int:
        """Median sample interval (ns); the nominal interval when none is given."""
        if self.t_ns.size < 2:
            raise ValueError('one IMU sample: give the IMU rate')
        return int(np.median(np.diff(self.t_ns)))

    def rates(self, nominal_dt_ns: int, gap_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """``(angular_velocity_b, linear_acceleration_b)``: increments divided by the interval of
        :func:`~limu_damping.core.common.imu_stream.sample_intervals_ns` (the nominal one for the
        first sample and across a gap longer than ``gap_ns``)."""
        dt = (sample_intervals_ns(self.t_ns, nominal_dt_ns, gap_ns) * 1e-9)[:, None]
        w = self.gyro_b / dt if self.gyro_kind == 'increment' else np.asarray(self.gyro_b, float)
        f = self.accel_b / dt if self.accel_kind == 'increment' else np.asarray(self.accel_b, float)
        return w, f


@dataclass
class GnssSeries:
    """GNSS fixes (and optionally velocities): ``lat_lon_h_deg`` (deg, deg, m ellipsoidal) as the
    file and NavSatFix hold them, ``sigma_enu`` (m), ``vel_enu`` / ``sigma_vel_enu`` (m/s) or
    None."""

    t_ns: np.ndarray
    lat_lon_h_deg: np.ndarray
    sigma_enu: np.ndarray
    vel_enu: np.ndarray | None = None
    sigma_vel_enu: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.t_ns.size)


@dataclass
class ReferenceSeries:
    """A reference trajectory: ``lla`` (rad, rad, m), and when known ``vel_enu`` (m/s) and
    ``quat_nb`` (ENU/FLU, xyzw); ``source`` says where it came from (for the report)."""

    t_ns: np.ndarray
    lla: np.ndarray
    vel_enu: np.ndarray | None = None
    quat_nb: np.ndarray | None = None
    source: str = ''

    def __len__(self) -> int:
        return int(self.t_ns.size)
