"""In-motion alignment (core/motion_alignment.py) and its use by SecondaryProcessor: errors against
truth within the stated sigmas, a straight drive does not give a confident heading, a start in motion
reaches the accuracy of a standstill start, and a reset in motion / a 60 s IMU gap in motion recover.

One simulated vehicle drive (seed 1, 70 s at rest, then the profile: straight 92-135 s and 164-217 s,
turns and speed changes between) serves every test but the fault-suite one."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from limu_damping.core.common import earth
from limu_damping.core.secondary.motion_alignment import MotionAligner
from limu_damping.core.secondary.processor import SecondaryProcessor
from limu_damping.core.sim.simulator import Simulator, simulate_all
from limu_damping.params.profiles import load_profile
from limu_damping.params.secondary import secondary_config
from limu_damping.params.simulator import simulator_config

SEED, REST_S, DURATION_S = 1, 70.0, 260.0
SIM_CFG = {'scenario': 'vehicle', 'duration_s': DURATION_S, 'seed': SEED,
           'vehicle_initial_stationary_s': REST_S, 'gps_outlier_probability': 0.0,
           'gps_outage_windows_s': [0.0, 0.0]}
NS = 1_000_000_000


@pytest.fixture(scope='module')
def sim():
    return simulate_all(simulator_config(SIM_CFG))


@pytest.fixture(scope='module')
def straight():
    """(start, end) s of the constant-velocity straight segments of the drive, from its profile."""
    seg = Simulator(simulator_config(SIM_CFG)).trajectory.segments
    return [(t0, t0 + T) for t0, T, s0, ds, _, dpsi in seg if ds == 0 and dpsi == 0 and s0 > 5.0]


def _truth_at(sim, t_ns):
    """Truth (quat_nb, vel_n, lla) interpolated at stamps ``t_ns`` (truth is at 10 Hz)."""
    tr = sim.truth
    t = np.atleast_1d(np.asarray(t_ns, float))
    q = Slerp(tr.t_ns.astype(float), Rotation.from_quat(tr.quat_nb))(t)
    vel = np.column_stack([np.interp(t, tr.t_ns, tr.vel_n[:, i]) for i in range(3)])
    lla = np.column_stack([np.interp(t, tr.t_ns, tr.lla[:, i]) for i in range(3)])
    return q, vel, lla


def _feed(al, sim, start_s, stop_s):
    """Drive a MotionAligner from ``start_s`` as the secondary does (IMU up to the first major end at
    or after each GPS stamp, then that GPS): returns the first accepted result (or None) and every
    solution seen on the way with its stamp."""
    imu, gps = sim.imu, sim.gps
    i0 = int(np.searchsorted(imu.t_ns, int(start_s * NS), side='right'))
    seen = []
    for k in range(int(np.searchsorted(gps.t_ns, imu.t_ns[i0])), gps.t_ns.size):
        if gps.t_ns[k] > stop_s * NS:
            break
        m = int(np.searchsorted(imu.t_ns[i0:], gps.t_ns[k], side='left')) + 1
        m = -(-(m + al.pending) // al.k) * al.k - al.pending
        dt = np.diff(imu.t_ns[i0 - 1:i0 + m]) * 1e-9
        al.add_imu(imu.t_ns[i0:i0 + m], imu.dtheta_b[i0:i0 + m], imu.dv_b[i0:i0 + m], dt)
        i0 += m
        al.add_gps_fix(gps.t_ns[k], gps.lla[k], gps.sigma_pos_enu[k])
        al.add_gps_vel(gps.t_ns[k], gps.vel_n[k], gps.sigma_vel[k])
        res = al.try_align()
        if al.last is not None:
            seen.append((al.t_end_ns, al.last))
        if res is not None:
            return res, seen
    return None, seen


def _att_error(sim, t_ns, quat_nb):
    """ENU rotation vector of computed x true^-1 (E, N tilt; U heading), rad."""
    q_true, _, _ = _truth_at(sim, t_ns)
    return (Rotation.from_quat(quat_nb) * q_true.inv()).as_rotvec()[0]


def test_alignment_errors_within_three_stated_sigmas(sim):
    """Windows started in motion at five points of the drive (in a turn, before a straight, during
    speed changes): every accepted alignment's tilt, heading, velocity and position errors are within
    3 of its own sigmas; the velocity-integration heading sigma is at most the 1 deg target; the
    windows end within 60 s. (Measured: heading errors 0.04-1.8 sigma, RMS ~1 sigma over 4 seeds.)"""
    lat, h = sim.truth.lla[0, 0], sim.truth.lla[0, 2]
    methods = []
    for start in (75.0, 100.0, 140.0, 170.0, 200.0):
        al = MotionAligner(lat, h)
        res, _ = _feed(al, sim, start, DURATION_S)
        assert res is not None, (start, al.status())
        assert res.duration_s <= 60.0 + 1.0
        methods.append(res.method)
        e = _att_error(sim, res.t_ns, res.quat_nb)
        assert np.abs(e[:2]).max() < 3.0 * res.sigma_tilt_rad, (start, e, res.sigma_tilt_rad)
        assert abs(e[2]) < 3.0 * res.sigma_heading_rad, (start, e, res.sigma_heading_rad)
        assert res.sigma_tilt_rad < math.radians(0.5)      # (tilt and heading correlate in short windows)
        if res.method == 'velocity_integration':
            assert res.sigma_heading_rad <= math.radians(1.0) + 1e-12
        _, v_true, lla_true = _truth_at(sim, res.t_ns)
        assert np.abs(res.vel_n - v_true[0]).max() < 3.0 * res.sigma_vel_mps
        d = earth.lla_to_enu(res.lla, lla_true[0])
        assert math.hypot(d[0], d[1]) < 3.0 * math.sqrt(2.0) * res.sigma_pos_m + 2.0    # + GPS GM part
    assert methods.count('velocity_integration') >= 4, methods


def test_consumer_mems_drift_is_fitted_with_the_attitude():
    """A consumer MEMS gyro (config/profiles/consumer_mems: turn-on drift 100-500 deg/h per axis),
    the same drive: the fit estimates the drift with the attitude, so every window started in motion
    is accepted by the velocity fit well before the longest window (measured over seeds 1-4: 10-54 s,
    fit residual 0.04-0.37 m/s; heading errors 0.1-2.6 sigma, RMS 1.1 sigma), with its errors
    within 3 of its sigmas; the horizontal drift, which tilts the window's gravity by degrees, is
    estimated to within 40 % of its size. (Left out of the fit, the residual grows to 2-3 m/s and
    only the GPS course aligns, after 120 s.)"""
    p = load_profile('consumer_mems').values
    sec = p['secondary_processing']
    sim = simulate_all(simulator_config(dict(SIM_CFG, **p['rlg_simulator'])))
    lat, h = sim.truth.lla[0, 0], sim.truth.lla[0, 2]
    deg_h = math.radians(1.0) / 3600.0
    for start in (75.0, 100.0, 140.0, 170.0, 200.0):
        al = MotionAligner(lat, h, minor_per_major=sec['minor_per_major'],
                           heading_sigma_rad=math.radians(sec['motion_alignment_heading_sigma_deg']),
                           max_residual_mps=sec['motion_alignment_max_residual_mps'],
                           accel_bias_sigma=sec['initial_sigma_accel_bias_ug'] * 1e-6 * 9.80665,
                           gyro_bias_sigma=sec['initial_sigma_gyro_drift_deg_per_h'] * deg_h)
        res, _ = _feed(al, sim, start, DURATION_S)
        assert res is not None and res.method == 'velocity_integration', (start, al.status())
        assert res.duration_s <= 55.0 and res.solution.residual_rms_mps < 0.5, (start, res)
        e = _att_error(sim, res.t_ns, res.quat_nb)
        assert np.abs(e[:2]).max() < 3.0 * res.sigma_tilt_rad, (start, e, res.sigma_tilt_rad)
        assert abs(e[2]) < 3.0 * res.sigma_heading_rad, (start, e, res.sigma_heading_rad)
        d_true = sim.truth.gyro_drift_b[min(np.searchsorted(sim.truth.t_ns, res.t_ns),
                                            sim.truth.t_ns.size - 1)]
        d_est = res.solution.gyro_drift_b_rad_s
        assert np.linalg.norm(d_est[:2] - d_true[:2]) < 0.4 * np.linalg.norm(d_true[:2]), \
            (start, d_est / deg_h, d_true / deg_h)


def test_straight_constant_velocity_gives_no_confident_heading(sim, straight):
    """On a straight constant-velocity drive heading is unobservable (only gravity and its rotation
    with the Earth are seen): the aligner must wait, its heading sigma stays large and covers the
    error; at the longest window it takes the GPS course with the course sigma (5 deg), or, with
    the fallback off, restarts the window instead of guessing."""
    lat, h = sim.truth.lla[0, 0], sim.truth.lla[0, 2]
    a, b = max(straight, key=lambda s: s[1] - s[0])          # 164-217 s
    assert b - a >= 40.0
    start, stop = a + 2.0, b - 2.0
    win = stop - start - 3.0                                  # reached inside the straight
    # default limits (max 60 s > the straight): nothing accepted on the straight
    al = MotionAligner(lat, h)
    res, seen = _feed(al, sim, start, stop)
    assert res is None and len(seen) > 20
    for t_e, sol in seen:
        e = _att_error(sim, t_e, sol.quat_nb)
        assert abs(e[2]) < 3.0 * sol.sigma_heading_rad, (t_e, e, sol.sigma_heading_rad)
    assert min(s.sigma_heading_rad for _, s in seen[10:]) > math.radians(2.0)
    assert max(s.excitation_mps for _, s in seen) < 0.5
    # the longest window inside the straight: the GPS course, stated as such
    al = MotionAligner(lat, h, max_window_s=win)
    res, _ = _feed(al, sim, start, stop)
    assert res is not None and res.method == 'gps_course'
    assert res.sigma_heading_rad >= math.radians(5.0)
    assert abs(_att_error(sim, res.t_ns, res.quat_nb)[2]) < 3.0 * res.sigma_heading_rad
    # without the fallback: a new window, no alignment
    al = MotionAligner(lat, h, max_window_s=win, course_min_speed_mps=0.0)
    res, _ = _feed(al, sim, start, stop)
    assert res is None and al.restarts['unobservable'] == 1


def _sec_cfg(sim, **over):
    lla0 = sim.truth.lla[0]
    return secondary_config({'initial_lat_deg': float(np.degrees(lla0[0])),
                             'initial_lon_deg': float(np.degrees(lla0[1])),
                             'initial_alt_m': float(lla0[2]), **over})


def _run(sim, cfg, keep_imu=None, gps_from_s=0.0):
    sec = SecondaryProcessor(cfg, record=True)
    g = sim.gps
    k = g.t_ns >= int(gps_from_s * NS)
    sec.add_gps_fix(g.t_ns[k], g.lla[k], g.sigma_pos_enu[k], g.status[k])
    sec.add_gps_vel(g.t_ns[k], g.vel_n[k], g.sigma_vel[k])
    keep = np.ones(sim.imu.t_ns.size, bool) if keep_imu is None else keep_imu
    sec.add_imu(sim.imu.t_ns[keep], sim.imu.dtheta_b[keep], sim.imu.dv_b[keep])
    sec.flush()
    return sec


def _h_error(sim, out):
    q, v, lla = _truth_at(sim, out.t_ns)
    d = earth.lla_to_enu(out.lla, lla[0]) - earth.lla_to_enu(lla, lla[0])
    head = (Rotation.from_quat(out.quat_nb) * q.inv()).as_rotvec()[:, 2]
    return out.t_ns * 1e-9, np.hypot(d[:, 0], d[:, 1]), head


@pytest.fixture(scope='module')
def reference(sim):
    """The drive aligned at the standstill (auto picks the stationary alignment): ~4 s CPU."""
    sec = _run(sim, _sec_cfg(sim))
    assert sec.alignment['method'] == 'stationary' and sec.alignment['stationary']
    return _h_error(sim, sec.outputs())


#: a start in motion / re-alignment: no output until aligned (the window: to the next turn or speed
#: change, at most 60 s), then within this of the standstill-aligned run's horizontal error
TOL_M = 1.0
#: ... from this long after the alignment on (the new filter's position uncertainty settles)
SETTLE_S = 20.0


def _after_alignment(sim, sec, reference, t_from_s):
    t, h, head = _h_error(sim, sec.outputs())
    t_ref, h_ref, _ = reference
    assert t.size and t[0] > t_from_s
    h_ref_i = np.interp(t, t_ref, h_ref)
    settled = t >= t[0] + SETTLE_S
    assert np.all(h[settled] <= h_ref_i[settled] + TOL_M), float((h - h_ref_i)[settled].max())
    assert np.all(np.isfinite(h)) and h.max() < 10.0
    return t, h, head


@pytest.mark.slow
def test_start_in_motion_reaches_standstill_accuracy(sim, reference):
    """The secondary started at 100 s (driving straight at 16 m/s: the stationary start cut away):
    it waits through the straight, aligns in motion after the turn at 135 s (window <= 60 s), its
    first heading error is within 3 of the stated sigma (< 1 deg), and from SETTLE_S after the
    alignment the horizontal error stays within TOL_M of the standstill-aligned run. ~3 s CPU."""
    cut = 100.0
    sec = _run(sim, _sec_cfg(sim), keep_imu=sim.imu.t_ns > int(cut * NS), gps_from_s=cut)
    a = sec.alignment
    assert a['state'] == 'aligned' and a['method'] == 'velocity_integration', a
    assert a['duration_s'] <= 60.0 + 1.0 and a['sigma_heading_rad'] <= math.radians(1.0)
    assert not a['kept_sensor_errors'] and sec.diagnostics()['alignment'] == a
    t, h, head = _after_alignment(sim, sec, reference, cut)
    assert t[0] < cut + 61.0
    assert abs(head[0]) < 3.0 * a['sigma_heading_rad']
    # the same from a forced in-motion alignment (no stationary aligner running beside it)
    sec2 = _run(sim, _sec_cfg(sim, alignment='in_motion'), keep_imu=sim.imu.t_ns > int(cut * NS),
                gps_from_s=cut)
    assert sec2.alignment['method'] == 'velocity_integration'
    assert sec2.alignment['duration_s'] == pytest.approx(a['duration_s'])


@pytest.mark.slow
def test_long_imu_gap_in_motion_realigns_keeping_sensor_errors(sim, reference):
    """60 s of IMU lost while driving (130-190 s): the navigation is dropped, the sensor-error
    estimates are kept, and it re-aligns in motion; normal accuracy (TOL_M of the run without the
    gap) from SETTLE_S after the re-alignment, which comes within 60 s of the gap end. A 3 s gap (below
    realign_gap_s) is bridged by the filter instead. ~4 s CPU."""
    t = sim.imu.t_ns
    keep = (t <= 130 * NS) | (t > 190 * NS)
    sec = _run(sim, _sec_cfg(sim), keep_imu=keep)
    a = sec.alignment
    assert sec.counts['realigns'] == 1 and a['kept_sensor_errors'], (sec.counts, a)
    assert a['method'] == 'velocity_integration' and a['restarts']['gap'] == 1, a
    t_out, h, _ = _h_error(sim, sec.outputs())
    after = t_out > 190.0
    assert after.any() and t_out[after][0] < 190.0 + 61.0
    t_ref, h_ref, _ = reference
    h_ref_i = np.interp(t_out, t_ref, h_ref)
    settled = t_out >= t_out[after][0] + SETTLE_S
    assert np.all(h[settled] <= h_ref_i[settled] + TOL_M)
    # the sensor errors carried over: the gyro drift estimate and its sigma at the first epoch after
    # the re-alignment are those before the gap (a fresh start: zero, 0.5 deg/h sigma)
    ep = sec.epoch_solutions()
    before = np.flatnonzero(ep['t_ns'] <= 130 * NS)[-1]
    first = np.flatnonzero(ep['t_ns'] > 190 * NS)[0]
    b0, b1 = ep['gyro_bias_b'][before], ep['gyro_bias_b'][first]
    s0 = np.sqrt(np.diagonal(ep['P'][before])[12:15])
    s1 = np.sqrt(np.diagonal(ep['P'][first])[12:15])
    assert np.all(np.abs(b1 - b0) < 0.5 * s0), (b0, b1, s0)
    assert np.allclose(s1, s0, rtol=0.02), (s0, s1)
    assert s0.min() < 0.8 * math.radians(0.5) / 3600.0, s0       # (x, y were learnt in the drive)
    # a short gap is bridged (covariance widening), no re-alignment
    keep = (t <= 130 * NS) | (t > 133 * NS)
    sec = _run(sim, _sec_cfg(sim), keep_imu=keep)
    assert sec.counts['realigns'] == 0 and sec.alignment['method'] == 'stationary'


@pytest.mark.slow
def test_reset_and_gap_in_motion_recover_in_the_fault_suite():
    """The fault suite's reset in motion (clock 5 s back at 130 s, forward again at 140 s) and 60 s
    IMU gap in motion (130-190 s), through both levels as the nodes run them: survived, NaN-free,
    named, and back to normal accuracy (within the suite's 1 m of the clean run, counting the
    re-alignment without output as not recovered) within RECOVERY_S of the fault end. Before the
    in-motion alignment: 464 m and 933 m worst, never recovered. The slowest test here: ~15 s CPU."""
    from limu_damping.offline.fault_suite import FaultSuite, SuiteConfig, default_faults
    RECOVERY_S = 45.0
    cfg = SuiteConfig(recovery_window_s=60.0)
    runs = [r for r in default_faults(cfg.fault_start_s) if r[0] in ('time_jump_back', 'gap_60s')]
    suite = FaultSuite(cfg, faults=runs)
    for r in suite.run():
        assert r.survived and r.nan_free and r.detected and not r.error, r.row()
        after = r.t_ns > int(round(r.end_s * NS))
        assert after.any(), r.row()
        first = r.t_ns[after][0] * 1e-9 - r.end_s             # re-alignment time (no output)
        assert r.recovery_s is not None, r.row()
        assert max(first, r.recovery_s) <= RECOVERY_S, (r.name, first, r.recovery_s)
        assert r.worst_err_m < r.clean_worst_err_m + 2.0, r.row()


@pytest.mark.slow
def test_tight_coupling_bookkeeping_across_a_realignment():
    """Tight coupling (the request/echo messages of nodes/feedback.py, 100 ms latency, the primary's
    periodic re-echo) with a 10 s IMU gap in motion (110-120 s): the secondary re-aligns, and for
    every sample its view of what the primary applied equals what the primary applied (exact, no
    correction lost or doubled); requests stop while aligning and resume after it with the kept
    drift estimate. ~5 s CPU."""
    from limu_damping.core.common.coupling import PrimaryFeedback
    from limu_damping.core.primary.processor import PrimaryProcessor
    from limu_damping.nodes import feedback as fb
    from limu_damping.params.primary import primary_config
    block, session, lat = 100, 'test-session', 1
    s = simulate_all(simulator_config({**SIM_CFG, 'duration_s': 200.0, 'seed': 11}))
    imu, g = s.imu, s.gps
    keep = (imu.t_ns <= 110 * NS) | (imu.t_ns > 120 * NS)
    T, TH, DV = imu.t_ns[keep], imu.dtheta_b[keep], imu.dv_b[keep]
    prim, pf = PrimaryProcessor(primary_config()), PrimaryFeedback()
    sec = SecondaryProcessor(_sec_cfg(s, coupling='tight', feedback_period_s=5.0))
    sec.add_gps_fix(g.t_ns, g.lla, g.sigma_pos_enu, g.status)
    sec.add_gps_vel(g.t_ns, g.vel_n, g.sigma_vel)
    to_p, to_s, history, reqs = [], [], [], []

    def send_echo(k):
        to_s.append((k + lat, fb.encode_echo(pf.echo())))

    send_echo(0)
    n_blocks = -(-T.size // block)
    for k in range(n_blocks + 25):
        for q, side in ((to_p, 'p'), (to_s, 's')):
            for m in [m for m in q if m[0] <= k]:
                q.remove(m)
                if side == 'p':
                    pf.on_request(*fb.decode_request(m[1]))
                else:
                    sec.add_echo(fb.decode_echo(m[1]), session)
        if k >= n_blocks:
            if k % 10 == 0:
                send_echo(k)
            continue
        a, b = k * block, min((k + 1) * block, T.size)
        for applied, out in pf.process_block(prim, T[a:b], TH[a:b], DV[a:b]):
            if applied is not None:
                history.append(applied)
                send_echo(k)
            sec.add_imu(out.t_ns, out.dtheta_b, out.dv_b)
        if k % 10 == 0:
            send_echo(k)
        req = sec.feedback_request()
        if req is not None:
            to_p.append((k + lat, fb.encode_request(req, session)))
            reqs.append(req)
    sec.flush()
    a = sec.alignment
    assert sec.counts['realigns'] == 1 and a['state'] == 'aligned' and a['kept_sensor_errors'], a
    t_aligned = 120.0 + a['duration_s']
    tt = T[::7]
    applied = np.zeros((tt.size, 3))
    for t_from, gg in history:
        applied[tt >= t_from] = gg
    np.testing.assert_array_equal(np.array([sec.coupling.applied_at(int(x))[0] for x in tt]), applied)
    # no request while re-aligning; the first after it continues from the last before the gap
    t_req = np.array([r.t_apply_ns for r in reqs]) * 1e-9
    assert not np.any((t_req > 111.0) & (t_req < t_aligned)), t_req
    before = reqs[int(np.flatnonzero(t_req < 111.0)[-1])]
    after = reqs[int(np.flatnonzero(t_req > t_aligned)[0])]
    assert np.abs(after.gyro_drift_b - before.gyro_drift_b).max() < np.radians(0.05) / 3600.0
    assert pf.n_applied == len(reqs) and sec.counts['late_echo_fixups'] == 0


def test_auto_without_gps_velocity_waits_for_a_standstill(sim):
    """Moving from the start and no GPS velocity: ``auto`` has no in-motion alignment and its
    stationary aligner restarts on the motion, so it waits (no output) instead of levelling and
    gyrocompassing on a moving vehicle, which ``stationary`` still does when asked (flagged
    ``stationary: False``). ~2 s CPU."""
    cut = 100.0
    keep = sim.imu.t_ns > int(cut * NS)
    sec = _run(sim, _sec_cfg(sim, use_gps_velocity=False), keep_imu=keep, gps_from_s=cut)
    assert sec.alignment['state'] == 'aligning' and sec.kf is None
    assert sec.outputs().t_ns.size == 0
    sec = _run(sim, _sec_cfg(sim, use_gps_velocity=False, alignment='stationary'), keep_imu=keep,
               gps_from_s=cut)
    assert sec.alignment['state'] == 'aligned' and sec.alignment['stationary'] is False
