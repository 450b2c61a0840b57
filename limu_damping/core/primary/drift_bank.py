"""The three per-axis drift filters of the primary level and the compensation they set (docs/algorithms.md,
Drift filter; Damping).

At each epoch close the bank turns the smoothed channel angles into the filters' measurement (the own
compensation integrated so far is taken off), runs one epoch of each
:class:`~limu_damping.core.primary.drift_filter.DriftFilter` and raises the channels' compensation rates
by what the damping asks for.

An axis whose invariant the attitude does not give well enough (its projected sigma beyond
``invariant_max_sigma``, or no attitude at all) is held: its filter only predicts, the estimate and the
compensation stay, and the epochs held are counted per axis (/diagnostics).

With ``drift_noise_adaptive`` the drift estimate comes from a bank of filters over a grid of drift
process noises, weighted by their innovation likelihood
(:mod:`~limu_damping.core.primary.drift_noise`); the compensation logic is the same.

Compensation asked for by the secondary level (tight coupling) is applied to the channels' output as
well, but kept out of the filters' view: their measurement excludes it, so their ``K_omega`` damping
cannot undo it, nothing is counted twice, and the own estimate is the same as without the request.
"""
from __future__ import annotations

import numpy as np

from limu_damping.core.common.robust.influence import RobustScheme
from limu_damping.core.primary.drift_filter import DriftFilter, DriftModel
from limu_damping.core.primary.drift_noise import DriftNoiseBank
from limu_damping.params.primary import DriftFilterConfig

__all__ = ['DriftFilterBank']


class DriftFilterBank:
    """Drift filters of the three axes, the own compensation integrals and the external compensation.

    Parameters
    ----------
    drift : DriftFilterConfig
    """

    def __init__(self, drift: DriftFilterConfig):
        self.config = drift
        self.K_omega = float(drift.K_omega)
        self.reset()

    def reset(self) -> None:
        """A new run: fresh filters, no compensation."""
        d = self.config
        model = DriftModel(d.arw_rad_sqrt_s, d.gm_sigma_rad_s, d.gm_tau_s, d.initial_sigma_rad_s,
                           d.gauss_markov)
        r = d.robust

        def robust():
            return RobustScheme(r.kind, c=r.huber_c, chi2_gate=r.chi2_gate,
                                max_rejections=r.max_rejections, mad_window=r.mad_window)

        self.noise_bank = None
        if d.noise_adaptive:
            self.noise_bank = DriftNoiseBank(model, d.noise_sigma_ratio, d.noise_window_epochs, robust,
                                             d.covariance_form, r.chi2_gate)
            self.filters = []
        else:
            self.filters = [DriftFilter(model, self.K_omega, robust(), d.covariance_form)
                            for _ in range(3)]
        self.own_angle = [0.0, 0.0, 0.0]     # integral of the own compensation (rad) per axis
        self.external = np.zeros(3)          # external compensation in force (rad/s) per axis
        self.held = [0, 0, 0]                # usable epochs not used: the invariant too uncertain
        self.observed = [0, 0, 0]            # observations of the secondary's drift taken

    def restart_reference(self) -> None:
        """A gap: the stationary references restart, the estimates are kept."""
        for f in self.filters:
            f.restart_reference()
        if self.noise_bank is not None:
            self.noise_bank.restart_reference()

    def set_K_omega(self, K_omega: float) -> None:
        self.K_omega = float(K_omega)
        for f in self.filters:
            f.K_omega = self.K_omega

    def add_external(self, delta_b: np.ndarray) -> None:
        """The secondary level's extra compensation ``delta_b`` (rad/s per axis)."""
        for a in range(3):
            self.external[a] += float(delta_b[a])

    def observe(self, residual_b: np.ndarray, sigma_b: np.ndarray, elapsed_s: float) -> list:
        """The secondary's residual drift ``residual_b`` (sigma ``sigma_b``, rad/s) as an observation
        of each axis' filter, ``elapsed_s`` into the current epoch; returns the compensation-rate
        increment per axis. It is own compensation from the next sample on: the epoch's integral
        (taken at the close as rate x epoch length) is corrected here for the part of the epoch
        already gone. The noise bank takes no observation (zero)."""
        dc = [0.0, 0.0, 0.0]
        if self.noise_bank is not None:
            return dc
        for a, f in enumerate(self.filters):
            dc[a] = f.observe_drift(float(residual_b[a]), float(sigma_b[a]) ** 2)
            self.own_angle[a] -= dc[a] * elapsed_s
        self.observed = [n + (d != 0.0) for n, d in zip(self.observed, dc)]
        return dc

    def epoch(self, t_s: float, duration_s: float, angles: list, variances: list, usable: bool,
              omega_axis: list, comp: list, b_sigma: list | None = None) -> tuple[bool, list, list]:
        """One epoch of the three filters.

        Parameters
        ----------
        t_s, duration_s : float
            Epoch end (s since the run's origin) and length (s).
        angles, variances : list of 3 float
            Smoothed angle of each channel at the epoch end (rad, before compensation) and its variance.
        usable : bool
            The invariant may be used (stationary, clean epoch, inside the calibration window).
        omega_axis : list of 3 float
            Earth rate on the axes (rad/s; nan while the attitude is unknown).
        comp : list of 3 float
            Compensation rates in force (rad/s); raised in place by the damping.
        b_sigma : list of 3 float, optional
            Sigma of each axis' invariant error from the attitude (rad/s; inf: no attitude).

        Returns
        -------
        (updated, drift, sigma)
            Whether any filter used the invariant; total drift estimate and its sigma per axis (rad/s).
        """
        ext = self.external.tolist()
        C = self.own_angle
        if self.noise_bank is not None:
            return self._epoch_bank(t_s, duration_s, angles, variances, usable, omega_axis, comp, ext,
                                    b_sigma)
        updated = False
        drift, sigma = [0.0] * 3, [0.0] * 3
        for a in range(3):
            f = self.filters[a]
            # the own compensation's integral over this epoch; the external part is left out so that
            # the filter neither sees it as a drift change nor damps it away
            C[a] += (comp[a] - ext[a]) * duration_s
            bs, use = self._use(a, usable, b_sigma)
            comp[a] += f.epoch(t_s, angles[a] - C[a], use, omega_axis[a], variances[a], bs)
            updated = updated or f.last is not None
            drift[a], sigma[a] = f.drift, f.sigma
        return updated, drift, sigma

    def _use(self, a: int, usable: bool, b_sigma) -> tuple[float, bool]:
        """Axis ``a``'s invariant-error sigma and whether it may use the invariant (else held)."""
        bs = 0.0 if b_sigma is None else b_sigma[a]
        if usable and not bs <= self.config.invariant_max_sigma_rad_s:
            self.held[a] += 1
            return bs, False
        return bs, usable

    def _epoch_bank(self, t_s, duration_s, angles, variances, usable, omega_axis, comp, ext, b_sigma):
        """:meth:`epoch` through the noise bank: every candidate sees the same measurement; the
        damping compensates ``K_omega`` of the weighted residual of each axis that used the invariant."""
        bank, C = self.noise_bank, self.own_angle
        used = [False] * 3
        for a in range(3):
            C[a] += (comp[a] - ext[a]) * duration_s
            bs, use = self._use(a, usable, b_sigma)
            used[a] = bank.epoch(a, t_s, angles[a] - C[a], use, omega_axis[a], variances[a], bs)
        bank.reweigh()
        drift, sigma = [0.0] * 3, [0.0] * 3
        for a in range(3):
            x, var = bank.residual(a)
            if used[a]:
                dc = self.K_omega * x
                bank.compensate(a, dc)
                comp[a] += dc
                x -= dc
            drift[a], sigma[a] = bank.compensation[a] + x, var ** 0.5
        return any(used), drift, sigma

    @property
    def compensations(self) -> list:
        """Own compensation applied per axis so far (rad/s)."""
        if self.noise_bank is not None:
            return list(self.noise_bank.compensation)
        return [f.compensation for f in self.filters]

    def status(self) -> dict:
        if self.noise_bank is not None:
            b = self.noise_bank
            sig = [b.residual(a)[1] ** 0.5 for a in range(3)]
            return {'drift_rad_s': [b.compensation[a] + b.residual(a)[0] for a in range(3)],
                    'drift_sigma_rad_s': sig, 'invariant_held_epochs': list(self.held),
                    'drift_noise_sigma_rad_s': b.sigma_estimate(), 'drift_noise_weights': list(b.weights)}
        return {'drift_rad_s': [f.drift for f in self.filters],
                'drift_sigma_rad_s': [f.sigma for f in self.filters],
                'invariant_held_epochs': list(self.held),
                'secondary_drift_observations': list(self.observed)}
