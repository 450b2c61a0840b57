"""The primary's drift process noise identified from the invariant's innovations: a bank of drift
filters over a bounded grid of Gauss-Markov sigmas, weighted by their innovation likelihood
(multiple-model adaptive estimation, Magill 1965; docs/algorithms.md, Drift noise identification).

What a stationary channel reveals about its drift model is in the innovations of the Earth-rate
invariant: a filter whose drift process noise ``q_b = 2 sigma^2 / tau`` is too small lags the wander of
the drift and its innovations grow and correlate; one whose ``q_b`` is too large follows the angle
noise and predicts innovations larger than it sees. The bank runs, per axis, one
:class:`~limu_damping.core.primary.drift_filter.DriftFilter` per candidate sigma
``sigma_cfg * 10^(k/2)``, ``|k| <= 2 log10(ratio)`` (the configured sigma always among them; default
ratio 10: 0.1x ... 10x in five steps), on the same measurements. Each candidate's log-likelihood over
the three axes,

    l_j = sum_axes -(log alpha + min(beta^2, gate) / 2),    alpha = sqrt(h P- h^T + R),

(the clipped square: an outlier the robust update rejects cannot decide the choice) is accumulated with
a forgetting factor ``1 - 1/window`` (``window`` epochs, default 900 = 30 min at 2 s: a drift wander of
``tau`` 1800 s shows within it). The weights ``w_j ~ exp(L_j)`` give the residual drift
``sum_j w_j x_j`` and its variance (the weighted covariance plus the spread of the candidates); the
damping compensates ``K_omega`` of it, and every candidate's residual is reduced by the same
compensation (all see the same compensated channel). The reported sigma is ``exp(sum_j w_j log sigma_j)``.
"""
from __future__ import annotations

import math

from limu_damping.core.primary.drift_filter import DriftFilter, DriftModel

__all__ = ['DriftNoiseBank', 'candidate_sigmas']


def candidate_sigmas(sigma_cfg: float, ratio: float) -> list[float]:
    """``sigma_cfg * 10^(k/2)`` for ``|k| <= 2 log10(ratio)`` (ratio >= 1; 1: only the configured one)."""
    n = int(math.floor(2.0 * math.log10(ratio) + 1e-9)) if ratio > 1.0 else 0
    return [sigma_cfg * 10.0 ** (0.5 * k) for k in range(-n, n + 1)]


class DriftNoiseBank:
    """Candidate drift filters of the three axes and their likelihood weights (module docstring).

    Parameters
    ----------
    model : DriftModel
        The configured model (its ``gm_sigma`` is the grid's centre).
    ratio : float
        Bound of the candidates' sigma over the configured one (both ways).
    window : float
        Forgetting time of the log-likelihoods, epochs.
    make_robust : callable
        A fresh :class:`~limu_damping.core.common.robust.influence.RobustScheme` (one per filter).
    cov_form : str
    gate : float
        Clip of ``beta^2`` in the likelihood.
    """

    def __init__(self, model: DriftModel, ratio: float, window: float, make_robust, cov_form: str,
                 gate: float):
        self.sigmas = candidate_sigmas(model.gm_sigma, ratio)
        self.members = [[DriftFilter(DriftModel(model.arw, s, model.gm_tau, model.initial_sigma,
                                                model.gauss_markov), 0.0, make_robust(), cov_form)
                         for _ in range(3)] for s in self.sigmas]
        self.forget = 1.0 - 1.0 / float(window)
        self.gate = float(gate)
        self.loglik = [0.0] * len(self.sigmas)
        self.weights = [1.0 / len(self.sigmas)] * len(self.sigmas)
        self.compensation = [0.0, 0.0, 0.0]     # rad/s applied to each channel so far
        self.n_updates = 0

    def restart_reference(self) -> None:
        for axes in self.members:
            for f in axes:
                f.restart_reference()

    def epoch(self, a: int, t: float, theta_c: float, stationary: bool, omega_axis: float,
              R: float, b_sigma: float = 0.0) -> bool:
        """Axis ``a``'s epoch in every candidate (arguments of
        :meth:`~limu_damping.core.primary.drift_filter.DriftFilter.epoch`); whether the invariant was
        used."""
        used = False
        for axes in self.members:
            f = axes[a]
            f.epoch(t, theta_c, stationary, omega_axis, R, b_sigma)
            used = used or f.last is not None
        return used

    def reweigh(self) -> None:
        """After the three axes' epochs: the candidates' likelihoods and weights."""
        g = self.forget
        any_used = False
        for j, axes in enumerate(self.members):
            ll = 0.0
            for f in axes:
                res = f.last
                if res is None or not math.isfinite(res.alpha) or res.alpha <= 0.0:
                    continue
                alpha = res.alpha / res.scale          # the model's alpha, before the MAD guard
                beta = res.innovation / alpha
                ll -= math.log(alpha) + 0.5 * min(beta * beta, self.gate)
                any_used = True
            self.loglik[j] = g * self.loglik[j] + ll
        if not any_used:
            return
        self.n_updates += 1
        top = max(self.loglik)
        e = [math.exp(v - top) for v in self.loglik]
        s = sum(e)
        self.weights = [v / s for v in e]

    def residual(self, a: int) -> tuple[float, float]:
        """Weighted residual drift of axis ``a`` (rad/s) and its variance."""
        w = self.weights
        x = [axes[a].x[1] for axes in self.members]
        mean = sum(wj * xj for wj, xj in zip(w, x))
        var = sum(wj * (axes[a].sigma ** 2 + (xj - mean) ** 2) for wj, xj, axes in zip(w, x, self.members))
        return float(mean), float(var)

    def compensate(self, a: int, dc: float) -> None:
        """The channel is compensated by ``dc`` (rad/s) more: every candidate's residual shrinks by it."""
        self.compensation[a] += dc
        for axes in self.members:
            axes[a].x[1] -= dc

    def sigma_estimate(self) -> float:
        """Weighted geometric mean of the candidates' sigma (rad/s)."""
        if self.sigmas[0] <= 0.0:
            return 0.0
        return float(math.exp(sum(w * math.log(s) for w, s in zip(self.weights, self.sigmas))))

    def counts(self, a: int) -> tuple[int, int]:
        """Updates and rejections of axis ``a`` (the configured candidate's)."""
        f = self.members[len(self.members) // 2][a]
        return f.n_updates, f.n_rejected
