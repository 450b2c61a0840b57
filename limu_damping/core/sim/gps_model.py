"""GPS receiver model: position and velocity fixes with white + Gauss-Markov noise, outliers, steps
and outages.

For fix ``j`` at time ``t_j`` (on the IMU sample grid)::

    pos_err_enu_j = white_j + gm_j (+ outlier_j) (+ step while t_j in a step window)
    vel_err_enu_j = white velocity noise

``white`` and ``gm`` split the nominal per-axis variance (``sigma_h`` for East/North, ``sigma_v``
for Up) as ``(1 - gm_fraction)`` and ``gm_fraction``; the Gauss-Markov part is discretised exactly at
the fix interval. An outlier (probability ``outlier_probability`` per fix, i.i.d.) adds
``outlier_magnitude`` metres in a uniformly random 3-D direction; its ``outlier`` flag is truth, not
something a receiver would report. Steps are windows ``[start, start + duration)`` during which a
constant ENU offset is added. The antenna may sit at a lever arm ``l_b`` from the IMU: position
``+ C_nb l_b``, velocity ``+ C_nb (omega_eb_b x l_b)``.

Outages (documented choice): during an outage window the receiver sends **no message at all** (the
fix is dropped, not sent as NO_FIX); ``status`` of every emitted fix is ``STATUS_FIX`` (0) and its
sigmas are the nominal total noise sigmas (honest for the white + GM noise, not for outliers/steps).

Random draws are made for every fix on the grid (emitted or not), each source from its own generator,
so outages and chunking do not shift the noise of later fixes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from limu_damping.core.common import earth
from limu_damping.core.sim.imu_model import GaussMarkov
from limu_damping.params.simulator import GpsConfig

__all__ = ['GpsFixes', 'GpsModel', 'in_windows', 'NOISE_SOURCES', 'STATUS_FIX']

NOISE_SOURCES = ('gps_white', 'gps_gm', 'gps_vel', 'gps_outlier')
STATUS_FIX = 0   # sensor_msgs/NavSatStatus.STATUS_FIX


@dataclass
class GpsFixes:
    """A batch of GPS fixes.

    Attributes
    ----------
    t_ns : ndarray (m,) int64
        Fix time (simulated), ns.
    lla : ndarray (m, 3)
        Measured antenna position (rad, rad, m).
    vel_n : ndarray (m, 3)
        Measured ENU velocity, m/s.
    sigma_pos_enu : ndarray (m, 3)
        Nominal 1-sigma position noise per ENU axis, m.
    sigma_vel : ndarray (m, 3)
        Nominal 1-sigma velocity noise per ENU axis, m/s.
    status : ndarray (m,) int8
        NavSatStatus status (always STATUS_FIX: no message is sent during an outage).
    outlier : ndarray (m,) bool
        Truth: this fix carries an outlier.
    """

    t_ns: np.ndarray
    lla: np.ndarray
    vel_n: np.ndarray
    sigma_pos_enu: np.ndarray
    sigma_vel: np.ndarray
    status: np.ndarray
    outlier: np.ndarray

    @classmethod
    def empty(cls) -> 'GpsFixes':
        z3 = np.zeros((0, 3))
        return cls(np.zeros(0, np.int64), z3, z3.copy(), z3.copy(), z3.copy(), np.zeros(0, np.int8),
                   np.zeros(0, bool))

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


def in_windows(t, windows) -> np.ndarray:
    """Boolean mask of times ``t`` inside any window ``[start, start + duration)``."""
    t = np.asarray(t, dtype=float)
    mask = np.zeros(t.shape, dtype=bool)
    for start, duration in windows:
        mask |= (t >= start) & (t < start + duration)
    return mask


class GpsModel:
    """Stateful GPS error model (see the module docstring).

    Parameters
    ----------
    gps : GpsConfig
    rngs : dict[str, numpy.random.Generator]
        One generator per name in :data:`NOISE_SOURCES`.
    """

    def __init__(self, gps: GpsConfig, rngs: dict):
        self.rate_hz = float(gps.rate_hz)
        sig = np.array([gps.pos_sigma_h_m, gps.pos_sigma_h_m, gps.pos_sigma_v_m])
        frac = float(gps.pos_gm_fraction)
        self.sigma_pos = sig
        self.sigma_white = sig * np.sqrt(1.0 - frac)
        self.gm = GaussMarkov(rngs['gps_gm'], sig * np.sqrt(frac), gps.pos_gm_tau_s, 1.0 / self.rate_hz)
        self.sigma_vel = np.full(3, float(gps.vel_sigma_mps))
        self.p_outlier = float(gps.outlier_probability)
        self.outlier_m = float(gps.outlier_magnitude_m)
        self.steps = [tuple(w) for w in gps.step_windows_s]
        self.step_enu = np.asarray(gps.step_magnitude_enu_m, dtype=float)
        self.outages = [tuple(w) for w in gps.outage_windows_s]
        self.lever_b = np.asarray(gps.lever_arm_b_m, dtype=float)
        self.rng_white = rngs['gps_white']
        self.rng_vel = rngs['gps_vel']
        self.rng_outlier = rngs['gps_outlier']

    def measure(self, t_ns, lla, vel_n, quat_nb=None, omega_eb_b=None) -> GpsFixes:
        """Fixes at the true IMU states of the grid times ``t_ns`` (m,); outage fixes are dropped.

        Parameters
        ----------
        t_ns : ndarray (m,) int64
        lla, vel_n : ndarray (m, 3)
            True IMU position and velocity.
        quat_nb : ndarray (m, 4), optional
            True attitude (needed only with a non-zero lever arm).
        omega_eb_b : ndarray (m, 3), optional
            Body rate with respect to the Earth, rad/s (lever-arm velocity).
        """
        t_ns = np.asarray(t_ns, dtype=np.int64)
        m = t_ns.shape[0]
        t = t_ns * 1e-9
        err = self.sigma_white * self.rng_white.standard_normal((m, 3)) + self.gm.next(m)
        # one row of draws per fix (occurrence, direction): the stream is the same whatever the
        # batch sizes, because rows are consumed in order
        r = self.rng_outlier.random((m, 3))
        outlier = r[:, 0] < self.p_outlier
        cos_el, az = 2.0 * r[:, 1] - 1.0, 2.0 * np.pi * r[:, 2]      # uniform on the sphere
        sin_el = np.sqrt(1.0 - cos_el ** 2)
        direction = np.stack([sin_el * np.cos(az), sin_el * np.sin(az), cos_el], axis=1)
        err = err + np.where(outlier[:, None], self.outlier_m * direction, 0.0)
        err = err + in_windows(t, self.steps)[:, None] * self.step_enu[None, :]
        vel = vel_n + self.sigma_vel * self.rng_vel.standard_normal((m, 3))
        if np.any(self.lever_b != 0.0):
            from scipy.spatial.transform import Rotation
            rot = Rotation.from_quat(quat_nb)
            err = err + rot.apply(self.lever_b)
            if omega_eb_b is not None:
                vel = vel + rot.apply(np.cross(omega_eb_b, self.lever_b))
        r_m, r_n = earth.principal_radii(lla[:, 0])
        lla_meas = np.stack([lla[:, 0] + err[:, 1] / (r_m + lla[:, 2]),
                             lla[:, 1] + err[:, 0] / ((r_n + lla[:, 2]) * np.cos(lla[:, 0])),
                             lla[:, 2] + err[:, 2]], axis=1)
        keep = ~in_windows(t, self.outages)
        return GpsFixes(t_ns=t_ns[keep], lla=lla_meas[keep], vel_n=vel[keep],
                        sigma_pos_enu=np.tile(self.sigma_pos, (int(keep.sum()), 1)),
                        sigma_vel=np.tile(self.sigma_vel, (int(keep.sum()), 1)),
                        status=np.full(int(keep.sum()), STATUS_FIX, dtype=np.int8),
                        outlier=outlier[keep])
