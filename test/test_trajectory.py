"""True trajectories: chunk invariance, analytic consistency, and free-inertial reproduction."""
import dataclasses

import numpy as np
import pytest
from scipy.integrate import trapezoid
from scipy.spatial.transform import Rotation

from limu_damping.core.common import earth
from limu_damping.core.sim.trajectory import (
    StaticTrajectory,
    TurntableTrajectory,
    VehicleTrajectory,
    euler_rates_to_body,
    euler_to_matrix,
    euler_to_quat,
    smooth_step,
)
from limu_damping.params.simulator import simulator_config

LLA0 = np.array([np.deg2rad(55.75), np.deg2rad(37.62), 150.0])
RATE = 1000.0


def _make(kind, duration=300.0, seed=7):
    if kind == 'static':
        tr = simulator_config({'static_roll_deg': float(np.degrees(0.01)),
                               'static_pitch_deg': float(np.degrees(-0.02))}).trajectory
        return StaticTrajectory(LLA0, RATE, np.deg2rad(30.0), tr.static)
    if kind == 'turntable':
        tr = simulator_config({'turntable_step_deg': 90.0, 'turntable_rotate_s': 4.0,
                               'turntable_dwell_s': 20.0}).trajectory
        return TurntableTrajectory(LLA0, RATE, 0.2, tr.turntable)
    vehicle = simulator_config({'vehicle_initial_stationary_s': 10.0}).trajectory.vehicle
    return VehicleTrajectory(LLA0, RATE, np.random.default_rng(seed), duration, 0.5, vehicle)


@pytest.mark.parametrize('kind', ['static', 'turntable', 'vehicle'])
def test_chunked_equals_one_shot_bit_for_bit(kind):
    one = _make(kind, 60.0).next(60000)
    traj = _make(kind, 60.0)
    parts = [traj.next(m) for m in (1, 999, 7, 20000, 33, 38960)]
    for f in dataclasses.fields(one):
        joined = np.concatenate([getattr(p, f.name) for p in parts])
        assert np.array_equal(getattr(one, f.name), joined), f.name


def test_euler_to_quat_and_matrix_match_scipy(rng):
    euler = rng.uniform(-3.0, 3.0, (500, 3))
    q = euler_to_quat(euler)
    ref = Rotation.from_euler('ZYX', euler[:, ::-1]).as_quat()
    assert np.max(np.abs(np.abs(np.sum(q * ref, axis=1)) - 1.0)) < 1e-14
    matrix = Rotation.from_euler('ZYX', euler[:, ::-1]).as_matrix()
    assert np.max(np.abs(euler_to_matrix(euler) - matrix)) < 1e-14


def test_euler_rates_to_body_matches_finite_difference(rng):
    # omega_nb_b from C_nb^T dC_nb/dt, by central differences of scipy rotations
    e0, de = rng.uniform(-1.0, 1.0, (50, 3)), rng.uniform(-0.5, 0.5, (50, 3))
    h = 1e-6
    r_minus = Rotation.from_euler('ZYX', (e0 - h * de)[:, ::-1])
    r_plus = Rotation.from_euler('ZYX', (e0 + h * de)[:, ::-1])
    fd = (r_minus.inv() * r_plus).as_rotvec() / (2 * h)
    assert np.max(np.abs(fd - euler_rates_to_body(e0, de))) < 1e-8


def test_smooth_step_ends_and_integral():
    x = np.linspace(0.0, 1.0, 100001)
    s, ds = smooth_step(x)
    assert s[0] == 0.0 and abs(s[-1] - 1.0) < 1e-15 and ds[0] == 0.0 and abs(ds[-1]) < 1e-15
    # dS/dx integrates to S (trapezoid error ~1e-10 on this grid)
    assert abs(trapezoid(ds, x) - 1.0) < 1e-9


def test_static_increments_are_earth_rate_and_gravity():
    traj = _make('static')
    c = traj.next(1000)
    c_bn = Rotation.from_quat(c.quat_nb[0]).inv()
    np.testing.assert_allclose(c.dtheta_b[0], c_bn.apply(earth.omega_ie_n(LLA0[0])) / RATE,
                               rtol=0, atol=1e-20)
    assert abs(np.linalg.norm(c.dv_b[0]) * RATE - earth.gravity_magnitude(LLA0[0], LLA0[2])) < 1e-12
    np.testing.assert_allclose(c.angle_b[-1], 1000 * c.dtheta_b[0], rtol=1e-12)
    assert c.stationary.all()


@pytest.mark.parametrize('kind', ['turntable', 'vehicle'])
def test_truth_consistent_by_numerical_differentiation(kind):
    """Increments, attitude, velocity and position agree sample by sample.

    Per sample (1 ms): the body rotation between consecutive true attitudes equals dtheta_b minus
    the navigation-frame rotation to 1e-12 rad (measured 1.6e-13: the motion here is nearly
    non-coning); the velocity change equals C_nb dv_b plus Coriolis and gravity to 1e-10 m/s
    (measured 1.7e-11); the position change equals the integrated lla rate to 1e-15 rad
    (measured 1.3e-16, i.e. 1 nm).
    """
    traj = _make(kind, 120.0)
    c = traj.next(120000)
    dt = 1.0 / RATE
    q = Rotation.from_quat(c.quat_nb)
    mid_lat = 0.5 * (c.lla[1:, 0] + c.lla[:-1, 0])
    mid_h = 0.5 * (c.lla[1:, 2] + c.lla[:-1, 2])
    v_mid = 0.5 * (c.vel_n[1:] + c.vel_n[:-1])
    omega_in = earth.omega_ie_n(mid_lat) + earth.omega_en_n(mid_lat, mid_h, v_mid)
    body_rot = (q[:-1].inv() * q[1:]).as_rotvec()
    c_mid = Rotation.from_quat(q[:-1].as_quat()) * Rotation.from_rotvec(0.5 * body_rot)
    expected = c.dtheta_b[1:] - c_mid.inv().apply(omega_in) * dt
    assert np.max(np.abs(body_rot - expected)) < 1e-12
    moving = ~c.stationary[1:]
    assert moving.mean() > 0.05          # the check has motion in it
    g_n = earth.gravity_n(mid_lat, mid_h)
    dv_pred = (c_mid.apply(c.dv_b[1:])
               + (g_n - np.cross(omega_in + earth.omega_ie_n(mid_lat), v_mid)) * dt)
    assert np.max(np.abs(np.diff(c.vel_n, axis=0) - dv_pred)) < 1e-10
    dlla = np.diff(c.lla, axis=0)
    pred = earth.lla_rate(mid_lat, mid_h, v_mid) * dt
    assert np.max(np.abs(dlla[:, :2] - pred[:, :2])) < 1e-15
    # stationary flag means: no motion over the sample
    assert np.all(np.linalg.norm(c.vel_n[1:][c.stationary[1:]], axis=1) == 0.0)


def test_vehicle_profile_has_turns_stops_speed_changes_and_is_seeded():
    a = _make('vehicle', 1800.0, seed=3)
    b = _make('vehicle', 1800.0, seed=3)
    other = _make('vehicle', 1800.0, seed=4)
    assert np.array_equal(a.segments, b.segments)
    assert not np.array_equal(a.segments, other.segments)
    t = np.arange(0.0, 1800.0, 0.1)
    euler, rate, vel, acc = a.kinematics(t)
    speed = np.linalg.norm(vel, axis=1)
    assert speed.max() <= 20.0 + 1e-9 and speed.max() > 10.0
    assert np.abs(rate[:, 2]).max() <= np.deg2rad(15.0) + 1e-12
    assert np.abs(rate[:, 2]).max() > np.deg2rad(3.0)               # turns
    stopped = speed == 0.0
    assert stopped[:100].all() and stopped[200:].any()              # initial rest and later stops
    assert np.linalg.norm(acc[:, :2], axis=1).max() <= 1.5 * 1.5 + 2.0  # bounded by the limits


@pytest.fixture(scope='module')
def strapdown():
    mech = pytest.importorskip('limu_damping.core.secondary.mechanization')
    return mech.Strapdown


@pytest.mark.parametrize('kind,pos_tol_m,att_tol_rad', [
    ('static', 1e-7, 1e-11), ('turntable', 1e-4, 1e-11), ('vehicle', 5e-3, 1e-9)])
def test_exact_mechanization_reproduces_truth(strapdown, kind, pos_tol_m, att_tol_rad):
    """Error-free increments through the team's Strapdown (coning + sculling) follow the truth.

    150 s, 1 kHz, minor_per_major=10. Measured errors (tolerances ~10x above): static 4e-9 m and
    1.5e-12 rad; turntable 4e-6 m and 9e-13 rad; vehicle (870 m driven, turns to 15 deg/s, 20 m/s,
    rocking) 5e-4 m, 1.2e-10 rad and 1e-5 m/s. Velocity tolerance: position tolerance / 10 per s.
    """
    duration = 150.0
    traj = _make(kind, duration)
    lla0, vel0, quat0 = traj.initial_state()
    c = traj.next(int(duration * RATE))
    sd = strapdown(lla0, vel0, quat0, minor_per_major=10)
    sd.run(c.dtheta_b, c.dv_b, 1.0 / RATE)
    pos_err = np.linalg.norm(earth.lla_to_enu(sd.lla, c.lla[-1]))
    att_err = np.linalg.norm((Rotation.from_quat(c.quat_nb[-1]).inv()
                              * Rotation.from_quat(sd.quat_nb)).as_rotvec())
    vel_err = np.linalg.norm(sd.vel_n - c.vel_n[-1])
    assert pos_err < pos_tol_m, pos_err
    assert att_err < att_tol_rad, att_err
    assert vel_err < pos_tol_m / 10.0, vel_err
