"""Evaluation metrics: angular error bookkeeping and the optimal drift bound."""
import numpy as np
import pytest

from limu_damping.offline import metrics as ev

N_ARW = 0.003 * np.pi / 180 / 60          # 0.003 deg/sqrt(h) in rad/sqrt(s)


@pytest.mark.parametrize('t_s, expected_deg_per_h', [(60, 0.023), (600, 0.0073), (3600, 0.0030)])
def test_optimal_sigma_reduces_to_arw_limit_for_constant_drift(t_s, expected_deg_per_h):
    model = ev.DriftTruthModel(arw_rad_per_sqrt_s=N_ARW, gm_sigma_rad_per_s=0.0, gm_tau_s=1800.0,
                               turn_on_sigma_rad_per_s=1.0 * ev.DEG_PER_H, angle_noise_rad=1e-9)
    sigma = ev.optimal_drift_sigma(model, 2.0, [t_s])[t_s] / ev.DEG_PER_H
    assert sigma == pytest.approx(N_ARW / np.sqrt(t_s) / ev.DEG_PER_H, rel=0.03)
    assert sigma == pytest.approx(expected_deg_per_h, rel=0.05)


def test_optimal_sigma_with_gauss_markov_is_larger_and_saturates():
    base = dict(arw_rad_per_sqrt_s=N_ARW, gm_tau_s=1800.0, turn_on_sigma_rad_per_s=ev.DEG_PER_H,
                angle_noise_rad=1e-6)
    const = ev.optimal_drift_sigma(ev.DriftTruthModel(gm_sigma_rad_per_s=0.0, **base), 2.0, [3600])
    gm = ev.optimal_drift_sigma(ev.DriftTruthModel(gm_sigma_rad_per_s=0.01 * ev.DEG_PER_H, **base),
                                2.0, [600, 3600, 36000])
    assert gm[3600] > const[3600]
    # A GM drift keeps moving: the error cannot shrink like 1/sqrt(T) forever.
    assert gm[36000] > 0.5 * gm[3600]


def test_residual_drift_is_the_rms_of_the_window_means():
    t_ns = np.arange(0, 301) * 1_000_000_000                 # 300 s of truth stamps at 1 Hz
    ts = t_ns * 1e-9
    # a drift of 2e-6 rad/s on x, one alternating +-1e-6 by 60 s window on y, none on z
    sign = np.where(((ts - 0.5) // 60) % 2 == 0, 1.0, -1.0)   # of the increment ending at ts
    y = np.concatenate(([0.0], np.cumsum(sign[1:] * 1e-6)))
    err = np.stack([2e-6 * ts, y, np.zeros_like(ts)], axis=1)
    rd = ev.residual_drift(t_ns, err, 0, 60.0)
    np.testing.assert_allclose(rd, [2e-6, 1e-6, 0.0], atol=1e-12)
    assert ev.residual_drift(t_ns[:50], err[:50], 0, 60.0) is None


def test_angular_error_of_a_constant_drift_and_reduction():
    rate_hz, T = 100, 50.0
    n = int(T * rate_hz)
    t_ns = (np.arange(1, n + 1) * 1e9 / rate_hz).astype(np.int64)
    true_rate = np.array([1e-4, -2e-4, 3e-4])
    drift = np.array([1e-6, 2e-6, -3e-6])
    raw = np.tile((true_rate + drift) / rate_hz, (n, 1))
    corr = np.tile((true_rate + 0.01 * drift) / rate_hz, (n, 1))
    t_truth = t_ns[9::10]
    angle_true = (t_truth[:, None] / 1e9) * true_rate
    e_raw = ev.angular_error(t_ns, raw, t_truth, angle_true)
    e_corr = ev.angular_error(t_ns, corr, t_truth, angle_true)
    np.testing.assert_allclose(e_raw[-1], drift * T, rtol=1e-9)
    np.testing.assert_allclose(ev.error_reduction(e_raw, e_corr), 100.0, rtol=1e-6)


def test_allan_recovers_white_rate_noise(rng):
    rate_hz = 1000.0
    arw = 1e-5
    rate = rng.standard_normal(400_000) * arw * np.sqrt(rate_hz)
    tau, adev = ev.allan_deviation(rate, rate_hz)
    assert ev.arw_from_allan(tau, adev) == pytest.approx(arw, rel=0.05)
