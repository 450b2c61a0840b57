"""WGS-84 Earth model in the local-level ENU navigation frame ``n``.

Conventions used everywhere in the package (documented once, here):

* navigation frame ``n`` = local-level East-North-Up (REP-103); body frame ``b`` = FLU (REP-103);
* ``C_nb`` rotates body vectors into ``n`` (``v_n = C_nb @ v_b``);
* geodetic position ``lla`` = (latitude rad, longitude rad, ellipsoidal height m);
* all quantities SI (rad, rad/s, m, m/s, m/s^2).

All functions accept scalars or numpy arrays (broadcasting) unless stated.
"""
from __future__ import annotations

import numpy as np
import pymap3d

A = 6378137.0                      # semi-major axis, m
F = 1.0 / 298.257223563            # flattening
E2 = F * (2.0 - F)                 # first eccentricity squared
B = A * (1.0 - F)                  # semi-minor axis, m
OMEGA_IE = 7.292115e-5             # Earth rotation rate, rad/s
GM = 3.986004418e14                # gravitational constant, m^3/s^2
GAMMA_E = 9.7803253359             # normal gravity at the equator, m/s^2
GAMMA_P = 9.8321849378             # normal gravity at the poles, m/s^2
K_SOMIGLIANA = (B * GAMMA_P - A * GAMMA_E) / (A * GAMMA_E)
M_GRAV = OMEGA_IE ** 2 * A ** 2 * B / GM

DEFAULT_LAT_DEG = 55.75            # the paper's bench site (Moscow)
DEFAULT_LON_DEG = 37.62


def principal_radii(lat):
    """Meridian radius ``R_M`` and prime-vertical radius ``R_N`` (m) at geodetic latitude ``lat``."""
    s2 = np.sin(lat) ** 2
    w = np.sqrt(1.0 - E2 * s2)
    r_n = A / w
    r_m = A * (1.0 - E2) / w ** 3
    return r_m, r_n


def gravity_magnitude(lat, alt):
    """Somigliana normal gravity with the WGS-84 second-order height correction (m/s^2)."""
    s2 = np.sin(lat) ** 2
    g0 = GAMMA_E * (1.0 + K_SOMIGLIANA * s2) / np.sqrt(1.0 - E2 * s2)
    return g0 * (1.0 - 2.0 / A * (1.0 + F + M_GRAV - 2.0 * F * s2) * alt + 3.0 / A ** 2 * alt ** 2)


def gravity_n(lat, alt):
    """Normal gravity vector in ENU, shape ``(..., 3)`` (points down: ``[0, 0, -g]``)."""
    g = np.asarray(gravity_magnitude(lat, alt), dtype=float)
    out = np.zeros(g.shape + (3,))
    out[..., 2] = -g
    return out


def omega_ie_n(lat):
    """Earth rate in ENU, shape ``(..., 3)``: ``Omega * [0, cos(lat), sin(lat)]``."""
    lat = np.asarray(lat, dtype=float)
    out = np.zeros(lat.shape + (3,))
    out[..., 1] = OMEGA_IE * np.cos(lat)
    out[..., 2] = OMEGA_IE * np.sin(lat)
    return out


def omega_en_n(lat, alt, vel_n):
    """Transport rate of ENU with respect to the Earth frame, shape ``(..., 3)``."""
    vel_n = np.asarray(vel_n, dtype=float)
    r_m, r_n = principal_radii(lat)
    out = np.empty(np.broadcast(np.asarray(lat), vel_n[..., 0]).shape + (3,))
    out[..., 0] = -vel_n[..., 1] / (r_m + alt)
    out[..., 1] = vel_n[..., 0] / (r_n + alt)
    out[..., 2] = vel_n[..., 0] * np.tan(lat) / (r_n + alt)
    return out


def lla_rate(lat, alt, vel_n):
    """Time derivative of (lat, lon, alt) for ENU velocity ``vel_n``, shape ``(..., 3)``."""
    vel_n = np.asarray(vel_n, dtype=float)
    r_m, r_n = principal_radii(lat)
    out = np.empty(vel_n.shape)
    out[..., 0] = vel_n[..., 1] / (r_m + alt)
    out[..., 1] = vel_n[..., 0] / ((r_n + alt) * np.cos(lat))
    out[..., 2] = vel_n[..., 2]
    return out


def lla_to_enu(lla, lla0):
    """Geodetic ``lla`` (rad, rad, m) to ENU metres about the origin ``lla0``; shape ``(..., 3)``."""
    lla = np.asarray(lla, dtype=float)
    e, n, u = pymap3d.geodetic2enu(lla[..., 0], lla[..., 1], lla[..., 2],
                                   lla0[0], lla0[1], lla0[2], deg=False)
    return np.stack([e, n, u], axis=-1)


def enu_to_lla(enu, lla0):
    """ENU metres about ``lla0`` to geodetic (rad, rad, m); shape ``(..., 3)``."""
    enu = np.asarray(enu, dtype=float)
    lat, lon, alt = pymap3d.enu2geodetic(enu[..., 0], enu[..., 1], enu[..., 2],
                                         lla0[0], lla0[1], lla0[2], deg=False)
    return np.stack([lat, lon, alt], axis=-1)


def skew(v):
    """Cross-product matrix ``[v x]`` for ``v`` of shape ``(..., 3)``."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out
