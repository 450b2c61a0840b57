"""State covariance of a Kalman filter as a full matrix (Joseph form) or as Bierman U-D factors
(docs/algorithms.md, Robust sequential update).

Both forms offer the same operations -- the time update ``P <- Phi P Phi^T + Q``, the scalar measurement
update with a given noise, and the widenings a re-acquisition needs -- so the update code
(:mod:`limu_damping.core.common.robust.update`) never special-cases the form. The U-D form carries
``P = U diag(d) U^T`` with ``U`` unit upper triangular: Bierman's scalar update and Thornton's modified
weighted Gram-Schmidt predict keep it positive semi-definite where the plain update loses it.
"""
from __future__ import annotations

import numpy as np

__all__ = ['Covariance', 'ud_factor']


def ud_factor(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Factor a symmetric positive semi-definite ``P = U diag(d) U^T``, ``U`` unit upper triangular.

    Zero pivots (singular ``P``) give ``d_j = 0`` and a zero column above the diagonal.
    """
    P = np.array(P, dtype=float, copy=True)
    n = P.shape[0]
    U = np.eye(n)
    d = np.zeros(n)
    for j in range(n - 1, -1, -1):
        d[j] = P[j, j]
        if d[j] > 0.0:
            col = P[:j, j] / d[j]
            U[:j, j] = col
            # remove the rank-one contribution of column j from the leading block
            P[:j, :j] -= d[j] * np.outer(col, col)
        else:
            d[j] = 0.0
    return U, d


class Covariance:
    """State covariance carried as a full matrix (Joseph form) or as Bierman U-D factors.

    Parameters
    ----------
    P : (n, n) array_like
        Initial covariance (symmetric positive semi-definite).
    form : {'joseph', 'ud'}
        ``joseph``: full ``P`` with the Joseph-form update and symmetrisation; ``ud``: ``P = U D U^T``
        with Bierman's scalar update and the Thornton modified weighted Gram-Schmidt (MWGS) predict.
    """

    def __init__(self, P, form: str = 'joseph'):
        if form not in ('joseph', 'ud'):
            raise ValueError(f"covariance form {form!r} is not 'joseph' or 'ud'")
        self.form = form
        self.P = P

    @property
    def n(self) -> int:
        """State dimension."""
        return self._n

    @property
    def P(self) -> np.ndarray:
        """The covariance matrix: for the Joseph form the form's own array (an in-place edit changes
        the state; assign to ``P`` to have it checked and symmetrised), a fresh array for the U-D form."""
        if self.form == 'joseph':
            return self._P
        return (self._U * self._d) @ self._U.T

    @P.setter
    def P(self, value) -> None:
        P = np.array(value, dtype=float, copy=True)
        if P.ndim != 2 or P.shape[0] != P.shape[1] or not np.all(np.isfinite(P)):
            raise ValueError('P must be a finite square matrix')
        self._n = P.shape[0]
        self._eye = np.eye(self._n)
        P = 0.5 * (P + P.T)
        if self.form == 'joseph':
            self._P = P
        else:
            self._U, self._d = ud_factor(P)

    @property
    def diag(self) -> np.ndarray:
        """Diagonal of ``P`` (variances) without forming the full matrix."""
        if self.form == 'joseph':
            return np.diag(self._P).copy()
        return (self._U ** 2) @ self._d

    def copy(self) -> 'Covariance':
        """Independent copy in the same form."""
        new = Covariance.__new__(Covariance)
        new.form, new._n, new._eye = self.form, self._n, self._eye
        if self.form == 'joseph':
            new._P = self._P.copy()
        else:
            new._U, new._d = self._U.copy(), self._d.copy()
        return new

    def inflate(self, factor: float) -> None:
        """``P <- factor * P`` (re-acquisition)."""
        if self.form == 'joseph':
            self._P *= factor
        else:
            self._d *= factor

    def scale_states(self, mask, factor: float) -> None:
        """``P <- S P S`` with ``S = diag(sqrt(factor)`` where ``mask``, 1 elsewhere): the variances
        of the masked states grow by ``factor``, their correlations with each other and with the rest
        are kept. Exact in U-D form (``S U S^-1`` is still unit upper triangular)."""
        sc = np.where(np.asarray(mask, bool), np.sqrt(float(factor)), 1.0)
        if self.form == 'joseph':
            self._P = sc[:, None] * self._P * sc[None, :]
        else:
            self._U = sc[:, None] * self._U / sc[None, :]
            self._d = self._d * sc * sc

    def add_outer(self, u, var: float) -> None:
        """``P <- P + var u u^T`` (a jump of variance ``var`` along ``u``; ``var >= 0``)."""
        u = np.asarray(u, dtype=float)
        if self.form == 'joseph':
            P = self._P + float(var) * np.outer(u, u)
            self._P = 0.5 * (P + P.T)
        else:
            # rare (a re-acquisition): refactor rather than an Agee-Turner rank-one update
            self.P = self.P + float(var) * np.outer(u, u)

    def Ph(self, h: np.ndarray) -> np.ndarray:
        """``P h^T`` for a row ``h``."""
        if self.form == 'joseph':
            if self._n == 2:
                P = self._P.tolist()
                h0, h1 = float(h[0]), float(h[1])
                return np.array([P[0][0] * h0 + P[0][1] * h1, P[1][0] * h0 + P[1][1] * h1])
            return self._P @ h
        return self._U @ (self._d * (self._U.T @ h))

    # -- time update ---------------------------------------------------------------------------
    def predict(self, Phi, Q) -> None:
        """``P <- Phi P Phi^T + Q``.

        For the U-D form ``Q`` is factored as ``G diag(q) G^T`` (cheaply when diagonal) and the new
        factors come from the MWGS orthogonalisation of ``[Phi U, G]`` (Thornton 1976), which never
        forms ``P``.
        """
        Phi = np.asarray(Phi, dtype=float)
        Q = np.asarray(Q, dtype=float)
        if self.form == 'joseph':
            if self._n == 2:
                (f00, f01), (f10, f11) = Phi.tolist()
                (p00, p01), (p10, p11) = self._P.tolist()
                (q00, q01), (q10, q11) = Q.tolist()
                b00, b01 = f00 * p00 + f01 * p10, f00 * p01 + f01 * p11
                b10, b11 = f10 * p00 + f11 * p10, f10 * p01 + f11 * p11
                n00 = b00 * f00 + b01 * f01 + q00
                n11 = b10 * f10 + b11 * f11 + q11
                off = 0.5 * ((b00 * f10 + b01 * f11 + q01) + (b10 * f00 + b11 * f01 + q10))
                self._P = np.array([[n00, off], [off, n11]])
                return
            P = Phi @ self._P @ Phi.T + Q
            self._P = 0.5 * (P + P.T)
            return
        n = self._n
        if np.count_nonzero(Q - np.diag(np.diag(Q))) == 0:
            G, q = np.eye(n), np.diag(Q).copy()
        else:
            G, q = ud_factor(Q)
        W = np.hstack((Phi @ self._U, G))
        Dw = np.concatenate((self._d, q))
        U = np.eye(n)
        d = np.zeros(n)
        for j in range(n - 1, -1, -1):
            wj = W[j]
            c = wj * Dw
            dj = float(wj @ c)
            d[j] = dj
            if j and dj > 0.0:
                col = W[:j] @ (c / dj)
                U[:j, j] = col
                W[:j] -= np.outer(col, wj)
        self._U, self._d = U, d

    # -- measurement update --------------------------------------------------------------------
    def kalman_update(self, h: np.ndarray, r_eff: float) -> np.ndarray:
        """Scalar Kalman covariance update with noise ``r_eff``; returns the gain ``K`` (n,)."""
        if self.form == 'joseph':
            if self._n == 2:
                return self._joseph2(h, r_eff)
            P = self._P
            Ph = P @ h
            s = float(h @ Ph) + r_eff
            K = Ph / s
            A = self._eye - K[:, None] * h[None, :]
            P = A @ P @ A.T + (r_eff * K)[:, None] * K[None, :]
            self._P = 0.5 * (P + P.T)
            return K
        return self._bierman(h, r_eff)

    def _joseph2(self, h: np.ndarray, r: float) -> np.ndarray:
        """Joseph update for two states in Python floats (the drift filters: numpy call overhead
        dominates at this size); the same formula as the general path."""
        (p00, p01), (p10, p11) = self._P.tolist()
        h0, h1 = float(h[0]), float(h[1])
        ph0 = p00 * h0 + p01 * h1
        ph1 = p10 * h0 + p11 * h1
        s = h0 * ph0 + h1 * ph1 + r
        k0, k1 = ph0 / s, ph1 / s
        # A = I - K h ; P' = A P A^T + r K K^T
        a00, a01, a10, a11 = 1.0 - k0 * h0, -k0 * h1, -k1 * h0, 1.0 - k1 * h1
        b00 = a00 * p00 + a01 * p10
        b01 = a00 * p01 + a01 * p11
        b10 = a10 * p00 + a11 * p10
        b11 = a10 * p01 + a11 * p11
        q00 = b00 * a00 + b01 * a01 + r * k0 * k0
        q01 = b00 * a10 + b01 * a11 + r * k0 * k1
        q10 = b10 * a00 + b11 * a01 + r * k1 * k0
        q11 = b10 * a10 + b11 * a11 + r * k1 * k1
        off = 0.5 * (q01 + q10)
        self._P = np.array([[q00, off], [off, q11]])
        return np.array([k0, k1])

    def _bierman(self, h: np.ndarray, r: float) -> np.ndarray:
        """Bierman's U-D scalar measurement update (Bierman 1977, alg. V.3.1)."""
        U, d = self._U, self._d
        f = U.T @ h
        g = d * f
        n = self._n
        K = np.zeros(n)
        alpha = r + g[0] * f[0]
        if alpha <= 0.0:
            # r = 0 and no prior uncertainty on the first factor: nothing to update
            return K
        d[0] *= r / alpha
        K[0] = g[0]
        for j in range(1, n):
            gj, fj = g[j], f[j]
            if gj == 0.0 and fj == 0.0:
                continue
            beta = alpha
            alpha = beta + gj * fj
            lam = -fj / beta
            d[j] *= beta / alpha
            col = U[:j, j].copy()
            U[:j, j] = col + lam * K[:j]
            K[:j] += gj * col
            K[j] = gj
        return K / alpha
