"""Robust sequential scalar Kalman update, shared by the primary and secondary levels (docs/algorithms.md,
Robust sequential update).

For one scalar component ``z = h x + e``, ``var e = r``:

* innovation ``v = z - h x``, predicted spread ``alpha^2 = h P h^T + r``, ``beta = v / alpha``;
* influence function ``psi(beta)`` (:mod:`~limu_damping.core.common.robust.influence`: Huber, Hampel,
  chi-square gate, none, or a registered plug-in), weight ``w = psi(beta)/beta``;
* ``x += (P h^T / alpha) psi(beta)``, ``P -= w P h^T h P / alpha^2``.

That update is *exactly* a standard Kalman update with the effective noise ``r_eff = alpha^2 / w - h P h^T``
(``w = 0`` skips the update), which is how it is implemented: the covariance can then be carried in
Joseph form or as Bierman U-D factors (:mod:`~limu_damping.core.common.robust.covariance`) without
any special case, and both stay exact.

Two guards keep a robust filter from locking itself out:

* a running MAD of ``beta`` over the last ``mad_window`` updates: when the innovations are consistently
  wider than ``alpha`` predicts (MAD sigma above ``mad_trigger``: an over-confident ``P``), ``alpha``
  is scaled up by that factor (it is never scaled down);
* consecutive outliers are counted (with ``same_sign_run``, only a run of one sign: a jump is a
  persistent offset, a burst of scattered outliers is not); after ``max_rejections`` of them ``P`` is
  widened and the current measurement is re-processed (re-acquisition after a true jump). How ``P`` is
  widened is a :class:`Reacquisition` chosen by the caller per update (the default: all of ``P``
  scaled by ``max(inflate_factor, v^2 / h P h^T)``):

  - ``'scale'`` on a set of states ``J``: the congruence ``P <- S P S``, ``S = diag(sqrt(k)`` on
    ``J``, 1 elsewhere), which keeps ``P`` positive semi-definite and the correlations within ``J``,
    with ``k >= inflate_factor`` just large enough that the innovation is a one-sigma event;
  - ``'jump'`` on ``J``: a jump of unknown size in the direction of ``J`` the measurement sees,
    ``P <- P + s2 u u^T`` with ``u = h_J / |h_J|^2`` and ``s2 = v^2 - alpha^2`` (the one-sample
    maximum-likelihood jump variance: the innovation becomes a one-sigma event). The other states keep
    their covariance, so a jump of the GPS error is not explained by the velocity or attitude.

State (MAD buffer, rejection counter) lives in the :class:`RobustScheme` instance: use one instance per
independent measurement stream.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_triangular

from limu_damping.core.common.robust.covariance import Covariance
from limu_damping.core.common.robust.influence import RobustScheme

__all__ = ['UpdateResult', 'Reacquisition', 'SCALE_ALL', 'widen', 'scalar_update', 'update_vector']


@dataclass(frozen=True)
class Reacquisition:
    """How a re-acquisition widens ``P`` (module docstring).

    Parameters
    ----------
    mode : {'scale', 'jump'}
        ``scale``: congruence scaling of ``states`` by ``k >= inflate_factor``; ``jump``: add the
        one-sample maximum-likelihood variance of a jump in ``states``.
    states : slice, sequence of int or None
        The states the persistent disagreement is about (None: all).
    label : str
        Name of the rule (for counts and diagnostics).
    max_run : int or None
        Re-acquire after this many consecutive outliers instead of the scheme's ``max_rejections``
        when that is smaller (None: the scheme's; a scheme with ``max_rejections = 0`` never
        re-acquires).
    """

    mode: str = 'scale'
    states: object = None
    label: str = 'scale_all'
    max_run: int | None = None

    def __post_init__(self):
        if self.mode not in ('scale', 'jump'):
            raise ValueError(f"reacquisition mode {self.mode!r} is not 'scale' or 'jump'")


#: the default rule: all of ``P`` scaled
SCALE_ALL = Reacquisition()


def _state_mask(n: int, states) -> np.ndarray:
    m = np.zeros(n, bool)
    if states is None:
        m[:] = True
    else:
        m[states] = True
    return m


def widen(cov: Covariance, h: np.ndarray, v: float, r: float, rule: Reacquisition,
          inflate_factor: float) -> float:
    """Widen ``cov`` for a re-acquisition of innovation ``v`` on row ``h`` (noise ``r``) by ``rule``.

    Returns the factor applied (``scale``) or the jump variance added (``jump``). A rule whose states
    the row does not see (``h_J = 0``) cannot explain the innovation: all of ``P`` is scaled instead.
    """
    h = np.asarray(h, dtype=float)
    mask = _state_mask(cov.n, rule.states)
    hJ = np.where(mask, h, 0.0)
    hO = h - hJ
    PhJ = cov.Ph(hJ)
    a = float(hJ @ PhJ)
    n2 = float(hJ @ hJ)
    if n2 == 0.0 or (rule.mode == 'scale' and a <= 0.0):
        return widen(cov, h, v, r, SCALE_ALL, inflate_factor)
    if rule.mode == 'jump':
        PhO = cov.Ph(hO)
        alpha2 = a + 2.0 * float(hJ @ PhO) + float(hO @ PhO) + r
        s2 = max(v * v - alpha2, 0.0)
        # P += s2 u u^T, u = h_J / |h_J|^2: h u = 1, so h P h^T grows by exactly s2
        cov.add_outer(hJ / n2, s2)
        return s2
    # scale: h S P S h^T = s^2 a + 2 s b + c (s = sqrt(k)); the smallest s with that >= v^2 - r
    PhO = cov.Ph(hO)
    b = float(hJ @ PhO)
    c = float(hO @ PhO)
    target = v * v - r
    disc = b * b - a * (c - target)
    s_need = (-b + np.sqrt(disc)) / a if disc > 0.0 else 1.0
    k = max(float(inflate_factor), s_need * s_need)
    cov.scale_states(mask, k)
    return k


@dataclass
class UpdateResult:
    """Outcome of one scalar update (all ``beta`` values are the scale-guarded ones)."""

    innovation: float
    alpha: float
    beta: float
    weight: float
    rejected: bool          # weight == 0: no update at all
    outlier: bool           # |beta| > sqrt(chi2_gate): counted for re-acquisition
    reacquired: bool = False
    scale: float = 1.0


def scalar_update(x: np.ndarray, cov: Covariance, h, z: float, r: float,
                  rob: RobustScheme, reacquire: Reacquisition | None = None) -> UpdateResult:
    """Robust scalar update of ``x`` (in place) and ``cov`` with ``z = h x + e``, ``var e = r``.

    Parameters
    ----------
    x : (n,) ndarray
        State estimate, updated in place.
    cov : Covariance
        Its covariance, updated in place.
    h : (n,) array_like
        Observation row.
    z, r : float
        Observation and its noise variance (``r >= 0``; ``h P h^T + r`` must be positive).
    rob : RobustScheme
        Influence function and guard state of this measurement stream.
    reacquire : Reacquisition, optional
        How ``P`` is widened if this update ends a run of ``max_rejections`` outliers (default
        :data:`SCALE_ALL`).

    Returns
    -------
    UpdateResult
    """
    h = np.asarray(h, dtype=float)
    Ph = cov.Ph(h)
    hPh = float(h @ Ph)
    v = float(z) - float(h @ x)
    alpha2 = hPh + float(r)
    if not (alpha2 > 0.0) or not np.isfinite(v) or not np.isfinite(alpha2):
        return UpdateResult(v, float('nan'), float('nan'), 0.0, True, True)
    alpha = np.sqrt(alpha2)
    beta_raw = v / alpha
    if rob.mad_window > 0:
        rob.push_abs_beta(abs(beta_raw))
    s = rob.scale()
    alpha_s = alpha * s
    beta = beta_raw / s
    w = rob.weight(beta)
    outlier = abs(beta) > rob.gate_sigma
    reacquired = False
    rob.n_updates += 1
    if outlier:
        rob.n_outliers += 1
        sign = 1.0 if v > 0.0 else -1.0
        if rob.same_sign_run and sign != rob.run_sign:
            rob.consecutive_outliers = 0            # a scattered burst, not a persistent offset
        rob.run_sign = sign
        rob.consecutive_outliers += 1
        limit = rob.max_rejections
        if reacquire is not None and reacquire.max_run is not None and limit > 0:
            limit = min(limit, max(int(reacquire.max_run), 0))
        if rob.max_rejections > 0 and rob.consecutive_outliers > limit:
            # a run of outliers is evidence of a real change: widen P and accept this measurement
            # widen at least enough that the jump itself is a one-sigma event of the prior
            if reacquire is None or reacquire is SCALE_ALL:
                factor = rob.inflate_factor
                if hPh > 0.0:
                    factor = max(factor, v * v / hPh)
                cov.inflate(factor)
            else:
                widen(cov, h, v, float(r), reacquire, rob.inflate_factor)
            rob.n_reacquisitions += 1
            rob.consecutive_outliers = 0
            rob.run_sign = 0.0
            rob.clear_abs_beta()
            reacquired = True
            Ph = cov.Ph(h)
            hPh = float(h @ Ph)
            alpha2 = hPh + float(r)
            alpha = alpha_s = np.sqrt(alpha2)
            beta = v / alpha
            w = rob.weight(beta)
            s = 1.0
    else:
        rob.consecutive_outliers = 0
        rob.run_sign = 0.0
    if w <= 0.0:
        return UpdateResult(v, alpha_s, beta, 0.0, True, outlier, reacquired, s)
    # psi-weighted update == Kalman update with r_eff = alpha_s^2 / w - h P h^T (module docstring)
    r_eff = alpha_s * alpha_s / w - hPh
    K = cov.kalman_update(h, max(r_eff, 0.0))
    x += K * v
    return UpdateResult(v, alpha_s, beta, w, False, outlier, reacquired, s)


def update_vector(x: np.ndarray, cov: Covariance, H, z, R, rob,
                  reacquire: Reacquisition | None = None) -> list[UpdateResult]:
    """Vector update processed as decorrelated scalar updates.

    ``R = L L^T`` (Cholesky); ``L^-1 z = L^-1 H x + e'`` has unit, uncorrelated noise, and its rows are
    processed one at a time with :func:`scalar_update`. A diagonal ``R`` is scaled directly.

    Parameters
    ----------
    x, cov
        State and covariance, updated in place.
    H : (m, n) array_like
    z : (m,) array_like
    R : (m, m) or (m,) array_like
        Noise covariance, or its diagonal.
    rob : RobustScheme or sequence of RobustScheme
        One scheme for all components, or one per component.
    reacquire : Reacquisition, optional
        Widening rule of a re-acquisition (:func:`scalar_update`), the same for every component.

    Returns
    -------
    list of UpdateResult, one per component (innovations are in the decorrelated units).
    """
    H = np.atleast_2d(np.asarray(H, dtype=float))
    z = np.atleast_1d(np.asarray(z, dtype=float))
    R = np.asarray(R, dtype=float)
    m = H.shape[0]
    if R.ndim == 1 or (R.ndim == 2 and np.count_nonzero(R - np.diag(np.diag(R))) == 0):
        sd = np.sqrt(R if R.ndim == 1 else np.diag(R))
        Hd, zd = H / sd[:, None], z / sd
    else:
        L = np.linalg.cholesky(R)
        Hd = solve_triangular(L, H, lower=True)
        zd = solve_triangular(L, z, lower=True)
    robs = [rob] * m if isinstance(rob, RobustScheme) else list(rob)
    if len(robs) != m:
        raise ValueError(f'{len(robs)} robust schemes for {m} components')
    return [scalar_update(x, cov, Hd[j], zd[j], 1.0, robs[j], reacquire) for j in range(m)]
