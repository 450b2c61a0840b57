"""Robust sequential scalar Kalman update (DESIGN.md 5.3), shared by the primary and secondary levels.

For one scalar component ``z = h x + e``, ``var e = r``:

* innovation ``v = z - h x``, predicted spread ``alpha^2 = h P h^T + r``, ``beta = v / alpha``;
* influence function ``psi(beta)`` (Huber, Hampel, chi-square gate or none), weight ``w = psi(beta)/beta``;
* ``x += (P h^T / alpha) psi(beta)``, ``P -= w P h^T h P / alpha^2``.

That update is *exactly* a standard Kalman update with the effective noise ``r_eff = alpha^2 / w - h P h^T``
(``w = 0`` skips the update), which is how it is implemented: the covariance can then be carried in
Joseph form or as Bierman U-D factors without any special case, and both stay exact.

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

from bisect import bisect_left, insort
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_triangular

_KINDS = ('huber', 'hampel', 'chi2', 'none')
_MAD_TO_SIGMA = 1.482602218505602     # 1 / Phi^-1(3/4): MAD of N(0,1) -> sigma


@dataclass
class RobustScheme:
    """Influence function, guard parameters and the guard state of one measurement stream.

    Parameters
    ----------
    kind : {'huber', 'hampel', 'chi2', 'none'}
        Influence function. ``huber``: linear up to ``c`` then constant; ``hampel``: three-part
        redescending with knots ``hampel``; ``chi2``: accept when ``beta^2 <= chi2_gate`` else reject;
        ``none``: plain Kalman update.
    c : float
        Huber constant (1.345 gives 95 % efficiency under Gaussian noise).
    hampel : tuple of 3 floats
        Hampel knots (a, b, c), ``0 < a <= b < c``.
    chi2_gate : float
        Gate on ``beta^2``; also the outlier threshold (``|beta| > sqrt(chi2_gate)``) counted for
        re-acquisition by every kind.
    max_rejections : int
        Consecutive outliers after which ``P`` is inflated and the filter re-acquires (0 disables).
    inflate_factor : float
        Factor applied to ``P`` on re-acquisition.
    mad_window : int
        Length of the running-MAD scale guard on ``beta`` (0 disables); the guard acts once the buffer
        holds ``mad_window`` values.
    mad_trigger : float
        The guard scales ``alpha`` only when the MAD sigma of ``beta`` exceeds this (a consistent
        filter is then left untouched: the MAD of a short window scatters by ~20 % around 1).
    same_sign_run : bool
        Count only consecutive outliers of one sign towards ``max_rejections`` (an outlier of the
        other sign starts a new run): a true jump is a persistent offset.
    """

    kind: str = 'huber'
    c: float = 1.345
    hampel: tuple = (2.0, 4.0, 8.0)
    chi2_gate: float = 9.0
    max_rejections: int = 5
    inflate_factor: float = 100.0
    mad_window: int = 0
    mad_trigger: float = 1.5
    same_sign_run: bool = False
    consecutive_outliers: int = field(default=0, init=False)
    run_sign: float = field(default=0.0, init=False)      # sign of the current run of outliers
    n_outliers: int = field(default=0, init=False)
    n_reacquisitions: int = field(default=0, init=False)
    n_updates: int = field(default=0, init=False)

    def __post_init__(self):
        if self.kind not in _KINDS:
            raise ValueError(f'robust kind {self.kind!r} is not one of {_KINDS}')
        a, b, c = (float(v) for v in self.hampel)
        if not (0.0 < a <= b < c):
            raise ValueError(f'hampel knots must satisfy 0 < a <= b < c, got {self.hampel}')
        if self.c <= 0 or self.chi2_gate <= 0 or self.inflate_factor < 1.0:
            raise ValueError('c and chi2_gate must be > 0 and inflate_factor >= 1')
        self.hampel = (a, b, c)
        self._gate_sigma = float(np.sqrt(self.chi2_gate))
        self._abs_beta = deque(maxlen=max(int(self.mad_window), 1))
        self._sorted = []                # the same values in ascending order (for the median)

    def reset(self) -> None:
        """Forget the guard state (after a filter reset)."""
        self.consecutive_outliers = 0
        self.run_sign = 0.0
        self.clear_abs_beta()

    def push_abs_beta(self, value: float) -> None:
        """Add ``|beta|`` of one update to the MAD window (the oldest value drops out)."""
        buf = self._abs_beta
        if len(buf) == buf.maxlen:
            srt = self._sorted
            del srt[bisect_left(srt, buf[0])]
        buf.append(value)
        insort(self._sorted, value)

    def clear_abs_beta(self) -> None:
        self._abs_beta.clear()
        self._sorted.clear()

    # -- influence function -------------------------------------------------------------------
    def psi(self, beta: float) -> float:
        """Influence function ``psi(beta)`` of the scheme (odd in ``beta``)."""
        ab = abs(beta)
        kind = self.kind
        if kind == 'none':
            return beta
        if kind == 'huber':
            return beta if ab <= self.c else self.c * np.sign(beta)
        if kind == 'chi2':
            return beta if ab <= self._gate_sigma else 0.0
        a, b, c = self.hampel
        if ab <= a:
            return beta
        if ab <= b:
            return a * np.sign(beta)
        if ab <= c:
            return a * np.sign(beta) * (c - ab) / (c - b)
        return 0.0

    def weight(self, beta: float) -> float:
        """``w = psi(beta)/beta`` in [0, 1] (1 at ``beta = 0``)."""
        if beta == 0.0:
            return 1.0
        return float(self.psi(beta) / beta)

    def scale(self) -> float:
        """Current MAD scale factor (>= 1) applied to ``alpha``."""
        if self.mad_window <= 0 or len(self._abs_beta) < self.mad_window:
            return 1.0
        srt = self._sorted                              # kept sorted on insertion: no sort per update
        k = len(srt) // 2
        med = srt[k] if len(srt) % 2 else 0.5 * (srt[k - 1] + srt[k])
        s = _MAD_TO_SIGMA * med
        return s if s > self.mad_trigger else 1.0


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


#: the rule of the earlier versions (and the default): all of ``P`` scaled
SCALE_ALL = Reacquisition()


def _state_mask(n: int, states) -> np.ndarray:
    m = np.zeros(n, bool)
    if states is None:
        m[:] = True
    else:
        m[states] = True
    return m


def widen(cov: 'Covariance', h: np.ndarray, v: float, r: float, rule: Reacquisition,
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
        """The covariance matrix (a fresh array for the U-D form)."""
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
    outlier = abs(beta) > rob._gate_sigma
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
