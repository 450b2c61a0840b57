"""Metrics against truth (pure numpy): angular error, drift-estimate error, its optimal bound,
Allan deviation.

Definitions (docs/algorithms.md, Evaluation):

* angular error of a gyro channel = integrated output minus true rotation about that axis, evaluated at the
  truth stamps (``angle_b`` of the truth = integral of the true omega_ib_b since the first IMU sample);
* ``angular_error_reduction`` = min over axes of |final raw error| / |final corrected error|;
* ``free_run_reduction`` = the same for the error accumulated after a calibration window;
* ``drift_error_over_bound`` = RMS of (drift-estimate error) / sigma_opt, sigma_opt from the Riccati
  recursion of the optimal filter for the simulated truth model (:func:`optimal_drift_sigma`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

DEG_PER_H = np.pi / 180.0 / 3600.0          # 1 deg/h in rad/s
ARCSEC = np.pi / 180.0 / 3600.0             # 1 arcsec in rad


def integrated_angle_at(t_ns_imu, dtheta_b, t_ns_query):
    """Cumulative sum of increments up to and including each query stamp, shape ``(len(query), 3)``.

    A query stamp before the first sample gives 0. Stamps are int64 ns; an increment stamped t_k covers
    (t_{k-1}, t_k], so the angle *at* t_k includes it.
    """
    cum = np.vstack([np.zeros((1, 3)), np.cumsum(dtheta_b, axis=0)])
    idx = np.searchsorted(np.asarray(t_ns_imu), np.asarray(t_ns_query), side='right')
    return cum[idx]


def angular_error(t_ns_imu, dtheta_b, t_ns_truth, angle_true_b):
    """Integrated gyro output minus the true rotation about each body axis, at the truth stamps (rad)."""
    return integrated_angle_at(t_ns_imu, dtheta_b, t_ns_truth) - np.asarray(angle_true_b)


def residual_drift(t_ns_truth, err_b, t0_ns: int, window_s: float):
    """Per axis, the RMS over consecutive ``window_s`` windows from ``t0_ns`` of the mean drift left in a
    stream (its angular-error growth over the window / the window, rad/s); None when the run is
    shorter than one window."""
    t = np.asarray(t_ns_truth, np.int64)
    w_ns = int(round(window_s * 1e9))
    n = int((t[-1] - t0_ns) // w_ns) if t.size else 0
    if n < 1:
        return None
    edges = (t0_ns + w_ns * np.arange(n + 1)).astype(float)
    tf = t.astype(float)
    e = np.stack([np.interp(edges, tf, np.asarray(err_b)[:, a]) for a in range(3)], axis=1)
    return np.sqrt(np.mean(np.square(np.diff(e, axis=0) / window_s), axis=0))


def error_reduction(err_raw, err_corr, *, start_index: int = 0):
    """Per-axis ratio |raw error growth| / |corrected error growth| from ``start_index`` to the end."""
    d_raw = np.abs(err_raw[-1] - err_raw[start_index])
    d_corr = np.abs(err_corr[-1] - err_corr[start_index])
    return d_raw / np.maximum(d_corr, 1e-15)


def drift_error_at_horizons(t_ns_est, drift_est_b, t_ns_truth, drift_true_b, t0_ns, horizons_s):
    """Drift-estimate error (estimate minus truth, rad/s per axis) at the last estimate before each horizon.

    Returns a dict ``{horizon_s: (3,) array}`` holding only horizons the run covers.
    """
    t_ns_est = np.asarray(t_ns_est)
    out = {}
    for h in horizons_s:
        t_h = t0_ns + int(round(h * 1e9))
        k = np.searchsorted(t_ns_est, t_h, side='right') - 1
        if k < 0 or t_h > t_ns_est[-1] + 1:
            continue
        true_at = np.array([np.interp(t_ns_est[k], t_ns_truth, drift_true_b[:, a]) for a in range(3)])
        out[h] = np.asarray(drift_est_b[k]) - true_at
    return out


@dataclass(frozen=True)
class DriftTruthModel:
    """Noise parameters of the simulated gyro (SI): what the optimal filter is allowed to know."""

    arw_rad_per_sqrt_s: float
    gm_sigma_rad_per_s: float
    gm_tau_s: float
    turn_on_sigma_rad_per_s: float
    angle_noise_rad: float


def optimal_drift_sigma(model: DriftTruthModel, epoch_s: float, horizons_s):
    """Error sigma (rad/s) of the optimal drift estimate at each horizon (Cramer-Rao for this model).

    States [angle error, constant drift, Gauss-Markov drift]; the angle error is observed every
    ``epoch_s`` with noise ``angle_noise_rad``; continuous ARW and GM process noise discretised exactly
    (Van Loan). The total drift is the sum of the two drift states. For a constant drift under ARW alone
    this reduces to ``N / sqrt(T)`` (docs/algorithms.md, Drift filter).
    """
    beta = 1.0 / model.gm_tau_s if np.isfinite(model.gm_tau_s) and model.gm_tau_s > 0 else 0.0
    F = np.array([[0.0, 1.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, -beta]])
    Qc = np.diag([model.arw_rad_per_sqrt_s ** 2, 0.0, 2.0 * model.gm_sigma_rad_per_s ** 2 * beta])
    n = 3
    vl = np.zeros((2 * n, 2 * n))
    vl[:n, :n], vl[:n, n:], vl[n:, n:] = -F, Qc, F.T
    vl = expm(vl * epoch_s)
    Phi = vl[n:, n:].T
    Q = Phi @ vl[:n, n:]
    P = np.diag([1.0, model.turn_on_sigma_rad_per_s ** 2, model.gm_sigma_rad_per_s ** 2])
    # The invariant is referenced to the start of the interval: the angle error starts known exactly.
    P[0, 0] = 0.0
    H = np.array([1.0, 0.0, 0.0])
    R = max(model.angle_noise_rad ** 2, 1e-30)
    s = np.array([0.0, 1.0, 1.0])
    horizons = sorted(horizons_s)
    out, k, t = {}, 0, 0.0
    for h in horizons:
        while t + 0.5 * epoch_s < h:
            P = Phi @ P @ Phi.T + Q
            K = P @ H / (H @ P @ H + R)
            P = P - np.outer(K, H @ P)
            t += epoch_s
            k += 1
        out[h] = float(np.sqrt(s @ P @ s))
    return out


def allan_deviation(rate, rate_hz, taus=None):
    """Overlapping Allan deviation of a rate signal (allantools); returns (tau_s, adev)."""
    import allantools
    if taus is None:
        n = len(rate)
        taus = np.unique(np.logspace(np.log10(1.0 / rate_hz), np.log10(n / rate_hz / 8.0), 40))
    tau, adev, _, _ = allantools.oadev(np.asarray(rate, dtype=float), rate=rate_hz, data_type='freq',
                                      taus=taus)
    return tau, adev


def arw_from_allan(tau, adev):
    """Angle random walk (rad/sqrt(s)) read at tau = 1 s from the -1/2 slope (interpolated in log-log)."""
    return float(np.exp(np.interp(0.0, np.log(tau), np.log(adev))))


def quantization_from_allan(tau, adev, rate_hz):
    """Quantization coefficient Q (rad): sigma(tau) = sqrt(3) Q / tau on the -1 slope at the shortest tau."""
    return float(adev[0] * tau[0] / np.sqrt(3.0))


def rms(x, axis=0):
    """Root mean square along ``axis``, ignoring NaN."""
    return np.sqrt(np.nanmean(np.square(x), axis=axis))
