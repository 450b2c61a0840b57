"""Strapdown inertial navigation (SINS) mechanization from angle and velocity increments.

The algorithm: docs/algorithms.md, Strapdown mechanization.

Frames and conventions are those of :mod:`limu_damping.core.common.earth`: navigation frame ``n`` = local
level ENU, body ``b`` = FLU, ``quat_nb`` = scipy ``xyzw`` quaternion of ``C_nb`` (b -> n), position
``lla`` = (lat rad, lon rad, h m).

Inputs are the *sensor* increments of each IMU sample ``k`` covering ``(t_{k-1}, t_k]``:
``dtheta_b`` = integral of omega_ib^b (rad) and ``dv_b`` = integral of the specific force in the
instantaneous body frame (m/s) -- i.e. what the accelerometers output, without rotation compensation.

Two-speed algorithm (Savage, "Strapdown Inertial Navigation Integration Algorithm Design", JGCD 1998)
-----------------------------------------------------------------------------------------------------
Samples are grouped in major intervals of ``K`` samples (``minor_per_major``). Inside a major interval
the coning and sculling sums are formed at the IMU rate, vectorised with numpy over every interval of
a batch at once::

    alpha_l = sum_{j<=l} dth_j,  nu_l = sum_{j<=l} dv_j           (alpha_0 = nu_0 = 0)
    beta    = sum_l [ alpha_{l-1} x dth_l / 2 + dth_{l-1} x dth_l / 12 ]           (coning)
    phi     = alpha_K + beta                                                   (body rotation vector)
    dv_rot  = alpha_K x nu_K / 2                                                     (rotation)
    dv_scul = sum_l [ (alpha_{l-1} + dth_{l-1}/6) x dv_l + (nu_{l-1} + dv_{l-1}/6) x dth_l ] / 2

where ``dth_{l-1}``/``dv_{l-1}`` for ``l = 1`` is the last sample of the previous interval. With
``K = 1`` this reduces to the per-sample form ``phi_k = dth_k + dth_{k-1} x dth_k / 12``. The
attitude, velocity and position updates then run once per major interval (scalar Python floats: a
numpy call per scalar costs more than the arithmetic)::

    q_nb <- q(-zeta) * q_nb * q(phi),           zeta = (omega_ie^n + omega_en^n)(mid-interval) T
    v_n  <- v_n + (I - zeta x / 2) C_nb (nu_K + dv_rot + dv_scul)
                + (g_n - (2 omega_ie^n + omega_en^n) x v_n) T
    lla  <- lla + lla_rate(mean velocity) T

With numba the whole block (coning, sculling and the major updates) runs compiled
(:func:`limu_damping.core.secondary.strapdown_kernel.integrate`, the same bits: tested); without it,
or with ``LIMU_DAMPING_NO_NUMBA=1``, the numpy/Python code here does. The streaming
:meth:`Strapdown.step` buffers samples until a major interval is full and then runs exactly the same
block function as the batch :meth:`Strapdown.run`, so both give the same numbers bit for bit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from limu_damping.core.common import earth
from limu_damping.core.primary import jit

__all__ = ['Strapdown', 'NavArrays', 'coning_sculling', 'stationary_increments',
           'quat_mul', 'quat_from_rotvec', 'quat_rotate']


# ----------------------------------------------------------------------------------------------
# small scalar quaternion helpers (xyzw, Hamilton product: C(a*b) = C(a) C(b), as scipy)
# ----------------------------------------------------------------------------------------------
def quat_mul(a, b):
    """Hamilton product of xyzw quaternions given as 4-sequences of floats (returns a tuple)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def quat_from_rotvec(x, y, z):
    """Xyzw quaternion of the rotation vector (x, y, z) rad (series near zero, no 0/0)."""
    th2 = x * x + y * y + z * z
    if th2 < 1e-12:
        s = 0.5 - th2 / 48.0
        c = 1.0 - th2 / 8.0
    else:
        th = math.sqrt(th2)
        s = math.sin(0.5 * th) / th
        c = math.cos(0.5 * th)
    return (s * x, s * y, s * z, c)


def quat_rotate(q, v):
    """``C(q) @ v`` for an xyzw quaternion ``q`` and a 3-vector ``v`` (returns a tuple)."""
    qx, qy, qz, qw = q
    vx, vy, vz = v
    # t = 2 q_vec x v ; v' = v + w t + q_vec x t
    tx = 2.0 * (qy * vz - qz * vy)
    ty = 2.0 * (qz * vx - qx * vz)
    tz = 2.0 * (qx * vy - qy * vx)
    return (vx + qw * tx + (qy * tz - qz * ty),
            vy + qw * ty + (qz * tx - qx * tz),
            vz + qw * tz + (qx * ty - qy * tx))


def _cross(a, b):
    """Row-wise cross product of arrays ``(..., 3)`` (faster than np.cross for small last axis)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def coning_sculling(dtheta_b, dv_b, dth_prev, dv_prev):
    """Major-interval rotation vector and compensated velocity increment, vectorised.

    Parameters
    ----------
    dtheta_b, dv_b : ndarray (M, K, 3)
        Angle (rad) and velocity (m/s) increments of M major intervals of K samples each.
    dth_prev, dv_prev : ndarray (3,)
        Last sample before the first interval (zeros at start-up).

    Returns
    -------
    phi_b : ndarray (M, 3)
        Rotation vector of b(m) relative to b(m-1) (coning-corrected), rad.
    dv_sf_b : ndarray (M, 3)
        Specific-force velocity increment resolved in b(m-1), with rotation and sculling
        compensation, m/s.
    """
    m, k = dtheta_b.shape[:2]
    flat_th = dtheta_b.reshape(m * k, 3)
    flat_dv = dv_b.reshape(m * k, 3)
    # previous sample of every sample (the sequence continues across interval boundaries)
    th_prev = np.concatenate([np.asarray(dth_prev, float)[None], flat_th[:-1]]).reshape(m, k, 3)
    dvp = np.concatenate([np.asarray(dv_prev, float)[None], flat_dv[:-1]]).reshape(m, k, 3)
    # cumsum is sequential, so a (1, K, 3) block and an (M, K, 3) batch round identically
    alpha = np.cumsum(dtheta_b, axis=1)
    nu = np.cumsum(dv_b, axis=1)
    alpha_prev = alpha - dtheta_b
    nu_prev = nu - dv_b
    coning = _cross(alpha_prev, dtheta_b) * 0.5 + _cross(th_prev, dtheta_b) * (1.0 / 12.0)
    scul = (_cross(alpha_prev + th_prev * (1.0 / 6.0), dv_b)
            + _cross(nu_prev + dvp * (1.0 / 6.0), dtheta_b)) * 0.5
    alpha_k = alpha[:, -1]
    nu_k = nu[:, -1]
    phi_b = alpha_k + np.cumsum(coning, axis=1)[:, -1]
    dv_sf_b = nu_k + 0.5 * _cross(alpha_k, nu_k) + np.cumsum(scul, axis=1)[:, -1]
    return phi_b, dv_sf_b


@dataclass
class NavArrays:
    """Navigation solution at the end of each major interval.

    Attributes
    ----------
    t : ndarray (M,)
        Time since the start of the run (sum of the sample intervals), s.
    sample_index : ndarray (M,) int
        Total number of IMU samples consumed when this solution was formed.
    lla, vel_n, quat_nb : ndarray (M, 3), (M, 3), (M, 4)
    """

    t: np.ndarray
    sample_index: np.ndarray
    lla: np.ndarray
    vel_n: np.ndarray
    quat_nb: np.ndarray


class Strapdown:
    """Streaming and batch SINS in ENU, from increments (see module docstring).

    Parameters
    ----------
    lla : array_like (3,)
        Initial geodetic position (rad, rad, m).
    vel_n : array_like (3,)
        Initial ENU velocity, m/s.
    quat_nb : array_like (4,)
        Initial attitude, scipy xyzw quaternion of C_nb.
    minor_per_major : int
        K, samples per major (attitude/velocity/position) update; 1 = per-sample updates.
    """

    def __init__(self, lla, vel_n, quat_nb, minor_per_major: int = 10):
        if int(minor_per_major) < 1:
            raise ValueError(f'minor_per_major must be >= 1, got {minor_per_major!r}')
        self.k = int(minor_per_major)
        self.set_state(lla, vel_n, quat_nb)
        self.t = 0.0
        self.samples = 0
        self._th_prev = np.zeros(3)
        self._dv_prev = np.zeros(3)
        self._buf_th: list = []
        self._buf_dv: list = []
        self._buf_dt: list = []
        # specific force in n over the last major interval (the error model needs it), m/s^2
        self.f_n = np.zeros(3)
        self.omega_ib_b = np.zeros(3)

    # -- state access ---------------------------------------------------------------------------
    def set_state(self, lla, vel_n, quat_nb) -> None:
        """Overwrite position, velocity and attitude (used for corrections and resets)."""
        lla = np.asarray(lla, float)
        vel_n = np.asarray(vel_n, float)
        q = np.asarray(quat_nb, float)
        if lla.shape != (3,) or vel_n.shape != (3,) or q.shape != (4,):
            raise ValueError('lla, vel_n must have shape (3,), quat_nb (4,)')
        if not (np.all(np.isfinite(lla)) and np.all(np.isfinite(vel_n)) and np.all(np.isfinite(q))):
            raise ValueError('non-finite navigation state')
        self._lat, self._lon, self._h = (float(x) for x in lla)
        self._v = [float(x) for x in vel_n]
        n = math.sqrt(float(q @ q))
        self._q = tuple(float(x) / n for x in q)

    @property
    def lla(self) -> np.ndarray:
        return np.array([self._lat, self._lon, self._h])

    @property
    def vel_n(self) -> np.ndarray:
        return np.array(self._v)

    @property
    def quat_nb(self) -> np.ndarray:
        return np.array(self._q)

    @property
    def pending(self) -> int:
        """Samples buffered and not yet integrated (less than one major interval)."""
        return len(self._buf_th)

    # -- streaming --------------------------------------------------------------------------------
    def step(self, dtheta_b, dv_b, dt) -> bool:
        """Add one IMU sample; integrate when a major interval is full.

        Returns
        -------
        bool
            True when this sample completed a major interval (state updated).
        """
        self._buf_th.append(np.asarray(dtheta_b, float))
        self._buf_dv.append(np.asarray(dv_b, float))
        self._buf_dt.append(float(dt))
        if len(self._buf_th) < self.k:
            return False
        th = np.array(self._buf_th).reshape(1, self.k, 3)
        dv = np.array(self._buf_dv).reshape(1, self.k, 3)
        dt_arr = np.array(self._buf_dt).reshape(1, self.k)
        self._buf_th.clear()
        self._buf_dv.clear()
        self._buf_dt.clear()
        self._integrate_blocks(th, dv, dt_arr, None)
        return True

    # -- batch ----------------------------------------------------------------------------------
    def run(self, dtheta_b, dv_b, dt) -> NavArrays:
        """Integrate a batch of samples; same numbers as calling :meth:`step` per sample.

        Parameters
        ----------
        dtheta_b, dv_b : array_like (n, 3)
        dt : float or array_like (n,)
            Sample interval(s), s.

        Returns
        -------
        NavArrays
            The solution after every completed major interval (samples left over stay buffered).
        """
        th = np.asarray(dtheta_b, float).reshape(-1, 3)
        dv = np.asarray(dv_b, float).reshape(-1, 3)
        dt_arr = np.broadcast_to(np.asarray(dt, float), (th.shape[0],))
        out = _Collector()
        # first complete a partially filled buffer sample by sample
        i = 0
        while self._buf_th and i < th.shape[0]:
            if self.step(th[i], dv[i], dt_arr[i]):
                out.add(self)
            i += 1
        n_full = (th.shape[0] - i) // self.k
        if n_full:
            j = i + n_full * self.k
            self._integrate_blocks(th[i:j].reshape(n_full, self.k, 3),
                                   dv[i:j].reshape(n_full, self.k, 3),
                                   dt_arr[i:j].reshape(n_full, self.k), out)
            i = j
        for r in range(i, th.shape[0]):
            self.step(th[r], dv[r], dt_arr[r])
        return out.arrays()

    # -- the major-rate update ---------------------------------------------------------------------
    def _integrate_blocks(self, th, dv, dt, out) -> None:
        if jit.HAVE_NUMBA:
            self._integrate_compiled(th, dv, dt, out)
            return
        phi_b, dv_sf_b = coning_sculling(th, dv, self._th_prev, self._dv_prev)
        t_major = np.cumsum(dt, axis=1)[:, -1]
        self._th_prev = th[-1, -1].copy()
        self._dv_prev = dv[-1, -1].copy()
        phis = phi_b.tolist()
        dvs = dv_sf_b.tolist()
        tms = t_major.tolist()
        k = th.shape[1]
        for m in range(th.shape[0]):
            self._major(phis[m], dvs[m], tms[m])
            self.samples += k
            if out is not None:
                out.add(self)
        # kept for the error model (linearisation point), from the last interval
        tm = tms[-1]
        if tm > 0.0:
            self.omega_ib_b = np.array(phis[-1]) / tm
            self.f_n = np.array(quat_rotate(self._q, dvs[-1])) / tm

    def _integrate_compiled(self, th, dv, dt, out) -> None:
        """:meth:`_integrate_blocks` by the compiled kernel (the same operations in the same order)."""
        from limu_damping.core.secondary import strapdown_kernel as kernel
        m = th.shape[0]
        prev = np.array([self._th_prev, self._dv_prev], float)
        state = np.array([self._lat, self._lon, self._h, *self._v, *self._q, self.t])
        n_rec = m if out is not None else 0
        rec = (np.empty(n_rec), np.empty(n_rec, np.int64), np.empty((n_rec, 3)),
               np.empty((n_rec, 3)), np.empty((n_rec, 4)))
        phi_b, dv_sf_b, t_major = np.empty((m, 3)), np.empty((m, 3)), np.empty(m)
        self.samples = int(kernel.integrate(
            np.ascontiguousarray(th, float), np.ascontiguousarray(dv, float),
            np.ascontiguousarray(dt, float), prev, state, kernel.CONSTS, self.samples,
            out is not None, *rec, phi_b, dv_sf_b, t_major))
        self._th_prev, self._dv_prev = prev[0], prev[1]
        st = state.tolist()
        self._lat, self._lon, self._h = st[0], st[1], st[2]
        self._v = st[3:6]
        self._q = tuple(st[6:10])
        self.t = st[10]
        if out is not None:
            out.add_block(*rec)
        tm = float(t_major[-1])
        if tm > 0.0:
            self.omega_ib_b = phi_b[-1] / tm
            self.f_n = np.array(quat_rotate(self._q, dv_sf_b[-1].tolist())) / tm

    def _major(self, phi, dv_sf, tm) -> None:
        lat, h = self._lat, self._h
        ve, vn, vu = self._v
        slat, clat = math.sin(lat), math.cos(lat)
        w = math.sqrt(1.0 - earth.E2 * slat * slat)
        r_n = earth.A / w + h
        r_m = earth.A * (1.0 - earth.E2) / (w * w * w) + h
        # Earth rate and transport rate in n (ENU)
        wie_n, wie_u = earth.OMEGA_IE * clat, earth.OMEGA_IE * slat
        wen_e, wen_n, wen_u = -vn / r_m, ve / r_n, ve * slat / (clat * r_n)
        win = (wen_e, wie_n + wen_n, wie_u + wen_u)
        zeta = (win[0] * tm, win[1] * tm, win[2] * tm)
        # velocity: specific force resolved with the attitude at the start of the interval,
        # corrected to the mid-interval n frame by (I - zeta x / 2)
        fx, fy, fz = quat_rotate(self._q, dv_sf)
        zx, zy, zz = 0.5 * zeta[0], 0.5 * zeta[1], 0.5 * zeta[2]
        dfx = fx - (zy * fz - zz * fy)
        dfy = fy - (zz * fx - zx * fz)
        dfz = fz - (zx * fy - zy * fx)
        # Somigliana normal gravity (as earth.gravity_magnitude, inlined: a numpy call costs ~us)
        s2 = slat * slat
        g = (earth.GAMMA_E * (1.0 + earth.K_SOMIGLIANA * s2) / w
             * (1.0 - 2.0 / earth.A * (1.0 + earth.F + earth.M_GRAV - 2.0 * earth.F * s2) * h
                + 3.0 / earth.A ** 2 * h * h))
        # Coriolis (2 omega_ie + omega_en) x v
        cx, cy, cz = wen_e, 2.0 * wie_n + wen_n, 2.0 * wie_u + wen_u
        ae = -(cy * vu - cz * vn)
        an = -(cz * ve - cx * vu)
        au = -(cx * vn - cy * ve) - g
        ve1 = ve + dfx + ae * tm
        vn1 = vn + dfy + an * tm
        vu1 = vu + dfz + au * tm
        # position by the trapezoid of the velocity
        me, mn, mu = 0.5 * (ve + ve1), 0.5 * (vn + vn1), 0.5 * (vu + vu1)
        lat1 = lat + mn / r_m * tm
        self._lat = lat1
        self._lon += me / (r_n * clat) * tm
        self._h = h + mu * tm
        # attitude: body rotation on the right, navigation-frame rotation on the left; the n-frame
        # rate is taken at mid-interval (mean velocity and latitude) so that it is second-order exact
        latm = 0.5 * (lat + lat1)
        slm, clm = math.sin(latm), math.cos(latm)
        wm = math.sqrt(1.0 - earth.E2 * slm * slm)
        hm = h + 0.5 * mu * tm
        r_nm = earth.A / wm + hm
        r_mm = earth.A * (1.0 - earth.E2) / (wm * wm * wm) + hm
        zx = -mn / r_mm * tm
        zy = (earth.OMEGA_IE * clm + me / r_nm) * tm
        zz = (earth.OMEGA_IE * slm + me * slm / (clm * r_nm)) * tm
        q = quat_mul(quat_mul(quat_from_rotvec(-zx, -zy, -zz), self._q), quat_from_rotvec(*phi))
        nq = 1.0 / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        self._q = (q[0] * nq, q[1] * nq, q[2] * nq, q[3] * nq)
        self._v = [ve1, vn1, vu1]
        self.t += tm


class _Collector:
    """Accumulates the solution after each major update into arrays."""

    def __init__(self):
        self.t, self.idx, self.lla, self.vel, self.q = [], [], [], [], []
        self.blocks: list = []

    def add(self, sd: Strapdown) -> None:
        self.t.append(sd.t)
        self.idx.append(sd.samples)
        self.lla.append((sd._lat, sd._lon, sd._h))
        self.vel.append(tuple(sd._v))
        self.q.append(sd._q)

    def add_block(self, t, idx, lla, vel, q) -> None:
        """Solutions already in arrays (the compiled path), after those added so far."""
        self._close_rows()
        self.blocks.append((t, idx, lla, vel, q))

    def _close_rows(self) -> None:
        if self.t:
            self.blocks.append((np.array(self.t, float), np.array(self.idx, np.int64),
                                np.array(self.lla, float).reshape(-1, 3),
                                np.array(self.vel, float).reshape(-1, 3),
                                np.array(self.q, float).reshape(-1, 4)))
            self.t, self.idx, self.lla, self.vel, self.q = [], [], [], [], []

    def arrays(self) -> NavArrays:
        self._close_rows()
        if len(self.blocks) == 1:
            return NavArrays(*self.blocks[0])
        if not self.blocks:
            return NavArrays(np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)),
                             np.zeros((0, 4)))
        return NavArrays(*(np.concatenate(col) for col in zip(*self.blocks)))


def stationary_increments(lla, quat_nb, dt: float, n: int):
    """Error-free increments of an IMU at rest on the Earth (analytical, for tests and alignment).

    The body is fixed in ``n``: omega_ib^b = C_bn omega_ie^n and the specific force is
    f^b = -C_bn g^n (normal gravity includes the centrifugal term), both constant, so the sensor
    integrals over each sample are exactly ``omega dt`` and ``f dt``.

    Returns
    -------
    dtheta_b, dv_b : ndarray (n, 3)
    """
    from scipy.spatial.transform import Rotation
    c_bn = Rotation.from_quat(quat_nb).inv()
    omega_ib_b = c_bn.apply(earth.omega_ie_n(lla[0]))
    f_b = c_bn.apply(-earth.gravity_n(lla[0], lla[2]))
    return np.tile(omega_ib_b * dt, (n, 1)), np.tile(f_b * dt, (n, 1))
