"""Strapdown mechanization: stationary free-inertial accuracy, Schuler theory, streaming == batch."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from limu_damping.core.common import earth
from limu_damping.core.secondary.mechanization import Strapdown, coning_sculling, stationary_increments

LLA0 = np.array([np.radians(55.75), np.radians(37.62), 150.0])


def test_static_hour_stays_at_start():
    """Error-free stationary increments (100 Hz, 1 h): the free-inertial solution must not move.

    Measured drift here (T = 0.1 s major interval): 1.2e-4 m horizontal (second-order truncation of the
    velocity frame correction, O(zeta^2 f T) per step, Schuler-bounded), vertical 3.7e-3 m
    (rounding amplified by the unstable vertical channel, e-folding ~ sqrt(R/2g) = 570 s), attitude
    < 1e-10 rad. At 1 kHz with K = 10 (T = 10 ms) the horizontal drift is 1e-9 m, vertical 2e-5 m.
    """
    q0 = Rotation.from_euler('ZYX', [30.0, 2.0, -1.0], degrees=True).as_quat()
    dt = 0.01
    th, dv = stationary_increments(LLA0, q0, dt, 360_000)
    sd = Strapdown(LLA0, np.zeros(3), q0, minor_per_major=10)
    out = sd.run(th, dv, dt)
    assert out.t[-1] == pytest.approx(3600.0, rel=1e-12)
    enu = earth.lla_to_enu(out.lla, LLA0)
    assert np.abs(enu[:, :2]).max() < 1e-3
    assert np.abs(enu[:, 2]).max() < 2e-2
    assert np.abs(out.vel_n).max() < 1e-6 * 100
    att_err = (Rotation.from_quat(out.quat_nb[-1]) * Rotation.from_quat(q0).inv()).magnitude()
    assert att_err < 1e-9


def test_gyro_drift_gives_schuler_error():
    """A constant drift eps about body x (= East for identity attitude) excites the Schuler loop.

    Single-channel theory: dv_N = -R eps (1 - cos w_s t), dr_N = -R eps (t - sin(w_s t)/w_s),
    short-time limit -g eps t^3 / 6. Earth-rate cross-coupling (Omega t ~ 0.4 rad at 84 min) is not in
    the theory, hence the tolerances: 2 % of the velocity peak, 1.5 % on position.
    """
    q0 = np.array([0.0, 0.0, 0.0, 1.0])
    dt = 0.01
    t_s = 5200.0                                   # a little over the Schuler period here
    th, dv = stationary_increments(LLA0, q0, dt, int(t_s / dt) + 100)
    eps = np.radians(0.01) / 3600.0
    th[:, 0] += eps * dt
    out = Strapdown(LLA0, np.zeros(3), q0, minor_per_major=10).run(th, dv, dt)
    r = np.sqrt(np.prod(earth.principal_radii(LLA0[0]))) + LLA0[2]
    g = float(earth.gravity_magnitude(LLA0[0], LLA0[2]))
    w_s = np.sqrt(g / r)
    assert 2 * np.pi / w_s == pytest.approx(84.4 * 60, rel=2e-3)
    t = out.t
    vn_theory = -r * eps * (1 - np.cos(w_s * t))
    peak = 2 * r * eps
    early = t < 2000.0
    assert np.abs(out.vel_n[early, 1] - vn_theory[early]).max() < 0.01 * peak
    assert np.abs(out.vel_n[:, 1] - vn_theory).max() < 0.04 * peak
    # the velocity error returns to ~zero after one Schuler period
    i_end = np.searchsorted(t, 2 * np.pi / w_s)
    assert abs(out.vel_n[i_end, 1]) < 0.02 * peak
    enu = earth.lla_to_enu(out.lla, LLA0)
    i300 = np.searchsorted(t, 300.0)
    assert enu[i300, 1] == pytest.approx(-g * eps * t[i300] ** 3 / 6, rel=0.015)
    i1200 = np.searchsorted(t, 1200.0)
    assert enu[i1200, 1] == pytest.approx(-r * eps * (t[i1200] - np.sin(w_s * t[i1200]) / w_s),
                                          rel=0.015)


def _dynamic_increments(n, dt, seed=7):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    w = np.stack([0.3 * np.sin(2 * np.pi * 0.7 * t), 0.2 * np.cos(2 * np.pi * 1.3 * t),
                  0.1 + 0.05 * np.sin(t)], axis=1)
    f = np.stack([0.5 * np.sin(t), 0.3 * np.cos(0.5 * t), 9.81 + 0.1 * np.sin(3 * t)], axis=1)
    return w * dt + 1e-6 * rng.standard_normal((n, 3)), f * dt


def test_streaming_equals_batch_bit_for_bit():
    th, dv = _dynamic_increments(2003, 1e-3)
    q0 = Rotation.from_euler('z', 40, degrees=True).as_quat()
    batch = Strapdown(LLA0, [10.0, 5.0, 0.0], q0, minor_per_major=10)
    out = batch.run(th, dv, 1e-3)
    stream = Strapdown(LLA0, [10.0, 5.0, 0.0], q0, minor_per_major=10)
    lla_s = []
    for i in range(th.shape[0]):
        if stream.step(th[i], dv[i], 1e-3):
            lla_s.append(stream.lla)
    assert len(lla_s) == out.lla.shape[0] == 200
    assert np.array_equal(np.array(lla_s), out.lla)
    assert np.array_equal(stream.quat_nb, batch.quat_nb)
    assert np.array_equal(stream.vel_n, batch.vel_n)
    assert stream.pending == batch.pending == 3
    # chunked batch (odd chunk sizes) equals one-shot
    chunked = Strapdown(LLA0, [10.0, 5.0, 0.0], q0, minor_per_major=10)
    for a, b in [(0, 7), (7, 1500), (1500, 2003)]:
        chunked.run(th[a:b], dv[a:b], 1e-3)
    assert np.array_equal(chunked.lla, batch.lla)


def test_two_speed_matches_per_sample():
    """K = 10 (two-speed) and K = 1 (per-sample) agree on a dynamic profile to integration accuracy."""
    th, dv = _dynamic_increments(20_000, 1e-3)
    a = Strapdown(LLA0, [10.0, 0.0, 0.0], [0, 0, 0, 1.0], minor_per_major=1)
    b = Strapdown(LLA0, [10.0, 0.0, 0.0], [0, 0, 0, 1.0], minor_per_major=10)
    a.run(th, dv, 1e-3)
    b.run(th, dv, 1e-3)
    att = (Rotation.from_quat(a.quat_nb) * Rotation.from_quat(b.quat_nb).inv()).magnitude()
    assert att < 1e-6
    assert np.abs(a.vel_n - b.vel_n).max() < 1e-3
    assert np.abs(earth.lla_to_enu(a.lla, b.lla)).max() < 1e-2


def test_coning_term_per_sample_form():
    """With K = 1 the rotation vector is dth_k + dth_{k-1} x dth_k / 12."""
    rng = np.random.default_rng(3)
    th = rng.normal(0, 1e-3, (5, 1, 3))
    dv = rng.normal(0, 1e-2, (5, 1, 3))
    phi, _ = coning_sculling(th, dv, np.zeros(3), np.zeros(3))
    prev = np.concatenate([np.zeros((1, 3)), th[:-1, 0]])
    np.testing.assert_allclose(phi, th[:, 0] + np.cross(prev, th[:, 0]) / 12, rtol=0, atol=1e-18)


def test_bad_input():
    with pytest.raises(ValueError):
        Strapdown(LLA0, np.zeros(3), [0, 0, 0, 1.0], minor_per_major=0)
    with pytest.raises(ValueError):
        Strapdown(LLA0, [np.nan, 0, 0], [0, 0, 0, 1.0])


def test_simulator_vehicle_truth_is_reproduced():
    """Error-free increments of the simulator's vehicle drive (turns, stops, rocking) integrate to
    its truth: measured 1.7 mm and < 1 urad after 600 s with K = 10; here 240 s."""
    from limu_damping.core.sim.simulator import simulate_all
    from limu_damping.params.simulator import simulator_config
    sim = simulate_all(simulator_config({'scenario': 'vehicle', 'duration_s': 240.0, 'seed': 2,
                                    'gps_enabled': False}), full_rate_truth=True)
    tr, ft = sim.truth, sim.full
    # the vehicle rests at the start, so the truth at its first stamp is the state at t = 0
    sd = Strapdown(tr.lla[0], tr.vel_n[0], tr.quat_nb[0], minor_per_major=10)
    out = sd.run(ft.dtheta_b, ft.dv_b, 1e-3)
    t_major = ft.t_ns[out.sample_index - 1]
    idx = np.searchsorted(tr.t_ns, t_major)
    ok = idx < tr.t_ns.size
    ok[ok] &= tr.t_ns[idx[ok]] == t_major[ok]
    assert ok.sum() > 2000 and np.ptp(tr.vel_n[:, 0]) > 5.0          # it really drove
    dpos = earth.lla_to_enu(out.lla[ok], tr.lla[0]) - earth.lla_to_enu(tr.lla[idx[ok]], tr.lla[0])
    assert np.abs(dpos).max() < 0.02
    assert np.abs(out.vel_n[ok] - tr.vel_n[idx[ok]]).max() < 1e-3
    att = (Rotation.from_quat(out.quat_nb[ok]) * Rotation.from_quat(tr.quat_nb[idx[ok]]).inv()).magnitude()
    assert att.max() < 1e-5
