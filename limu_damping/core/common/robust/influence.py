"""Influence functions of the robust sequential update and the guard state of one measurement stream
(docs/algorithms.md, Robust sequential update).

An update standardises its innovation, ``beta = v / alpha``, and weights it by ``w = psi(beta) / beta``.
``psi`` is a plug-in: an :class:`InfluenceFunction` implements :meth:`~InfluenceFunction.psi` (and
:meth:`~InfluenceFunction.weight` where a closed form is cheaper) and is registered under a name with
:func:`register_influence`; :class:`RobustScheme` then builds it from its ``kind``. The built-in
functions are ``huber``, ``hampel``, ``chi2`` (a gate) and ``none`` (the plain Kalman update).

:class:`RobustScheme` also carries the two guards that keep a robust filter from locking itself out:
a running MAD of ``|beta|`` (an over-confident ``P`` widens ``alpha``) and the count of consecutive
outliers that triggers a re-acquisition (:mod:`limu_damping.core.common.robust.update`). The guard
state belongs to one measurement stream: use one scheme per independent stream.
"""
from __future__ import annotations

from bisect import bisect_left, insort
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

__all__ = ['InfluenceFunction', 'Huber', 'Hampel', 'Chi2Gate', 'Gaussian', 'RobustScheme',
           'register_influence', 'influence_kinds']

_MAD_TO_SIGMA = 1.482602218505602     # 1 / Phi^-1(3/4): MAD of N(0,1) -> sigma


class InfluenceFunction:
    """``psi(beta)`` of a robust update; subclasses implement :meth:`psi` (odd in ``beta``)."""

    def psi(self, beta: float) -> float:
        raise NotImplementedError

    def weight(self, beta: float) -> float:
        """``w = psi(beta) / beta`` in [0, 1] (1 at ``beta = 0``)."""
        if beta == 0.0:
            return 1.0
        return float(self.psi(beta) / beta)


class Gaussian(InfluenceFunction):
    """``psi(beta) = beta``: the plain Kalman update."""

    def psi(self, beta: float) -> float:
        return beta


@dataclass(frozen=True)
class Huber(InfluenceFunction):
    """Linear up to ``c``, constant beyond (1.345 gives 95 % efficiency under Gaussian noise)."""

    c: float

    def psi(self, beta: float) -> float:
        return beta if abs(beta) <= self.c else self.c * np.sign(beta)


@dataclass(frozen=True)
class Hampel(InfluenceFunction):
    """Three-part redescending ``psi`` with knots ``0 < a <= b < c``: zero weight beyond ``c``."""

    a: float
    b: float
    c: float

    def psi(self, beta: float) -> float:
        ab = abs(beta)
        a, b, c = self.a, self.b, self.c
        if ab <= a:
            return beta
        if ab <= b:
            return a * np.sign(beta)
        if ab <= c:
            return a * np.sign(beta) * (c - ab) / (c - b)
        return 0.0


@dataclass(frozen=True)
class Chi2Gate(InfluenceFunction):
    """Accept when ``|beta| <= gate_sigma`` (``beta^2 <= chi2_gate``), reject otherwise."""

    gate_sigma: float

    def psi(self, beta: float) -> float:
        return beta if abs(beta) <= self.gate_sigma else 0.0


#: kind -> factory building the influence function from the scheme's parameters
_INFLUENCE: dict[str, Callable[['RobustScheme'], InfluenceFunction]] = {
    'huber': lambda s: Huber(s.c),
    'hampel': lambda s: Hampel(*s.hampel),
    'chi2': lambda s: Chi2Gate(s._gate_sigma),
    'none': lambda s: Gaussian(),
}


def register_influence(kind: str, factory: Callable[['RobustScheme'], InfluenceFunction]) -> None:
    """Make ``RobustScheme(kind)`` use ``factory(scheme)`` (a new loss; the scheme gives its
    parameters, e.g. ``c``). A built-in kind cannot be replaced."""
    if kind in ('huber', 'hampel', 'chi2', 'none'):
        raise ValueError(f'influence kind {kind!r} is built in')
    _INFLUENCE[kind] = factory


def influence_kinds() -> tuple[str, ...]:
    """The registered influence kinds."""
    return tuple(_INFLUENCE)


@dataclass
class RobustScheme:
    """Influence function, guard parameters and the guard state of one measurement stream.

    Parameters
    ----------
    kind : str
        A registered influence function (:func:`influence_kinds`). ``huber``: linear up to ``c`` then
        constant; ``hampel``: three-part redescending with knots ``hampel``; ``chi2``: accept when
        ``beta^2 <= chi2_gate`` else reject; ``none``: plain Kalman update.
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
        if self.kind not in _INFLUENCE:
            raise ValueError(f'robust kind {self.kind!r} is not one of {influence_kinds()}')
        a, b, c = (float(v) for v in self.hampel)
        if not (0.0 < a <= b < c):
            raise ValueError(f'hampel knots must satisfy 0 < a <= b < c, got {self.hampel}')
        if self.c <= 0 or self.chi2_gate <= 0 or self.inflate_factor < 1.0:
            raise ValueError('c and chi2_gate must be > 0 and inflate_factor >= 1')
        self.hampel = (a, b, c)
        self._gate_sigma = float(np.sqrt(self.chi2_gate))
        self.influence = _INFLUENCE[self.kind](self)
        self._abs_beta = deque(maxlen=max(int(self.mad_window), 1))
        self._sorted = []                # the same values in ascending order (for the median)

    @property
    def gate_sigma(self) -> float:
        """Outlier threshold on ``|beta|`` (``sqrt(chi2_gate)``)."""
        return self._gate_sigma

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

    def psi(self, beta: float) -> float:
        """Influence function ``psi(beta)`` of the scheme (odd in ``beta``)."""
        return self.influence.psi(beta)

    def weight(self, beta: float) -> float:
        """``w = psi(beta)/beta`` in [0, 1] (1 at ``beta = 0``)."""
        return self.influence.weight(beta)

    def scale(self) -> float:
        """Current MAD scale factor (>= 1) applied to ``alpha``."""
        if self.mad_window <= 0 or len(self._abs_beta) < self.mad_window:
            return 1.0
        srt = self._sorted                              # kept sorted on insertion: no sort per update
        k = len(srt) // 2
        med = srt[k] if len(srt) % 2 else 0.5 * (srt[k - 1] + srt[k])
        s = _MAD_TO_SIGMA * med
        return s if s > self.mad_trigger else 1.0
