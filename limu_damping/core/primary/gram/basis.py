"""Gram polynomials, FIR weights and the exact moment weights of the sliding fit (docs/algorithms.md,
Gram smoothing).

Basis: on a window of ``N`` equally spaced samples ``i = 0..N-1`` with ``t = i - (N-1)/2``,
``P_0 = 1, P_1 = t, P_{k+1} = t P_k - beta_k P_{k-1}``, ``beta_k = k^2 (N^2 - k^2) / (4 (4k^2 - 1))``,
norms ``h_0 = N, h_k = beta_k h_{k-1}``, orthonormal ``p_k = P_k / sqrt(h_k)``. The least-squares fit of
degree ``m`` evaluated at ``s`` is the FIR ``y_hat(s) = sum_i w_i y_i`` with
``w_i = sum_{k<=m} p_k(s) p_k(i)``;
``s = N-1`` is the window-end (smoothed) value, ``s = N`` the one-step prediction.

Sliding form. The binomial moments ``S_r = sum_i C(i, r) y_i`` obey the exact recurrence
``S_0 += y_new - y_old``, ``S_r(n+1) = S_r(n) + C(N, r) y_new - S_{r-1}(n+1)`` (r >= 1). Each fitted value
is a fixed rational combination ``sum_r G_r S_r`` of the moments: :class:`MomentWeights` holds the
``G_r``, computed in exact rational arithmetic and rounded once, and :func:`combine` evaluates the sum
left to right (the order every form of the smoother uses, so that they agree bit for bit).
"""
from __future__ import annotations

from fractions import Fraction
from functools import lru_cache
from math import comb

import numpy as np

__all__ = ['gram_beta', 'gram_basis', 'fir_weights', 'noise_gain', 'MomentWeights', 'combine']

def gram_beta(N: int, k: int) -> float:
    """Recurrence coefficient ``beta_k = k^2 (N^2 - k^2) / (4 (4 k^2 - 1))``."""
    return k * k * (N * N - k * k) / (4.0 * (4.0 * k * k - 1.0))


def gram_basis(N: int, m: int, s=None) -> np.ndarray:
    """Orthonormal Gram polynomials ``p_k(s)``, ``k = 0..m``, shape ``(m+1, len(s))``.

    Parameters
    ----------
    N : int
        Window length (``N > m``).
    m : int
        Highest degree.
    s : array_like, optional
        Sample positions (window index, may lie outside ``0..N-1``); default ``0..N``, i.e. the window
        plus the one-step prediction point.
    """
    if not (0 <= m < N):
        raise ValueError(f'need 0 <= m < N, got m={m}, N={N}')
    s = np.arange(N + 1, dtype=float) if s is None else np.atleast_1d(np.asarray(s, dtype=float))
    t = s - (N - 1) / 2.0
    P = np.empty((m + 1, t.size))
    P[0] = 1.0
    h = [float(N)]
    if m >= 1:
        P[1] = t
    for k in range(1, m + 1):
        bk = gram_beta(N, k)
        h.append(h[-1] * bk)
        if k < m:
            P[k + 1] = t * P[k] - bk * P[k - 1]
    return P / np.sqrt(np.array(h))[:, None]


def fir_weights(N: int, m: int, s: float) -> np.ndarray:
    """FIR weights ``w_i`` (oldest sample first) of the degree-``m`` fit evaluated at ``s``.

    ``s = N-1``: window end (equals ``scipy.signal.savgol_coeffs(N, m, pos=N-1, use='dot')``);
    ``s = N``: one-step prediction.
    """
    p = gram_basis(N, m, np.arange(N))
    ps = gram_basis(N, m, [s])[:, 0]
    return ps @ p


def noise_gain(N: int, m: int, s: float) -> float:
    """White-noise variance gain ``sum_i w_i^2 = sum_k p_k(s)^2`` of the fit at ``s``.

    About ``(m+1)^2/N`` at the window end.
    """
    return float(np.sum(gram_basis(N, m, [s])[:, 0] ** 2))


@lru_cache(maxsize=256)       # the three axes' smoothers (and every new processor) share them
def exact_moment_weights(N: int, m: int, s: int) -> tuple[Fraction, ...]:
    """Rationals ``G_r`` with ``y_hat(s) = sum_{r<=m} G_r S_r`` for binomial moments ``S_r``
    (a tuple: cached, immutable)."""
    t0 = Fraction(-(N - 1), 2)
    # unnormalised P_k at i = 0..m (for the Newton series) and at s, exactly
    pts = list(range(m + 1)) + [s]
    P = [[Fraction(1)] * len(pts)]
    h = [Fraction(N)]
    if m >= 1:
        P.append([t0 + i for i in pts])
    for k in range(1, m + 1):
        bk = Fraction(k * k * (N * N - k * k), 4 * (4 * k * k - 1))
        h.append(h[-1] * bk)
        if k < m:
            P.append([(t0 + i) * P[k][j] - bk * P[k - 1][j] for j, i in enumerate(pts)])
    G = [Fraction(0)] * (m + 1)
    for k in range(m + 1):
        # Newton forward differences at 0: P_k(i) = sum_r D_r C(i, r)  =>  q_k = sum_r D_r S_r
        vals = P[k][:m + 1]
        for r in range(m + 1):
            G[r] += P[k][-1] * vals[0] / h[k]
            vals = [vals[j + 1] - vals[j] for j in range(len(vals) - 1)]
            if not vals:
                break
    return tuple(G)


class MomentWeights:
    """Float moment weights for degrees 0..M at the window end and the prediction point.

    ``end[m]`` and ``pred[m]`` are tuples of ``m+1`` floats; ``binom_N[r] = C(N, r)`` and
    ``binom_N1[r] = C(N, r+1) = sum_i C(i, r)`` (the moment of a constant).
    """

    def __init__(self, N: int, M: int):
        self.N, self.M = N, M
        self.end = [tuple(float(g) for g in exact_moment_weights(N, m, N - 1)) for m in range(M + 1)]
        self.pred = [tuple(float(g) for g in exact_moment_weights(N, m, N)) for m in range(M + 1)]
        self.binom_N = [comb(N, r) for r in range(M + 1)]
        self.binom_N1 = [comb(N, r + 1) for r in range(M + 1)]
        self.gain_end = [noise_gain(N, m, N - 1) for m in range(M + 1)]
        self.gain_pred = [noise_gain(N, m, N) for m in range(M + 1)]


def combine(G, Sf):
    """``sum_r G_r Sf_r`` accumulated left to right (scalars or arrays: the same float operations)."""
    acc = G[0] * Sf[0]
    for r in range(1, len(G)):
        acc = acc + G[r] * Sf[r]
    return acc
