"""In-motion coarse alignment aided by GPS velocity: the velocity-integration ("optimization-based",
OBA) method of Wu & Pan (IEEE TAES 2013), with its error covariance from the geometry.

The algorithm: docs/algorithms.md, Alignment.

Frames: ``n0`` is the ENU frame at the window start ``t0`` frozen in inertial space, ``b0`` the body
frame at ``t0`` frozen in inertial space. Then ``C_nb(t) = C_n_n0(t) C_n0_b0 C_b0_b(t)`` where the
gyros give ``C_b0_b`` (they measure ``omega_ib``) and ``C_n0_n(t)`` is the rotation of the nav frame
at ``omega_in = omega_ie + omega_en`` (Earth rate: 0.25 deg in a minute, included). Integrating the
velocity equation ``dv/dt = C_nb f - (2 omega_ie + omega_en) x v + g`` from ``t_r`` (the first GPS
velocity stamp of the window) to each later GPS stamp ``t_k`` gives the vector pairs::

    alpha_k = int C_b0_b f dt                                   (body side, from the IMU)
    beta_k  = C_n0_n(t_k) v(t_k) - C_n0_n(t_r) v(t_r) + int C_n0_n (omega_ie x v - g) dt  (GPS)
    beta_k  = C_n0_b0 alpha_k                                    (Wahba: scipy align_vectors)

Heading is observable only when the horizontal parts of ``beta`` vary (a turn or a speed change);
on a straight constant-velocity drive only gravity and its slow rotation with the Earth are seen
(gyrocompassing in motion, heading error ~ drift / (Omega cos lat), a few degrees).

Sensor errors in the fit. The accelerometer bias ``b`` and the gyro drift ``eps`` change the body
side to first order: ``d alpha_k = A_k b`` with ``A = int C_b0_b dt``, ``d alpha_k = G_k eps`` with
``G = -int [d alpha x] A``, and ``eps`` rotates the final ``C_b0_b(t_end)`` by ``A(t_end) eps``.
Both are estimated with the rotation, ``beta_k = C (alpha_k - G_k eps - A_k b)``, their one-sigma
sensor errors as zero-mean priors (MAP, a few Gauss-Newton steps from the Wahba solution): a
navigation-grade prior holds them at ~0 (the plain Wahba fit), a MEMS one lets the fit take out a
drift of hundreds of deg/h, which would otherwise tilt the window's gravity by degrees and leave
metres per second of residual.

Covariance (first order). With ``a_k = C (alpha_k - ...)``, the unknowns ``x = (theta, eps, b)``
(``theta`` the rotation error in ``n0``) and ``e_k = -[a_k x] theta - C G_k eps - C A_k b`` the
pair's error, the normal matrix ``N = sum J_k^T J_k / sigma_w^2 + prior`` gives the covariance of
``x``; the final attitude error is ``theta - C A(t_end) eps``. The sources, all propagated through
this geometry (none is a constant guess):

* GPS velocity white noise at ``t_k`` (``sigma_w``: the receiver's sigma, scaled up when the fit
  residuals are larger than it explains -- lever arm, latency, vibration);
* the same noise at the reference ``t_r`` (common to every pair);
* the priors of ``b`` and ``eps`` (what the window cannot tell apart from the attitude, e.g. a
  horizontal drift against the heading on a straight drive, keeps its prior sigma).

Not modelled (small for a land vehicle, stated rather than hidden): scale-factor errors (100 ppm of
a 20 m/s change is 2 mm/s), the GPS lever arm (``omega x l``: 1 cm/s at 10 deg/s and 5 cm) and a
GPS/IMU time offset -- the last two show in the residuals and thus in ``sigma_w``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from limu_damping.core.common import earth
from limu_damping.core.secondary.error_model import lla_add_enu
from limu_damping.core.secondary.mechanization import coning_sculling, quat_from_rotvec, quat_mul

__all__ = ['MotionAligner', 'MotionAlignmentResult', 'MotionSolution', 'fit_with_sensor_errors',
           'solve_velocity_integration']


@dataclass
class MotionSolution:
    """One solve of the window (accepted or not).

    Attributes
    ----------
    quat_nb : ndarray (4,)
        Attitude at ``t_end_ns``, xyzw quaternion of C_nb.
    cov_att : ndarray (3, 3)
        Covariance of the attitude error (ENU rotation vector), rad^2.
    sigma_tilt_rad, sigma_heading_rad : float
        ``sqrt(max(P_EE, P_NN))`` and ``sqrt(P_UU)`` of ``cov_att``.
    residual_rms_mps : float
        RMS per axis of ``beta_k - C alpha_k``.
    sigma_white_mps : float
        The white velocity error used (receiver sigma, or larger from the residuals).
    excitation_mps : float
        RMS deviation of the horizontal ``beta`` from their mean (0 on a straight constant-speed
        drive: heading unobservable).
    n_pairs : int
    gyro_drift_b_rad_s, accel_bias_b_mps2 : ndarray (3,)
        The window's gyro drift and accelerometer bias estimated with the attitude (body frame).
    """

    quat_nb: np.ndarray
    cov_att: np.ndarray
    sigma_tilt_rad: float
    sigma_heading_rad: float
    residual_rms_mps: float
    sigma_white_mps: float
    excitation_mps: float
    n_pairs: int
    gyro_drift_b_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_bias_b_mps2: np.ndarray = field(default_factory=lambda: np.zeros(3))


def solve_velocity_integration(alpha_b0, beta_n0):
    """Wahba solve of ``beta = C_n0_b0 alpha`` (equal weights) and the rotation-error map.

    Parameters
    ----------
    alpha_b0, beta_n0 : ndarray (m, 3)
        Vector pairs (m >= 2), m/s.

    Returns
    -------
    rot : scipy Rotation
        ``C_n0_b0``.
    S : ndarray (m, 3, 3)
        ``[a_k x]`` with ``a_k = C alpha_k``.
    H_inv : ndarray (3, 3)
        ``(sum S_k^T S_k)^-1`` (entries ~inf along an unobservable axis).
    resid : ndarray (m, 3)
        ``beta_k - C alpha_k``.
    """
    rot, _ = Rotation.align_vectors(beta_n0, alpha_b0)
    a = rot.apply(alpha_b0)
    S = earth.skew(a)
    H = np.einsum('kji,kjl->il', S, S)          # sum S^T S = sum (|a|^2 I - a a^T)
    w, V = np.linalg.eigh(H)
    # an eigenvalue tiny against the largest is an unobservable direction: a huge variance there
    # (1e30, finite so that the products below stay finite)
    w_inv = np.where(w > 1e-12 * max(w[-1], 1e-300), 1.0 / np.maximum(w, 1e-300), 1e30)
    H_inv = (V * w_inv) @ V.T
    return rot, S, H_inv, beta_n0 - a


def fit_with_sensor_errors(alpha_b0, beta_n0, dA, dG, sigma_gps2, sigma_bg, sigma_ba):
    """The velocity fit with the gyro drift and the accelerometer bias estimated alongside (module
    docstring): Gauss-Newton steps on the rotation from the Wahba solution.

    Parameters
    ----------
    alpha_b0, beta_n0 : ndarray (m, 3)
        Vector pairs, m/s.
    dA, dG : ndarray (m, 3, 3)
        ``d alpha / d b`` and ``d alpha / d eps`` of each pair, s and m/s / (rad/s).
    sigma_gps2 : float
        The receiver's velocity variance per axis, (m/s)^2.
    sigma_bg, sigma_ba : float
        Prior sigmas of the drift (rad/s) and the bias (m/s^2).

    Returns
    -------
    C : ndarray (3, 3)
        ``C_n0_b0``.
    x_err : ndarray (6,)
        Drift (rad/s) and bias (m/s^2), body frame.
    resid : ndarray (m, 3)
        ``beta_k - C (alpha_k - G_k eps - A_k b)``.
    sw2 : float
        The white velocity variance used (the receiver's, or larger from the residuals).
    Px : ndarray (9, 9)
        Covariance of (rotation error in ``n0``, drift, bias).
    """
    rot, _, _, resid = solve_velocity_integration(alpha_b0, beta_n0)
    C = rot.as_matrix()
    m = alpha_b0.shape[0]
    # residuals hold the white part twice (at t_k and at t_r): scale the model up, never down
    sw2 = max(sigma_gps2, 0.5 * float(np.sum(resid ** 2)) / max(3 * m - 3, 1))
    prior = np.concatenate([np.zeros(3), np.full(3, 1.0 / max(sigma_bg, 1e-30) ** 2),
                            np.full(3, 1.0 / max(sigma_ba, 1e-30) ** 2)])
    x_err = np.zeros(6)

    def linearise(C, x_err):
        a = alpha_b0 - np.einsum('kij,j->ki', dG, x_err[:3]) - np.einsum('kij,j->ki', dA, x_err[3:])
        # e_k ~ -[C a_k x] theta - C G_k d_eps - C A_k d_b: the columns of J_k
        J = -np.concatenate([earth.skew(a @ C.T), np.einsum('ij,kjl->kil', C, dG),
                             np.einsum('ij,kjl->kil', C, dA)], axis=2)
        return beta_n0 - a @ C.T, J

    for _ in range(3):
        e, J = linearise(C, x_err)
        N = np.einsum('kji,kjl->il', J, J) / sw2 + np.diag(prior)
        r = np.einsum('kji,kj->i', J, e) / sw2 - prior * np.concatenate([np.zeros(3), x_err])
        dx = _solve_normal(N, r)[0]
        C = Rotation.from_rotvec(dx[:3]).as_matrix() @ C
        x_err = x_err + dx[3:]
        if float(np.max(np.abs(dx[:3]))) < 1e-9:
            break
    resid, J = linearise(C, x_err)
    sw2 = max(sigma_gps2, 0.5 * float(np.sum(resid ** 2)) / max(3 * m - 9, 1))
    N = np.einsum('kji,kjl->il', J, J) / sw2 + np.diag(prior)
    N_inv = _solve_normal(N, np.zeros(9))[1]
    # the reference velocity's noise is common to every pair
    M_r = N_inv @ J.sum(axis=0).T / sw2
    return C, x_err, resid, sw2, N_inv + sw2 * M_r @ M_r.T


def _solve_normal(N, r):
    """``N^-1 r`` (an unobservable direction left out) and ``N^-1`` with a huge variance (1e30) along
    an unobservable direction: eigenvalues tiny against the largest after scaling ``N`` to a unit
    diagonal (rad and rad/s, m/s^2 differ by orders of magnitude)."""
    d = 1.0 / np.sqrt(np.maximum(np.diag(N), 1e-300))
    w, V = np.linalg.eigh(N * d[:, None] * d[None, :])
    ok = w > 1e-12 * max(w[-1], 1e-300)
    w_sol = np.where(ok, 1.0 / np.maximum(w, 1e-300), 0.0)
    w_cov = np.where(ok, 1.0 / np.maximum(w, 1e-300), 1e30)
    x = d * ((V * w_sol) @ (V.T @ (d * r)))
    return x, ((V * w_cov) @ V.T) * d[:, None] * d[None, :]


@dataclass
class MotionAlignmentResult:
    """An accepted in-motion alignment (what the navigation starts from).

    Attributes
    ----------
    t_ns : int
        Stamp of the state (the window end, an IMU sample).
    quat_nb, vel_n, lla : ndarray
        Attitude (xyzw of C_nb), ENU velocity (m/s) and position (rad, rad, m; None without fixes).
    sigma_tilt_rad, sigma_heading_rad, sigma_vel_mps, sigma_pos_m : float
    method : str
        ``'velocity_integration'`` or ``'gps_course'`` (heading from the GPS course, last resort).
    duration_s : float
        Window length (first GPS velocity to the end).
    solution : MotionSolution
    """

    t_ns: int
    quat_nb: np.ndarray
    vel_n: np.ndarray
    lla: np.ndarray | None
    sigma_tilt_rad: float
    sigma_heading_rad: float
    sigma_vel_mps: float
    sigma_pos_m: float
    method: str
    duration_s: float
    solution: MotionSolution = field(repr=False)


class MotionAligner:
    """Streaming velocity-integration alignment over a window that grows until heading is known.

    Feed compensated IMU increments (:meth:`add_imu`) and the GPS (:meth:`add_gps_vel`,
    :meth:`add_gps_fix`) in time order; :meth:`solve` at a major-interval end returns a
    :class:`MotionAlignmentResult` when the window is long enough (``min_window_s``), the fit is
    consistent (residual RMS <= ``max_residual_mps``) and the heading sigma is at most
    ``heading_sigma_rad``. At ``max_window_s`` without that: heading from the GPS course if the speed
    is at least ``course_min_speed_mps`` (sigma ``course_sigma_rad``; assumes body x along the
    direction of travel, i.e. a land vehicle without side-slip) when that is better than the fit,
    otherwise the window restarts (keep waiting). An inconsistent fit also restarts the window.

    Parameters
    ----------
    lat, h : float
        Position for gravity and Earth rate until a fix arrives (rad, m).
    minor_per_major : int
        IMU samples per attitude update (coning/sculling over each).
    accel_bias_sigma, gyro_bias_sigma : float
        One-sigma residual sensor errors after compensation (m/s^2, rad/s), for the covariance.
    """

    def __init__(self, lat: float, h: float = 0.0, *, minor_per_major: int = 10,
                 min_window_s: float = 10.0, max_window_s: float = 60.0,
                 heading_sigma_rad: float = math.radians(1.0), max_residual_mps: float = 0.5,
                 course_min_speed_mps: float = 5.0, course_sigma_rad: float = math.radians(5.0),
                 accel_bias_sigma: float = 100e-6 * 9.80665,
                 gyro_bias_sigma: float = math.radians(0.5) / 3600.0):
        if min_window_s <= 0.0 or max_window_s < min_window_s:
            raise ValueError('need 0 < min_window_s <= max_window_s')
        self.k = int(minor_per_major)
        self.lat0, self.h0 = float(lat), float(h)
        self.min_window_s, self.max_window_s = float(min_window_s), float(max_window_s)
        self.heading_sigma_rad, self.max_residual_mps = float(heading_sigma_rad), float(max_residual_mps)
        self.course_min_speed_mps = float(course_min_speed_mps)
        self.course_sigma_rad = float(course_sigma_rad)
        self.sigma_ba, self.sigma_bg = float(accel_bias_sigma), float(gyro_bias_sigma)
        self.restarts = {'gap': 0, 'residual': 0, 'unobservable': 0}
        self.last: MotionSolution | None = None
        self.reset()

    def reset(self) -> None:
        """Forget the window (a new one starts with the next IMU sample)."""
        self.t0_ns: int | None = None
        self._q = (0.0, 0.0, 0.0, 1.0)          # C_b0_b at the last major end
        self._alpha = np.zeros(3)
        self._A = np.zeros((3, 3))
        self._G = np.zeros((3, 3))
        self._carry_th = np.zeros((0, 3))
        self._carry_dv = np.zeros((0, 3))
        self._carry_dt = np.zeros(0)
        self._carry_t = np.zeros(0, np.int64)
        self._prev = (np.zeros(3), np.zeros(3))
        # per major end (and t0): stamp, and alpha (3), A (9), G (9), q (4); capacity doubles
        self._rec_t = np.zeros(256, np.int64)
        self._rec = np.zeros((256, 25))
        self._n_rec = 0
        self._vel: list = []                     # (t_ns, v_n, sigma (3,))
        self._fix = None                         # latest (t_ns, lla, sigma_enu)
        # samples added but not integrated yet (integration waits for a solve: a node adds a few
        # samples per call, and numpy per call costs more than the arithmetic)
        self._buf: list = []
        self._n_samples = 0
        self._t_end = None
        self._fixes: list = []                   # (t_ns, lla, sigma_enu) inside the window

    @property
    def pending(self) -> int:
        """IMU samples waiting for their major interval to complete."""
        return self._n_samples % self.k

    @property
    def t_end_ns(self) -> int | None:
        """Stamp of the last completed major interval (None before the first)."""
        return self._t_end

    @property
    def window_s(self) -> float:
        """Window length from the first usable GPS velocity to the last major end, s."""
        if not self._vel or self.t_end_ns is None:
            return 0.0
        return max((self.t_end_ns - self._vel[0][0]) * 1e-9, 0.0)

    # -- inputs -----------------------------------------------------------------------------------
    def add_imu(self, t_ns, dtheta_b, dv_b, dt) -> None:
        """Compensated increments of consecutive samples (no gap inside: the caller restarts)."""
        t_ns = np.asarray(t_ns, np.int64).reshape(-1)
        if t_ns.size == 0:
            return
        dt = np.broadcast_to(np.asarray(dt, float), t_ns.shape)
        if self.t0_ns is None:
            self.t0_ns = int(t_ns[0]) - int(round(float(dt[0]) * 1e9))
            self._append(np.array([self.t0_ns], np.int64),
                         np.concatenate([np.zeros(21), [0.0, 0.0, 0.0, 1.0]])[None])
        self._buf.append((t_ns.copy(), np.asarray(dtheta_b, float).reshape(-1, 3).copy(),
                          np.asarray(dv_b, float).reshape(-1, 3).copy(), np.array(dt, float)))
        n0 = self._n_samples
        self._n_samples += t_ns.size
        last = (self._n_samples // self.k) * self.k - 1      # index of the last major end
        if last >= n0:
            self._t_end = int(t_ns[last - n0])

    def _integrate(self) -> None:
        """Integrate the buffered samples (complete major intervals; the rest stays as carry)."""
        if not self._buf:
            return
        parts = self._buf
        self._buf = []
        th = np.concatenate([self._carry_th] + [p[1] for p in parts])
        dv = np.concatenate([self._carry_dv] + [p[2] for p in parts])
        dts = np.concatenate([self._carry_dt] + [p[3] for p in parts])
        ts = np.concatenate([self._carry_t] + [p[0] for p in parts])
        m = th.shape[0] // self.k
        n = m * self.k
        self._carry_th, self._carry_dv, self._carry_dt, self._carry_t = th[n:], dv[n:], dts[n:], ts[n:]
        if m == 0:
            return
        phi, dvs = coning_sculling(th[:n].reshape(m, self.k, 3), dv[:n].reshape(m, self.k, 3),
                                   *self._prev)
        self._prev = (th[n - 1].copy(), dv[n - 1].copy())
        T = dts[:n].reshape(m, self.k).sum(axis=1)
        # C_b0_b at the start of every major interval (sequential: scalar quaternion products)
        qs = np.empty((m + 1, 4))
        q = self._q
        qs[0] = q
        for i, (x, y, z) in enumerate(phi.tolist()):
            q = quat_mul(q, quat_from_rotvec(x, y, z))
            qs[i + 1] = q
        self._q = q
        C = Rotation.from_quat(qs).as_matrix()
        d_alpha = np.einsum('mij,mj->mi', C[:-1], dvs)
        # A = int C dt (trapezoid over each interval), G = -int [d alpha x] A (A at mid-interval)
        dA = 0.5 * (C[:-1] + C[1:]) * T[:, None, None]
        A = self._A + np.cumsum(dA, axis=0)
        A_mid = A - 0.5 * dA
        G = self._G - np.cumsum(earth.skew(d_alpha) @ A_mid, axis=0)
        alpha = self._alpha + np.cumsum(d_alpha, axis=0)
        self._alpha, self._A, self._G = alpha[-1].copy(), A[-1].copy(), G[-1].copy()
        ends = ts[:n].reshape(m, self.k)[:, -1]
        self._append(ends, np.concatenate([alpha, A.reshape(m, 9), G.reshape(m, 9), qs[1:]], axis=1))

    def _append(self, t, rows) -> None:
        n = self._n_rec + t.size
        if n > self._rec_t.size:
            cap = max(2 * self._rec_t.size, n)
            self._rec_t = np.concatenate([self._rec_t, np.zeros(cap - self._rec_t.size, np.int64)])
            self._rec = np.concatenate([self._rec, np.zeros((cap - self._rec.shape[0], 25))])
        self._rec_t[self._n_rec:n] = t
        self._rec[self._n_rec:n] = rows
        self._n_rec = n

    def add_gps_vel(self, t_ns: int, vel_n, sigma) -> None:
        """A GPS velocity (ENU m/s, sigma per axis m/s); stamps before the window are ignored."""
        if self.t0_ns is None or int(t_ns) < self.t0_ns:
            return
        if self._vel and int(t_ns) <= self._vel[-1][0]:
            return
        v = np.asarray(vel_n, float)
        s = np.broadcast_to(np.asarray(sigma, float), (3,)).copy()
        if np.all(np.isfinite(v)) and np.all(np.isfinite(s)):
            self._vel.append((int(t_ns), v.copy(), s))

    def add_gps_fix(self, t_ns: int, lla, sigma_enu) -> None:
        """A GPS fix (rad, rad, m; sigma ENU m): the newest is the start position."""
        lla = np.asarray(lla, float)
        if np.all(np.isfinite(lla)):
            self._fix = (int(t_ns), lla.copy(), np.broadcast_to(np.asarray(sigma_enu, float), (3,)).copy())
            if self.t0_ns is not None and int(t_ns) >= self.t0_ns:
                self._fixes.append(self._fix)

    # -- solving --------------------------------------------------------------------------------
    def _at(self, t_ns):
        """Interpolated records (alpha, A, G) at stamps ``t_ns`` inside the recorded span."""
        self._integrate()
        rt = self._rec_t[:self._n_rec]
        rec = self._rec[:self._n_rec]
        t_ns = np.asarray(t_ns, np.int64)
        j = np.clip(np.searchsorted(rt, t_ns, side='left'), 1, rt.size - 1)
        w = ((t_ns - rt[j - 1]) / np.maximum(rt[j] - rt[j - 1], 1)).astype(float)[:, None]
        r = rec[j - 1] * (1.0 - w) + rec[j] * w
        return r[:, :3], r[:, 3:12].reshape(-1, 3, 3), r[:, 12:21].reshape(-1, 3, 3)

    def _position(self):
        if self._fix is not None:
            return self._fix[1][0], self._fix[1][2]
        return self.lat0, self.h0

    def solve(self) -> MotionSolution | None:
        """Solve over the GPS velocities up to the last major end (None when fewer than 3)."""
        t_e = self.t_end_ns
        vel = [v for v in self._vel if t_e is not None and v[0] <= t_e]
        if len(vel) < 3:
            return None
        self._integrate()
        lat, h = self._position()
        t = np.array([v[0] for v in vel], np.int64)
        V = np.array([v[1] for v in vel])
        sig = np.array([v[2] for v in vel])
        g_n = earth.gravity_n(lat, h)
        w_ie = earth.omega_ie_n(lat)
        # C_n0_n at each stamp: the nav frame turns at omega_in (mid-interval velocity)
        tt = np.concatenate([[self.t0_ns], t])
        vv = np.concatenate([V[:1], V])
        v_mid = 0.5 * (vv[1:] + vv[:-1])
        dts = np.diff(tt) * 1e-9
        w_in = w_ie[None, :] + earth.omega_en_n(lat, h, v_mid)
        rotv = np.cumsum(w_in * dts[:, None], axis=0)
        Cn0n = Rotation.from_rotvec(rotv).as_matrix()
        # integrand C_n0_n (omega_ie x v - g) at the stamps, trapezoid between them
        integrand = np.einsum('kij,kj->ki', Cn0n, np.cross(w_ie, V) - g_n)
        integ = np.concatenate([[np.zeros(3)], np.cumsum(0.5 * (integrand[1:] + integrand[:-1])
                                                          * dts[1:, None], axis=0)])
        Cv = np.einsum('kij,kj->ki', Cn0n, V)
        beta = (Cv[1:] - Cv[0]) + integ[1:]
        al, A, G = self._at(t)
        alpha = al[1:] - al[0]
        dA, dG = A[1:] - A[0], G[1:] - G[0]
        C, x_err, resid, sw2, Px = fit_with_sensor_errors(alpha, beta, dA, dG, float(np.mean(sig ** 2)),
                                                          self.sigma_bg, self.sigma_ba)
        m = alpha.shape[0]
        # the final attitude at t_e: C_b0_b(t_e) carries the drift's rotation A(t_e) eps, corrected
        # by the estimate (its error enters with the drift's error)
        A_e = np.asarray(self._rec[self._n_rec - 1][3:12]).reshape(3, 3)
        T = np.concatenate([np.eye(3), -C @ A_e, np.zeros((3, 3))], axis=1)
        P0 = T @ Px @ T.T
        # into the nav frame at t_e
        C_nn0 = Cn0n[-1].T
        P = C_nn0 @ P0 @ C_nn0.T
        P = np.where(np.isfinite(P), P, 1e30)
        q_b0b = self._rec[self._n_rec - 1][21:25]
        C_b0b = Rotation.from_rotvec(-A_e @ x_err[:3]).as_matrix() @ Rotation.from_quat(q_b0b).as_matrix()
        C_nb = C_nn0 @ C @ C_b0b
        quat = Rotation.from_matrix(C_nb).as_quat()
        bh = beta[:, :2]
        exc = float(np.sqrt(np.mean(np.sum((bh - bh.mean(axis=0)) ** 2, axis=1))))
        sol = MotionSolution(quat, P, float(np.sqrt(max(P[0, 0], P[1, 1]))), float(np.sqrt(P[2, 2])),
                             float(np.sqrt(float(np.mean(resid ** 2)))), float(np.sqrt(sw2)), exc, m,
                             x_err[:3].copy(), x_err[3:].copy())
        self.last = sol
        return sol

    def _state_at_end(self, sol: MotionSolution):
        """Velocity and position at the window end from the newest GPS, transported by the IMU."""
        t_e = self.t_end_ns
        tv, v, sv = [x for x in self._vel if x[0] <= t_e][-1]
        lat, h = self._position()
        # v(t_e) = v(t_v) + C_nb-rotated specific force + gravity - Coriolis over (t_v, t_e]
        al, _, _ = self._at(np.array([tv, t_e]))
        C_nb0 = Rotation.from_quat(sol.quat_nb).as_matrix() @ Rotation.from_quat(
            self._rec[self._n_rec - 1][21:25]).as_matrix().T
        dt = (t_e - tv) * 1e-9
        vel = v + C_nb0 @ (al[1] - al[0]) + (earth.gravity_n(lat, h)
                                             - np.cross(2.0 * earth.omega_ie_n(lat), v)) * dt
        sig_v = float(np.sqrt(np.mean(sv ** 2)) + 1e-3 * dt)
        lla, sig_p = None, float('nan')
        t_v = np.array([x[0] for x in self._vel], np.int64)
        fixes = [f for f in self._fixes if t_v[0] <= f[0] <= t_e]
        if fixes:
            # every fix of the window moved to t_e along the GPS-velocity track, then averaged: the
            # white part of the fix noise averages out (the stationary start does the same)
            V = np.array([x[1] for x in self._vel])
            tt = np.concatenate([t_v, [t_e]]) if t_e > t_v[-1] else t_v
            VV = np.concatenate([V, vel[None]]) if t_e > t_v[-1] else V
            D = np.concatenate([[np.zeros(3)], np.cumsum(0.5 * (VV[1:] + VV[:-1])
                                                          * (np.diff(tt) * 1e-9)[:, None], axis=0)])
            tf = np.array([f[0] for f in fixes], np.int64)
            D_f = np.column_stack([np.interp(tf, tt, D[:, i]) for i in range(3)])
            ref = fixes[-1][1]
            enu = earth.lla_to_enu(np.array([f[1] for f in fixes]), ref) + (D[-1] - D_f)
            lla = earth.enu_to_lla(enu.mean(axis=0), ref)
            s_f = np.array([f[2] for f in fixes])
            sig_p = float(max(np.sqrt(np.mean(s_f[:, :2] ** 2) / len(fixes)), 1.0))
        elif self._fix is not None:
            tf, lla_f, s_f = self._fix
            lla = lla_add_enu(lla_f, vel * (t_e - tf) * 1e-9)
            sig_p = float(max(s_f[0], s_f[1]))
        return vel, lla, sig_v, sig_p

    def try_align(self) -> MotionAlignmentResult | None:
        """Solve at the current window end; an accepted alignment, or None (keeps waiting, or
        restarts the window when it is inconsistent or has reached ``max_window_s`` unobservable)."""
        sol = self.solve()
        if sol is None:
            return None
        win = self.window_s
        if win < self.min_window_s:
            return None
        if sol.residual_rms_mps > self.max_residual_mps:
            # IMU and GPS disagree (wrong stamps after a time jump, a bad GPS): start again
            self.restarts['residual'] += 1
            self.restart()
            return None
        method = 'velocity_integration'
        quat, sig_tilt, sig_head = sol.quat_nb, sol.sigma_tilt_rad, sol.sigma_heading_rad
        if sig_head > self.heading_sigma_rad:
            if win < self.max_window_s:
                return None
            vel, _, sig_v, _ = self._state_at_end(sol)
            speed = float(np.hypot(vel[0], vel[1]))
            course_sig = math.hypot(self.course_sigma_rad, sig_v / max(speed, 1e-3))
            if speed < self.course_min_speed_mps or self.course_min_speed_mps <= 0.0 \
                    or course_sig >= sig_head:
                self.restarts['unobservable'] += 1
                self.restart()
                return None
            # last resort: rotate about Up so that body x points along the horizontal velocity
            C = Rotation.from_quat(quat).as_matrix()
            x_n = C[:, 0]
            d_yaw = math.atan2(vel[1], vel[0]) - math.atan2(x_n[1], x_n[0])
            quat = (Rotation.from_rotvec([0.0, 0.0, d_yaw]) * Rotation.from_quat(quat)).as_quat()
            sig_head = course_sig
            method = 'gps_course'
        vel, lla, sig_v, sig_p = self._state_at_end(sol)
        return MotionAlignmentResult(int(self.t_end_ns), quat, vel, lla, sig_tilt, sig_head, sig_v,
                                     sig_p, method, win, sol)

    def restart(self) -> None:
        """Forget the window, keep the newest fix and the counters: a new window starts with the
        next IMU sample."""
        fix = self._fix
        restarts, last = self.restarts, self.last
        self.reset()
        self._fix, self.restarts, self.last = fix, restarts, last

    def status(self) -> dict:
        """For diagnostics: window length, last solve's sigmas and residual, restarts."""
        d = {'window_s': round(self.window_s, 3), 'gps_vel_in_window': len(self._vel),
             'restarts': dict(self.restarts)}
        if self.last is not None:
            d.update({'last_sigma_heading_deg': math.degrees(self.last.sigma_heading_rad),
                      'last_sigma_tilt_deg': math.degrees(self.last.sigma_tilt_rad),
                      'last_residual_rms_mps': self.last.residual_rms_mps,
                      'last_excitation_mps': self.last.excitation_mps})
        return d
