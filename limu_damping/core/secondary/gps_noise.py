"""Online estimate of the GPS position noise from the innovation sequence (the paper's "a priori
uncertainty"; docs/algorithms.md, GPS noise estimate).

The filter models a fix's error per ENU axis as white noise plus, with the GPS error states, a
first-order Gauss-Markov part of correlation time ``gps_pos_gm_tau_s``. The receiver reports one
sigma per fix; what is not known a priori is how large the error really is and how much of it is
correlated. Two numbers are estimated (Mehra 1972, Myers & Tapley 1976: innovation-based covariance
matching over a sliding window):

* **level** ``s_h``, ``s_v``: the fix's reported variance times ``s`` is the total error variance
  (East/North share one factor, Up has its own). Over the last ``window`` clean position updates the
  normalised innovations ``u = nu / sqrt(S_jj)`` (``S = H P- H^T + R``, the filter's predicted
  innovation covariance) should have unit variance; their variance ``k`` in the window moves the
  level as ``s <- s k^(1/window)`` per update, so that a persistent ratio k is applied once per
  window. ``k`` is the mean square of the components the robust update did not flag and with
  ``|u| < 4``, corrected for that truncation: outliers (flagged or not) cannot inflate it;
* **correlated share** ``rho`` (one for all axes, only with the GPS error states): the innovations of a
  filter whose noise model is right are white. Under-modelled correlation makes consecutive
  innovations alike, over-modelled correlation (the error states absorbing white noise) makes them
  alternate. The lag-1 correlation from the signs of consecutive clean innovations,
  ``r1 = sin(pi/2 mean(sign u_k sign u_k-1))`` (robust to outlier size), moves the share as
  ``rho <- rho + r1 / (2 window)`` per update: each pair of innovations moves it by about
  ``0.8 / window`` in all, which in the filter's loop (a wrong share shows in r1) keeps its
  wander to ~0.1 while a wrong share of 0.5 is halved within ~5 windows.

Bounds: ``s`` in [``scale_min``, ``scale_max``] = [0.04, 25] (sigma 0.2x to 5x the reported one) and
``rho`` in [0, 0.9]; nothing moves before ``min_samples`` clean updates. The filter uses
``R = (1 - rho) s sigma_fix^2`` for the fix and ``rho s sigma_fix^2`` as the variance of the error
states (their process noise, from the latest fix), so the total stays ``s sigma_fix^2``.

With ``adaptive = False`` the split is the configured one: the error states' sigma as configured and
``R = max(sigma_fix^2 - sigma_gm^2, (0.3 sigma_fix)^2)``.
"""
from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ['GpsNoiseEstimator']

#: normalised innovations beyond this are left out of the level estimate: an outlier the robust
#: update did not flag cannot inflate it, and a unit normal loses only 0.006 % of its samples
U_CUT = 4.0
#: variance of a unit normal truncated to |u| < U_CUT: 1 - 2 c phi(c) / (2 Phi(c) - 1)
TRUNCATED_VAR = 0.9989289


class GpsNoiseEstimator:
    """Level and correlated share of the GPS position noise (module docstring).

    Parameters
    ----------
    gm_sigma_enu : array_like (3,)
        Configured sigma of the correlated part per ENU axis, m (0: no GPS error states).
    adaptive : bool
        Estimate online; False keeps the configured split.
    window : int
        Clean position updates in the sliding window.
    min_samples : int
        Clean updates needed before anything moves.
    scale_min, scale_max : float
        Bounds of the variance factor ``s``.
    share_max : float
        Upper bound of the correlated share ``rho``.
    """

    def __init__(self, gm_sigma_enu, adaptive: bool = True, window: int = 120, min_samples: int = 30,
                 scale_min: float = 0.04, scale_max: float = 25.0, share_max: float = 0.9):
        if not (window >= 2 and 2 <= min_samples <= window and 0.0 < scale_min <= 1.0 <= scale_max
                and 0.0 <= share_max < 1.0):
            raise ValueError('GPS noise estimator: need window >= 2, 2 <= min_samples <= window, '
                             '0 < scale_min <= 1 <= scale_max and 0 <= share_max < 1')
        self.gm_sigma_cfg = np.asarray(gm_sigma_enu, float).reshape(3)
        self.correlated = bool(np.any(self.gm_sigma_cfg > 0.0))
        self.adaptive = bool(adaptive)
        self.window, self.min_samples = int(window), int(min_samples)
        self.scale_min, self.scale_max, self.share_max = float(scale_min), float(scale_max), float(share_max)
        self.scale = np.ones(3)                  # E, N share the horizontal factor
        self.share: float | None = None          # set from the first fix (configured split)
        self._var_fix = None                     # reported variance of the latest fix, m^2
        self._u = deque(maxlen=self.window)      # normalised innovations (3,), NaN where left out
        self._t_prev_ns: int | None = None
        self._dt_min_ns = float('inf')
        self._sign_prev = np.zeros(3)
        self._agree = deque(maxlen=self.window)  # sign(u_k) sign(u_k-1) of consecutive clean pairs
        self.n_used = 0
        self.n_left_out = 0

    # -- what the filter uses ------------------------------------------------------------------
    def _init_share(self, var_fix: np.ndarray) -> None:
        if self.correlated:
            self.share = float(np.clip(np.mean(self.gm_sigma_cfg ** 2 / var_fix), 0.0, self.share_max))
        else:
            self.share = 0.0

    def white_sigma(self, sigma_fix) -> np.ndarray:
        """Sigma of the white part of a fix whose receiver reports ``sigma_fix`` (3,), m."""
        sig = np.asarray(sigma_fix, float)
        var = sig ** 2
        if self._var_fix is None:
            self._init_share(var)
        self._var_fix = var
        if not self.adaptive:
            if not self.correlated:
                return sig
            return np.sqrt(np.maximum(var - self.gm_sigma_cfg ** 2, (0.3 * sig) ** 2))
        return np.sqrt((1.0 - self.share) * self.scale * var)

    def gm_sigma(self) -> np.ndarray:
        """Sigma of the correlated part per ENU axis (the GPS error states' process noise), m."""
        if not self.adaptive or self._var_fix is None or not self.correlated:
            return self.gm_sigma_cfg.copy()
        return np.sqrt(self.share * self.scale * self._var_fix)

    # -- learning from the innovations ------------------------------------------------------------
    def add(self, t_ns: int, innovation, innovation_sigma, left_out) -> None:
        """One position update: innovation ``nu`` (3,), ``sqrt(diag S)`` (3,) and the components the
        robust update flagged (3,) bool (left out of the statistics)."""
        u = np.asarray(innovation, float) / np.asarray(innovation_sigma, float)
        bad = np.asarray(left_out, bool) | ~np.isfinite(u)
        self.n_left_out += int(bad.any())
        u = np.where(bad, np.nan, u)
        self._u.append(u)
        sign = np.where(bad, 0.0, np.sign(u))
        # consecutive fixes only: a gap (outage, rejected fix) breaks the pair
        if self._t_prev_ns is not None:
            dt = int(t_ns) - self._t_prev_ns
            if dt > 0:
                self._dt_min_ns = min(self._dt_min_ns, dt)
            if 0 < dt <= 1.5 * self._dt_min_ns:
                pair = sign * self._sign_prev
                if np.any(pair != 0.0):
                    self._agree.append(float(pair[pair != 0.0].mean()))
        self._t_prev_ns, self._sign_prev = int(t_ns), sign
        if not np.all(bad):
            self.n_used += 1
        if not self.adaptive or self.n_used < self.min_samples:
            return
        arr = np.array(self._u)
        k = self._robust_var(arr)
        g = 1.0 / self.window
        if np.isfinite(k[0]):
            self.scale[:2] = np.clip(self.scale[:2] * k[0] ** g, self.scale_min, self.scale_max)
        if np.isfinite(k[1]):
            self.scale[2] = np.clip(self.scale[2] * k[1] ** g, self.scale_min, self.scale_max)
        if self.correlated and len(self._agree) >= self.min_samples:
            r1 = float(np.sin(0.5 * np.pi * np.mean(self._agree)))
            self.share = float(np.clip(self.share + 0.5 * g * r1, 0.0, self.share_max))

    @staticmethod
    def _robust_var(arr: np.ndarray) -> np.ndarray:
        """(horizontal, vertical) variance of the normalised innovations in the window: the mean
        square of the components inside ``|u| < U_CUT`` (flagged ones are NaN already), divided by
        that truncation's factor for a unit normal."""
        out = np.full(2, np.nan)
        for i, a in enumerate((arr[:, :2].ravel(), arr[:, 2])):
            a = a[np.abs(a) < U_CUT]              # NaN compares False: left out
            if a.size >= 2:
                out[i] = float(np.mean(a * a)) / TRUNCATED_VAR
        return out

    def stats(self) -> dict:
        """The estimate for /diagnostics."""
        share = self.share if self.share is not None else float('nan')
        d = {'adaptive': self.adaptive, 'scale_h': float(self.scale[0]), 'scale_v': float(self.scale[2]),
             'share_correlated': float(share), 'updates_used': self.n_used,
             'updates_left_out': self.n_left_out}
        if self._var_fix is not None:
            white = self.white_sigma(np.sqrt(self._var_fix))
            d['sigma_white_enu_m'] = white.tolist()
            d['sigma_correlated_enu_m'] = self.gm_sigma().tolist()
        return d
