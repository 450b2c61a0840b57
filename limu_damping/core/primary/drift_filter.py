"""Per-axis gyro drift filter with the stationary Earth-rate invariant and damping (docs/algorithms.md,
Drift filter).

State ``x = [dTheta, domega]``: the angle error of the (compensated, smoothed) channel accumulated since
the reference time ``t0`` (rad) and the residual drift (rad/s). Epoch ``T`` (default 2 s):

* ``Phi = [[1, T], [0, phi]]``, ``phi = exp(-T/tau)`` for a Gauss-Markov drift, 1 for the default random
  constant + random walk (the slow Gauss-Markov part approximated by a random walk of density
  ``q_b = 2 sigma_m^2 / tau``);
* ``Q = [[N^2 T + q_b T^3/3, q_b T^2/2], [q_b T^2/2, q_b T]]`` (``N`` = angle random walk, rad/sqrt(s));
* on a stationary base, ``z = Theta_c(t_k) - Theta_c(t0) - Omega_axis (t_k - t0) = dTheta + v``,
  ``H = [1, 0]``, ``R`` = variance of the smoothed-angle error; the reference error of ``Theta_c(t0)``
  enters as the initial ``var dTheta`` (it is common to every observation of the interval);
* robust sequential update (:mod:`limu_damping.core.common.robust.update`);
* damping: the channel is compensated by ``K_omega * domega_hat`` from now on and
  ``domega_hat <- (1 - K_omega) domega_hat``; the *total* drift estimate is the compensation applied
  so far plus the residual estimate. ``K_omega = 0`` is open loop, 1 full compensation.

When the base moves the invariant is not available: the filter only predicts (the drift estimate is
held, its variance grows by the model) and the reference restarts at the next stationary epoch.

The invariant's own error: the Earth rate ``Omega_axis`` projected with an attitude of sigma
``phi`` is wrong by a constant ``b`` over the stop (sigma ``b_sigma``, from
:mod:`limu_damping.core.primary.attitude`), indistinguishable from drift within the stop. With
``b_sigma > 0`` the filter carries it as a third state of the stop, ``z = dTheta + b (t - t0)``
(``h = [1, 0, t - t0]``, prior ``b_sigma^2``), and drops it (marginalises) when the stop ends: the drift
estimate of a stop is never more precise than the attitude allows, and an axis whose ``b_sigma``
exceeds the drift prior is hardly updated. (The class exceeds ~350 lines: its two numeric paths,
the general and the bit-identical fast one, and the stop state belong together.)
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from limu_damping.core.common.robust.covariance import Covariance
from limu_damping.core.common.robust.influence import RobustScheme
from limu_damping.core.common.robust.update import UpdateResult, scalar_update

_H_ANGLE = np.array([1.0, 0.0])          # z = dTheta (read only)
_H_ANGLE.flags.writeable = False


@dataclass
class DriftModel:
    """Noise model of one gyro channel, SI units.

    Attributes
    ----------
    arw : float
        Angle random walk ``N``, rad/sqrt(s).
    gm_sigma, gm_tau : float
        Gauss-Markov drift sigma (rad/s) and correlation time (s).
    initial_sigma : float
        Prior sigma of the drift (rad/s) (turn-on constant).
    gauss_markov : bool
        ``False``: random constant + random walk ``q_b = 2 sigma^2/tau``, ``phi = 1``;
        ``True``: first-order Gauss-Markov, ``phi = exp(-T/tau)``.
    """

    arw: float
    gm_sigma: float
    gm_tau: float
    initial_sigma: float
    gauss_markov: bool

    def transition(self, T: float):
        """``Phi, Q`` over an interval ``T`` (s) (cached for the last ``T``: epochs repeat it)."""
        cached = self.__dict__.get('_cache')
        if cached is not None and cached[0] == T:
            return cached[1], cached[2]
        q_b = 2.0 * self.gm_sigma ** 2 / self.gm_tau if self.gm_tau > 0 else 0.0
        phi = float(np.exp(-T / self.gm_tau)) if (self.gauss_markov and self.gm_tau > 0) else 1.0
        Phi = np.array([[1.0, T], [0.0, phi]])
        Q = np.array([[self.arw ** 2 * T + q_b * T ** 3 / 3.0, q_b * T ** 2 / 2.0],
                      [q_b * T ** 2 / 2.0, q_b * T]])
        self.__dict__['_cache'] = (T, Phi, Q)
        return Phi, Q

    def transition_floats(self, T: float):
        """``Phi, Q`` of :meth:`transition` as flat tuples of Python floats (row major)."""
        cached = self.__dict__.get('_cache_f')
        if cached is not None and cached[0] == T:
            return cached[1], cached[2]
        Phi, Q = self.transition(T)
        Phi_f, Q_f = tuple(Phi.ravel().tolist()), tuple(Q.ravel().tolist())
        self.__dict__['_cache_f'] = (T, Phi_f, Q_f)
        return Phi_f, Q_f


class DriftFilter:
    """Drift estimator of one gyro channel.

    Parameters
    ----------
    model : DriftModel
    K_omega : float
        Damping coefficient in [0, 1].
    robust : RobustScheme
        Robust update scheme (one per channel: it carries the guard state).
    cov_form : {'joseph', 'ud'}
    """

    def __init__(self, model: DriftModel, K_omega: float, robust: RobustScheme, cov_form: str):
        if not 0.0 <= K_omega <= 1.0:
            raise ValueError('K_omega must lie in [0, 1]')
        self.model = model
        self.K_omega = float(K_omega)
        self.robust = robust
        self.cov_form = cov_form
        self.x = np.zeros(2)
        self.cov = Covariance(np.diag([0.0, model.initial_sigma ** 2]), cov_form)
        self.compensation = 0.0          # rad/s applied to the channel so far (closed loop)
        self.t_ref = None                # reference epoch t0 of the current stationary interval
        self.theta_ref = 0.0
        self.t_last = None
        self.n_updates = 0
        self.n_rejected = 0
        self.last = None

    # -- outputs ---------------------------------------------------------------------------------
    @property
    def drift(self) -> float:
        """Total drift estimate (rad/s): compensation applied so far + residual estimate."""
        return self.compensation + float(self.x[1])

    @property
    def sigma(self) -> float:
        """Standard deviation of the drift estimate (rad/s)."""
        if self.cov.form == 'joseph':                  # read P[1, 1] without copying the diagonal
            return math.sqrt(max(float(self.cov.P[1, 1]), 0.0))
        return float(np.sqrt(max(self.cov.diag[1], 0.0)))

    # -- epoch -----------------------------------------------------------------------------------
    def restart_reference(self) -> None:
        """Forget the stationary reference (base moved, gap, reset); the next stationary epoch sets it."""
        self.t_ref = None
        self._end_stop()

    def _end_stop(self) -> None:
        """Drop the invariant-error state of a stop (the marginal of the drift states is kept)."""
        if self.cov.n == 3:
            P = self.cov.P
            self.x = np.array(self.x[:2])
            self.cov = Covariance(P[:2, :2], self.cov_form)

    def epoch(self, t: float, theta_c: float, stationary: bool, omega_axis: float, R: float,
              b_sigma: float = 0.0):
        """Advance to epoch time ``t`` and use the invariant if the base is stationary.

        Parameters
        ----------
        t : float
            Epoch time, s (any origin, increasing).
        theta_c : float
            Smoothed, compensated accumulated angle of the channel at ``t`` (rad, any origin).
        stationary : bool
            Whether the base was stationary over the epoch ending at ``t``.
        omega_axis : float
            Earth rate projected on the axis, rad/s (nan if the attitude is not known yet).
        R : float
            Variance of the smoothed-angle error at ``t`` (rad^2).
        b_sigma : float
            Sigma of the invariant's error from the attitude (rad/s), taken at the stop's first epoch.

        Returns
        -------
        float
            The compensation-rate increment (rad/s) to apply to the channel from ``t`` on.
        """
        if self.cov.n == 3 or (b_sigma > 0.0 and stationary and self.t_ref is None):
            return self._epoch_stop_error(t, theta_c, stationary, omega_axis, R, b_sigma)
        if self.cov.form == 'joseph' and self.cov.n == 2:
            return self._epoch_joseph2(t, theta_c, stationary, omega_axis, R)
        return self._epoch_general(t, theta_c, stationary, omega_axis, R)

    def _epoch_general(self, t, theta_c, stationary, omega_axis, R):
        """:meth:`epoch` through :class:`Covariance` and :func:`scalar_update` (any covariance form;
        the reference the Joseph fast path is tested against)."""
        if self.t_last is not None:
            T = t - self.t_last
            if T > 0:
                Phi, Q = self.model.transition(T)
                # x <- Phi x for two states in Python floats (numpy call overhead dominates here)
                x0, x1 = self.x.tolist()
                (f00, f01), (f10, f11) = Phi.tolist()
                self.x = np.array([f00 * x0 + f01 * x1, f10 * x0 + f11 * x1])
                self.cov.predict(Phi, Q)
        self.t_last = t
        self.last = None
        if not stationary or not math.isfinite(omega_axis):
            self.t_ref = None
            return 0.0
        if self.t_ref is None:
            # new stationary interval: dTheta is referenced here; its prior is the reference error
            self.t_ref, self.theta_ref = t, theta_c
            self.x[0] = 0.0
            P = self.cov.P
            P[0, 0], P[0, 1], P[1, 0] = R, 0.0, 0.0
            self.cov.P = P
            return 0.0
        z = theta_c - self.theta_ref - omega_axis * (t - self.t_ref)
        return self._update_and_compensate(_H_ANGLE, z, R)

    def _epoch_stop_error(self, t, theta_c, stationary, omega_axis, R, b_sigma):
        """:meth:`epoch` with the invariant-error state ``b`` of the stop (three states in a stop)."""
        if self.t_last is not None:
            T = t - self.t_last
            if T > 0:
                Phi, Q = self.model.transition(T)
                if self.cov.n == 3:
                    Phi3, Q3 = np.eye(3), np.zeros((3, 3))
                    Phi3[:2, :2], Q3[:2, :2] = Phi, Q
                    Phi, Q = Phi3, Q3
                self.x = Phi @ self.x
                self.cov.predict(Phi, Q)
        self.t_last = t
        self.last = None
        if not stationary or not math.isfinite(omega_axis):
            self.t_ref = None
            self._end_stop()
            return 0.0
        if self.t_ref is None:
            self.t_ref, self.theta_ref = t, theta_c
            p11 = float(self.cov.P[1, 1])
            self.x = np.array([0.0, float(self.x[1]), 0.0])
            self.cov = Covariance(np.diag([R, p11, b_sigma * b_sigma]), self.cov_form)
            return 0.0
        tau = t - self.t_ref
        z = theta_c - self.theta_ref - omega_axis * tau
        return self._update_and_compensate(np.array([1.0, 0.0, tau]), z, R)

    def observe_drift(self, z: float, var: float) -> float:
        """The residual drift ``z`` (rad/s, variance ``var``) another estimator sees after this
        filter's compensation (the secondary level, tight coupling): returns the compensation-rate
        increment to apply from the next sample on.

        The other estimate is not independent of this one (it is formed from a stream this filter
        compensated, and it is sent again every request period), so it is fused as covariance
        intersection does for one state: the estimate with the smaller variance wins. If ``var`` is
        below the filter's drift variance the update ``h = [0, 1]`` is made with the noise that
        leaves exactly ``var`` behind, else nothing changes. Then the damping compensates
        ``K_omega`` of the residual estimate, as after an invariant update."""
        P = np.array(self.cov.P)
        p11 = float(P[1, 1])
        if not (math.isfinite(z) and math.isfinite(var) and 0.0 < var < p11):
            return 0.0
        R = var * p11 / (p11 - var)
        h = np.zeros(self.cov.n)
        h[1] = 1.0
        s = p11 + R
        k = P[:, 1] / s
        x = np.array(self.x, float) + k * (z - float(self.x[1]))
        ikh = np.eye(self.cov.n) - np.outer(k, h)
        P = ikh @ P @ ikh.T + R * np.outer(k, k)       # Joseph form
        self.x = x
        self.cov = Covariance(0.5 * (P + P.T), self.cov_form)
        dc = self.K_omega * float(self.x[1])
        self.compensation += dc
        self.x[1] -= dc
        return dc

    def _update_and_compensate(self, H, z, R) -> float:
        """The robust update of the invariant ``z`` (observation row ``H``), then the damping:
        ``K_omega`` of the residual drift estimate compensated at the sensor level (returned)."""
        res = scalar_update(self.x, self.cov, H, z, R, self.robust)
        self.n_updates += 1
        self.n_rejected += int(res.rejected)
        self.last = res
        dc = self.K_omega * float(self.x[1])
        self.compensation += dc
        self.x[1] -= dc
        return dc

    def _epoch_joseph2(self, t, theta_c, stationary, omega_axis, R):
        """:meth:`epoch` for the Joseph form in Python floats: the prediction of
        :meth:`Covariance.predict`, :func:`~limu_damping.core.common.robust.update.scalar_update` with
        ``h = [1, 0]`` (incl. the MAD guard and re-acquisition, through the same ``RobustScheme``
        methods) and the damping step, operation for operation, so the numbers are bit-identical
        (tested). One epoch of three axes costs a few tens of us instead of ~150 us of numpy calls."""
        (x0, x1), ((p00, p01), (p10, p11)) = self.x.tolist(), self.cov.P.tolist()
        if self.t_last is not None:
            T = t - self.t_last
            if T > 0:
                (f00, f01, f10, f11), (q00, q01, q10, q11) = self.model.transition_floats(T)
                x0, x1 = f00 * x0 + f01 * x1, f10 * x0 + f11 * x1
                # Covariance.predict, two-state Joseph branch
                b00, b01 = f00 * p00 + f01 * p10, f00 * p01 + f01 * p11
                b10, b11 = f10 * p00 + f11 * p10, f10 * p01 + f11 * p11
                p00 = b00 * f00 + b01 * f01 + q00
                p11 = b10 * f10 + b11 * f11 + q11
                p01 = p10 = 0.5 * ((b00 * f10 + b01 * f11 + q01) + (b10 * f00 + b11 * f01 + q10))
        self.t_last = t
        self.last = None
        if not stationary or not math.isfinite(omega_axis):
            self.t_ref = None
            self._store2(x0, x1, p00, p01, p10, p11)
            return 0.0
        if self.t_ref is None:
            # new stationary interval: dTheta is referenced here; its prior is the reference error
            self.t_ref, self.theta_ref = t, theta_c
            # as the general path: P is edited first, then the Covariance.P setter symmetrises it
            # (0.5 * (P + P^T)) or rejects a non-finite one (leaving the edited P behind)
            self.x = np.array([0.0, x1])
            P = self.cov.P                      # the Joseph form's own array: edited in place
            P[0, 0], P[0, 1], P[1, 0], P[1, 1] = R, 0.0, 0.0, p11
            self.cov.P = P
            return 0.0
        z = theta_c - self.theta_ref - omega_axis * (t - self.t_ref)
        res, x0, x1, p00, p01, p10, p11 = _robust_update_h10(x0, x1, p00, p01, p10, p11, z, R,
                                                               self.robust)
        self.n_updates += 1
        self.n_rejected += int(res.rejected)
        self.last = res
        # damping: compensate K_omega of the residual estimate at the sensor level
        dc = self.K_omega * x1
        self.compensation += dc
        x1 -= dc
        self._store2(x0, x1, p00, p01, p10, p11)
        return dc

    def _store2(self, x0, x1, p00, p01, p10, p11):
        # in place (the general path updates ``x`` in place too): no new arrays per epoch
        x, P = self.x, self.cov.P            # the Joseph form's own array
        x[0] = x0
        x[1] = x1
        P[0, 0] = p00
        P[0, 1] = p01
        P[1, 0] = p10
        P[1, 1] = p11


def _robust_update_h10(x0, x1, p00, p01, p10, p11, z, r, rob):
    """:func:`~limu_damping.core.common.robust.update.scalar_update` for two states, Joseph form and
    ``h = [1, 0]`` in Python floats, the same operations in the same order (``h`` terms kept so that
    the IEEE results, signed zeros and non-finite cases included, are those of the general code).

    Returns ``(UpdateResult, x0, x1, p00, p01, p10, p11)``.
    """
    h0, h1 = 1.0, 0.0
    ph0, ph1 = p00 * h0 + p01 * h1, p10 * h0 + p11 * h1          # Covariance.Ph
    hPh = h0 * ph0 + h1 * ph1
    v = z - (h0 * x0 + h1 * x1)
    alpha2 = hPh + r
    if not (alpha2 > 0.0) or not math.isfinite(v) or not math.isfinite(alpha2):
        return (UpdateResult(v, float('nan'), float('nan'), 0.0, True, True),
                x0, x1, p00, p01, p10, p11)
    alpha = math.sqrt(alpha2)
    beta_raw = v / alpha
    if rob.mad_window > 0:
        rob.push_abs_beta(abs(beta_raw))
    s = rob.scale()
    alpha_s = alpha * s
    beta = beta_raw / s
    if rob.kind == 'huber':
        # RobustScheme.weight for Huber, inline: c * sign(beta) / beta == c / |beta| exactly
        ab = abs(beta)
        w = 1.0 if ab <= rob.c else rob.c / ab
    else:
        w = rob.weight(beta)
    outlier = abs(beta) > rob.gate_sigma
    reacquired = False
    rob.n_updates += 1
    if outlier:
        rob.n_outliers += 1
        rob.consecutive_outliers += 1
        if rob.max_rejections > 0 and rob.consecutive_outliers > rob.max_rejections:
            factor = rob.inflate_factor
            if hPh > 0.0:
                factor = max(factor, v * v / hPh)
            p00, p01, p10, p11 = p00 * factor, p01 * factor, p10 * factor, p11 * factor
            rob.n_reacquisitions += 1
            rob.consecutive_outliers = 0
            rob.clear_abs_beta()
            reacquired = True
            ph0, ph1 = p00 * h0 + p01 * h1, p10 * h0 + p11 * h1
            hPh = h0 * ph0 + h1 * ph1
            alpha2 = hPh + r
            alpha = alpha_s = math.sqrt(alpha2)
            beta = v / alpha
            w = rob.weight(beta)
            s = 1.0
    else:
        rob.consecutive_outliers = 0
    if w <= 0.0:
        return (UpdateResult(v, alpha_s, beta, 0.0, True, outlier, reacquired, s),
                x0, x1, p00, p01, p10, p11)
    r_eff = max(alpha_s * alpha_s / w - hPh, 0.0)
    # Covariance._joseph2
    ph0, ph1 = p00 * h0 + p01 * h1, p10 * h0 + p11 * h1
    sv = h0 * ph0 + h1 * ph1 + r_eff
    k0, k1 = ph0 / sv, ph1 / sv
    a00, a01, a10, a11 = 1.0 - k0 * h0, -k0 * h1, -k1 * h0, 1.0 - k1 * h1
    b00 = a00 * p00 + a01 * p10
    b01 = a00 * p01 + a01 * p11
    b10 = a10 * p00 + a11 * p10
    b11 = a10 * p01 + a11 * p11
    n00 = b00 * a00 + b01 * a01 + r_eff * k0 * k0
    n01 = b00 * a10 + b01 * a11 + r_eff * k0 * k1
    n10 = b10 * a00 + b11 * a01 + r_eff * k1 * k0
    n11 = b10 * a10 + b11 * a11 + r_eff * k1 * k1
    off = 0.5 * (n01 + n10)
    x0, x1 = x0 + k0 * v, x1 + k1 * v
    return (UpdateResult(v, alpha_s, beta, w, False, outlier, reacquired, s),
            x0, x1, n00, off, off, n11)
