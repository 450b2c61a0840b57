"""Reliability of the secondary level over whole runs (docs/reliability.md): the bag ending while it
re-aligns, divergence, a level that produces nothing, backwards jumps inside a block."""
from __future__ import annotations

import json

import numpy as np
import pytest

from limu_damping.cli.main import main
from limu_damping.io.bag import BagReader, BagWriter

S = 1_000_000_000


def _sim_bag(path, duration_s, rest_s, seed=3, imu_drop=None, imu_shift_s=0.0, accel_fault=None,
             gps_log_late_s=0.0, **extra):
    """A simulated vehicle bag (Imu, GPS fix and velocity); ``imu_drop`` (a, b) s: the IMU messages
    stamped in [a, b) left out; ``imu_shift_s``: every IMU stamp moved by that much;
    ``accel_fault`` (a, b, m/s^2): that much added to the x specific force over [a, b) s;
    ``gps_log_late_s``: every GPS message logged that long after its stamp (the IMU's log time is
    its stamp)."""
    from limu_damping.core.sim.simulator import simulate_all
    from limu_damping.params.simulator import simulator_config
    ch = simulate_all(simulator_config({'scenario': 'vehicle', 'duration_s': float(duration_s),
                                        'seed': seed, 'vehicle_initial_stationary_s': float(rest_s),
                                        'gps_outage_windows_s': [], **extra}))
    t, dv = ch.imu.t_ns.copy(), ch.imu.dv_b.copy()
    if accel_fault is not None:
        a, b, f = accel_fault
        dv[(t >= a * S) & (t < b * S), 0] += f * 1e-3
    keep = np.ones(t.size, bool)
    if imu_drop is not None:
        keep = (t < imu_drop[0] * S) | (t >= imu_drop[1] * S)
    t = t + int(round(imu_shift_s * S))
    with BagWriter(path) as w:
        w.write_imu_increments(t[keep], ch.imu.dtheta_b[keep], dv[keep], 1e-3)
        if gps_log_late_s:
            _write_gps_logged_late(w, ch.gps, int(round(gps_log_late_s * S)))
        else:
            w.write_navsatfix(ch.gps.t_ns, ch.gps.lla, ch.gps.sigma_pos_enu, ch.gps.status)
            w.write_twist_cov(ch.gps.t_ns, ch.gps.vel_n, ch.gps.sigma_vel)
    return path


def _write_gps_logged_late(w, gps, late_ns):
    """GPS fix and velocity records stamped as simulated, logged ``late_ns`` later."""
    from limu_damping.io.cdr import imu_bulk
    n = gps.t_ns.size
    cov = np.zeros((n, 9))
    cov[:, [0, 4, 8]] = np.broadcast_to(np.asarray(gps.sigma_pos_enu, float).reshape(n, -1), (n, 3)) ** 2
    lla_deg = np.c_[np.degrees(gps.lla[:, 0]), np.degrees(gps.lla[:, 1]), gps.lla[:, 2]]
    fixes = imu_bulk.encode_navsatfix(gps.t_ns, 'gps_link', np.asarray(gps.status, np.int8), 1,
                                      lla_deg, cov, 2)
    dbl = np.zeros((n, 42))
    dbl[:, 0:3] = gps.vel_n
    dbl[:, [6, 13, 20]] = np.broadcast_to(np.asarray(gps.sigma_vel, float).reshape(n, -1), (n, 3)) ** 2
    dbl[:, [27, 34, 41]] = 1e12
    vels = imu_bulk.encode_stamped_doubles(gps.t_ns, 'enu', dbl)
    for k in range(n):
        log_ns = int(gps.t_ns[k]) + late_ns
        w.write_raw('/gps/fix', log_ns, fixes[k].tobytes(), 'sensor_msgs/msg/NavSatFix')
        w.write_raw('/gps/vel', log_ns, vels[k].tobytes(),
                    'geometry_msgs/msg/TwistWithCovarianceStamped')


def _process(bag, out, capsys, *sets):
    capsys.readouterr()
    args = ['process', str(bag), '--out', str(out), '--quiet', '--no-variants']
    for s in sets:
        args += ['--set', s]
    rc = main(args)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.slow
def test_bag_ending_while_realigning_keeps_every_output(tmp_path, capsys):
    """An IMU dropout longer than realign_gap_s in motion near the end: the secondary is still
    re-aligning when the bag ends. Every output up to the dropout is written, the re-alignment is
    named in the summary, exit 0."""
    bag = _sim_bag(tmp_path / 'drop', 120, 35, imu_drop=(108, 114))
    rc, out, err = _process(bag, tmp_path / 'out', capsys)
    assert rc == 0, err
    summary = json.loads(out)
    assert summary['processors']['secondary']['realigns'] == 1
    with BagReader(tmp_path / 'out') as r:
        t = r.read_records('/limu/nav/fix')[0]
    assert t.size and t[-1] < 108 * S and t[-1] > 107 * S          # up to the dropout


@pytest.mark.slow
def test_imu_stamps_shifted_against_gps(tmp_path, capsys):
    """IMU stamps 1 h ahead of the GPS: no crash; the GPS never matches the IMU time (late /
    stale), and whatever the secondary did is in the summary."""
    bag = _sim_bag(tmp_path / 'shift', 120, 35, imu_shift_s=3600.0)
    rc, out, err = _process(bag, tmp_path / 'out', capsys)
    assert rc in (0, 4), err
    assert 'Traceback' not in err and len(err.strip().splitlines()) <= 3


def _nav_fix_lla(bag):
    """Log times and (lat, lon) deg of the written /limu/nav/fix."""
    from limu_damping.io.bag.topics import TYPESTORE
    t, lat_lon = [], []
    with BagReader(bag) as r:
        for topic, msgtype, log_ns, raw in r.raw_messages():
            if topic == '/limu/nav/fix':
                m = TYPESTORE.deserialize_cdr(raw, msgtype)
                t.append(log_ns)
                lat_lon.append((m.latitude, m.longitude))
    return np.array(t, np.int64), np.array(lat_lon)


@pytest.mark.slow
def test_gps_logged_late_keeps_the_navigation(tmp_path, capsys):
    """Every GPS message logged 0.8 s after its stamp (a receiver's latency), more than
    gps_max_late_s: the first gps_latency_messages - 1 fixes and velocities are dropped as late,
    the stream's sustained latency is then taken into the late threshold and the rest are applied
    late, each counted (gps_latency_applied) and named in the summary line and the metadata. The
    navigation is the on-time run's: outputs to the end (771 against 781: the in-motion alignment
    ends 1 s later), positions at the same times within 0.5 m (measured 0.31 m, seed 3, used only
    here; the velocity extrapolation over 0.8 s in a 2 m/s^2 turn is 0.64 m at most)."""
    from limu_damping.offline.process import PROCESSING_KEY, summary_line
    late = _sim_bag(tmp_path / 'late', 120, 35, gps_log_late_s=0.8)
    rc, out, err = _process(late, tmp_path / 'out_late', capsys)
    assert rc == 0, err
    summary = json.loads(out)
    sec = summary['input_checks']['secondary']
    n_gps = 2 * 120                                        # 1 Hz fixes and velocities
    assert sec['gps_late'] == 2 * 5                        # gps_latency_messages 6: 5 each
    assert sec['gps_late'] + sec['gps_latency_applied'] in (n_gps - 2, n_gps)
    assert 'gps_latency_applied' in summary_line(summary)
    with BagReader(tmp_path / 'out_late') as r:
        assert json.loads(r.custom_data[PROCESSING_KEY])['input_checks'] == summary['input_checks']
    on_time = _sim_bag(tmp_path / 'on_time', 120, 35)
    rc, out, err = _process(on_time, tmp_path / 'out_on_time', capsys)
    assert rc == 0, err
    assert 'gps_late' not in json.loads(out)['input_checks']['secondary']
    t_late, ll_late = _nav_fix_lla(tmp_path / 'out_late')
    t_ref, ll_ref = _nav_fix_lla(tmp_path / 'out_on_time')
    # the in-motion alignment waits for GPS velocity: the late stream starts it up to ~1 s later
    assert t_late.size > 500 and t_late[-1] == t_ref[-1] and 0 <= t_late[0] - t_ref[0] <= 2 * S
    common = np.isin(t_late, t_ref)                       # all but the first (the alignment's)
    assert common[1:].all()
    ll_late, ll_ref = ll_late[common], ll_ref[np.isin(t_ref, t_late)]
    d_n = np.radians(ll_late[:, 0] - ll_ref[:, 0]) * 6.378e6
    d_e = np.radians(ll_late[:, 1] - ll_ref[:, 1]) * 6.378e6 * np.cos(np.radians(ll_ref[:, 0]))
    assert np.hypot(d_n, d_e).max() < 0.5


@pytest.mark.slow
def test_stationary_alignment_forced_on_a_moving_bag_stays_bounded(tmp_path, capsys):
    """A stationary alignment forced on a bag that moves from 30 s (the alignment over 0-60 s takes
    the motion for the Earth): no crash, nothing non-finite written, the speed stays bounded (the
    robust update's re-acquisitions pull the filter back; measured 18 m/s at most, truth 17)."""
    bag = _sim_bag(tmp_path / 'moving', 280, 30)
    rc, out, err = _process(bag, tmp_path / 'out', capsys, 'secondary.alignment=stationary')
    assert rc == 0, err
    with BagReader(tmp_path / 'out') as r:
        od = r.read_odometry('/limu/nav/odometry')
    v = np.linalg.norm(od['vel_b'], axis=1)
    assert v.size > 2000 and np.isfinite(v).all() and v.max() < 30.0


@pytest.mark.slow
def test_divergence_is_detected_and_the_navigation_aligns_again(tmp_path, capsys):
    """A 30 m/s^2 accelerometer fault over 120-140 s drives the solution past the physical speed
    limit (150 m/s): the divergence is detected at the next filter epoch, counted and named in the
    summary, the navigation aligns again in motion and goes on to the end; exit 0, every output
    finite."""
    bag = _sim_bag(tmp_path / 'fault', 200, 35, accel_fault=(120, 140, 30.0))
    rc, out, err = _process(bag, tmp_path / 'out', capsys)
    assert rc == 0, err
    summary = json.loads(out)
    assert summary['processors']['secondary']['divergences'] == 1
    assert 'divergences 1' in err
    with BagReader(tmp_path / 'out') as r:
        od = r.read_odometry('/limu/nav/odometry')
    t, v = od['t_ns'] * 1e-9, np.linalg.norm(od['vel_b'], axis=1)
    assert np.isfinite(v).all()
    assert (t < 120).any() and (t > 180).any()                   # before the fault and after it
    assert v[t > 180].max() < 30.0                                # navigating again
    # the outputs of at most one filter epoch before the detection exceed the limit
    assert np.ptp(t[v > 150.0]) <= 1.0 if (v > 150.0).any() else True


def test_divergence_monitor_names_each_limit():
    """Each check of :class:`DivergenceMonitor` on its own: speed, height, attitude rate, the median
    NIS over the window, a non-finite state; a consistent solution passes."""
    from limu_damping.core.secondary.divergence import DivergenceMonitor
    from limu_damping.params.secondary import secondary_config
    cfg = secondary_config({}).divergence
    lla, q0 = np.array([0.97, 0.66, 150.0]), np.array([0.0, 0.0, 0.0, 1.0])
    m = DivergenceMonitor(cfg)
    for _ in range(3 * cfg.nis_window):
        m.add_nis(2.4)
        assert m.check(1.0, lla, np.array([15.0, 0.0, 0.0]), q0) is None
    assert 'speed' in m.check(1.0, lla, np.array([200.0, 0.0, 0.0]), q0)
    assert 'height' in m.check(1.0, lla + [0, 0, 4e4], np.zeros(3), q0)
    m.clear()
    m.check(1.0, lla, np.zeros(3), q0)
    half = np.radians(150.0) / 2                                  # 150 deg in 1 s (limit 120)
    assert 'attitude rate' in m.check(1.0, lla, np.zeros(3), [0, 0, np.sin(half), np.cos(half)])
    m.clear()
    for _ in range(cfg.nis_window):
        m.add_nis(1e4)
    assert 'median NIS' in m.check(1.0, lla, np.zeros(3), q0)
    assert m.check(1.0, lla * np.nan, np.zeros(3), q0) == 'non-finite navigation state'


@pytest.mark.slow
def test_a_level_that_produced_nothing_exits_4_saying_why(tmp_path, capsys):
    """A 20 s bag at rest: the secondary never aligns (the stationary alignment needs 60 s):
    ``process`` writes the bag, exits 4 and says why in one line."""
    bag = _sim_bag(tmp_path / 'short', 20, 35)
    rc, out, err = _process(bag, tmp_path / 'out', capsys)
    assert rc == 4
    line = [x for x in err.splitlines() if x.startswith('limu-damping process: error:')]
    assert len(line) == 1 and 'secondary never aligned' in line[0], err
    assert 'needs 60 s' in line[0] and 'the run had 20.0 s' in line[0]
    assert json.loads(out)['no_output'] and (tmp_path / 'out').is_dir()


def test_block_and_sample_runs_agree_on_a_jump_back_inside_a_block():
    """A backwards jump of 5 s in the middle of an array call resets there, as the per-sample
    (node) path does: the same resets and rejections, the same processing after it."""
    from limu_damping.core.secondary.processor import SecondaryProcessor
    from limu_damping.core.sim.simulator import simulate_all
    from limu_damping.params.secondary import secondary_config
    from limu_damping.params.simulator import simulator_config
    ch = simulate_all(simulator_config({'scenario': 'static', 'duration_s': 20.0, 'seed': 2}))
    t, th, dv = ch.imu.t_ns.copy(), ch.imu.dtheta_b, ch.imu.dv_b
    t[12000:] -= 5 * S                                   # back 5 s at 12 s, inside one block
    th = th.copy()
    th[15000] = np.nan
    cfg = secondary_config({'alignment': 'parameters'})
    runs = []
    for chunk in (t.size, 1):
        p = SecondaryProcessor(cfg)
        for a in range(0, t.size, chunk):
            p.add_imu(t[a:a + chunk], th[a:a + chunk], dv[a:a + chunk])
        runs.append(p.counts)
    keys = ('resets', 'imu_nonfinite', 'imu_dropped_bad_dt')
    assert runs[0]['resets'] == 1
    assert {k: runs[0][k] for k in keys} == {k: runs[1][k] for k in keys}


@pytest.mark.slow
def test_in_motion_start_with_lost_samples_aligns_within_the_window(tmp_path):
    """The secondary starts in the middle of a drive (a restart in motion, while the vehicle speeds
    up from 2 to 18 m/s) and 100 ms of IMU are lost every 2 s: the gaps are bridged (no restart of
    the in-motion window) and the navigation starts 15 s after the first sample, as without the
    losses (measured: 15.0 s both; 21.0 s with 300 ms lost every 2 s). Without the bridging
    (``motion_alignment_max_gap_s`` 0) every gap restarts the window and it never aligns."""
    from limu_damping.core.secondary.processor import SecondaryProcessor
    from limu_damping.core.sim.simulator import simulate_all
    from limu_damping.params.secondary import secondary_config
    from limu_damping.params.simulator import simulator_config
    ch = simulate_all(simulator_config({'scenario': 'vehicle', 'duration_s': 100.0, 'seed': 4,
                                        'vehicle_initial_stationary_s': 30.0,
                                        'gps_outage_windows_s': []}))
    t, th, dv = ch.imu.t_ns, ch.imu.dtheta_b, ch.imu.dv_b
    start = 38 * S                                       # in motion, speeding up
    keep = (t >= start) & ~(((t - start) % (2 * S)) < 100_000_000)
    g = ch.gps
    gk = g.t_ns >= start
    lla0 = g.lla[gk][0]
    for tol, want_aligned in ((0.5, True), (0.0, False)):
        cfg = secondary_config({'motion_alignment_max_gap_s': tol, 'initial_lat_deg':
                                float(np.degrees(lla0[0])), 'initial_lon_deg': float(np.degrees(lla0[1])),
                                'initial_alt_m': float(lla0[2])})
        p = SecondaryProcessor(cfg)
        p.add_gps_fix(g.t_ns[gk], g.lla[gk], g.sigma_pos_enu[gk], g.status[gk])
        p.add_gps_vel(g.t_ns[gk], g.vel_n[gk], g.sigma_vel[gk])
        # the node's input: rate * the interval since the previous received sample; the gap
        # sample's increment is one nominal interval (the interval rule)
        p.add_imu(t[keep], th[keep], dv[keep])
        p.flush()
        out = p.outputs()
        if want_aligned:
            assert p.counts['alignment_gaps_bridged'] > 0
            assert out.t_ns.size and (out.t_ns[0] - start) * 1e-9 <= 16.0, p.alignment
        else:
            assert p.counts['alignment_restarts'] > 20 and out.t_ns.size == 0
