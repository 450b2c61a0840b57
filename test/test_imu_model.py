"""RLG gyro and accelerometer error model: each test checks a property a wrong model would fail."""
import allantools
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from limu_damping.core.common import earth
from limu_damping.core.sim.imu_model import GaussMarkov, ImuModel, misalignment_matrix
from limu_damping.core.sim.simulator import simulate_all
from limu_damping.params.simulator import ARCSEC, DEG_PER_H, simulator_config


def _gm_allan_var(tau, sigma, tc):
    """Allan variance of a first-order Gauss-Markov rate (sigma, correlation time tc)."""
    q = 2.0 * sigma ** 2 / tc
    return q * tc ** 2 / tau * (1.0 - tc / (2.0 * tau) * (3.0 - 4.0 * np.exp(-tau / tc)
                                                         + np.exp(-2.0 * tau / tc)))


@pytest.fixture(scope='module')
def static_hour():
    """1 h static at 1 kHz with the default error model (seed 2), full-rate truth."""
    cfg = simulator_config({'duration_s': 3600.0, 'seed': 2, 'gps_enabled': False})
    return cfg, simulate_all(cfg, full_rate_truth=True)


@pytest.mark.slow
def test_allan_deviation_recovers_quantization_and_arw(static_hour):
    """Allan deviation of the 1 h output, per axis, fitted as 3Q^2/tau^2 + N^2/tau (+ the known GM term).

    With the randomized readout the quantization coefficient is Q = Delta/sqrt(6) (imu_model
    docstring). Tolerances: Q within 3 % per axis (measured < 0.6 %: millions of samples at short
    tau); N from one hour is a ~10 % estimate per axis, so the RMS over the 3 axes must be within
    20 % (about 3 sigma) and every axis within 35 %.
    """
    cfg, run = static_hour
    delta, n_arw = cfg.gyro.pulse_weight_rad, cfg.gyro.arw_rad_sqrt_s
    q_expected = delta / np.sqrt(6.0)
    theta = np.cumsum(run.imu.dtheta_b, axis=0)
    taus = np.logspace(-3, np.log10(600.0), 25)
    n_ratio = []
    for ax in range(3):
        tau, adev, _, n = allantools.oadev(theta[:, ax], rate=1000.0, data_type='phase', taus=taus)
        # at 1-10 ms the quantization alone: sigma = sqrt(3) Q / tau
        assert abs(adev[0] / (np.sqrt(3.0) * q_expected / tau[0]) - 1.0) < 0.01
        avar = adev ** 2 - _gm_allan_var(tau, cfg.gyro.gm_sigma_rad_s, cfg.gyro.gm_tau_s)
        w = np.sqrt(n) / adev ** 2              # ~ inverse standard error of each avar point
        a = np.stack([3.0 / tau ** 2, 1.0 / tau], axis=1)
        (q2x3, n2), *_ = np.linalg.lstsq(a * w[:, None], avar * w, rcond=None)
        assert abs(np.sqrt(q2x3) / q_expected - 1.0) < 0.03
        n_ratio.append(np.sqrt(max(n2, 0.0)) / n_arw)
    n_ratio = np.array(n_ratio)
    assert np.all(np.abs(n_ratio - 1.0) < 0.35), n_ratio
    assert abs(np.sqrt(np.mean(n_ratio ** 2)) - 1.0) < 0.20, n_ratio


def test_arw_alone_scales_with_sqrt_tau():
    """A tiny pulse weight and no GM: sigma_A(tau) = N / sqrt(tau) at 0.01, 0.1 and 1 s within 7 %
    (about 3 sigma of a 600 s overlapping estimate at 1 s: edf ~ 900)."""
    cfg = simulator_config({'duration_s': 600.0, 'seed': 5, 'gps_enabled': False,
                       'gyro_pulse_weight_arcsec': 1e-4, 'gyro_gm_sigma_deg_per_h': 0.0,
                       'gyro_arw_deg_per_sqrt_h': 0.01})
    run = simulate_all(cfg)
    theta = np.cumsum(run.imu.dtheta_b, axis=0)
    for ax in range(3):
        tau, adev, _, _ = allantools.oadev(theta[:, ax], rate=1000.0, data_type='phase',
                                           taus=[0.01, 0.1, 1.0])
        ratio = adev * np.sqrt(tau) / cfg.gyro.arw_rad_sqrt_s
        assert np.all(np.abs(ratio - 1.0) < 0.07), ratio


@pytest.mark.slow
def test_mean_rate_is_earth_rate_projection_plus_drift(static_hour):
    """Hour-mean output rate = M_g C_bn omega_ie_n + mean true drift, to 5 sigma of ARW + 2 pulses/T.

    The Earth rate is projected independently of the trajectory code (from the true attitude and
    earth.omega_ie_n). A model without the drift misses by >= 0.1 deg/h (> 30 sigma).
    """
    cfg, run = static_hour
    T = 3600.0
    mean_rate = run.imu.dtheta_b.sum(axis=0) / T
    c_bn = Rotation.from_quat(run.truth.quat_nb[0]).inv()
    m_g = misalignment_matrix(cfg.gyro.scale_factor, cfg.gyro.misalignment_rad)
    expected = m_g @ c_bn.apply(earth.omega_ie_n(cfg.lla0[0])) + run.full.gyro_drift_b.mean(axis=0)
    tol = 5.0 * cfg.gyro.arw_rad_sqrt_s / np.sqrt(T) + 2.0 * cfg.gyro.pulse_weight_rad / T
    assert np.all(np.abs(mean_rate - expected) < tol), (mean_rate - expected) / DEG_PER_H
    drift = run.full.gyro_drift_b.mean(axis=0)
    assert np.all(np.abs(drift) > 0.05 * DEG_PER_H)     # the drift is really in there


def _model(overrides=None, seed=0):
    cfg = simulator_config(overrides or {})
    seqs = np.random.SeedSequence(seed).spawn(7)
    names = ('gyro_turn_on', 'gyro_gm', 'gyro_arw', 'gyro_readout', 'accel_turn_on', 'accel_gm',
             'accel_vrw')
    rngs = {k: np.random.default_rng(s) for k, s in zip(names, seqs)}
    return cfg, ImuModel(cfg.gyro, cfg.accel, rngs, 1e-3)


@pytest.mark.parametrize('random_readout,offset', [(True, 0.5), (False, 0.5), (False, 0.0)])
def test_quantization_error_bounded_and_not_accumulating(random_readout, offset):
    """Delta*count - Theta stays inside one pulse over 10^6 samples (randomized: (-Delta, Delta);
    constant u: [(u-1) Delta, u Delta)), the output is whole pulses, and its sum is Delta*count."""
    cfg, model = _model({'gyro_random_readout': random_readout, 'gyro_readout_offset': offset})
    rng = np.random.default_rng(1)
    n = 1_000_000
    true = np.tile([3e-5, -1e-5, 7e-5], (n, 1)) * 1e-3 + 1e-7 * rng.standard_normal((n, 3))
    out = model.apply(np.arange(1, n + 1) * 1e-3, true, np.zeros((n, 3)))
    delta = cfg.gyro.pulse_weight_rad
    err = delta * out.count_b - out.theta_cont_b
    if random_readout:
        assert np.all(np.abs(err) < delta)
        assert abs(err.mean()) < 0.01 * delta                      # unbiased
    else:
        assert np.all(err >= (offset - 1.0) * delta - 1e-18) and np.all(err < offset * delta)
    pulses = out.dtheta_b / delta
    assert np.array_equal(pulses, np.round(pulses))
    assert np.allclose(np.sum(out.dtheta_b, axis=0), delta * out.count_b[-1], rtol=0, atol=1e-12)
    assert np.all(np.abs(np.sum(out.dtheta_b, axis=0) - out.theta_cont_b[-1]) < delta)


def test_ripple_stays_in_the_angle_and_is_bounded():
    """400 Hz, 1 arcsec ripple: error bounded by one pulse + the ripple and not accumulating.

    (Sampled at 1 kHz the 400 Hz square wave aliases: 5 samples span 2 periods, so it leaves a
    constant angle offset of ripple/5 -- an offset of the angle, not a rate.)"""
    cfg, model = _model({'gyro_ripple_arcsec': 1.0})
    n = 200_000
    out = model.apply(np.arange(1, n + 1) * 1e-3, np.full((n, 3), 2e-8), np.zeros((n, 3)))
    delta = cfg.gyro.pulse_weight_rad
    err = delta * out.count_b - out.theta_cont_b
    assert np.all(np.abs(err) < delta + ARCSEC)
    _, plain = _model({})
    base = delta * plain.apply(np.arange(1, n + 1) * 1e-3, np.full((n, 3), 2e-8),
                               np.zeros((n, 3))).count_b - out.theta_cont_b
    assert np.std(err) > np.std(base)                              # the ripple is really there
    assert abs(err.mean()) < 0.2 * ARCSEC + 0.02 * delta
    assert abs(err[:20000].mean() - err[-20000:].mean()) < 0.05 * delta


def test_gauss_markov_variance_correlation_and_chunking():
    """Exact discretisation: stationary variance sigma^2 (3 %), lag-1 correlation exp(-dt/tau)
    (1e-3), correlation e^-1 at lag tau (0.03), and chunked draws equal one-shot draws."""
    sigma, tau, dt, n = np.array([1.0, 2.0, 0.5]), 0.05, 1e-3, 600_000
    x = GaussMarkov(np.random.default_rng(11), sigma, tau, dt).next(n)
    assert np.all(np.abs(x.var(axis=0) / sigma ** 2 - 1.0) < 0.03)
    xn = x / sigma

    def corr(lag):
        return np.mean(np.sum(xn[lag:] * xn[:-lag], axis=0) / np.sum(xn * xn, axis=0))

    assert abs(corr(1) - np.exp(-dt / tau)) < 1e-3
    assert abs(corr(int(tau / dt)) - np.exp(-1.0)) < 0.03
    g = GaussMarkov(np.random.default_rng(11), sigma, tau, dt)
    chunked = np.concatenate([g.next(m) for m in (1, 99, 100000, 499900)])
    assert np.array_equal(chunked, x)
    with pytest.raises(ValueError):
        GaussMarkov(np.random.default_rng(0), 1.0, 0.0, dt)


def test_gyro_drift_truth_gm_statistics_through_the_simulator():
    """Truth drift = explicit turn-on + GM: with tau 1 s over 600 s its variance is sigma^2 (15 %,
    ~5 sigma for 600 correlation times pooled over 3 axes) and its mean the turn-on."""
    turn_on = [0.3, -0.2, 0.4]
    cfg = simulator_config({'duration_s': 600.0, 'seed': 3, 'gps_enabled': False,
                       'gyro_turn_on_drift_explicit': True, 'gyro_turn_on_drift_b_deg_per_h': turn_on,
                       'gyro_gm_sigma_deg_per_h': 1.0, 'gyro_gm_tau_s': 1.0})
    run = simulate_all(cfg, full_rate_truth=True)
    gm = run.full.gyro_drift_b - np.array(turn_on) * DEG_PER_H
    sig = 1.0 * DEG_PER_H
    assert abs(np.mean(gm.var(axis=0)) / sig ** 2 - 1.0) < 0.15
    assert np.all(np.abs(gm.mean(axis=0)) < 0.3 * sig)   # ~4 sigma of the mean over 600 tau
    x = gm / gm.std(axis=0)
    lag = 1000                                            # 1 s = tau
    c = np.mean(np.sum(x[lag:] * x[:-lag], axis=0) / np.sum(x * x, axis=0))
    assert abs(c - np.exp(-1.0)) < 0.1


def test_turn_on_drift_is_random_per_seed_within_range():
    mags, signs = [], []
    for seed in range(300):
        cfg, model = _model({}, seed=seed)
        mags.append(np.abs(model.gyro_turn_on_b))
        signs.append(np.sign(model.gyro_turn_on_b))
    mags, signs = np.concatenate(mags) / DEG_PER_H, np.concatenate(signs)
    assert mags.min() >= 0.1 and mags.max() <= 0.5
    assert abs(mags.mean() - 0.3) < 0.02                  # uniform: sd of the mean 0.0067
    assert abs(np.mean(signs > 0) - 0.5) < 0.06           # random sign: sd 0.017
    cfg, fixed = _model({'gyro_turn_on_drift_explicit': True,
                         'gyro_turn_on_drift_b_deg_per_h': [0.25, -0.1, 0.0]})
    assert np.allclose(fixed.gyro_turn_on_b / DEG_PER_H, [0.25, -0.1, 0.0])


def test_warmup_transient_decays_exponentially():
    cfg, model = _model({'gyro_gm_sigma_deg_per_h': 0.0, 'gyro_warmup_deg_per_h': 2.0,
                         'gyro_warmup_tau_s': 100.0})
    t = np.array([1e-3, 100.0, 300.0])
    drift = model.gyro_drift(t, np.zeros((3, 3))) - model.gyro_turn_on_b
    np.testing.assert_allclose(np.abs(drift) / DEG_PER_H,
                               2.0 * np.exp(-t / 100.0)[:, None] * np.ones((1, 3)), rtol=1e-12)


def test_misalignment_and_scale_factor_act_on_true_rotation():
    """Turntable, no noise: each output axis integrates M_g times the true rotation (to one pulse),
    e.g. x picks up M_xz * theta_z from the indexing about z."""
    cfg = simulator_config({'scenario': 'turntable', 'duration_s': 130.0, 'turntable_dwell_s': 1.0,
                       'gyro_arw_deg_per_sqrt_h': 0.0, 'gyro_gm_sigma_deg_per_h': 0.0,
                       'gyro_turn_on_drift_explicit': True,
                       'gyro_turn_on_drift_b_deg_per_h': [0.0, 0.0, 0.0],
                       'gyro_misalignment_arcsec': [0.0, 300.0, 0.0, -200.0, 0.0, 0.0],
                       'gyro_scale_factor_ppm': [0.0, 0.0, 1000.0], 'gps_enabled': False})
    run = simulate_all(cfg, full_rate_truth=True)
    m_g = misalignment_matrix(cfg.gyro.scale_factor, cfg.gyro.misalignment_rad)
    measured = run.imu.dtheta_b.sum(axis=0)
    expected = m_g @ run.full.angle_b[-1]
    assert abs(run.full.angle_b[-1, 2]) > 20.0            # ~26 index steps of 90 deg
    assert np.all(np.abs(measured - expected) < cfg.gyro.pulse_weight_rad)
    assert abs(measured[0] - run.full.angle_b[-1, 0] - 300 * ARCSEC * run.full.angle_b[-1, 2]) < 1e-4


@pytest.mark.slow
def test_accelerometer_bias_vrw_and_scale_factor(static_hour):
    """dv_out - M_a dv_true - bias dt is white with sigma VRW sqrt(dt) (1 %), mean zero; the bias
    has the configured turn-on magnitude (random sign)."""
    cfg, run = static_hour
    m_a = misalignment_matrix(cfg.accel.scale_factor, cfg.accel.misalignment_rad)
    resid = run.imu.dv_b - run.full.dv_b @ m_a.T - run.full.accel_bias_b * 1e-3
    sigma = cfg.accel.vrw_mps_sqrt_s * np.sqrt(1e-3)
    assert np.all(np.abs(resid.std(axis=0) / sigma - 1.0) < 0.01)
    assert np.all(np.abs(resid.mean(axis=0)) < 5 * sigma / np.sqrt(resid.shape[0]))
    lag1 = np.sum(resid[1:] * resid[:-1], axis=0) / np.sum(resid * resid, axis=0)
    assert np.all(np.abs(lag1) < 5 / np.sqrt(resid.shape[0]))
    bias = run.full.accel_bias_b
    turn_on = bias.mean(axis=0)
    assert np.all(np.abs(np.abs(turn_on) - cfg.accel.turn_on_bias_mps2)
                  < 5 * cfg.accel.gm_sigma_mps2)
