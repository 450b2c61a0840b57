"""GPS model: noise statistics, outlier rate, steps, outage windows, honest sigmas, lever arm."""
import numpy as np
import pytest

from limu_damping.core.common import earth
from limu_damping.core.sim.gps_model import NOISE_SOURCES, STATUS_FIX, GpsModel, in_windows
from limu_damping.core.sim.simulator import simulate_all
from limu_damping.params.simulator import simulator_config

LLA0 = np.array([np.deg2rad(55.75), np.deg2rad(37.62), 150.0])


def _model(overrides, seed=0):
    cfg = simulator_config(overrides)
    seqs = np.random.SeedSequence(seed).spawn(len(NOISE_SOURCES))
    return cfg, GpsModel(cfg.gps, {k: np.random.default_rng(s) for k, s in zip(NOISE_SOURCES, seqs)})


def _static_fixes(model, n, rate_hz):
    t_ns = (np.arange(1, n + 1) * (1e9 / rate_hz)).astype(np.int64)
    lla = np.tile(LLA0, (n, 1))
    return t_ns, model.measure(t_ns, lla, np.zeros((n, 3)))


def test_white_plus_gm_noise_statistics():
    """20 h at 1 Hz (1200 GM correlation times): per-axis sigma within 5 %, lag-1 s correlation
    = gm_fraction * exp(-1/tau) within 0.03, velocity sigma within 2 %; sigmas reported honestly."""
    cfg, model = _model({'gps_outlier_probability': 0.0, 'gps_outage_windows_s': [0.0, 0.0],
                         'gps_pos_gm_fraction': 0.6, 'gps_pos_gm_tau_s': 60.0})
    n = 72000
    _, fixes = _static_fixes(model, n, 1.0)
    err = earth.lla_to_enu(fixes.lla, LLA0)
    sig = np.array([2.5, 2.5, 4.0])
    assert np.all(np.abs(err.std(axis=0) / sig - 1.0) < 0.05)
    x = err / err.std(axis=0)
    lag1 = np.sum(x[1:] * x[:-1], axis=0) / np.sum(x * x, axis=0)
    assert np.all(np.abs(lag1 - 0.6 * np.exp(-1.0 / 60.0)) < 0.03), lag1
    assert np.all(np.abs(fixes.vel_n.std(axis=0) / 0.05 - 1.0) < 0.02)
    np.testing.assert_array_equal(fixes.sigma_pos_enu, np.tile(sig, (n, 1)))
    np.testing.assert_array_equal(fixes.sigma_vel, np.full((n, 3), 0.05))
    assert np.all(fixes.status == STATUS_FIX) and not fixes.outlier.any()


def test_outlier_rate_and_magnitude():
    """P = 0.03 over 36000 fixes: count within 4 binomial sigma; outlier errors are ~30 m in
    size (30 m +- the 2.5-4 m noise), the others are not."""
    cfg, model = _model({'gps_outage_windows_s': [0.0, 0.0], 'gps_pos_gm_fraction': 0.0})
    n, p = 36000, 0.03
    _, fixes = _static_fixes(model, n, 10.0)
    k = fixes.outlier.sum()
    assert abs(k - n * p) < 4.0 * np.sqrt(n * p * (1 - p)), k
    size = np.linalg.norm(earth.lla_to_enu(fixes.lla, LLA0), axis=1)
    assert abs(np.median(size[fixes.outlier]) - 30.0) < 3.0
    assert np.percentile(size[~fixes.outlier], 99) < 20.0


def test_steps_and_outage_windows_as_configured():
    cfg, model = _model({'gps_outlier_probability': 0.0, 'gps_pos_sigma_h_m': 0.1,
                         'gps_pos_sigma_v_m': 0.1, 'gps_pos_gm_fraction': 0.0,
                         'gps_step_windows_s': [100.0, 20.0, 300.0, 5.0],
                         'gps_step_magnitude_enu_m': [10.0, -5.0, 2.0],
                         'gps_outage_windows_s': [50.0, 30.0, 400.0, 60.5, 900.0, 0.0]})
    n, rate = 5000, 5.0
    t_ns, fixes = _static_fixes(model, n, rate)
    t = fixes.t_ns * 1e-9
    # outages: nothing inside [start, start + duration), every other grid time present
    assert not np.any(((t >= 50.0) & (t < 80.0)) | ((t >= 400.0) & (t < 460.5)))
    expected = t_ns[~in_windows(t_ns * 1e-9, [(50.0, 30.0), (400.0, 60.5)])]
    np.testing.assert_array_equal(fixes.t_ns, expected)
    assert len(fixes) == n - 30 * 5 - 303
    err = earth.lla_to_enu(fixes.lla, LLA0)
    in_step = in_windows(t, [(100.0, 20.0), (300.0, 5.0)])
    assert in_step.sum() == 125
    np.testing.assert_allclose(err[in_step].mean(axis=0), [10.0, -5.0, 2.0], atol=0.05)
    assert np.all(np.abs(err[~in_step]) < 1.0)


def test_outages_do_not_shift_later_noise():
    """The noise of a fix does not depend on whether earlier fixes fell into an outage."""
    _, with_outage = _model({'gps_outage_windows_s': [10.0, 30.0]}, seed=4)
    _, without = _model({'gps_outage_windows_s': [0.0, 0.0]}, seed=4)
    _, a = _static_fixes(with_outage, 100, 1.0)
    _, b = _static_fixes(without, 100, 1.0)
    keep = np.isin(b.t_ns, a.t_ns)
    assert keep.sum() == 70
    np.testing.assert_array_equal(a.lla, b.lla[keep])
    np.testing.assert_array_equal(a.outlier, b.outlier[keep])


def test_lever_arm_offsets_position_by_c_nb_l():
    from scipy.spatial.transform import Rotation
    _, model = _model({'gps_pos_sigma_h_m': 0.0, 'gps_pos_sigma_v_m': 0.0, 'gps_vel_sigma_mps': 0.0,
                       'gps_outlier_probability': 0.0, 'gps_outage_windows_s': [0.0, 0.0],
                       'gps_lever_arm_b_m': [1.0, 0.5, 2.0]})
    quat = Rotation.from_euler('z', 90, degrees=True).as_quat()[None]
    omega_eb_b = np.array([[0.0, 0.0, 0.1]])
    fix = model.measure(np.array([10 ** 9]), LLA0[None], np.zeros((1, 3)), quat, omega_eb_b)
    np.testing.assert_allclose(earth.lla_to_enu(fix.lla[0], LLA0), [-0.5, 1.0, 2.0], atol=1e-6)
    # velocity C_nb (omega x l) = Rz90 (0.1 z x (1, 0.5, 2)) = Rz90 (-0.05, 0.1, 0)
    np.testing.assert_allclose(fix.vel_n[0], [-0.1, -0.05, 0.0], atol=1e-12)


@pytest.mark.parametrize('rate_hz', [1.0, 10.0])
def test_simulator_gps_rate_truth_and_outages(rate_hz):
    """Through the simulator: fixes on the grid at the configured rate, none in the outage, the
    non-outlier fixes within 5 sigma of the true vehicle position."""
    cfg = simulator_config({'scenario': 'vehicle', 'duration_s': 200.0, 'gps_rate_hz': rate_hz,
                       'gps_outage_windows_s': [150.0, 20.0], 'vehicle_initial_stationary_s': 10.0,
                       'seed': 9})
    run = simulate_all(cfg)
    t = run.gps.t_ns * 1e-9
    assert len(run.gps) == int(round(180 * rate_hz))
    assert np.all(np.diff(run.gps.t_ns)[t[1:] < 150] == int(1e9 / rate_hz))
    assert not np.any((t >= 150.0) & (t < 170.0))
    truth_t = run.truth.t_ns
    idx = np.searchsorted(truth_t, run.gps.t_ns)
    assert np.array_equal(truth_t[idx], run.gps.t_ns)        # GPS on the truth grid
    err = np.array([earth.lla_to_enu(m, tr) for m, tr in zip(run.gps.lla, run.truth.lla[idx])])
    ok = ~run.gps.outlier
    assert np.all(np.abs(err[ok]) < 5.0 * run.gps.sigma_pos_enu[ok])
    assert np.linalg.norm(run.truth.vel_n, axis=1).max() > 5.0


def test_batch_size_does_not_change_the_fixes():
    _, one = _model({}, seed=6)
    _, chunked = _model({}, seed=6)
    t_ns, a = _static_fixes(one, 300, 1.0)
    lla = np.tile(LLA0, (300, 1))
    parts = [chunked.measure(t_ns[i:j], lla[i:j], np.zeros((j - i, 3)))
             for i, j in [(0, 1), (1, 50), (50, 51), (51, 300)]]
    np.testing.assert_array_equal(a.lla, np.concatenate([p.lla for p in parts]))
    np.testing.assert_array_equal(a.outlier, np.concatenate([p.outlier for p in parts]))
    np.testing.assert_array_equal(a.vel_n, np.concatenate([p.vel_n for p in parts]))
