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
``adaptive``   Lambda_j adapted on line per state by the corrected eqs 8-11 (scalar, diagonal Lambda,
               regressor X = x_{i-1/i-1, j}, noise P = the **posterior** P_jj, our choice)::

                   S-   = S + M_j
                   S+   = S- - S- X (X S- X + P_jj)^-1 X S- = S- P_jj / (X^2 S- + P_jj)
                   Lam+ = Lam + S+ X / P_jj (x_{i/i, j} - X Lam)

               safeguards: epochs without a measurement or flagged by the robust update are skipped,
               states with ``|X| < 2 sqrt(P_jj)`` are skipped (no information), Lambda clamped into
               ``[lambda_min, lambda_max]`` and ``[0, Phi_jj]``, ``S`` kept in ``[s_min, s_max]``,
               optional mean reversion ``Lam += rho (lambda_0 - Lam)`` per adapted epoch.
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
        Adaptive: initial S and its process noise M per epoch.
    s_min, s_max : float
        Adaptive: bounds that keep S positive and finite.
    mean_reversion : float
        Adaptive: rho in [0, 1] (0 = none).
    n_states : {15, 21}
        Model states fed back (extra GPS error states beyond them are never fed back).
    """

    def __init__(self, mode: str = 'full', lambdas=0.5, t_ref_s: float = 1.0,
                 lambda_min: float = 0.0, lambda_max: float = 1.0, s0: float = 0.1,
                 m_process: float = 1e-3, s_min: float = 1e-8, s_max: float = 10.0,
                 mean_reversion: float = 0.0, n_states: int = N_STATES):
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
        self.n_adapted = np.zeros(n, np.int64)
        self._x_prev = np.zeros(n)
        self._p_prev = np.zeros(n)

    def lambda_matrix(self, Phi: np.ndarray, T: float) -> np.ndarray:
        """Lambda used over an epoch of length ``T`` with transition ``Phi``."""
        if self.mode == 'open_loop':
            return Phi.copy()
        if self.mode == 'full':
            return np.zeros_like(Phi)
        phi_d = np.diag(Phi)
        lam = self.lam if self.mode == 'adaptive' else self.lam ** (T / self.t_ref_s)
        return np.diag(np.clip(lam, 0.0, np.maximum(phi_d, 0.0)))

    def propagate(self, x: np.ndarray, Phi: np.ndarray, T: float, P_diag=None):
        """One epoch of eqs 3-4.

        Parameters
        ----------
        x : ndarray (n,)
            ``x_{i-1/i-1}`` (``n >= n_states``: extra GPS error states are not fed back).
        Phi : ndarray (n, n)
            Transition over the epoch.
        T : float
            Epoch length, s.
        P_diag : ndarray (n,), optional
            Posterior variances at ``i-1`` (kept for the adaptive regression).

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
        if n > m:
            # extra states (GPS error) are not navigation errors: never fed back (open loop)
            lam = Phi.copy()
            lam[:m, :m] = self.lambda_matrix(Phi[:m, :m], T)
            lam[:m, m:] = 0.0
            lam[m:, :m] = 0.0
            self._x_prev = x[:m].copy()
            self._p_prev = np.zeros(m) if P_diag is None else np.asarray(P_diag, float)[:m].copy()
            self._phi_d = np.diag(Phi)[:m].copy()
            return lam @ x, (Phi - lam) @ x
        lam = self.lambda_matrix(Phi, T)
        self._x_prev = x.copy()
        self._p_prev = np.zeros(m) if P_diag is None else np.asarray(P_diag, float).copy()
        self._phi_d = np.diag(Phi).copy()
        return lam @ x, (Phi - lam) @ x

    def adapt(self, x_post: np.ndarray, P_post_diag: np.ndarray, flagged: bool) -> None:
        """Eqs 8-11 after a measurement update at epoch ``i`` (adaptive mode only).

        Parameters
        ----------
        x_post : ndarray (n,)
            ``x_{i/i}``.
        P_post_diag : ndarray (n,)
            Posterior variances ``P_{i/i, jj}``.
        flagged : bool
            The robust update down-weighted or rejected something this epoch: skip.
        """
        if self.mode != 'adaptive' or flagged:
            return
        X = self._x_prev
        x_post = np.asarray(x_post, float)[:self.n]
        p = np.maximum(np.asarray(P_post_diag, float)[:self.n], 1e-300)
        use = np.abs(X) >= 2.0 * np.sqrt(np.maximum(self._p_prev, 0.0))
        use &= np.abs(X) > 0.0
        if not use.any():
            return
        s_pred = np.minimum(self.S + self.m_process, self.s_max)
        s_post = s_pred * p / (X * X * s_pred + p)
        lam_new = self.lam + s_post * X / p * (x_post - X * self.lam)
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
