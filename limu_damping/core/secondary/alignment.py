"""Initial alignment on a stationary base: levelling from the accelerometers, gyrocompassing for heading.

The algorithm: docs/algorithms.md, Alignment.

Over a stationary interval the mean specific force is ``f_b = C_bn [0, 0, g]`` and the mean body rate
``omega_b = C_bn omega_ie^n``. ``C_nb`` is the rotation that maps the measured pair onto the known ENU
pair with the gravity pair matched exactly (levelling) and the Earth-rate pair used for the remaining
degree of freedom, heading (gyrocompassing): TRIAD, :func:`limu_damping.core.common.attitude.triad`.
Sums are accumulated sample by sample, so streaming and batch give the same result.

Accuracy (first order, ENU attitude error ``psi``, errors = computed - true):

* tilt: ``psi_N = b_E / g``, ``psi_E = -b_N / g`` (accelerometer bias b in n), plus the VRW term
  ``VRW / (g sqrt(T))``;
* heading: ``psi_U = tan(lat) psi_N - eps_E / (Omega cos(lat))`` (eps_E east component of the gyro
  drift), plus ``ARW / (sqrt(T) Omega cos(lat))``.

For the default LIMU (50 ug bias, 0.1-0.5 deg/h drift, 0.003 deg/sqrt(h) ARW) at 55.75 N this is a tilt
of ~10 arcsec and a heading of 0.7-3.4 deg: an uncalibrated RLG's drift dominates gyrocompassing, and
the filter must refine heading afterwards (GPS velocity under manoeuvres). When the orientation is
known (bench), give it as parameters instead: :func:`attitude_from_euler`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from limu_damping.core.common import earth
from limu_damping.core.common.accumulate import running_sum
from limu_damping.core.common.attitude import triad

__all__ = ['AlignmentResult', 'StationaryAligner', 'align_stationary', 'attitude_from_euler',
           'euler_from_quat']


def attitude_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``quat_nb`` (xyzw) from roll, pitch, yaw (rad), intrinsic Z-Y-X in ENU/FLU (REP-103):
    yaw is about Up from East (yaw = 0: body x points East), pitch positive nose down per REP-103's
    right-handed y axis, roll about body x."""
    return Rotation.from_euler('ZYX', [yaw, pitch, roll]).as_quat()


def euler_from_quat(quat_nb) -> np.ndarray:
    """(roll, pitch, yaw) rad for ``quat_nb`` of shape (..., 4), inverse of :func:`attitude_from_euler`."""
    ypr = Rotation.from_quat(quat_nb).as_euler('ZYX')
    return ypr[..., ::-1]


@dataclass
class AlignmentResult:
    """Outcome of a stationary alignment.

    Attributes
    ----------
    quat_nb : ndarray (4,)
        Attitude, xyzw quaternion of C_nb.
    duration_s : float
        Length of the interval used.
    n_samples : int
    sigma_tilt_rad, sigma_heading_rad : float
        Predicted one-sigma errors from the sensor specification given (see module docstring).
    stationary : bool
        False when the data show motion (alignment then unreliable; the caller decides).
    max_rate_dev_rad_s, max_force_dev_mps2 : float
        Largest deviation of a 1 s window mean from the overall mean (the motion test statistics).
    """

    quat_nb: np.ndarray
    duration_s: float
    n_samples: int
    sigma_tilt_rad: float
    sigma_heading_rad: float
    stationary: bool
    max_rate_dev_rad_s: float
    max_force_dev_mps2: float


class StationaryAligner:
    """Accumulates increments over a stationary interval and aligns (levelling + gyrocompassing).

    Parameters
    ----------
    lat : float
        Latitude (rad), from parameters or GPS.
    h : float
        Height (m), for normal gravity.
    accel_bias_sigma, gyro_bias_sigma : float
        Sensor specification for the accuracy prediction (m/s^2, rad/s).
    accel_vrw, gyro_arw : float
        White-noise densities (m/s/sqrt(s), rad/sqrt(s)).
    window_s : float
        Window for the motion test.
    rate_threshold, force_threshold : float
        Motion-test thresholds on window means (rad/s, m/s^2).
    """

    def __init__(self, lat: float, h: float = 0.0, *, accel_bias_sigma: float = 50e-6 * 9.80665,
                 gyro_bias_sigma: float = np.radians(0.3) / 3600.0, accel_vrw: float = 20e-6 * 9.80665,
                 gyro_arw: float = np.radians(0.003) / 60.0, window_s: float = 1.0,
                 rate_threshold: float = 1e-4, force_threshold: float = 0.05):
        if abs(np.cos(lat)) < 1e-3:
            raise ValueError('gyrocompassing is impossible at the poles')
        self.lat, self.h = float(lat), float(h)
        self.spec = (accel_bias_sigma, gyro_bias_sigma, accel_vrw, gyro_arw)
        self.window_s = float(window_s)
        self.rate_threshold, self.force_threshold = float(rate_threshold), float(force_threshold)
        self.reset()

    def reset(self) -> None:
        """Forget everything accumulated (motion detected, restart)."""
        self._sum_th = np.zeros(3)
        self._sum_dv = np.zeros(3)
        self._t = 0.0
        self._n = 0
        # window means for the motion test
        self._win_th, self._win_dv, self._win_t = np.zeros(3), np.zeros(3), 0.0
        self._windows: list[tuple[np.ndarray, np.ndarray]] = []
        self._checked = 0

    @property
    def duration_s(self) -> float:
        """Time in complete windows (what :meth:`result` uses), s."""
        return self._t

    @property
    def accumulated_s(self) -> float:
        """Time of every sample added, including an incomplete last window, s."""
        return self._t + self._win_t

    def add(self, dtheta_b, dv_b, dt) -> None:
        """Accumulate samples (arrays (n, 3) or one sample (3,); ``dt`` scalar or (n,))."""
        th = np.asarray(dtheta_b, float).reshape(-1, 3)
        dv = np.asarray(dv_b, float).reshape(-1, 3)
        dts = np.broadcast_to(np.asarray(dt, float), (th.shape[0],))
        # split at window boundaries so that window statistics do not depend on chunking
        i = 0
        n = th.shape[0]
        while i < n:
            # running sums in sample order: the same bits for any chunking (core.accumulate)
            cum = np.cumsum(np.concatenate([[self._win_t], dts[i:]]))[1:]
            j = i + int(np.searchsorted(cum, self.window_s - 1e-12)) + 1
            j = min(j, n)
            self._win_th = running_sum(self._win_th, th[i:j])
            self._win_dv = running_sum(self._win_dv, dv[i:j])
            self._win_t = float(cum[j - i - 1])
            if self._win_t >= self.window_s - 1e-12:
                self._windows.append((self._win_th / self._win_t, self._win_dv / self._win_t))
                self._sum_th += self._win_th
                self._sum_dv += self._win_dv
                self._t += self._win_t
                self._win_th, self._win_dv, self._win_t = np.zeros(3), np.zeros(3), 0.0
            self._n += j - i
            i = j

    def moving(self) -> bool:
        """True when a window completed since the last call deviates from the mean of the complete
        windows by more than the motion thresholds (the test :meth:`result` applies at the end,
        applied as the windows come, so that a caller can stop waiting for a standstill early)."""
        if len(self._windows) <= self._checked or self._t <= 0.0:
            return False
        omega_b, f_b = self._sum_th / self._t, self._sum_dv / self._t
        new = self._windows[self._checked:]
        self._checked = len(self._windows)
        return any(float(np.abs(w - omega_b).max()) > self.rate_threshold
                   or float(np.abs(f - f_b).max()) > self.force_threshold for w, f in new)

    def result(self) -> AlignmentResult:
        """Align from the complete windows accumulated so far."""
        if self._t <= 0.0:
            raise ValueError('no complete alignment window accumulated yet')
        omega_b = self._sum_th / self._t
        f_b = self._sum_dv / self._t
        f_n = -earth.gravity_n(self.lat, self.h)
        w_n = earth.omega_ie_n(self.lat)
        quat_nb = Rotation.from_matrix(triad(f_n, w_n, f_b, omega_b)).as_quat()
        wins = np.array([w for w, _ in self._windows])
        fins = np.array([f for _, f in self._windows])
        rate_dev = float(np.abs(wins - omega_b).max())
        force_dev = float(np.abs(fins - f_b).max())
        sa, sg, vrw, arw = self.spec
        g = float(earth.gravity_magnitude(self.lat, self.h))
        om_h = earth.OMEGA_IE * np.cos(self.lat)
        sig_tilt = float(np.hypot(sa / g, vrw / (g * np.sqrt(self._t))))
        sig_head = float(np.sqrt((sg / om_h) ** 2 + (arw / (np.sqrt(self._t) * om_h)) ** 2
                                 + (np.tan(self.lat) * sig_tilt) ** 2))
        stationary = rate_dev <= self.rate_threshold and force_dev <= self.force_threshold
        return AlignmentResult(quat_nb, self._t, self._n, sig_tilt, sig_head, stationary,
                               rate_dev, force_dev)


def align_stationary(dtheta_b, dv_b, dt, lat: float, h: float = 0.0, **kwargs) -> AlignmentResult:
    """Batch alignment over whole arrays (same numbers as streaming :class:`StationaryAligner`)."""
    aligner = StationaryAligner(lat, h, **kwargs)
    aligner.add(dtheta_b, dv_b, dt)
    return aligner.result()
