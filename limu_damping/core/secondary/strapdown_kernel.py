"""The strapdown's major-interval loop compiled with numba: coning and sculling sums at the IMU rate,
then the attitude, velocity and position updates once per major interval.

The reference is the Python/numpy code of :class:`~limu_damping.core.secondary.mechanization.Strapdown`
(:func:`~limu_damping.core.secondary.mechanization.coning_sculling` and ``Strapdown._major``):
:func:`integrate` does the same operations in the same order, so the results are the same bits
(tested against the reference). Why each step is written as it is:

* the numpy reference forms ``alpha_{l-1}`` as ``alpha_l - dth_l`` (not the previous partial sum:
  ``(a + b) - b`` need not be ``a``), and starts each cumulative sum with its first term (``0.0 + x``
  would turn ``-0.0`` into ``+0.0``); the loop below does the same;
* products and sums keep the reference's association, e.g. ``((a*b) + (c*d)) - (e*f)``; numba
  compiles without fast-math, so nothing is reassociated or fused into an FMA;
* the Earth constants come in as the array :data:`CONSTS` (not as globals compiled into the
  cached machine code, which numba would not renew when :mod:`~limu_damping.core.common.earth`
  changes: it checks the time stamp of this file only).
"""
from __future__ import annotations

import math

import numpy as np

from limu_damping.core.common import earth
from limu_damping.core.primary.jit import njit

__all__ = ['CONSTS', 'integrate']

#: A, E2, OMEGA_IE, GAMMA_E, K_SOMIGLIANA, F, M_GRAV, A ** 2 (as the reference evaluates them)
CONSTS = np.array([earth.A, earth.E2, earth.OMEGA_IE, earth.GAMMA_E, earth.K_SOMIGLIANA, earth.F,
                   earth.M_GRAV, earth.A ** 2])


@njit(cache=True)
def _quat_mul(ax, ay, az, aw, bx, by, bz, bw):
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


@njit(cache=True)
def _quat_from_rotvec(x, y, z):
    th2 = x * x + y * y + z * z
    if th2 < 1e-12:
        s = 0.5 - th2 / 48.0
        c = 1.0 - th2 / 8.0
    else:
        th = math.sqrt(th2)
        s = math.sin(0.5 * th) / th
        c = math.cos(0.5 * th)
    return s * x, s * y, s * z, c


@njit(cache=True)
def _quat_rotate(qx, qy, qz, qw, vx, vy, vz):
    tx = 2.0 * (qy * vz - qz * vy)
    ty = 2.0 * (qz * vx - qx * vz)
    tz = 2.0 * (qx * vy - qy * vx)
    return (vx + qw * tx + (qy * tz - qz * ty),
            vy + qw * ty + (qz * tx - qx * tz),
            vz + qw * tz + (qx * ty - qy * tx))


@njit(cache=True)
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def integrate(th, dv, dt, prev, state, c, samples, record, out_t, out_idx, out_lla, out_vel, out_q,
              phi_out, dv_out, tm_out):
    """Integrate M major intervals of K samples.

    Parameters
    ----------
    th, dv : (M, K, 3) float64
        Compensated angle (rad) and velocity (m/s) increments.
    dt : (M, K) float64
        Sample intervals, s.
    prev : (2, 3) float64
        The sample before the first interval (angle, velocity); overwritten with the last one.
    state : (11,) float64
        lat, lon, h, v_e, v_n, v_u, q_x, q_y, q_z, q_w, t; updated in place.
    c : (8,) float64
        :data:`CONSTS`.
    samples : int
        Samples integrated before these intervals.
    record : bool
        Write the solution after each interval into ``out_*`` (row m).
    out_t (M,), out_idx (M,) int64, out_lla (M, 3), out_vel (M, 3), out_q (M, 4)
    phi_out, dv_out : (M, 3)
        Rotation vector and compensated velocity increment of each interval.
    tm_out : (M,)
        Length of each interval, s.

    Returns
    -------
    int
        Samples integrated after these intervals.
    """
    A, E2, OMEGA_IE, GAMMA_E, K_SOM, F, M_GRAV, A2 = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]
    m_count, k = th.shape[0], th.shape[1]
    tp0, tp1, tp2 = prev[0, 0], prev[0, 1], prev[0, 2]
    dp0, dp1, dp2 = prev[1, 0], prev[1, 1], prev[1, 2]
    lat, lon, h = state[0], state[1], state[2]
    ve, vn, vu = state[3], state[4], state[5]
    qx, qy, qz, qw = state[6], state[7], state[8], state[9]
    t = state[10]
    for m in range(m_count):
        # -- coning and sculling (mechanization.coning_sculling)
        al0 = al1 = al2 = 0.0
        nu0 = nu1 = nu2 = 0.0
        cs0 = cs1 = cs2 = 0.0
        ss0 = ss1 = ss2 = 0.0
        tm = 0.0
        for j in range(k):
            x0, x1, x2 = th[m, j, 0], th[m, j, 1], th[m, j, 2]
            y0, y1, y2 = dv[m, j, 0], dv[m, j, 1], dv[m, j, 2]
            if j == 0:
                al0, al1, al2 = x0, x1, x2
                nu0, nu1, nu2 = y0, y1, y2
                tm = dt[m, 0]
            else:
                al0, al1, al2 = al0 + x0, al1 + x1, al2 + x2
                nu0, nu1, nu2 = nu0 + y0, nu1 + y1, nu2 + y2
                tm = tm + dt[m, j]
            ap0, ap1, ap2 = al0 - x0, al1 - x1, al2 - x2
            np0, np1, np2 = nu0 - y0, nu1 - y1, nu2 - y2
            c0, c1, c2 = _cross(ap0, ap1, ap2, x0, x1, x2)
            d0, d1, d2 = _cross(tp0, tp1, tp2, x0, x1, x2)
            co0 = c0 * 0.5 + d0 * (1.0 / 12.0)
            co1 = c1 * 0.5 + d1 * (1.0 / 12.0)
            co2 = c2 * 0.5 + d2 * (1.0 / 12.0)
            e0, e1, e2 = _cross(ap0 + tp0 * (1.0 / 6.0), ap1 + tp1 * (1.0 / 6.0),
                                ap2 + tp2 * (1.0 / 6.0), y0, y1, y2)
            f0, f1, f2 = _cross(np0 + dp0 * (1.0 / 6.0), np1 + dp1 * (1.0 / 6.0),
                                np2 + dp2 * (1.0 / 6.0), x0, x1, x2)
            sc0 = (e0 + f0) * 0.5
            sc1 = (e1 + f1) * 0.5
            sc2 = (e2 + f2) * 0.5
            if j == 0:
                cs0, cs1, cs2 = co0, co1, co2
                ss0, ss1, ss2 = sc0, sc1, sc2
            else:
                cs0, cs1, cs2 = cs0 + co0, cs1 + co1, cs2 + co2
                ss0, ss1, ss2 = ss0 + sc0, ss1 + sc1, ss2 + sc2
            tp0, tp1, tp2 = x0, x1, x2
            dp0, dp1, dp2 = y0, y1, y2
        p0, p1, p2 = al0 + cs0, al1 + cs1, al2 + cs2
        r0, r1, r2 = _cross(al0, al1, al2, nu0, nu1, nu2)
        s0 = nu0 + 0.5 * r0 + ss0
        s1 = nu1 + 0.5 * r1 + ss1
        s2 = nu2 + 0.5 * r2 + ss2
        phi_out[m, 0], phi_out[m, 1], phi_out[m, 2] = p0, p1, p2
        dv_out[m, 0], dv_out[m, 1], dv_out[m, 2] = s0, s1, s2
        tm_out[m] = tm
        # -- the major update (Strapdown._major)
        slat, clat = math.sin(lat), math.cos(lat)
        w = math.sqrt(1.0 - E2 * slat * slat)
        r_n = A / w + h
        r_m = A * (1.0 - E2) / (w * w * w) + h
        wie_n, wie_u = OMEGA_IE * clat, OMEGA_IE * slat
        wen_e, wen_n, wen_u = -vn / r_m, ve / r_n, ve * slat / (clat * r_n)
        win0, win1, win2 = wen_e, wie_n + wen_n, wie_u + wen_u
        ze0, ze1, ze2 = win0 * tm, win1 * tm, win2 * tm
        fx, fy, fz = _quat_rotate(qx, qy, qz, qw, s0, s1, s2)
        zx, zy, zz = 0.5 * ze0, 0.5 * ze1, 0.5 * ze2
        dfx = fx - (zy * fz - zz * fy)
        dfy = fy - (zz * fx - zx * fz)
        dfz = fz - (zx * fy - zy * fx)
        s2l = slat * slat
        g = (GAMMA_E * (1.0 + K_SOM * s2l) / w
             * (1.0 - 2.0 / A * (1.0 + F + M_GRAV - 2.0 * F * s2l) * h
                + 3.0 / A2 * h * h))
        cx, cy, cz = wen_e, 2.0 * wie_n + wen_n, 2.0 * wie_u + wen_u
        ae = -(cy * vu - cz * vn)
        an = -(cz * ve - cx * vu)
        au = -(cx * vn - cy * ve) - g
        ve1 = ve + dfx + ae * tm
        vn1 = vn + dfy + an * tm
        vu1 = vu + dfz + au * tm
        me, mn, mu = 0.5 * (ve + ve1), 0.5 * (vn + vn1), 0.5 * (vu + vu1)
        lat1 = lat + mn / r_m * tm
        lon = lon + me / (r_n * clat) * tm
        h1 = h + mu * tm
        latm = 0.5 * (lat + lat1)
        slm, clm = math.sin(latm), math.cos(latm)
        wm = math.sqrt(1.0 - E2 * slm * slm)
        hm = h + 0.5 * mu * tm
        r_nm = A / wm + hm
        r_mm = A * (1.0 - E2) / (wm * wm * wm) + hm
        zx = -mn / r_mm * tm
        zy = (OMEGA_IE * clm + me / r_nm) * tm
        zz = (OMEGA_IE * slm + me * slm / (clm * r_nm)) * tm
        ax, ay, az, aw = _quat_from_rotvec(-zx, -zy, -zz)
        bx, by, bz, bw = _quat_from_rotvec(p0, p1, p2)
        ux, uy, uz, uw = _quat_mul(ax, ay, az, aw, qx, qy, qz, qw)
        q0, q1, q2, q3 = _quat_mul(ux, uy, uz, uw, bx, by, bz, bw)
        nq = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        qx, qy, qz, qw = q0 * nq, q1 * nq, q2 * nq, q3 * nq
        ve, vn, vu = ve1, vn1, vu1
        lat, h = lat1, h1
        t = t + tm
        samples += k
        if record:
            out_t[m] = t
            out_idx[m] = samples
            out_lla[m, 0], out_lla[m, 1], out_lla[m, 2] = lat, lon, h
            out_vel[m, 0], out_vel[m, 1], out_vel[m, 2] = ve, vn, vu
            out_q[m, 0], out_q[m, 1], out_q[m, 2], out_q[m, 3] = qx, qy, qz, qw
    prev[0, 0], prev[0, 1], prev[0, 2] = tp0, tp1, tp2
    prev[1, 0], prev[1, 1], prev[1, 2] = dp0, dp1, dp2
    state[0], state[1], state[2] = lat, lon, h
    state[3], state[4], state[5] = ve, vn, vu
    state[6], state[7], state[8], state[9] = qx, qy, qz, qw
    state[10] = t
    return samples
