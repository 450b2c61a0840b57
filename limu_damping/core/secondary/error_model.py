"""15- or 21-state SINS error model in the ENU navigation frame and its discretisation.

The algorithm: docs/algorithms.md, Error-state model.

State ``x = [dr_n (3), dv_n (3), psi_n (3), b_a (3), b_g (3)]`` (15), optionally followed by the
scale-factor errors ``[s_a (3), s_g (3)]`` (21 states), every error defined as *computed minus true*:

* ``dr_n`` position error in **ENU metres** (choice made: metres rather than lat/lon/h keep the states
  of one scale and the GPS observation matrix an identity), ``dr_E = (R_N + h) cos(lat) dlon``,
  ``dr_N = (R_M + h) dlat``, ``dr_U = dh``;
* ``dv_n`` velocity error, m/s;
* ``psi_n`` attitude (phi-angle) error, rad: ``C_nb_computed = (I - [psi x]) C_nb_true``, i.e.
  ``C_nb_true = exp([psi x]) C_nb_computed`` (how corrections are applied, multiplicatively);
* ``b_a`` accelerometer error (measured minus true specific force, body, m/s^2) left after the
  compensation the SINS applies; ``b_g`` the same for the gyros (rad/s);
* ``s_a``, ``s_g`` (21 states) relative scale-factor errors left after compensation, per body axis
  (dimensionless): the sensor error is ``b + s * f_b`` (accelerometers) and ``b + s * omega_ib_b``
  (gyros), elementwise, with the true specific force / rate (the measured one to first order).

Continuous dynamics ``dx/dt = F x + G w`` with ``w = [w_a, w_g, w_ba, w_bg]`` (12) and
``E[w w^T] = Qc delta(t)``::

    d(dr)/dt  = dv + F_rr dr
    d(dv)/dt  = f_n x psi + C_nb (b_a + diag(f_b) s_a) - (2 w_ie + w_en) x dv - (2 dw_ie + dw_en) x v
                + dg
    d(psi)/dt = -w_in x psi + dw_in - C_nb (b_g + diag(omega_ib_b) s_g)
    d(b)/dt   = -b / tau + w_b           (tau = inf: random constant driven by w_b)
    d(s)/dt   = w_s                      (random constant, optionally a slow random walk)

The scale-factor columns ``C_nb diag(f_b)`` and ``C_nb diag(omega_ib_b)`` change with every
manoeuvre; :func:`system_matrices` takes their means over the filter epoch (``C_f``, ``C_w``) the way
it takes the mean ``C_nb`` for the bias columns.

Sensor biases: random constant plus first-order Gauss-Markov is carried by one state per axis:
``bias_model='random_walk'`` (default) keeps ``F_bb = 0`` and drives the state with the GM's
``q = 2 sigma^2 / tau`` (random constant + random-walk approximation of the GM part: exact for the
constant, conservative for the GM beyond tau); ``'gauss_markov'`` uses ``F_bb = -1/tau``.

Discretisation: ``Phi = I + F T + F^2 T^2 / 2`` and ``Q`` by Van Loan (``scipy.linalg.expm``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.linalg import expm

from limu_damping.core.common import earth
from limu_damping.params.secondary import SensorNoiseConfig, secondary_config

__all__ = ['N_STATES', 'N_STATES_SF', 'POS', 'VEL', 'ATT', 'BA', 'BG', 'SA', 'SG', 'GPS',
           'NoiseModel', 'system_matrices', 'augment_gps', 'discretize', 'position_error_enu',
           'lla_add_enu', 'lla_remove_error', 'gps_slice']

N_STATES = 15           # navigation + bias states (what NEES and the outputs' sigmas cover)
N_STATES_SF = 21        # with the scale-factor states
POS, VEL, ATT, BA, BG = (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15))
SA, SG = slice(15, 18), slice(18, 21)     # scale-factor errors (21-state model)
GPS = slice(15, 18)     # optional GPS position Gauss-Markov error states of the 15-state model


def gps_slice(n_nav: int) -> slice:
    """The GPS Gauss-Markov error states, appended after the ``n_nav`` (15 or 21) model states."""
    return slice(n_nav, n_nav + 3)


@dataclass
class NoiseModel:
    """Continuous-time sensor noise of the 15-state model (SI); :meth:`from_config` builds it from the
    parameters (:class:`~limu_damping.params.secondary.SensorNoiseConfig`, same fields).

    Attributes
    ----------
    accel_vrw : float
        Velocity random walk, m/s/sqrt(s).
    gyro_arw : float
        Angle random walk, rad/sqrt(s).
    accel_bias_sigma, accel_bias_tau : float
        Gauss-Markov sigma (m/s^2) and correlation time (s) of the accelerometer bias.
    gyro_bias_sigma, gyro_bias_tau : float
        The same for the gyro drift (rad/s, s).
    bias_model : {'random_walk', 'gauss_markov'}
        See the module docstring.
    accel_sf_rw, gyro_sf_rw : float
        21 states: random-walk density of the scale-factor errors, 1/sqrt(s) (0 = random constants).
    gyro_misalignment_sigma : float
        Unmodelled gyro misalignment, rad: the processor adds its effect on the attitude over each
        epoch as white noise proportional to the body rotation (0 = off); not part of ``qc``.
    """

    accel_vrw: float
    gyro_arw: float
    accel_bias_sigma: float
    accel_bias_tau: float
    gyro_bias_sigma: float
    gyro_bias_tau: float
    bias_model: str
    accel_sf_rw: float
    gyro_sf_rw: float
    gyro_misalignment_sigma: float

    @classmethod
    def from_config(cls, config: SensorNoiseConfig | None = None, **changes) -> 'NoiseModel':
        """The model of ``config`` (None: the parameters' defaults), with ``changes`` to its fields."""
        noise = config if config is not None else secondary_config().noise
        return cls(**{**asdict(noise), **changes})

    def __post_init__(self):
        if self.bias_model not in ('random_walk', 'gauss_markov'):
            raise ValueError(f"bias_model {self.bias_model!r} is not 'random_walk' or 'gauss_markov'")
        for name in ('accel_vrw', 'gyro_arw', 'accel_bias_sigma', 'gyro_bias_sigma', 'accel_sf_rw',
                     'gyro_sf_rw', 'gyro_misalignment_sigma'):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f'{name} must be >= 0')
        for name in ('accel_bias_tau', 'gyro_bias_tau'):
            if not getattr(self, name) > 0.0:
                raise ValueError(f'{name} must be > 0')

    def qc(self, scale_factors: bool = False) -> np.ndarray:
        """Diagonal of the continuous noise density ``Qc``: (12,), or (18,) with the scale factors."""
        q_ba = 2.0 * self.accel_bias_sigma ** 2 / self.accel_bias_tau
        q_bg = 2.0 * self.gyro_bias_sigma ** 2 / self.gyro_bias_tau
        q = [self.accel_vrw ** 2, self.gyro_arw ** 2, q_ba, q_bg]
        if scale_factors:
            q += [self.accel_sf_rw ** 2, self.gyro_sf_rw ** 2]
        return np.repeat(q, 3)


def system_matrices(lla, vel_n, C_nb, f_n, noise: NoiseModel, C_f=None, C_w=None):
    """Continuous-time ``F`` and ``G`` at a linearisation point: 15x15 and 15x12, or with the
    scale-factor columns ``C_f``, ``C_w`` given, 21x21 and 21x18.

    Parameters
    ----------
    lla : array_like (3,)
        Geodetic position (rad, rad, m).
    vel_n : array_like (3,)
        ENU velocity, m/s.
    C_nb : ndarray (3, 3)
        Attitude, body to ENU.
    f_n : array_like (3,)
        Specific force in ENU, m/s^2.
    noise : NoiseModel
    C_f, C_w : ndarray (3, 3), optional
        21-state model: ``C_nb diag(f_b)`` (m/s^2) and ``C_nb diag(omega_ib_b)`` (rad/s), or their
        means over the interval (both or neither).

    Returns
    -------
    F, G : ndarray
    """
    lat, _, h = (float(v) for v in lla)
    ve, vn, vu = (float(v) for v in vel_n)
    r_m, r_n = earth.principal_radii(lat)
    rm, rn = float(r_m) + h, float(r_n) + h
    sl, cl = np.sin(lat), np.cos(lat)
    tl = sl / cl
    om = earth.OMEGA_IE
    w_ie = np.array([0.0, om * cl, om * sl])
    w_en = np.array([-vn / rm, ve / rn, ve * tl / rn])
    # d(omega_en)/d(dv) and d(omega_en)/d(dr), d(omega_ie)/d(dr) (dlat = dr_N / rm)
    a_v = np.array([[0.0, -1.0 / rm, 0.0], [1.0 / rn, 0.0, 0.0], [tl / rn, 0.0, 0.0]])
    a_r = np.array([[0.0, 0.0, vn / rm ** 2],
                    [0.0, 0.0, -ve / rn ** 2],
                    [0.0, ve / (cl * cl * rn * rm), -ve * tl / rn ** 2]])
    b_ie = np.array([[0.0, 0.0, 0.0], [0.0, -om * sl / rm, 0.0], [0.0, om * cl / rm, 0.0]])
    vel = np.array([ve, vn, vu])
    sk_v = earth.skew(vel)

    if (C_f is None) != (C_w is None):
        raise ValueError('give both scale-factor columns C_f and C_w, or neither')
    n = N_STATES if C_f is None else N_STATES_SF
    F = np.zeros((n, n))
    # position (metres): d(dr_E) and d(dr_N) carry the curvature terms of the lat/lon kinematics
    F[0, 0] = vu / rn - vn * tl / rm
    F[0, 1] = ve * tl / rm
    F[0, 2] = -ve / rn
    F[1, 1] = vu / rm
    F[1, 2] = -vn / rm
    F[POS, VEL] = np.eye(3)
    # velocity
    F[VEL, POS] = sk_v @ (2.0 * b_ie + a_r)
    # normal gravity decreases with height: dg_U = -(dg/dh) dh (the unstable vertical channel)
    dgdh = float(earth.gravity_magnitude(lat, h + 0.5) - earth.gravity_magnitude(lat, h - 0.5))
    F[5, 2] += -dgdh
    F[VEL, VEL] = -earth.skew(2.0 * w_ie + w_en) + sk_v @ a_v
    F[VEL, ATT] = earth.skew(np.asarray(f_n, float))
    F[VEL, BA] = C_nb
    # attitude
    F[ATT, POS] = b_ie + a_r
    F[ATT, VEL] = a_v
    F[ATT, ATT] = -earth.skew(w_ie + w_en)
    F[ATT, BG] = -C_nb
    if noise.bias_model == 'gauss_markov':
        F[BA, BA] = -np.eye(3) / noise.accel_bias_tau
        F[BG, BG] = -np.eye(3) / noise.gyro_bias_tau
    if C_f is not None:
        F[VEL, SA] = C_f
        F[ATT, SG] = -np.asarray(C_w, float)

    G = np.zeros((n, 12 if n == N_STATES else 18))
    G[VEL, 0:3] = C_nb
    G[ATT, 3:6] = -C_nb
    G[BA, 6:9] = np.eye(3)
    G[BG, 9:12] = np.eye(3)
    if n > N_STATES:
        G[SA, 12:15] = np.eye(3)
        G[SG, 15:18] = np.eye(3)
    return F, G


def augment_gps(F, G, qc, tau_s: float, sigma_enu):
    """Append 3 first-order Gauss-Markov GPS position error states (ENU, m) to the model.

    GPS position noise is partly time-correlated (multipath, atmosphere: tens of seconds); a filter
    that takes it as white averages it away and becomes over-confident. With these states
    ``z = r_nav - r_gps = dr - e_gps + white`` and the white part alone goes into R.

    Parameters
    ----------
    F, G, qc : the 15- or 21-state model from :func:`system_matrices` and ``NoiseModel.qc()``.
    tau_s : float
        Correlation time, s (> 0).
    sigma_enu : array_like (3,)
        Stationary sigma per ENU axis, m.

    Returns
    -------
    F (n + 3, n + 3), G (n + 3, p + 3), qc (p + 3,)
    """
    if not tau_s > 0.0:
        raise ValueError('GPS Gauss-Markov tau must be > 0')
    n, p = F.shape[0], G.shape[1]
    Fa = np.zeros((n + 3, n + 3))
    Fa[:n, :n] = F
    Fa[n:, n:] = -np.eye(3) / tau_s
    Ga = np.zeros((n + 3, p + 3))
    Ga[:n, :p] = G
    Ga[n:, p:] = np.eye(3)
    qa = np.concatenate([np.asarray(qc, float), 2.0 * np.asarray(sigma_enu, float) ** 2 / tau_s])
    return Fa, Ga, qa


def discretize(F, G, qc, T: float):
    """Transition ``Phi = I + F T + (F T)^2 / 2`` and Van Loan process noise ``Qd``.

    Parameters
    ----------
    F : (n, n), G : (n, p)
    qc : (p,) or (p, p)
        Continuous noise density (diagonal or full).
    T : float
        Interval, s (> 0).

    Returns
    -------
    Phi, Qd : ndarray (n, n)
    """
    if not T > 0.0:
        raise ValueError(f'discretisation interval must be > 0, got {T!r}')
    n = F.shape[0]
    qc = np.asarray(qc, float)
    GQG = (G * qc) @ G.T if qc.ndim == 1 else G @ qc @ G.T
    FT = F * T
    Phi = np.eye(n) + FT + 0.5 * (FT @ FT)
    # Van Loan (1978): expm([[-F, GQG^T], [0, F^T]] T) = [[., Phi^-1 Qd], [0, Phi^T]]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -FT
    M[:n, n:] = GQG * T
    M[n:, n:] = FT.T
    E = expm(M)
    phi_exact = E[n:, n:].T
    Qd = phi_exact @ E[:n, n:]
    return Phi, 0.5 * (Qd + Qd.T)


def position_error_enu(lla_hat, lla_ref) -> np.ndarray:
    """``dr_n`` (ENU metres) of ``lla_hat`` against ``lla_ref`` with the radii at ``lla_ref``.

    The linear map of the error state (not the exact ENU offset of pymap3d): the two agree to second
    order, and this one is the inverse of :func:`lla_add_enu`.
    """
    lla_hat = np.asarray(lla_hat, float)
    lla_ref = np.asarray(lla_ref, float)
    r_m, r_n = earth.principal_radii(lla_ref[..., 0])
    d = lla_hat - lla_ref
    return np.stack([d[..., 1] * (r_n + lla_ref[..., 2]) * np.cos(lla_ref[..., 0]),
                     d[..., 0] * (r_m + lla_ref[..., 2]), d[..., 2]], axis=-1)


def lla_add_enu(lla, dr_n) -> np.ndarray:
    """Geodetic position moved by the small ENU offset ``dr_n`` (m), inverse of the map above."""
    lla = np.asarray(lla, float)
    dr_n = np.asarray(dr_n, float)
    r_m, r_n = earth.principal_radii(lla[..., 0])
    return np.stack([lla[..., 0] + dr_n[..., 1] / (r_m + lla[..., 2]),
                     lla[..., 1] + dr_n[..., 0] / ((r_n + lla[..., 2]) * np.cos(lla[..., 0])),
                     lla[..., 2] + dr_n[..., 2]], axis=-1)


def lla_remove_error(lla_hat, dr_n, iterations: int = 2) -> np.ndarray:
    """The reference position ``lla`` with ``position_error_enu(lla_hat, lla) == dr_n``.

    The error state's metres use the radii at the *true* position; with the kilometre-size errors an
    open-loop SINS accumulates, using the radii at ``lla_hat`` instead (:func:`lla_add_enu`) costs
    tens of metres (cos(lat) changes 0.2 % per 9 km at 55 deg). A fixed-point iteration on the
    radii removes that (each iteration gains a factor ~|dr| / R).
    """
    lla_hat = np.asarray(lla_hat, float)
    dr_n = np.asarray(dr_n, float)
    ref = lla_add_enu(lla_hat, -dr_n)
    for _ in range(iterations):
        r_m, r_n = earth.principal_radii(ref[..., 0])
        ref = np.stack([lla_hat[..., 0] - dr_n[..., 1] / (r_m + ref[..., 2]),
                        lla_hat[..., 1] - dr_n[..., 0] / ((r_n + ref[..., 2]) * np.cos(ref[..., 0])),
                        lla_hat[..., 2] - dr_n[..., 2]], axis=-1)
    return ref
