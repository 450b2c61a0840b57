"""The attitude the primary level projects the Earth rate with, valid at every stop, and its uncertainty
(docs/algorithms.md, Stationarity and the Earth-rate invariant).

Sources, best first:

1. an attitude fix from outside (the secondary level with the loop closed): ``C_nb``, its covariance
   and the latitude, stamped (:class:`AttitudeFix`, :meth:`AttitudeSource.add_fix`); a fix that is
   stale, not finite, or whose tilt disagrees with the levelling of a stop by more than
   ``fix_gate_sigma`` sigma is rejected and counted, and the next source is used;
2. the primary's own attitude carried from the last known one by its corrected increments
   (:mod:`limu_damping.core.primary.motion`; the navigation frame's Earth rotation once per epoch),
   held while the base is stationary and re-levelled at each stop from the stop's mean specific force
   (a Kalman update of the two tilts; the levelling error ``level_sigma_mps2 / g`` stems from the
   accelerometer bias);
3. the configured bench attitude (``parameters``) or a coarse self-alignment (levelling +
   gyrocompassing; a horizontal drift ``d`` tilts its heading by ``d / (Omega cos lat)``, so its heading
   sigma is the drift prior over ``Omega cos lat``) as the start of the carried one.

The attitude error ``phi`` (n frame, rad; covariance ``P``) makes the invariant wrong by
``delta Omega_b = C_bn (omega_ie_n x phi)``; :meth:`AttitudeSource.epoch` returns the per-axis sigma
of that error so that the drift filters treat it as an unknown constant of the stop
(:mod:`limu_damping.core.primary.drift_filter`). Without an attitude (a self-alignment not done yet)
the sigma is infinite and the filters hold their estimates.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from limu_damping.core.common import earth
from limu_damping.core.common.attitude import triad
from limu_damping.core.primary.epoch_sums import EpochSums
from limu_damping.params.primary import AttitudeConfig

__all__ = ['AttitudeFix', 'AttitudeSource', 'FIX_REJECT_REASONS', 'bench_C_nb', 'coarse_alignment',
           'fix_from_navigation', 'fix_from_solution']

FIX_REJECT_REASONS = ('stale', 'nonfinite', 'inconsistent')
_UP = np.array([0.0, 0.0, 1.0])


def bench_C_nb(heading: float, roll: float, pitch: float) -> np.ndarray:
    """``C_nb`` (ENU <- FLU) of a bench with heading (clockwise from North), roll and pitch (rad)."""
    yaw = np.pi / 2 - heading
    return Rotation.from_euler('ZYX', [yaw, pitch, roll]).as_matrix()


def coarse_alignment(f_b: np.ndarray, omega_b: np.ndarray, lat: float) -> np.ndarray:
    """``C_nb`` from mean specific force and rate on a stationary base (levelling + gyrocompassing).

    The specific force is matched exactly (levelling); the Earth rate fixes heading (TRIAD).
    """
    g = earth.gravity_magnitude(lat, 0.0)
    return triad(np.array([0.0, 0.0, g]), earth.omega_ie_n(lat), f_b, omega_b)


@dataclass(frozen=True)
class AttitudeFix:
    """An attitude from outside, valid at ``t_ns``.

    ``quat_nb`` is ``C_nb`` (ENU <- FLU) as ``(x, y, z, w)`` (ROS order); ``cov_rad2`` the 3x3
    covariance of its error about the ENU axes (rad^2, the rotation block of a ROS pose covariance);
    ``latitude_rad`` and ``speed_mps`` (the horizontal speed, for the stationarity test) nan when the
    source does not know them.
    """

    t_ns: int
    quat_nb: tuple
    cov_rad2: tuple
    latitude_rad: float = float('nan')
    speed_mps: float = float('nan')

    def valid(self) -> bool:
        q = np.asarray(self.quat_nb, float)
        P = np.asarray(self.cov_rad2, float)
        return (q.shape == (4,) and P.shape == (3, 3) and bool(np.all(np.isfinite(q)))
                and bool(np.all(np.isfinite(P))) and float(q @ q) > 0.5 and bool(np.all(np.diag(P) >= 0.0)))


def fix_from_navigation(t_ns: int, quat_nb_xyzw, pose_cov_6x6, vel_b, latitude_rad: float = float('nan')
                        ) -> AttitudeFix:
    """The secondary level's navigation solution (its odometry: ``C_nb`` as ``(x, y, z, w)``, the
    6x6 pose covariance whose rotation block is the attitude error about E, N, U, the body-frame
    velocity) and its latitude as an :class:`AttitudeFix`; the speed is the horizontal one."""
    q = np.asarray(quat_nb_xyzw, float)
    P6 = np.asarray(pose_cov_6x6, float).reshape(6, 6)
    speed = float('nan')
    v = np.asarray(vel_b, float)
    if np.all(np.isfinite(q)) and float(q @ q) > 0.5 and np.all(np.isfinite(v)):
        v_n = Rotation.from_quat(q).apply(v)
        speed = float(math.hypot(v_n[0], v_n[1]))
    return AttitudeFix(int(t_ns), tuple(q.tolist()), tuple(map(tuple, P6[3:, 3:].tolist())),
                       float(latitude_rad), speed)


def fix_from_solution(t_ns: int, lla, vel_n, quat_nb_xyzw, sigma) -> AttitudeFix:
    """The secondary level's navigation solution as the primary node receives it from its odometry
    and fix (:func:`fix_from_navigation`): ``lla`` (rad, rad, m), ``vel_n`` ENU m/s, ``C_nb`` as
    ``(x, y, z, w)``, ``sigma`` the one-sigma of its 15 error states (the attitude ones about E, N, U
    at 6:9, as the odometry's pose covariance carries them)."""
    sig = np.asarray(sigma, float)[6:9]
    P = np.diag(np.where(np.isfinite(sig), sig, 0.0) ** 2)
    v = np.asarray(vel_n, float)
    speed = float(math.hypot(v[0], v[1])) if np.all(np.isfinite(v)) else float('nan')
    return AttitudeFix(int(t_ns), tuple(np.asarray(quat_nb_xyzw, float).tolist()),
                       tuple(map(tuple, P.tolist())), float(np.asarray(lla, float)[0]), speed)


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


class AttitudeSource:
    """``C_nb``, its error covariance and the latitude for the Earth-rate invariant of each epoch.

    Parameters
    ----------
    attitude : AttitudeConfig
    latitude_rad : float
        Site latitude (until a fix gives one).
    drift_prior_rad_s : float
        Prior sigma of a gyro drift (the self-alignment's heading sigma follows from it).
    """

    def __init__(self, attitude: AttitudeConfig, latitude_rad: float, drift_prior_rad_s: float):
        self.config = attitude
        self.latitude0 = float(latitude_rad)
        self.drift_prior = float(drift_prior_rad_s)
        self.counts = dict.fromkeys(FIX_REJECT_REASONS, 0)
        self.n_fixes_used = 0
        self.reset()

    def reset(self) -> None:
        """A new run: the bench attitude again, or a self-alignment that starts over."""
        c = self.config
        self.latitude_rad = self.latitude0
        self.g = float(earth.gravity_magnitude(self.latitude_rad, 0.0))
        self.C_nb = None
        self.P = None
        self.source = 'unknown'
        if c.source == 'parameters':
            self.C_nb = bench_C_nb(c.bench_heading_rad, c.bench_roll_rad, c.bench_pitch_rad)
            self.P = np.diag([c.bench_tilt_sigma_rad ** 2, c.bench_tilt_sigma_rad ** 2,
                              c.bench_heading_sigma_rad ** 2])
            self.source = 'bench'
        self._align = [0.0, np.zeros(3), np.zeros(3)]      # time, sum dtheta, sum dv
        self._stop = None                                  # (prior C, prior P, time, sum dv)
        self._fixes: list[AttitudeFix] = []
        self.quat_epoch_start = self._quat()

    # -- state -------------------------------------------------------------------------------------
    @property
    def known(self) -> bool:
        return self.C_nb is not None

    @property
    def omega_ie_n(self) -> np.ndarray:
        return earth.omega_ie_n(self.latitude_rad)

    @property
    def omega_axis_b(self) -> np.ndarray:
        """Earth rate in body axes (rad/s), nan until the attitude is known."""
        if self.C_nb is None:
            return np.full(3, np.nan)
        return self.C_nb.T @ self.omega_ie_n

    def invariant_sigma_b(self) -> np.ndarray:
        """Per body axis, the sigma (rad/s) of the Earth rate's projection error (inf: unknown)."""
        if self.C_nb is None:
            return np.full(3, np.inf)
        J = self.C_nb.T @ _skew(self.omega_ie_n)
        return np.sqrt(np.maximum(np.diag(J @ self.P @ J.T), 0.0))

    def attitude_sigma_n(self) -> np.ndarray:
        """Sigma (rad) of the attitude error about E, N, U (tilts, heading); nan while unknown."""
        if self.P is None:
            return np.full(3, np.nan)
        return np.sqrt(np.maximum(np.diag(self.P), 0.0))

    def _quat(self) -> list:
        """``C_nb`` as a scalar-first quaternion (what :mod:`~limu_damping.core.primary.motion` carries)."""
        if self.C_nb is None:
            return [1.0, 0.0, 0.0, 0.0]
        x, y, z, w = Rotation.from_matrix(self.C_nb).as_quat().tolist()
        return [w, x, y, z]

    # -- inputs ------------------------------------------------------------------------------------
    def add_fix(self, fix: AttitudeFix) -> None:
        """Queue an attitude from outside; the epoch closes use the newest one not after them."""
        if not fix.valid():
            self.counts['nonfinite'] += 1
            return
        self._fixes.append(fix)

    def take_fix(self, t_end_ns: int):
        """The newest queued fix stamped at or before ``t_end_ns`` (older ones are superseded and
        dropped), or None; one older than ``fix_max_age_s`` is rejected as stale."""
        due = [f for f in self._fixes if f.t_ns <= t_end_ns]
        if not due:
            return None
        self._fixes = [f for f in self._fixes if f.t_ns > t_end_ns]
        best = max(due, key=lambda f: f.t_ns)
        if (t_end_ns - best.t_ns) * 1e-9 > self.config.fix_max_age_s:
            self.counts['stale'] += 1
            return None
        return best

    # -- epoch -------------------------------------------------------------------------------------
    def epoch(self, sums: EpochSums, stationary: bool, usable: bool, quat_carried: list,
              drift_sigma_b: list, fix: AttitudeFix | None = None) -> tuple[np.ndarray, np.ndarray, list]:
        """One closed epoch.

        Parameters
        ----------
        sums : EpochSums
        stationary, usable : bool
            The base was stationary over the epoch; the invariant may be used (stationary, clean).
        quat_carried : list of 4 float
            The attitude carried by the corrected increments over the epoch (scalar first).
        drift_sigma_b : list of 3 float
            Sigma of the drift left in the corrected increments (rad/s per axis).
        fix : AttitudeFix, optional
            The fix of this epoch (:meth:`take_fix`).

        Returns
        -------
        (omega_axis_b, invariant_sigma_b, quat)
            The Earth rate on the body axes and the sigma of its error (inf where unknown), and the
            attitude the carrying continues from (scalar first).
        """
        c = self.config
        T = sums.duration_s
        if self.C_nb is None:
            self._self_align(sums, usable)
        elif c.carry:
            if stationary:
                self.C_nb = Rotation.from_quat(_xyzw(self.quat_epoch_start)).as_matrix()
            else:
                # body rotation from the increments, the navigation frame's rotation from the left
                C = Rotation.from_quat(_xyzw(quat_carried)).as_matrix()
                E = Rotation.from_rotvec(-self.omega_ie_n * T).as_matrix()
                self.C_nb = E @ C
                rate_n = np.sqrt(np.diag(self.C_nb @ np.diag(np.square(drift_sigma_b)) @ self.C_nb.T)
                                 + c.unmodelled_rate_rad_s ** 2)
                sig = np.sqrt(np.maximum(np.diag(self.P), 0.0))
                self.P = self.P + np.diag((sig + rate_n * T) ** 2 - sig ** 2)
                self.source = 'carried' if self.source != 'unknown' else self.source
                self._stop = None
        if stationary and self.C_nb is not None and c.carry:
            self._accumulate_stop(sums)
        if fix is not None:
            self._use_fix(fix, stationary and c.carry)
        if stationary and self._stop is not None and c.carry:
            self.C_nb, self.P = self._level(self._stop[0], self._stop[1])
        q = self._quat()
        self.quat_epoch_start = q
        return self.omega_axis_b, self.invariant_sigma_b(), q

    def _self_align(self, sums: EpochSums, usable: bool) -> None:
        c = self.config
        if c.source != 'self_alignment' or not usable:
            self._align = [0.0, np.zeros(3), np.zeros(3)]
            return
        al = self._align
        al[0] += sums.duration_s
        al[1] = al[1] + np.array(sums.dtheta_rad)
        al[2] = al[2] + np.array(sums.dv_mps)
        if al[0] >= c.alignment_s:
            Ta = al[0]
            self.C_nb = coarse_alignment(al[2] / Ta, al[1] / Ta, self.latitude_rad)
            om_h = float(np.linalg.norm(self.omega_ie_n[:2]))
            tilt = c.level_sigma_mps2 / self.g
            psi = min(self.drift_prior / max(om_h, 1e-12), math.pi)
            self.P = np.diag([tilt ** 2, tilt ** 2, psi ** 2])
            self.source = 'self_alignment'

    def _accumulate_stop(self, sums: EpochSums) -> None:
        if self._stop is None:
            self._stop = [self.C_nb.copy(), self.P.copy(), 0.0, np.zeros(3)]
        st = self._stop
        st[2] += sums.duration_s
        st[3] = st[3] + np.array(sums.dv_mps)

    def _level_innovation(self, C: np.ndarray) -> np.ndarray | None:
        """Tilt (about E, N, rad) that takes ``C`` to the levelling of the stop so far, or None."""
        st = self._stop
        if st is None or st[2] <= 0.0:
            return None
        f_b = st[3] / st[2]
        # the body axis closest to horizontal keeps its azimuth
        s_b = np.zeros(3)
        s_b[int(np.argmin(np.abs(f_b)))] = 1.0
        C_lev = triad(_UP, C @ s_b, f_b, s_b)
        return Rotation.from_matrix(C_lev @ C.T).as_rotvec()[:2]

    def _level(self, C: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``C, P`` updated with the levelling of the stop (a Kalman update of the two tilts)."""
        z = self._level_innovation(C)
        if z is None:
            return C, P
        R = (self.config.level_sigma_mps2 / self.g) ** 2
        H = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        S = H @ P @ H.T + R * np.eye(2)
        K = P @ H.T @ np.linalg.inv(S)
        dphi = K @ z
        I_KH = np.eye(3) - K @ H
        P_new = I_KH @ P @ I_KH.T + R * (K @ K.T)
        return Rotation.from_rotvec(dphi).as_matrix() @ C, 0.5 * (P_new + P_new.T)

    def _use_fix(self, fix: AttitudeFix, at_stop: bool) -> None:
        """Check ``fix`` against the levelling of the stop (if any) and take it, or count it."""
        C = Rotation.from_quat(np.asarray(fix.quat_nb, float)).as_matrix()
        P = np.asarray(fix.cov_rad2, float)
        P = 0.5 * (P + P.T)
        if at_stop:
            z = self._level_innovation(C)
            if z is not None:
                var = np.diag(P)[:2] + (self.config.level_sigma_mps2 / self.g) ** 2
                if np.any(np.abs(z) > self.config.fix_gate_sigma * np.sqrt(var)):
                    self.counts['inconsistent'] += 1
                    return
        self.C_nb, self.P = C, P
        if math.isfinite(fix.latitude_rad) and abs(fix.latitude_rad) <= math.pi / 2:
            self.latitude_rad = float(fix.latitude_rad)
            self.g = float(earth.gravity_magnitude(self.latitude_rad, 0.0))
        if self._stop is not None:
            self._stop[0], self._stop[1] = C.copy(), P.copy()
        self.source = 'fix'
        self.n_fixes_used += 1

    def status(self) -> dict:
        sig = self.attitude_sigma_n()
        return {'attitude_known': self.known, 'attitude_in_use': self.source,
                'attitude_sigma_deg': np.degrees(sig).tolist(),
                'invariant_sigma_rad_s': self.invariant_sigma_b().tolist(),
                'latitude_deg': math.degrees(self.latitude_rad),
                'attitude_fixes_used': self.n_fixes_used,
                'attitude_fixes_rejected': dict(self.counts)}


def _xyzw(q: list) -> list:
    return [q[1], q[2], q[3], q[0]]
