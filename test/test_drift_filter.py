"""Drift filter: open/closed loop equivalence, efficiency against the physical limit, motion handling."""
import numpy as np
import pytest

from limu_damping.core.common.robust.influence import RobustScheme
from limu_damping.core.primary.drift_filter import DriftFilter, DriftModel

DEG_H = np.pi / 180 / 3600
ARW = 0.003 * np.pi / 180 / 60          # 0.003 deg/sqrt(h) in rad/sqrt(s)
OMEGA_AXIS = 7.292115e-5 * np.sin(np.radians(55.75))


def _epoch_angles(seed, n_epochs, T, drift, r_sigma):
    """Angle of one channel at epoch ends: Earth rate + constant drift + ARW + white reading error."""
    rng = np.random.default_rng(seed)
    t = T * np.arange(n_epochs + 1)
    walk = np.concatenate(([0.0], np.cumsum(rng.normal(0.0, ARW * np.sqrt(T), n_epochs))))
    return t, (OMEGA_AXIS + drift) * t + walk + rng.normal(0.0, r_sigma, t.size)


def _model(**kw):
    base = dict(arw=ARW, gm_sigma=0.01 * DEG_H, gm_tau=1800.0, initial_sigma=1.0 * DEG_H, gauss_markov=False)
    base.update(kw)
    return DriftModel(**base)


def _run(t, theta, K, kind='huber', r_sigma=1e-6, stationary=None):
    f = DriftFilter(_model(), K, RobustScheme(kind), 'joseph')
    applied = 0.0                     # integral of the compensation already applied to the channel
    comp = 0.0
    totals = []
    for k in range(t.size):
        if k:
            applied += comp * (t[k] - t[k - 1])
        stat = True if stationary is None else bool(stationary[k])
        comp += f.epoch(t[k], theta[k] - applied, stat, OMEGA_AXIS, r_sigma ** 2)
        totals.append(f.drift)
    return np.array(totals), f


@pytest.mark.parametrize('kind', ['none', 'huber'])
def test_open_and_closed_loop_agree_on_linear_model(kind):
    t, theta = _epoch_angles(1, 300, 2.0, 0.3 * DEG_H, 1e-6)
    ref, fo = _run(t, theta, 0.0, kind)
    for K in (1.0, 0.5):
        tot, fc = _run(t, theta, K, kind)
        assert np.max(np.abs(tot - ref)) < 1e-9 * 0.3 * DEG_H
        assert fc.sigma == pytest.approx(fo.sigma, rel=1e-12)
    assert fo.compensation == 0.0


def test_drift_error_near_physical_limit_after_600s():
    # constant drift under ARW only: sigma_opt = N / sqrt(T) = 0.0073 deg/h at 600 s
    # (docs/algorithms.md, Drift filter)
    bound = ARW / np.sqrt(600.0)
    errs, sigmas = [], []
    for seed in range(60):
        drift = (0.1 + 0.4 * (seed % 5) / 4) * DEG_H
        t, theta = _epoch_angles(100 + seed, 300, 2.0, drift, 2e-7)
        tot, f = _run(t, theta, 1.0, r_sigma=2e-7)
        errs.append(tot[-1] - drift)
        sigmas.append(f.sigma)
    rms = np.sqrt(np.mean(np.square(errs)))
    # 60 draws: the RMS of N(0, s^2) is within +-25 % of s with > 99 % probability; the filter's own
    # model adds the Gauss-Markov random walk and reading noise (~5 %)
    assert 0.75 < rms / bound < 1.35
    assert 0.95 < np.mean(sigmas) / bound < 1.25               # its covariance tells the truth too


def test_motion_holds_estimate_and_restarts_reference():
    t, theta = _epoch_angles(9, 300, 2.0, 0.2 * DEG_H, 1e-6)
    moving = (t > 200) & (t < 300)
    theta = theta + np.where(t >= 300, 1.234, 0.0) + np.where(moving, 5.0 * np.sin(t), 0.0)
    tot, f = _run(t, theta, 1.0, stationary=~moving)
    k0, k1 = np.searchsorted(t, 200.0), np.searchsorted(t, 300.0)
    held = tot[k0 + 1:k1]
    assert np.all(held == held[0])                              # estimate held while moving
    assert abs(tot[-1] - 0.2 * DEG_H) < 4 * f.sigma             # the 1.234 rad offset did no harm
    assert f.n_rejected == 0


def test_outlier_epoch_is_rejected():
    t, theta = _epoch_angles(4, 200, 2.0, 0.2 * DEG_H, 1e-6)
    theta[120] += 1e-3                                          # a gross reading error
    tot, f = _run(t, theta, 1.0, kind='hampel')
    clean, _ = _run(*_epoch_angles(4, 200, 2.0, 0.2 * DEG_H, 1e-6), 1.0, kind='hampel')
    assert f.n_rejected >= 1
    assert abs(tot[-1] - clean[-1]) < 0.2 * f.sigma


def test_gauss_markov_transition():
    m = _model(gauss_markov=True)
    Phi, Q = m.transition(2.0)
    assert Phi[1, 1] == pytest.approx(np.exp(-2.0 / 1800.0))
    assert np.all(np.linalg.eigvalsh(Q) > 0)
    with pytest.raises(ValueError):
        DriftFilter(m, 1.5, RobustScheme('huber'), 'joseph')


def _state(f):
    # repr: exact for floats and equal for nan
    last = None if f.last is None else tuple(repr(float(v)) for v in (
        f.last.innovation, f.last.alpha, f.last.beta, f.last.weight, f.last.rejected, f.last.outlier,
        f.last.reacquired, f.last.scale))
    r = f.robust
    return (f.x.tobytes(), f.cov.P.tobytes(), f.compensation, f.t_ref, f.theta_ref, f.n_updates,
            f.n_rejected, last, r.consecutive_outliers, r.n_outliers, r.n_reacquisitions, r.n_updates,
            tuple(r._abs_beta))


@pytest.mark.parametrize('kind', ['huber', 'hampel', 'chi2', 'none'])
@pytest.mark.parametrize('gm', [False, True])
def test_joseph_fast_path_bit_identical_to_scalar_update(kind, gm):
    # the two-state Python-float epoch == the general path through Covariance/scalar_update, bit for
    # bit, through outliers, a true jump (re-acquisition), the MAD guard, motion, unknown attitude,
    # a repeated stamp and an irregular epoch length
    t, theta = _epoch_angles(11, 400, 2.0, 0.3 * DEG_H, 1e-6)
    t[200:] += 0.37
    t[150] = t[149]
    theta[60] += 5e-5
    theta[90:97] += np.linspace(2e-4, 3e-4, 7)                  # a run of outliers
    theta[300:] += 2e-3                                          # a true jump: re-acquisition
    stationary = np.ones(t.size, bool)
    stationary[120:130] = False
    omega = np.full(t.size, OMEGA_AXIS)
    omega[250] = np.nan
    fast, ref = [DriftFilter(_model(gauss_markov=gm), 0.7,
                             RobustScheme(kind, mad_window=15, max_rejections=3), 'joseph')
                 for _ in range(2)]
    R = (1e-6 * (1.0 + 0.5 * np.sin(t))) ** 2
    seen = set()
    for k in range(t.size):
        dc_f = fast.epoch(t[k], theta[k], bool(stationary[k]), omega[k], R[k])
        dc_r = ref._epoch_general(t[k], theta[k], bool(stationary[k]), omega[k], R[k])
        assert dc_f == dc_r
        assert _state(fast) == _state(ref), k
        if fast.last is not None:
            seen.add((fast.last.rejected, fast.last.reacquired, fast.last.scale > 1.0))
        assert fast.sigma == float(np.sqrt(max(ref.cov.diag[1], 0.0)))
    # the cases were exercised: outliers, a re-acquisition, the MAD guard acting, rejections
    assert fast.robust.n_outliers > 0 and fast.robust.n_reacquisitions > 0
    assert any(sc for _, _, sc in seen)
    assert any(rej for rej, _, _ in seen) == (kind in ('hampel', 'chi2'))


def test_joseph_fast_path_bad_R_matches_general():
    # a non-finite R: the general path raises in the reference reset, the fast path does the same;
    # a negative R after the reference: both skip the update identically
    for R_bad, at in ((np.nan, 0), (-1.0, 3)):
        fast, ref = [DriftFilter(_model(), 1.0, RobustScheme('huber'), 'joseph') for _ in range(2)]
        for k in range(6):
            R = R_bad if k == at else 1e-12
            outs = []
            for fn in (fast.epoch, ref._epoch_general):
                try:
                    outs.append(fn(2.0 * k, 1e-7 * k, True, OMEGA_AXIS, R))
                except ValueError:
                    outs.append('raised')
            assert outs[0] == outs[1]
            assert _state(fast) == _state(ref)
