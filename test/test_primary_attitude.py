"""The primary's Earth-rate invariant at any stop: the carried attitude, its uncertainty, attitude fixes
from outside (accepted, or rejected and counted), held estimates without an attitude, and the
stationarity test against the simulator's truth."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from limu_damping.core.primary import jit
from limu_damping.core.primary import motion as mo
from limu_damping.core.primary.attitude import AttitudeFix
from limu_damping.core.primary.processor import PrimaryProcessor
from limu_damping.core.sim.simulator import simulate_all
from limu_damping.params.primary import primary_config
from limu_damping.params.simulator import simulator_config

DEG_H = np.pi / 180 / 3600


def _sim(scenario, duration, seed, **kw):
    return simulate_all(simulator_config({'scenario': scenario, 'duration_s': float(duration),
                                          'seed': seed, **kw}), full_rate_truth=False)


def _run(run, fixes=(), **params):
    """The primary over a simulated run; ``fixes``: ``(t_feed_ns, AttitudeFix)``, each fed before the
    first sample stamped at or after ``t_feed_ns``. Returns the processor and its epochs."""
    p = PrimaryProcessor(primary_config(params))
    imu = run.imu
    events = []
    fx = sorted(fixes, key=lambda f: f[0])
    bounds = sorted({0, imu.t_ns.size} | {int(np.searchsorted(imu.t_ns, t)) for t, _ in fx})
    k = 0
    for a, b in zip(bounds[:-1], bounds[1:]):
        while k < len(fx) and fx[k][0] <= imu.t_ns[a]:
            p.add_attitude_fix(fx[k][1])
            k += 1
        for j in range(a, b, 100_000):
            e = min(j + 100_000, b)
            events += p.process(imu.t_ns[j:e], imu.dtheta_b[j:e], imu.dv_b[j:e]).drift_events
    return p, events


def _drift_error(run, events):
    t = np.array([e.t_ns for e in events])
    d = np.array([e.drift_b for e in events])
    tr = run.truth
    true = np.array([np.interp(t, tr.t_ns, tr.gyro_drift_b[:, k]) for k in range(3)]).T
    return t, (d - true) / DEG_H


@pytest.fixture(scope='module')
def turntable():
    # indexing by 90 deg about body z every 60 s: stops at four headings
    return _sim('turntable', 400.0, 11)


def test_motion_kernel_equals_python_and_scipy():
    rng = np.random.default_rng(3)
    d = rng.normal(0, 2e-3, (5000, 3))
    d[::97] *= 80.0                                            # a few beyond the series range
    v = rng.normal(0, 1e-2, (5000, 3))
    s_py = mo.new_state()
    mo.step_rows(s_py, d, v, 100, True, compiled=False)
    if jit.HAVE_NUMBA:
        s_c = mo.new_state()
        mo.step_rows(s_c, d[:1234], v[:1234], 100, True, compiled=True)
        mo.step_rows(s_c, d[1234:], v[1234:], 100, True, compiled=True)
        assert s_c == s_py                                      # bit for bit, any split
    R = Rotation.identity()
    for row in d:
        R = R * Rotation.from_rotvec(row)
    q = np.array(s_py[1:4] + s_py[:1])
    assert min(np.abs(q - R.as_quat()).max(), np.abs(q + R.as_quat()).max()) < 1e-12
    assert s_py[mo.BINS] == 50.0
    bins = d.reshape(50, 100, 3).sum(axis=1)
    assert np.allclose(s_py[mo.TH_SQ:mo.TH_SQ + 3], (bins ** 2).sum(axis=0), rtol=1e-12)


@pytest.mark.slow
def test_invariant_right_at_every_turntable_stop(turntable):
    p, ev = _run(turntable)
    _, err = _drift_error(turntable, ev)
    assert p.status()['attitude_in_use'] == 'carried'
    # stops at 0, 90, 180, 270 deg: the carried attitude keeps every axis right
    assert np.abs(err[30:]).max() < 0.1, np.abs(err[30:]).max(axis=0)
    assert np.abs(err[-1]).max() < 0.05
    # the attitude fixed at start-up: the horizontal axes go wrong by up to Omega cos(lat) (8.5 deg/h)
    _, ev0 = _run(turntable, attitude_carry=False)
    _, err0 = _drift_error(turntable, ev0)
    assert np.abs(err0[:, :2]).max() > 3.0


@pytest.mark.slow
def test_attitude_fix_used_and_bad_fixes_rejected_and_counted(turntable):
    tr = turntable.truth
    cov = tuple(map(tuple, np.diag([1e-5, 1e-5, 1e-4]) ** 2))
    # the bench wrong by 2 deg in heading: the horizontal invariants are off by ~0.3 deg/h
    wrong = dict(bench_heading_deg=2.0)
    _, ev_w = _run(turntable, **wrong)
    _, err_w = _drift_error(turntable, ev_w)
    sel = np.arange(4, tr.t_ns.size, 5)                        # a fix every 0.5 s
    good = [(int(tr.t_ns[i]), AttitudeFix(int(tr.t_ns[i]), tuple(tr.quat_nb[i]), cov, np.radians(55.75),
                                          0.0)) for i in sel]
    p, ev = _run(turntable, good, **wrong)
    _, err = _drift_error(turntable, ev)
    assert p.status()['attitude_in_use'] == 'fix'
    assert p.status()['attitude_fixes_used'] > 100
    assert np.abs(err_w[-1, :2]).max() > 0.08
    assert np.abs(err[-1]).max() < 0.05
    # stale, NaN and tilted-by-1-deg fixes: all rejected and counted; the result is the same as
    # with no fixes at all, bit for bit (the next source, the carried attitude, is used)
    tilt = Rotation.from_rotvec([np.radians(1.0), 0.0, 0.0])
    bad = []
    sel2 = np.arange(19, tr.t_ns.size, 20)                     # one an epoch, at its close
    still = np.array([tr.stationary[max(i - 40, 0):i + 40].all() for i in sel2])
    for i in sel2[still][5:40]:
        q = (tilt * Rotation.from_quat(tr.quat_nb[i])).as_quat()
        bad.append((int(tr.t_ns[i]), AttitudeFix(int(tr.t_ns[i]), tuple(q), cov)))
    t1, t2 = int(tr.t_ns[sel[-40]]), int(tr.t_ns[sel[-10]])
    bad.append((t1, AttitudeFix(t1, (np.nan, 0.0, 0.0, 1.0), cov)))
    # stamped 5 s before it arrives
    bad.append((t2, AttitudeFix(t2 - 5_000_000_000, tuple(tr.quat_nb[sel[-20]]), cov)))
    p_b, ev_b = _run(turntable, bad, **wrong)
    rej = p_b.status()['attitude_fixes_rejected']
    assert rej == {'nonfinite': 1, 'stale': 1, 'inconsistent': len(bad) - 2}
    assert p_b.status()['attitude_fixes_used'] == 0
    assert all(np.array_equal(a.drift_b, b.drift_b) for a, b in zip(ev_b, ev_w, strict=True))


def test_no_attitude_no_compensation_and_said_so():
    run = _sim('static', 60.0, 5)
    p, ev = _run(run, attitude_source='self_alignment', alignment_s=1e5)
    st = p.status()
    assert not st['attitude_known'] and st['attitude_in_use'] == 'unknown'
    assert all(h > 10 for h in st['invariant_held_epochs'])
    assert all(np.all(e.drift_b == 0.0) for e in ev)
    assert np.all(np.isinf(st['invariant_sigma_rad_s']))


@pytest.mark.slow
def test_heading_uncertainty_weighs_the_horizontal_axes():
    run = _sim('static', 600.0, 4, heading_deg=30.0)
    # bench heading 1 deg off: Omega_N * 1 deg = 0.15 deg/h of invariant error on the horizontal axes
    p, ev = _run(run, bench_heading_deg=31.0, bench_heading_sigma_deg=1.0)
    _, err = _drift_error(run, ev)
    sig = np.array(ev[-1].sigma_b) / DEG_H
    b_sig = np.array(p.status()['invariant_sigma_rad_s']) / DEG_H
    assert np.all(b_sig[:2] > 0.05) and b_sig[2] < 1e-3      # the vertical axis needs no heading
    assert np.all(sig[:2] >= 0.9 * b_sig[:2])                  # never more precise than the attitude
    assert np.all(np.abs(err[-1]) < 3.0 * sig + 1e-3)          # not confidently wrong
    # an attitude beyond the hold threshold: the horizontal axes are held, the vertical one is used
    p2, ev2 = _run(run, bench_heading_deg=31.0, bench_heading_sigma_deg=20.0,
                   invariant_max_sigma_deg_per_h=1.0)
    held = p2.status()['invariant_held_epochs']
    assert held[0] > 100 and held[1] > 100 and held[2] == 0
    _, err2 = _drift_error(run, ev2)
    assert abs(err2[-1, 2]) < 0.05


def _motion_epochs(run, events):
    """Per epoch: whether the truth moved anywhere in it (any truth sample not at rest)."""
    t = np.array([e.t_ns for e in events])
    st = np.array([e.stationary for e in events])
    tr = run.truth
    prev = np.concatenate(([0], t[:-1]))
    i0 = np.searchsorted(tr.t_ns, prev, side='right')
    i1 = np.searchsorted(tr.t_ns, t, side='right')
    moving = np.array([not tr.stationary[a:b].all() for a, b in zip(i0, i1)])
    return st, moving


def _true_stops(moving):
    runs, i = [], 0
    while i < moving.size:
        if not moving[i]:
            j = i
            while j < moving.size and not moving[j]:
                j += 1
            runs.append((i, j))
            i = j
        else:
            i += 1
    return [(a, b) for a, b in runs if b - a >= 2]


@pytest.mark.slow
@pytest.mark.parametrize('seed', [2, 3, 4])
def test_stationarity_on_vehicle_drives(seed):
    run = _sim('vehicle', 900.0, seed)
    _, ev = _run(run)
    st, moving = _motion_epochs(run, ev)
    assert not np.any(st & moving)                             # no epoch in motion flagged
    stops = _true_stops(moving)
    assert stops and all(st[a:b].any() for a, b in stops)      # every stop of >= 2 epochs found


@pytest.mark.slow
def test_stationarity_at_constant_velocity(monkeypatch):
    from limu_damping.core.sim import trajectory as trj

    def profile(rng, duration, yaw0, vmax, amax, rmax, alat, t_rest):
        # rest, accelerate to 16 m/s, cruise straight at constant velocity to the end
        return np.array([(0.0, t_rest, 0.0, 0.0, yaw0, 0.0), (t_rest, 16.0, 0.0, 16.0, yaw0, 0.0),
                         (t_rest + 16.0, duration, 16.0, 0.0, yaw0, 0.0)])
    monkeypatch.setattr(trj.VehicleTrajectory, '_profile', staticmethod(profile))
    run = _sim('vehicle', 400.0, 6, vehicle_initial_stationary_s=60.0)
    _, ev = _run(run)
    st, moving = _motion_epochs(run, ev)
    assert moving.sum() > 150
    assert not np.any(st & moving)
    assert st[~moving].mean() > 0.9


def test_fix_from_navigation_takes_the_rotation_block_and_the_horizontal_speed():
    from limu_damping.core.primary.attitude import fix_from_navigation
    q = Rotation.from_euler('z', 30, degrees=True).as_quat()
    P6 = np.diag([1.0, 2.0, 3.0, 4e-8, 5e-8, 6e-6])
    fx = fix_from_navigation(7, q, P6, [10.0, 0.0, 0.5], np.radians(40.0))
    assert fx.valid() and fx.t_ns == 7 and fx.latitude_rad == pytest.approx(np.radians(40.0))
    np.testing.assert_array_equal(np.array(fx.cov_rad2), np.diag([4e-8, 5e-8, 6e-6]))
    assert fx.speed_mps == pytest.approx(10.0)               # body x turned 30 deg: still horizontal
    bad = fix_from_navigation(8, (np.nan, 0.0, 0.0, 1.0), P6, [0.0, 0.0, 0.0])
    assert not bad.valid() and np.isnan(bad.speed_mps) and np.isnan(bad.latitude_rad)


def test_the_offline_fix_is_the_one_the_node_builds_from_odometry_and_fix():
    """``process``'s closed loop builds the fix from the secondary's solution
    (:func:`fix_from_solution`); the primary node builds it from the odometry the secondary node
    publishes of the same solution (pose covariance rotation block = the attitude sigmas squared,
    body velocity) and the fix's latitude. Both give the same fix (to rounding of the velocity
    rotation)."""
    from limu_damping.core.primary.attitude import fix_from_navigation, fix_from_solution
    rng = np.random.default_rng(5)
    for _ in range(20):
        rot = Rotation.from_rotvec(rng.normal(0.0, 1.0, 3))
        q, vel_n = rot.as_quat(), rng.normal(0.0, 10.0, 3)
        lla = np.array([np.radians(rng.uniform(-80, 80)), 0.3, 120.0])
        sigma = np.abs(rng.normal(0.0, 1e-3, 15))
        pose_cov = np.zeros((6, 6))                       # as secondary_processing publishes it
        pose_cov[:3, :3] = np.diag(sigma[0:3] ** 2)
        pose_cov[3:, 3:] = np.diag(sigma[6:9] ** 2)
        node = fix_from_navigation(11, q, pose_cov, rot.inv().apply(vel_n), lla[0])
        off = fix_from_solution(11, lla, vel_n, q, sigma)
        assert off.valid() and off.t_ns == node.t_ns and off.quat_nb == node.quat_nb
        assert off.cov_rad2 == node.cov_rad2 and off.latitude_rad == node.latitude_rad
        assert off.speed_mps == pytest.approx(node.speed_mps, rel=1e-12, abs=1e-12)
