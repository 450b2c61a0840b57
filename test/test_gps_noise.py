"""Online GPS noise estimate (core/secondary/gps_noise.py): the configured split when off, bounds,
outliers left out, the share following the innovations' whiteness, and on simulated drives (white and
correlated GPS noise) normalised innovations within 10 % of 1."""
import numpy as np
import pytest

from limu_damping.core.secondary.gps_noise import GpsNoiseEstimator
from limu_damping.core.secondary.processor import SecondaryProcessor
from limu_damping.core.sim.simulator import simulate_all
from limu_damping.params.secondary import secondary_config
from limu_damping.params.simulator import simulator_config

GM = [1.77, 1.77, 2.83]
SIG = np.array([2.5, 2.5, 4.0])


def _feed(est, u_rows, t0=0, dt=1_000_000_000, left_out=None, true_var=None):
    """Innovations ``u_rows`` (normalised by sigma 1), or with ``true_var`` (3,) errors of that variance
    normalised by the estimator's own total (what the filter's S does when the fix noise dominates)."""
    for k, u in enumerate(u_rows):
        white = est.white_sigma(SIG)
        sigma = np.ones(3)
        if true_var is not None:
            sigma = np.sqrt(white ** 2 + est.gm_sigma() ** 2)
            u = np.asarray(u) * np.sqrt(true_var)
        bad = np.zeros(3, bool) if left_out is None else left_out[k]
        est.add(t0 + k * dt, u, sigma, bad)


def test_off_is_the_configured_split():
    est = GpsNoiseEstimator(GM, adaptive=False)
    np.testing.assert_allclose(est.white_sigma(SIG), np.sqrt(np.maximum(SIG ** 2 - np.square(GM),
                                                                        (0.3 * SIG) ** 2)))
    np.testing.assert_allclose(est.gm_sigma(), GM)
    _feed(est, 5.0 * np.ones((200, 3)))
    np.testing.assert_allclose(est.gm_sigma(), GM)
    est = GpsNoiseEstimator(np.zeros(3), adaptive=False)          # no GPS error states
    np.testing.assert_allclose(est.white_sigma(SIG), SIG)


def test_level_moves_within_bounds_and_ignores_outliers():
    rng = np.random.default_rng(3)
    # innovations twice their predicted size: the level rises, bounded by the sigma ratio 5 (s <= 25)
    est = GpsNoiseEstimator(GM, window=50, min_samples=10)
    _feed(est, 2.0 * rng.standard_normal((400, 3)))
    assert est.scale[0] == pytest.approx(25.0) and est.scale[2] == pytest.approx(25.0)
    est = GpsNoiseEstimator(GM, window=50, min_samples=10)
    _feed(est, 0.1 * rng.standard_normal((400, 3)))
    assert est.scale[0] == pytest.approx(0.04)
    # errors of 1.5 times the reported variance, 10 % outliers of 40 sigma, flagged or not: the level
    # converges to 1.5 (within 15 %) all the same
    for flag in (True, False):
        est = GpsNoiseEstimator(GM, window=120, min_samples=30)
        u = rng.standard_normal((1000, 3))
        out = rng.random(1000) < 0.1
        u[out] += 40.0 * np.sign(rng.standard_normal((out.sum(), 3)))
        _feed(est, u, left_out=np.repeat(out[:, None], 3, axis=1) if flag else None,
              true_var=1.5 * SIG ** 2)
        assert abs(est.scale[0] / 1.5 - 1) < 0.15 and abs(est.scale[2] / 1.5 - 1) < 0.15, (flag, est.scale)
    # stats for /diagnostics: the white and correlated sigmas keep the total
    s = est.stats()
    tot = np.square(s['sigma_white_enu_m']) + np.square(s['sigma_correlated_enu_m'])
    np.testing.assert_allclose(tot, est.scale * SIG ** 2)


def test_share_follows_the_whiteness_of_the_innovations():
    rng = np.random.default_rng(4)
    n = 1500
    # alternating innovations (the error states absorb white noise): the share falls to 0
    est = GpsNoiseEstimator(GM)
    u = rng.standard_normal((n, 3))
    u = np.abs(u) * np.where(np.arange(n) % 2 == 0, 1.0, -1.0)[:, None]
    _feed(est, u)
    assert est.share == 0.0
    # alike consecutive innovations (unmodelled correlation): it rises to its bound
    est = GpsNoiseEstimator(GM, share_max=0.8)
    e = np.zeros(3)
    rows = []
    for _ in range(n):
        e = 0.95 * e + np.sqrt(1 - 0.95 ** 2) * rng.standard_normal(3)
        rows.append(e.copy())
    _feed(est, rows)
    assert est.share == pytest.approx(0.8)
    # a gap breaks the consecutive pairs
    est = GpsNoiseEstimator(GM)
    _feed(est, np.ones((100, 3)), dt=5_000_000_000)
    _feed(est, -np.ones((1, 3)), t0=10 ** 12)
    assert len(est._agree) == 99


def test_bad_parameters():
    with pytest.raises(ValueError, match='GPS noise'):
        GpsNoiseEstimator(GM, window=1)
    with pytest.raises(ValueError, match='GPS noise'):
        GpsNoiseEstimator(GM, share_max=1.0)


# -- on simulated drives ------------------------------------------------------------------------------

DURATION = 600.0
SEED = 21          # the estimator's window and bounds were chosen on seed 3; this seed is held out


def _drive(gm_fraction, outliers=True):
    sim = simulate_all(simulator_config({
        'scenario': 'vehicle', 'duration_s': DURATION, 'seed': SEED,
        'gps_pos_gm_fraction': gm_fraction, 'gps_outage_windows_s': [0.0, 0.0],
        'gps_outlier_probability': 0.03 if outliers else 0.0}))
    lla0 = sim.truth.lla[0]
    sec = SecondaryProcessor(secondary_config({'initial_lat_deg': float(np.degrees(lla0[0])),
                                               'initial_lon_deg': float(np.degrees(lla0[1])),
                                               'initial_alt_m': float(lla0[2])}), record=True)
    g = sim.gps
    sec.add_gps_fix(g.t_ns, g.lla, g.sigma_pos_enu, g.status)
    sec.add_gps_vel(g.t_ns, g.vel_n, g.sigma_vel)
    sec.add_imu(sim.imu.t_ns, sim.imu.dtheta_b, sim.imu.dv_b)
    bad = {int(t) for t, o in zip(g.t_ns, g.outlier) if o}
    half = int(sim.imu.t_ns[0] + (sim.imu.t_ns[-1] - sim.imu.t_ns[0]) // 2)
    nis = np.array([n for (ts, kind, _, _, _, n) in sec.innovations()
                    if kind == 'pos' and int(ts) not in bad and ts > half])
    return float(np.sqrt(nis.mean() / 3.0)), sec.diagnostics()['gps_noise']


@pytest.fixture(scope='module')
def drives():
    return {'white': _drive(0.0), 'white_clean': _drive(0.0, outliers=False),
            'correlated': _drive(0.5)}


@pytest.mark.slow
@pytest.mark.parametrize('name', ['white', 'correlated'])
def test_normalised_innovations_within_10_percent_of_one(drives, name):
    """Second half of a 600 s drive, fixes without a simulated outlier: RMS of the normalised
    position innovation sqrt(mean NIS / 3) within [0.9, 1.1] (the configured split, white GPS:
    1.33 on seed 3)."""
    rms, est = drives[name]
    assert 0.9 <= rms <= 1.1, (name, rms, est)
    assert est['adaptive'] and est['updates_used'] > 400
    assert 0.2 <= np.sqrt(est['scale_h']) <= 5.0 and 0.0 <= est['share_correlated'] <= 0.9


@pytest.mark.slow
def test_outliers_do_not_inflate_the_estimate(drives):
    """3 % outliers of 30 m: the estimated horizontal and vertical sigmas within 10 % of the same
    drive's without outliers; white GPS pulls the correlated share below its configured 0.5."""
    _, est = drives['white']
    _, ref = drives['white_clean']
    for k in ('scale_h', 'scale_v'):
        assert abs(np.sqrt(est[k] / ref[k]) - 1.0) < 0.10, (k, est[k], ref[k])
    assert est['share_correlated'] < 0.4 and ref['share_correlated'] < 0.4
