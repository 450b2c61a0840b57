"""Closed-loop damping of SINS errors: open loop, full reset, partial and adaptive Lambda (paper eqs 3-11).

At each filter epoch ``i`` (docs/algorithms.md, Damping; paper eqs 3-4)::

    Y_{i/i-1} = F(Y_{i-1/i-1}) - (Phi_i - Lambda) x_{i-1/i-1}       (correction u applied to the SINS)
    x_{i/i-1} = Lambda x_{i-1/i-1}

so the SINS is propagated uncorrected over the epoch and then corrected by ``u = (Phi - Lambda) x``;
``Lambda = Phi`` is the open loop (``u = 0``, estimates accumulated and applied only to the output),
``Lambda = 0`` the full reset (``K_x = 1``). In the linear matched model ``Lambda`` does not change
the estimation error (``e_{i/i-1} = Phi e_{i-1/i-1}`` whatever ``Lambda``), hence the same corrected
solution ``Y - x`` in every mode; it matters through nonlinearity and model mismatch.

Modes
-----
``open_loop``  Lambda = Phi.
``full``       Lambda = 0.
``partial``    Lambda = diag(lambda_j) per state group (position, velocity, attitude, accelerometer
               bias, gyro bias; with 21 states also accelerometer and gyro scale factor, which
               take the bias groups' values unless given), given for an epoch of ``t_ref_s``; an
               epoch of length T uses ``lambda_j^(T / t_ref_s)`` so that the damping per second
               does not depend on the GPS rate; clamped into ``[0, Phi_jj]``.
``adaptive``   Lambda_j estimated on line per state (diagonal Lambda) by the Bellman-Sridhar
               recursion of eqs 8-11, which minimises criterion (6) ``0.5 sum eta^T W^-1 eta``
               over the residuals (7) ``eta_i = x_{i/i} - X_i Lambda`` of the regression of the
               posterior estimate on the previous one (docs/algorithms.md, Adaptive Λ: the printed
               sign of eta, the X missing in eq 10 and Lambda_{i-1} for Lambda_{i/i-1} in eq 11
               corrected)::

                   (8)  Lam- = Lam                          (Lambda a random walk between epochs)
                   (9)  S-   = S + M                        every epoch, in propagate()
                   (10) S+   = S- - S- X (X S- X + W)^-1 X S- = S- W / (X^2 S- + W)
                   (11) Lam+ = Lam- + S+ X W^-1 (x_{i/i} - X Lam-)

               Choices where the paper is silent or corrected (docs/algorithms.md, Adaptive Λ):

               * regressor ``X = x_{i-1/i-1, j}`` (eq 7's diag of the previous estimate);
               * weight ``W = cov(eta_j) = P_{i/i-1, jj} - P_{i/i, jj}``, the variance of the
                 update increment of the epoch (for the filter's gain, ``K S K^T = P- - P+``), in
                 place of eqs 6, 10, 11's posterior ``P_{i/i}``: with ``Lambda`` used in eq 4,
                 ``eta`` *is* that increment, and the posterior, far larger once the filter has
                 converged, freezes the recursion;
               * skip rule, per state and epoch, on quantities of one kind: the state is not
                 adapted when ``|X| < skip_ratio * sqrt(W)`` (the regressor below the noise of the
                 regression: less than ``skip_ratio^2`` of information ``X^2 / W``) or when the
                 measurements carried no information about it (``W <= 1e-9 P-``); the whole epoch
                 is skipped when it had no measurement or the robust update down-weighted,
                 rejected or re-acquired anything (eta is then not the Gaussian increment);
               * ``Lambda_j`` clamped into ``[lambda_min, lambda_max]`` and ``[0, Phi_jj]``; ``S`` kept
                 in ``[s_min, s_max]``; optional mean reversion ``Lam += rho (lambda_0 - Lam)``
                 per adapted epoch.

               On a matched model the increment is orthogonal to ``X``: the recursion has no drift
               and ``Lambda`` stays where it is, up to its own noise ``sqrt(S)`` (it is not
               identifiable). It moves only where the posterior estimate is predictable from the
               previous one beyond ``Lambda`` -- a model that is wrong about how the estimate
               evolves once fed back (test_damping shows both on a scalar system). That includes
               every filter that under-reacts (a prior or noise model too small): ``X`` accumulates
               the increments, ``X_i = sum_k Lambda^k eta_{i-1-k}``, which then keep their sign, so
               eq 11 raises ``Lambda`` -- towards less feedback -- whether or not feedback helps the
               navigation; on a linear model the increments do not depend on ``Lambda``, so nothing
               stops it below the clamp (docs/algorithms.md, Adaptive Λ; test_damping).
"""
from __future__ import annotations

import numpy as np

from limu_damping.core.secondary.error_model import N_STATES, N_STATES_SF

__all__ = ['MODES', 'GROUPS', 'GROUPS_SF', 'Damping']

MODES = ('open_loop', 'full', 'partial', 'adaptive')
GROUPS = ('pos', 'vel', 'att', 'accel_bias', 'gyro_bias')
GROUPS_SF = GROUPS + ('accel_scale', 'gyro_scale')


def _per_state(values, n: int = N_STATES) -> np.ndarray:
    """Expand per-group values (a scalar, 5 groups, 7 groups for 21 states, or n per-state values)
    to n per-state values; with 21 states and 5 groups the scale factors take the bias values."""
    v = np.atleast_1d(np.asarray(values, float))
    if v.size == 1:
        return np.full(n, float(v[0]))
    if n == N_STATES_SF and v.size == len(GROUPS):
        v = np.concatenate([v, v[3:5]])
    if v.size == n // 3 and n in (N_STATES, N_STATES_SF):
        return np.repeat(v, 3)
    if v.size == n:
        return v.copy()
    raise ValueError(f'damping coefficients for {n} states need 1, {len(GROUPS)}'
                     + (f', {len(GROUPS_SF)}' if n == N_STATES_SF else '') + f' or {n} values, '
                     f'got {v.size}')


class Damping:
    """Feedback of the error estimates into the SINS.

    Parameters
    ----------
    mode : {'open_loop', 'full', 'partial', 'adaptive'}
    lambdas : float or sequence
        Partial mode: per-group (pos, vel, att, accel_bias, gyro_bias) Lambda for an epoch of
        ``t_ref_s``; adaptive mode: the initial Lambda (and the mean-reversion target).
    t_ref_s : float
        Epoch the partial lambdas are given for.
    lambda_min, lambda_max : float
        Adaptive clamp (within [0, Phi_jj]).
    s0, m_process : float
        Adaptive: initial S (variance of Lambda) and its growth M per epoch (eq 9).
    s_min, s_max : float
        Adaptive: bounds that keep S positive and finite.
    mean_reversion : float
        Adaptive: rho in [0, 1] (0 = none).
    skip_ratio : float
        Adaptive: a state is not adapted in an epoch where ``|X| < skip_ratio sqrt(cov eta)``.
    n_states : {15, 21}
        Model states fed back (extra GPS error states beyond them are never fed back).
    """

    #: cov(eta) at or below this fraction of the prior variance: the epoch's measurements carried no
    #: information about the state (its increment is rounding noise)
    W_REL_FLOOR = 1e-9

    def __init__(self, mode: str = 'full', lambdas=0.5, t_ref_s: float = 1.0,
                 lambda_min: float = 0.0, lambda_max: float = 1.0, s0: float = 0.1,
                 m_process: float = 1e-3, s_min: float = 1e-8, s_max: float = 10.0,
                 mean_reversion: float = 0.0, skip_ratio: float = 1.0, n_states: int = N_STATES):
        if n_states not in (N_STATES, N_STATES_SF):
            raise ValueError(f'n_states must be {N_STATES} or {N_STATES_SF}, got {n_states!r}')
        if mode not in MODES:
            raise ValueError(f"damping mode {mode!r} is not one of {', '.join(MODES)}")
        if not 0.0 <= lambda_min <= lambda_max <= 1.0:
            raise ValueError('need 0 <= lambda_min <= lambda_max <= 1')
        if not t_ref_s > 0.0:
            raise ValueError('t_ref_s must be > 0')
        if not 0.0 <= mean_reversion <= 1.0:
            raise ValueError('mean_reversion must be in [0, 1]')
        if not (skip_ratio >= 0.0 and 0.0 < s_min <= s0 <= s_max and m_process >= 0.0):
            raise ValueError('need skip_ratio >= 0, 0 < s_min <= s0 <= s_max and m_process >= 0')
        self.mode = mode
        self.n = n = int(n_states)
        self.lambda0 = np.clip(_per_state(lambdas, n), 0.0, 1.0)
        self.lam = self.lambda0.copy()
        self.t_ref_s = float(t_ref_s)
        self.lambda_min, self.lambda_max = float(lambda_min), float(lambda_max)
        self.S = np.full(n, float(s0))
        self.m_process = float(m_process)
        self.s_min, self.s_max = float(s_min), float(s_max)
        self.mean_reversion = float(mean_reversion)
        self.skip_ratio = float(skip_ratio)
        self.n_adapted = np.zeros(n, np.int64)
        self.n_skipped = np.zeros(n, np.int64)      # adaptable epochs a state was skipped in
        self.n_epochs_flagged = 0                   # epochs skipped whole (robust update flagged)
        self._x_prev = np.zeros(n)
        self._p_prior = np.zeros(n)
        self._phi_d = np.ones(n)

    def lambda_matrix(self, Phi: np.ndarray, T: float) -> np.ndarray:
        """Lambda used over an epoch of length ``T`` with transition ``Phi``."""
        if self.mode == 'open_loop':
            return Phi.copy()
        if self.mode == 'full':
            return np.zeros_like(Phi)
        phi_d = np.diag(Phi)
        lam = self.lam if self.mode == 'adaptive' else self.lam ** (T / self.t_ref_s)
        return np.diag(np.clip(lam, 0.0, np.maximum(phi_d, 0.0)))

    def propagate(self, x: np.ndarray, Phi: np.ndarray, T: float, P_prior_diag=None):
        """One epoch of eqs 3-4 (and, adaptive, the time update 8-9 of Lambda).

        Parameters
        ----------
        x : ndarray (n,)
            ``x_{i-1/i-1}`` (``n >= n_states``: extra GPS error states are not fed back).
        Phi : ndarray (n, n)
            Transition over the epoch.
        T : float
            Epoch length, s.
        P_prior_diag : ndarray (n,), optional
            Predicted variances ``P_{i/i-1, jj}`` (after the covariance time update): with the
            posterior ones given to :meth:`adapt` they form ``cov eta``.

        Returns
        -------
        x_prior : ndarray (n,)
            ``x_{i/i-1} = Lambda x_{i-1/i-1}``.
        u : ndarray (n,)
            Correction to subtract from the propagated SINS state, ``(Phi - Lambda) x_{i-1/i-1}``.
        """
        n, m = x.size, self.n
        if n < m:
            raise ValueError(f'state has {n} elements, the damping feeds back {m}')
        if self.mode == 'adaptive':
            self.S = np.minimum(self.S + self.m_process, self.s_max)           # eqs 8-9
        self._x_prev = x[:m].copy()
        self._p_prior = np.zeros(m) if P_prior_diag is None else np.asarray(P_prior_diag, float)[:m].copy()
        self._phi_d = np.diag(Phi)[:m].copy()
        if n > m:
            # extra states (GPS error) are not navigation errors: never fed back (open loop)
            lam = Phi.copy()
            lam[:m, :m] = self.lambda_matrix(Phi[:m, :m], T)
            lam[:m, m:] = 0.0
            lam[m:, :m] = 0.0
            return lam @ x, (Phi - lam) @ x
        lam = self.lambda_matrix(Phi, T)
        return lam @ x, (Phi - lam) @ x

    def adapt(self, x_post: np.ndarray, P_post_diag: np.ndarray, flagged: bool) -> None:
        """Eqs 10-11 after the measurement updates of epoch ``i`` (adaptive mode only).

        Parameters
        ----------
        x_post : ndarray (n,)
            ``x_{i/i}``.
        P_post_diag : ndarray (n,)
            Posterior variances ``P_{i/i, jj}``.
        flagged : bool
            The robust update down-weighted, rejected or re-acquired something this epoch: skip.
        """
        if self.mode != 'adaptive':
            return
        if flagged:
            self.n_epochs_flagged += 1
            return
        X = self._x_prev
        x_post = np.asarray(x_post, float)[:self.n]
        p_prior = self._p_prior
        W = p_prior - np.asarray(P_post_diag, float)[:self.n]                 # cov eta
        informative = W > self.W_REL_FLOOR * np.maximum(p_prior, 0.0)
        W = np.where(informative, W, 1.0)
        use = informative & (np.abs(X) >= self.skip_ratio * np.sqrt(W)) & (X != 0.0)
        self.n_skipped += ~use
        if not use.any():
            return
        s_pred = self.S
        s_post = s_pred * W / (X * X * s_pred + W)                             # eq 10
        lam_new = self.lam + s_post * X / W * (x_post - X * self.lam)         # eq 11
        if self.mean_reversion > 0.0:
            lam_new += self.mean_reversion * (self.lambda0 - lam_new)
        hi = np.minimum(self.lambda_max, np.maximum(self._phi_d, 0.0))
        lam_new = np.clip(lam_new, np.minimum(self.lambda_min, hi), hi)
        self.lam = np.where(use, lam_new, self.lam)
        self.S = np.where(use, np.clip(s_post, self.s_min, self.s_max), self.S)
        self.n_adapted += use

    def current_lambda(self) -> np.ndarray:
        """Per-state Lambda for a reference epoch (what diagnostics and the trace show)."""
        if self.mode == 'open_loop':
            return np.ones(self.n)
        if self.mode == 'full':
            return np.zeros(self.n)
        return self.lam.copy()

    def stats(self) -> dict:
        """Adaptive-recursion counters for /diagnostics (per state: adapted / skipped epochs)."""
        return {'adapted_epochs': self.n_adapted.tolist(), 'skipped_epochs': self.n_skipped.tolist(),
                'flagged_epochs': int(self.n_epochs_flagged),
                'lambda_sigma': np.sqrt(self.S).tolist()}
