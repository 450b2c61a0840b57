"""True trajectories (static bench, turntable indexing, vehicle drive) and their exact IMU increments.

Every trajectory is an analytic function of time: Euler angles ``(roll, pitch, yaw)`` of ``C_nb``
(scipy ``'ZYX'`` = yaw about Up, pitch about the new y, roll about body x; ENU/FLU, see
:mod:`limu_damping.core.common.earth`) with their rates, and the ENU velocity with its time derivative.
``yaw`` is measured counter-clockwise from East; the navigation *heading* (clockwise from North) used
in parameters is ``heading = pi/2 - yaw``. The position follows by integrating the velocity on the
WGS-84 ellipsoid.

IMU sample ``k`` (``k = 1, 2, ...``) covers ``(t_{k-1}, t_k]`` with ``t_k = k dt``. Its true increments
are the integrals of the *inertial* body rate and of the specific force over the interval::

    omega_ib_b = C_bn (omega_ie_n + omega_en_n) + omega_nb_b          (Earth + transport + motion)
    f_b        = C_bn (dv_n/dt + (2 omega_ie_n + omega_en_n) x v_n - g_n)
    dtheta_b   = int omega_ib_b dt,      dv_b = int f_b dt

evaluated with 3-point Gauss-Legendre quadrature per interval (exact for polynomials of degree 5;
the error is ~dt^7 times the 6th derivative, far below any sensor effect at 1 kHz). ``angle_b`` is the
running sum of ``dtheta_b`` since the start, per axis.

Generation is chunked: :meth:`Trajectory.next` returns the next ``n`` samples and carries the running
sums (position, ``angle_b``) as state. Sums are sequential (``numpy.cumsum`` of the carried value
followed by the new terms), so chunked output equals one-shot output bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from limu_damping.core.common import earth
from limu_damping.params.simulator import StaticConfig, TrajectoryConfig, TurntableConfig, VehicleConfig

__all__ = ['TrajectoryChunk', 'Trajectory', 'StaticTrajectory', 'TurntableTrajectory',
           'VehicleTrajectory', 'make_trajectory', 'smooth_step', 'euler_rates_to_body',
           'euler_to_quat', 'euler_to_matrix']

# 3-point Gauss-Legendre nodes on [0, 1] and weights summing to 1
_GL_X = 0.5 * (1.0 + np.array([-np.sqrt(0.6), 0.0, np.sqrt(0.6)]))
_GL_W = np.array([5.0, 8.0, 5.0]) / 18.0


@dataclass
class TrajectoryChunk:
    """True state at the end of each sample and the true increments over each sample.

    Attributes
    ----------
    k : ndarray (n,) int64
        Sample index (1-based); the sample covers ``((k-1) dt, k dt]``.
    t : ndarray (n,)
        End time ``t_k`` of each sample, s.
    quat_nb : ndarray (n, 4)
        scipy xyzw quaternion of ``C_nb`` at ``t_k``.
    vel_n : ndarray (n, 3)
        ENU velocity at ``t_k``, m/s.
    lla : ndarray (n, 3)
        Geodetic position at ``t_k`` (rad, rad, m).
    dtheta_b, dv_b : ndarray (n, 3)
        True angle (rad) and velocity (m/s) increments over the sample.
    angle_b : ndarray (n, 3)
        Cumulative ``dtheta_b`` since the start, rad.
    stationary : ndarray (n,) bool
        True when the body does not move with respect to the Earth over the whole sample.
    """

    k: np.ndarray
    t: np.ndarray
    quat_nb: np.ndarray
    vel_n: np.ndarray
    lla: np.ndarray
    dtheta_b: np.ndarray
    dv_b: np.ndarray
    angle_b: np.ndarray
    stationary: np.ndarray


def smooth_step(x):
    """Smooth 0->1 transition ``S(x) = x - sin(2 pi x)/(2 pi)`` on ``x`` clipped to [0, 1].

    Returns ``(S, dS/dx)``. ``dS/dx = 1 - cos(2 pi x)`` vanishes at both ends, as does its derivative,
    so rates and accelerations built from it are continuous (a "raised-cosine" rate profile).
    """
    x = np.clip(x, 0.0, 1.0)
    two_pi_x = 2.0 * np.pi * x
    return x - np.sin(two_pi_x) / (2.0 * np.pi), 1.0 - np.cos(two_pi_x)


def euler_rates_to_body(euler, euler_rate):
    """Body rate ``omega_nb_b`` (n, 3) from ZYX Euler angles ``(roll, pitch, yaw)`` and their rates."""
    roll, pitch = euler[..., 0], euler[..., 1]
    droll, dpitch, dyaw = euler_rate[..., 0], euler_rate[..., 1], euler_rate[..., 2]
    sr, cr = np.sin(roll), np.cos(roll)
    sp, cp = np.sin(pitch), np.cos(pitch)
    return np.stack([droll - dyaw * sp,
                     dpitch * cr + dyaw * sr * cp,
                     -dpitch * sr + dyaw * cr * cp], axis=-1)


def euler_to_quat(euler):
    """Xyzw quaternion of ``C_nb = Rz(yaw) Ry(pitch) Rx(roll)`` for ``euler = (roll, pitch, yaw)``.

    Equals ``Rotation.from_euler('ZYX', [yaw, pitch, roll]).as_quat()`` (tested) at a fraction of
    its cost on large arrays.
    """
    half = 0.5 * np.asarray(euler, dtype=float)
    cr, sr = np.cos(half[..., 0]), np.sin(half[..., 0])
    cp, sp = np.cos(half[..., 1]), np.sin(half[..., 1])
    cy, sy = np.cos(half[..., 2]), np.sin(half[..., 2])
    return np.stack([sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy,
                     cr * cp * cy + sr * sp * sy], axis=-1)


def euler_to_matrix(euler):
    """``C_nb = Rz(yaw) Ry(pitch) Rx(roll)``, shape ``(..., 3, 3)``, for ``euler = (roll, pitch, yaw)``."""
    euler = np.asarray(euler, dtype=float)
    cr, sr = np.cos(euler[..., 0]), np.sin(euler[..., 0])
    cp, sp = np.cos(euler[..., 1]), np.sin(euler[..., 1])
    cy, sy = np.cos(euler[..., 2]), np.sin(euler[..., 2])
    return np.stack([np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
                     np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
                     np.stack([-sp, cp * sr, cp * cr], -1)], -2)


def _rotation(euler) -> Rotation:
    return Rotation.from_quat(euler_to_quat(euler))


class Trajectory:
    """Base class: analytic kinematics in, chunked truth and increments out.

    Subclasses implement :meth:`kinematics` and may set ``moves_position = False`` when the body
    never leaves ``lla0`` (position integration is then skipped).

    Parameters
    ----------
    lla0 : array_like (3,)
        Start position (rad, rad, m).
    imu_rate_hz : float
        Sample rate; ``dt = 1 / imu_rate_hz``.
    """

    moves_position = True

    def __init__(self, lla0, imu_rate_hz: float):
        self.lla0 = np.asarray(lla0, dtype=float).copy()
        if self.lla0.shape != (3,):
            raise ValueError('lla0 must have shape (3,)')
        if not imu_rate_hz > 0:
            raise ValueError(f'imu_rate_hz must be > 0, got {imu_rate_hz!r}')
        self.imu_rate_hz = float(imu_rate_hz)
        self.dt = 1.0 / self.imu_rate_hz
        self.reset()

    def reset(self) -> None:
        """Restart from ``t = 0``."""
        self._k = 0
        self._angle = np.zeros(3)
        self._dlla = np.zeros(3)       # running position increments (lat, lon, h) from lla0
        self._dne = np.zeros(2)        # running north/east distance, first-pass latitude

    # -- to be provided by subclasses -------------------------------------------------------
    def kinematics(self, t):
        """Analytic motion at times ``t`` (any shape ``s``).

        Returns
        -------
        euler, euler_rate : ndarray (s + (3,))
            ``(roll, pitch, yaw)`` rad and their time derivatives, rad/s.
        vel_n, acc_n : ndarray (s + (3,))
            ENU velocity (m/s) and the time derivative of its components (m/s^2).
        """
        raise NotImplementedError

    # -- public ---------------------------------------------------------------------------------
    def initial_state(self):
        """True ``(lla, vel_n, quat_nb)`` at ``t = 0``."""
        euler, _, vel, _ = self.kinematics(np.zeros(1))
        return self.lla0.copy(), vel[0], euler_to_quat(euler[0])

    @property
    def samples_done(self) -> int:
        """Number of samples generated so far."""
        return self._k

    def next(self, n: int) -> TrajectoryChunk:
        """Generate the next ``n`` samples (continuing from the previous call)."""
        n = int(n)
        if n < 0:
            raise ValueError('n must be >= 0')
        k = self._k + np.arange(1, n + 1, dtype=np.int64)
        t_end = k * self.dt
        t_start = (k - 1) * self.dt
        t_nodes = t_start[:, None] + self.dt * _GL_X[None, :]          # (n, 3)
        t_all = np.concatenate([t_nodes, t_end[:, None]], axis=1)      # (n, 4): 3 nodes + end
        euler, euler_rate, vel_n, acc_n = self.kinematics(t_all)

        lat, hgt, lla_end = self._positions(vel_n)
        # rates and specific force are needed at the 3 quadrature nodes only
        lat, hgt = lat[:, :3], hgt[:, :3]
        e3, r3, v3 = euler[:, :3], euler_rate[:, :3], vel_n[:, :3]
        omega_ie = earth.omega_ie_n(lat)
        omega_en = earth.omega_en_n(lat, hgt, v3)
        f_n = acc_n[:, :3] + np.cross(2.0 * omega_ie + omega_en, v3) - earth.gravity_n(lat, hgt)
        c_nb = euler_to_matrix(e3)
        # C_bn x = C_nb^T x
        omega_ib_b = (np.einsum('nkji,nkj->nki', c_nb, omega_ie + omega_en)
                      + euler_rates_to_body(e3, r3))
        f_b = np.einsum('nkji,nkj->nki', c_nb, f_n)
        w = _GL_W[None, :, None] * self.dt
        dtheta_b = np.sum(omega_ib_b * w, axis=1)
        dv_b = np.sum(f_b * w, axis=1)

        angle_b = self._running_sum(self._angle, dtheta_b)
        self._angle = angle_b[-1].copy() if n else self._angle
        moving = np.abs(r3).max(axis=(1, 2)) + np.abs(v3).max(axis=(1, 2))
        quat = euler_to_quat(euler[:, 3])
        self._k += n
        return TrajectoryChunk(k=k, t=t_end, quat_nb=quat, vel_n=vel_n[:, 3].copy(), lla=lla_end,
                               dtheta_b=dtheta_b, dv_b=dv_b, angle_b=angle_b,
                               stationary=moving == 0.0)

    # -- internals ----------------------------------------------------------------------------
    @staticmethod
    def _running_sum(carry, terms):
        """``carry + cumsum(terms)`` computed sequentially so that chunking does not change it."""
        if terms.shape[0] == 0:
            return terms.copy()
        return np.cumsum(np.concatenate([carry[None], terms]), axis=0)[1:]

    def _positions(self, vel_n):
        """Latitude/height at the quadrature nodes and ends (n, 4) and ``lla`` at the ends (n, 3).

        Two passes: a first-pass latitude from the north distance over the start radius (error
        ~1e-6 rad over 50 km) evaluates the radii at the nodes; the second pass integrates
        ``d(lat, lon, h)/dt`` with them. Rates then use the second-pass latitude interpolated
        linearly inside each 1 ms interval (its curvature there is ~1e-15 rad).
        """
        n = vel_n.shape[0]
        lat0, lon0, h0 = self.lla0
        if not self.moves_position or n == 0:
            lat = np.full((n, 4), lat0)
            hgt = np.full((n, 4), h0)
            return lat, hgt, np.tile(self.lla0, (n, 1))
        r_m0, r_n0 = earth.principal_radii(lat0)
        w = _GL_W[None, :] * self.dt
        d_ne = np.stack([np.sum(vel_n[:, :3, 1] * w, axis=1), np.sum(vel_n[:, :3, 0] * w, axis=1)], 1)
        ne = self._running_sum(self._dne, d_ne)
        ne_start = np.concatenate([self._dne[None], ne[:-1]])
        lat_a = lat0 + (ne_start[:, :1] + _GL_X[None, :] * (ne[:, :1] - ne_start[:, :1])) / (r_m0 + h0)
        dh = np.sum(vel_n[:, :3, 2] * w, axis=1)
        h_end = self._running_sum(self._dlla[2:], dh[:, None])[:, 0]
        h_nodes = h0 + (h_end - dh)[:, None] + _GL_X[None, :] * dh[:, None]
        rate = earth.lla_rate(lat_a, h_nodes, vel_n[:, :3])                 # (n, 3, 3)
        dlla = np.sum(rate * w[:, :, None], axis=1)
        cum = self._running_sum(self._dlla, dlla)
        start = np.concatenate([self._dlla[None], cum[:-1]])
        self._dne = ne[-1].copy()
        self._dlla = cum[-1].copy()
        lla_end = self.lla0[None, :] + cum
        x4 = np.append(_GL_X, 1.0)[None, :]
        lat = lat0 + start[:, :1] + x4 * (cum[:, :1] - start[:, :1])
        hgt = h0 + start[:, 2:3] + x4 * (cum[:, 2:3] - start[:, 2:3])
        return lat, hgt, lla_end


class StaticTrajectory(Trajectory):
    """Bench test: body fixed with respect to the Earth, heading and tilt given.

    Parameters
    ----------
    heading : float
        Heading of body x, clockwise from North, rad.
    static : StaticConfig
        Constant roll and pitch, rad.
    """

    moves_position = False

    def __init__(self, lla0, imu_rate_hz: float, heading: float, static: StaticConfig):
        self.euler0 = np.array([static.roll_rad, static.pitch_rad, np.pi / 2 - heading], dtype=float)
        super().__init__(lla0, imu_rate_hz)

    def kinematics(self, t):
        shape = np.shape(t) + (3,)
        z = np.zeros(shape)
        return np.broadcast_to(self.euler0, shape).copy(), z, z.copy(), z.copy()

    def next(self, n: int) -> TrajectoryChunk:
        """Constant rate and specific force: the increments are exactly ``omega dt`` and ``f dt``."""
        n = int(n)
        if n < 0:
            raise ValueError('n must be >= 0')
        k = self._k + np.arange(1, n + 1, dtype=np.int64)
        rot = _rotation(self.euler0)
        lat, _, h = self.lla0
        omega_ib_b = rot.inv().apply(earth.omega_ie_n(lat))
        f_b = rot.inv().apply(-earth.gravity_n(lat, h))
        dtheta_b = np.tile(omega_ib_b * self.dt, (n, 1))
        angle_b = self._running_sum(self._angle, dtheta_b)
        if n:
            self._angle = angle_b[-1].copy()
        self._k += n
        return TrajectoryChunk(k=k, t=k * self.dt, quat_nb=np.tile(rot.as_quat(), (n, 1)),
                               vel_n=np.zeros((n, 3)), lla=np.tile(self.lla0, (n, 1)),
                               dtheta_b=dtheta_b, dv_b=np.tile(f_b * self.dt, (n, 1)),
                               angle_b=angle_b, stationary=np.ones(n, dtype=bool))


class TurntableTrajectory(Trajectory):
    """Indexing about the vertical (body z): dwell, rotate by ``step`` with a raised-cosine rate, repeat.

    The cycle is ``dwell_s`` at rest then ``rotate_s`` of rotation (peak rate ``2 step / rotate_s``);
    the run starts with a dwell.
    """

    moves_position = False

    def __init__(self, lla0, imu_rate_hz: float, heading: float, turntable: TurntableConfig):
        step, rotate_s, dwell_s = turntable.step_rad, turntable.rotate_s, turntable.dwell_s
        if not rotate_s > 0 or not dwell_s >= 0:
            raise ValueError('rotate_s must be > 0 and dwell_s >= 0')
        self.yaw0 = np.pi / 2 - heading
        self.step = float(step)
        self.rotate_s = float(rotate_s)
        self.dwell_s = float(dwell_s)
        super().__init__(lla0, imu_rate_hz)

    def kinematics(self, t):
        t = np.asarray(t, dtype=float)
        cycle = self.dwell_s + self.rotate_s
        idx = np.floor(t / cycle)
        tau = t - idx * cycle
        s, ds = smooth_step((tau - self.dwell_s) / self.rotate_s)
        euler = np.zeros(t.shape + (3,))
        rate = np.zeros(t.shape + (3,))
        euler[..., 2] = self.yaw0 + self.step * (idx + s)
        rate[..., 2] = self.step / self.rotate_s * ds
        z = np.zeros(t.shape + (3,))
        return euler, rate, z, z.copy()


class VehicleTrajectory(Trajectory):
    """A land-vehicle drive: stops, accelerations, cruises, turns and speed changes at constant height.

    The drive is a list of segments, each a smooth (``smooth_step``) change of speed ``s`` and yaw
    ``psi`` over an integer number of seconds; velocity ``v_n = s (cos psi, sin psi, 0)`` (no
    side-slip). The body also rocks in roll and pitch (amplitude ``body_rock_rad`` scaled by
    ``s / max_speed``, so it is still when stopped). The run starts with ``initial_stationary_s`` at
    rest (for alignment). The profile is drawn from ``rng`` (deterministic per seed) up to
    ``duration_s``; beyond that the last segment's end state continues.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the profile.
    duration_s : float
        Length of the generated profile, s.
    heading : float
        Initial heading (clockwise from North), rad.
    vehicle : VehicleConfig
        Limits of the profile, the rest at the start and the rocking amplitude at ``max_speed_mps``.
    """

    def __init__(self, lla0, imu_rate_hz: float, rng: np.random.Generator, duration_s: float,
                 heading: float, vehicle: VehicleConfig):
        self.max_speed = float(vehicle.max_speed_mps)
        self.body_rock = float(vehicle.body_rock_rad)
        self.segments = self._profile(rng, float(duration_s), np.pi / 2 - heading, self.max_speed,
                                      float(vehicle.max_accel_mps2), float(vehicle.max_yaw_rate_rad_s),
                                      float(vehicle.max_lat_accel_mps2), float(vehicle.initial_stationary_s))
        super().__init__(lla0, imu_rate_hz)

    @staticmethod
    def _profile(rng, duration, yaw0, vmax, amax, rmax, alat, t_rest):
        """Segments as an array of rows ``(t0, T, s0, ds, psi0, dpsi)``."""
        rows = []
        t, s, psi = 0.0, 0.0, yaw0

        def add(T, ds=0.0, dpsi=0.0):
            nonlocal t, s, psi
            T = float(max(1, int(np.ceil(T))))
            rows.append((t, T, s, ds, psi, dpsi))
            t, s, psi = t + T, s + ds, psi + dpsi

        add(max(t_rest, 1.0))
        while t < duration:
            if s == 0.0:
                ds = rng.uniform(0.3, 1.0) * vmax
                add(2.0 * ds / amax, ds=ds)                 # peak accel of smooth_step is 2 ds / T
                continue
            u = rng.random()
            if u < 0.30:
                add(rng.uniform(10.0, 60.0))
            elif u < 0.65:
                dpsi = rng.choice([-1.0, 1.0]) * np.deg2rad(rng.uniform(30.0, 120.0))
                add(max(2.0 * abs(dpsi) / rmax, 2.0 * abs(dpsi) * s / alat), dpsi=dpsi)
            elif u < 0.85:
                ds = rng.uniform(0.3, 1.0) * vmax - s
                add(max(2.0 * abs(ds) / amax, 2.0), ds=ds)
            else:
                add(2.0 * s / amax, ds=-s)
                s = 0.0                                      # exact zero: a true stop
                add(rng.uniform(10.0, 60.0))
        return np.array(rows)

    def kinematics(self, t):
        t = np.asarray(t, dtype=float)
        seg = self.segments
        i = np.clip(np.searchsorted(seg[:, 0], t, side='right') - 1, 0, len(seg) - 1)
        t0, T, s0, ds, psi0, dpsi = (seg[i, j] for j in range(6))
        S, dS = smooth_step((t - t0) / T)
        # past the last segment the profile holds its end state (S = 1, dS = 0 after clipping)
        speed = s0 + ds * S
        dspeed = ds / T * dS
        psi = psi0 + dpsi * S
        dpsi_dt = dpsi / T * dS
        c, s = np.cos(psi), np.sin(psi)
        vel = np.stack([speed * c, speed * s, np.zeros_like(speed)], axis=-1)
        acc = np.stack([dspeed * c - speed * s * dpsi_dt, dspeed * s + speed * c * dpsi_dt,
                        np.zeros_like(speed)], axis=-1)
        # rocking: two incommensurate periods, amplitude proportional to speed
        a = self.body_rock / self.max_speed
        w_r, w_p = 2.0 * np.pi / 3.7, 2.0 * np.pi / 5.3
        roll = a * speed * np.sin(w_r * t)
        pitch = a * speed * np.sin(w_p * t + 1.0)
        droll = a * (dspeed * np.sin(w_r * t) + speed * w_r * np.cos(w_r * t))
        dpitch = a * (dspeed * np.sin(w_p * t + 1.0) + speed * w_p * np.cos(w_p * t + 1.0))
        euler = np.stack([roll, pitch, psi], axis=-1)
        rate = np.stack([droll, dpitch, dpsi_dt], axis=-1)
        return euler, rate, vel, acc


def make_trajectory(trajectory: TrajectoryConfig, lla0, imu_rate_hz: float, duration_s: float,
                    rng: np.random.Generator) -> Trajectory:
    """The trajectory named by ``trajectory.scenario`` (profile drawn from ``rng`` up to
    ``duration_s`` for a vehicle)."""
    scenario, heading = trajectory.scenario, trajectory.heading_rad
    if scenario == 'static':
        return StaticTrajectory(lla0, imu_rate_hz, heading, trajectory.static)
    if scenario == 'turntable':
        return TurntableTrajectory(lla0, imu_rate_hz, heading, trajectory.turntable)
    if scenario == 'vehicle':
        return VehicleTrajectory(lla0, imu_rate_hz, rng, duration_s, heading, trajectory.vehicle)
    raise ValueError(f'unknown scenario {scenario!r} (static, turntable, vehicle)')
