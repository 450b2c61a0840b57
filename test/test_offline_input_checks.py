"""``limu-damping process`` applies the nodes' input checks: on a bag with injected faults
(:mod:`limu_damping.core.sim.faults`) :func:`limu_damping.offline.process.process_bag` gives the same accepted
samples, the same counts and the same outputs as the nodes' per-message input path
(:meth:`ImuInputPath.push`, :meth:`GpsInputCheck.check_fix` ... called as the nodes call them) run
over the same records in log-time order.

The reference below runs the input checks one message at a time (the subject of the test); the
processors behind them are fed whole arrays (:class:`PrimaryProcessor` gives the same numbers for any
split of its input, ``test_primary.py``), so the primary's outputs must be bit-identical and the
secondary's equal to the last bit of the written navigation fix.
"""
from __future__ import annotations

import numpy as np
import pytest

from limu_damping.core.input.path import ImuInputPath
from limu_damping.core.sim.faults import Fault, GpsStream, combine
from limu_damping.io.bag import BagReader, BagWriter
from limu_damping.io.bag.topics import TYPESTORE, stamp_ns
from limu_damping.io.cdr import imu_bulk

DURATION_S = 40.0
STATIONARY_S = 12.0
SEC_PARAMS = {'secondary.alignment_duration_s': 8.0}
#: how late the late fixes arrive (s). Live, a message's lateness is relative to the newest IMU the
#: secondary has received, which trails the replay by up to the flow window less imu_lag_s (1 s with
#: FAULTY_FLOW_WINDOW_S); the fault stays beyond imu_lag_s + gps_max_late_s = 2.5 s after that trail
#: (two late messages per stream leave the sustained-latency allowance at 0), so it is dropped live
#: as offline. With a 6 s window a loaded chain trailed by over 3.5 s and took the late fixes.
LATE_S = 6.0
FAULTY_FLOW_WINDOW_S = 3.0
#: faults (seconds from the first stamp), staggered so that none hides another
FAULTS = [Fault('imu_nan', 18.0, 0.2), Fault('dt_huge', 19.0), Fault('duplicate', 20.0, 0.05),
          Fault('saturated_axis', 21.0, 0.03), Fault('wrong_frame_id', 22.0, 0.2),
          Fault('imu_cov_nan', 23.0, 0.1), Fault('gps_no_fix', 24.5, 3.0),
          Fault('gps_nan', 27.5, 3.0), Fault('gps_late', 30.5, 2.0, magnitude=LATE_S)]


@pytest.fixture(scope='module')
def faulty_bag(tmp_path_factory):
    """A simulated vehicle bag with :data:`FAULTS` injected, written message by message with the
    header stamp of the faulted stream and the log time of its arrival."""
    from limu_damping.core.sim.simulator import simulate_all
    from limu_damping.params.simulator import simulator_config, simulator_values

    values = simulator_values(overrides={
        'scenario': 'vehicle', 'duration_s': DURATION_S, 'seed': 7,
        'vehicle_initial_stationary_s': STATIONARY_S, 'gps_outlier_probability': 0.0,
        'gps_outage_windows_s': [0.0, 0.0]})
    sim = simulate_all(simulator_config(values))
    imu = sim.imu
    dt_s = float(imu.t_ns[1] - imu.t_ns[0]) * 1e-9
    fs = combine(imu.t_ns, imu.dtheta_b, imu.dv_b, GpsStream.from_simulator(sim.gps), FAULTS,
                 wall_ns=imu.t_ns)
    n = fs.t_ns.size
    rate, accel = fs.dtheta_b / dt_s, fs.dv_b / dt_s         # what the simulator publishes
    masks = {f.name: m for f, m in fs.msg_faults}
    rec = imu_bulk.encode_imu(fs.t_ns, rate, accel)
    wrong = imu_bulk.encode_imu(fs.t_ns, rate, accel, frame_id='wrong_frame')
    cov_nan = imu_bulk.encode_imu(fs.t_ns, rate, accel,
                                 angular_velocity_covariance=np.full((n, 9), np.nan))
    g = fs.gps
    msgs = []                                  # (log time, order, topic, record, type)
    for k in range(n):
        r = wrong[k] if masks['wrong_frame_id'][k] else cov_nan[k] if masks['imu_cov_nan'][k] else rec[k]
        msgs.append((int(fs.wall_ns[k]), 0, '/limu/imu/raw', r.tobytes(), imu_bulk.IMU_MSGTYPE))
    cov = np.zeros((g.t_ns.size, 9))
    cov[:, [0, 4, 8]] = g.pos_var_enu
    lla_deg = np.c_[np.degrees(g.lla[:, 0]), np.degrees(g.lla[:, 1]), g.lla[:, 2]]
    fixes = imu_bulk.encode_navsatfix(g.t_ns, 'gps_link', g.status.astype(np.int8), 1, lla_deg, cov, 2)
    dbl = np.zeros((g.t_ns.size, 42))
    dbl[:, 0:3] = g.vel_n
    dbl[:, [6, 13, 20]] = g.vel_var
    dbl[:, [27, 34, 41]] = 1e12
    vels = imu_bulk.encode_stamped_doubles(g.t_ns, 'enu', dbl)
    for k in range(g.t_ns.size):
        msgs.append((int(g.arrival_ns[k]), 1, '/gps/fix', fixes[k].tobytes(),
                     'sensor_msgs/msg/NavSatFix'))
        if g.has_vel[k]:
            msgs.append((int(g.arrival_ns[k]), 2, '/gps/vel', vels[k].tobytes(),
                         'geometry_msgs/msg/TwistWithCovarianceStamped'))
    msgs.sort(key=lambda m: (m[0], m[1]))
    path = tmp_path_factory.mktemp('offline_checks') / 'faulty'
    with BagWriter(path) as w:
        for t, _, topic, data, msgtype in msgs:
            w.write_raw(topic, t, data, msgtype)
    return {'bag': path, 'streams': fs, 'masks': masks}


def _reference(bag, pv, sv):
    """The nodes' input path, one message at a time in log-time order (IMU before GPS at equal log
    times), as ``primary_processing`` / ``secondary_processing`` call it."""
    from limu_damping.core.input.path import Released, primary_published
    from limu_damping.core.primary.processor import PrimaryProcessor
    from limu_damping.io.cdr import imu_wire
    from limu_damping.offline.process import primary_config_of, primary_input_path, secondary_input_path

    p1 = primary_input_path(pv)
    p2, gps = secondary_input_path(sv)
    with BagReader(bag) as r:
        recs = [(t, {'/limu/imu/raw': 0}.get(topic, 1), topic, raw, msgtype)
                for topic, msgtype, t, raw in r.raw_messages()]
    recs.sort(key=lambda m: (m[0], m[1]))
    undecodable = {}
    # 1. primary node: fields, values, stamp guard, interval (ImuInputPath.push), per message
    rel1, arrival_of = [], []
    for log_t, _, topic, raw, _ in recs:
        if topic != '/limu/imu/raw':
            continue
        view, _, fault, _ = imu_wire.decode(raw)
        if view is None:
            undecodable[fault] = undecodable.get(fault, 0) + 1
            continue
        ok, _ = p1.check_fields(view.frame_id_raw.decode(), *view.checked_fields())
        if not ok:
            continue
        _, released = p1.push(view.t_ns, view.gyro, view.accel)
        for t, dt_ns, _, w, a in released:
            rel1.append((t, dt_ns, w, a))
            arrival_of.append(log_t)
    r1 = Released(np.array([x[0] for x in rel1], np.int64), np.array([x[1] for x in rel1], np.int64),
                  np.array([x[2] for x in rel1], float), np.array([x[3] for x in rel1], float),
                  np.arange(len(rel1)), np.arange(len(rel1)))
    # 2. the primary processor over its released input (split-invariant), published as the node
    prim = PrimaryProcessor(primary_config_of(pv))
    dth, dv = r1.increments()
    out = prim.process(r1.t_ns, dth, dv)
    pub_t, pub_rate, pub_acc, src, _ = primary_published(out.t_ns, out.dtheta_b, r1)
    pub_arrival = np.array(arrival_of, np.int64)[src]
    # 3. secondary node, per message: corrected IMU and GPS interleaved by arrival
    rel2, fix_ok, vel_ok = [], [], []
    j = 0

    def imu_until(log_t):
        nonlocal j
        while j < pub_t.size and pub_arrival[j] <= log_t:
            _, released = p2.push(int(pub_t[j]), tuple(pub_rate[j].tolist()),
                                  tuple(pub_acc[j].tolist()))
            for t, dt_ns, _, w, a in released:
                rel2.append((t, dt_ns, w, a))
                gps.on_imu(t)
            j += 1

    for log_t, _, topic, raw, msgtype in recs:
        if topic == '/limu/imu/raw':
            continue
        imu_until(log_t)
        m = TYPESTORE.deserialize_cdr(raw, msgtype)
        if topic == '/gps/fix':
            lla = [np.radians(m.latitude), np.radians(m.longitude), m.altitude]
            ok, sig, _ = gps.check_fix(stamp_ns(m.header.stamp), lla,
                                       np.asarray(m.position_covariance).reshape(3, 3).diagonal(),
                                       int(m.status.status), m.header.frame_id, (5.0, 5.0, 8.0),
                                       newest_imu_ns=p2.prev_t_ns)
            fix_ok.append((stamp_ns(m.header.stamp), ok, tuple(sig)))
        else:
            lin = m.twist.twist.linear
            ok, sig, _ = gps.check_vel([lin.x, lin.y, lin.z],
                                       np.asarray(m.twist.covariance).reshape(6, 6).diagonal()[:3],
                                       m.header.frame_id, 0.2, t_ns=stamp_ns(m.header.stamp),
                                       newest_imu_ns=p2.prev_t_ns)
            vel_ok.append((ok, tuple(sig)))
    imu_until(np.iinfo(np.int64).max)
    return {'primary_counts': {**undecodable, **p1.counts}, 'secondary_counts': {**p2.counts,
                                                                                **gps.counts},
            'released1': r1, 'out_t': out.t_ns, 'drift_t': [e.t_ns for e in out.drift_events],
            'drift': np.array([e.drift_b for e in out.drift_events]), 'pub_t': pub_t,
            'pub_rate': pub_rate, 'pub_acc': pub_acc, 'rel2': rel2, 'fix_ok': fix_ok,
            'vel_ok': vel_ok}


@pytest.fixture(scope='module')
def processed(faulty_bag):
    from limu_damping.offline.process import primary_values, process_bag, secondary_values, split_overrides
    out = faulty_bag['bag'].parent / 'processed'
    summary = process_bag(faulty_bag['bag'], out, overrides=SEC_PARAMS, variants=False,
                          progress=False)
    prim_o, sec_o = split_overrides(SEC_PARAMS)
    with BagReader(faulty_bag['bag']) as r:
        from limu_damping.offline.process import read_gps_messages
        fix, _ = read_gps_messages(r)
    good = np.flatnonzero(np.isfinite(fix['lla']).all(axis=1) & (fix['status'] >= 0))
    pv, sv = primary_values(None, prim_o), secondary_values(None, sec_o, fix['lla'][good[0]])
    return {'summary': summary, 'out': out, 'ref': _reference(faulty_bag['bag'], pv, sv), 'sv': sv}


@pytest.mark.slow
def test_faults_are_counted_by_name(faulty_bag, processed):
    """Each injected fault shows up under its name, as many times as it was injected."""
    masks = faulty_bag['masks']
    prim = processed['summary']['input_checks']['primary']
    sec = processed['summary']['input_checks']['secondary']
    assert prim['wrong_frame_id'] == int(masks['wrong_frame_id'].sum()) > 100
    assert prim['bad_covariance'] == int(masks['imu_cov_nan'].sum()) > 50
    assert prim['stamp_outlier'] == 1                       # the one sample 1e5 s ahead
    assert prim['saturated'] >= 25
    # NaN samples and duplicated stamps pass the input checks and are rejected by the processor
    assert processed['summary']['rejected'] >= 200 + 50
    assert sec['gps_no_fix'] == 3 and sec['gps_nonfinite'] == 3
    assert sec['gps_late'] >= 2                             # fixes (and velocities) 6 s late
    assert sec['gps_fix_rejected'] == sec['gps_no_fix'] + sec['gps_nonfinite'] + 2
    # recorded in the output bag's metadata, as printed
    import json

    from limu_damping.offline.process import PROCESSING_KEY, summary_line
    with BagReader(processed['out']) as r:
        doc = json.loads(r.custom_data[PROCESSING_KEY])
    assert doc['input_checks'] == processed['summary']['input_checks']
    assert doc['processors'] == processed['summary']['processors']
    line = summary_line(processed['summary'])
    assert 'wrong_frame_id' in line and 'gps_no_fix 3' in line
    # the processors' own rejections are named too (NaN samples, duplicated stamps)
    prim = processed['summary']['processors']['primary']
    assert prim['nonfinite'] >= 200 and prim['duplicate'] >= 50
    assert f"nonfinite {prim['nonfinite']}" in line.split(' | ')[1]


def test_same_counts_as_the_per_message_node_path(processed):
    ref, summary = processed['ref'], processed['summary']
    assert summary['input_checks']['primary'] == ref['primary_counts']
    sec = dict(summary['input_checks']['secondary'])
    n_rej = sec.pop('gps_fix_rejected', 0)
    assert sec == ref['secondary_counts']
    assert n_rej == sum(not ok for _, ok, _ in ref['fix_ok'])


def test_same_accepted_samples_and_primary_outputs(faulty_bag, processed):
    """Corrected Imu (stamps, rates, specific forces) and drift bit-identical to the node path; the
    rejected messages are absent from it."""
    ref = processed['ref']
    with BagReader(processed['out']) as r:
        cor = r.read_imu('/limu/imu/corrected')
        drift = r.read_vector3('/limu/drift')
    np.testing.assert_array_equal(cor.t_ns, ref['pub_t'])
    np.testing.assert_array_equal(cor.angular_velocity, ref['pub_rate'])
    np.testing.assert_array_equal(cor.linear_acceleration, ref['pub_acc'])
    np.testing.assert_array_equal(drift['t_ns'], ref['drift_t'])
    np.testing.assert_array_equal(drift['xyz'], ref['drift'])
    fs, masks = faulty_bag['streams'], faulty_bag['masks']
    # no wrong-frame message and not the corrupt stamp reached the output; no NaN published
    assert not np.isin(fs.t_ns[masks['wrong_frame_id']], cor.t_ns).any()
    assert cor.t_ns.max() < fs.t_ns.max()
    assert np.isfinite(cor.angular_velocity).all() and np.isfinite(cor.linear_acceleration).all()
    # the checks rejected something: fewer outputs than messages
    assert cor.t_ns.size < fs.t_ns.size - 300


def test_same_secondary_inputs_and_navigation(processed):
    """The GPS decisions, the IMU the secondary processor got and its navigation output equal the
    node path's (the written fix to its last bit)."""
    from limu_damping.core.secondary.processor import SecondaryProcessor
    from limu_damping.offline.process import BLOCK, secondary_config_of

    ref = processed['ref']
    rel2 = ref['rel2']
    t2 = np.array([x[0] for x in rel2], np.int64)
    dt2 = np.array([x[1] for x in rel2], np.int64)
    w2 = np.array([x[2] for x in rel2], float)
    a2 = np.array([x[3] for x in rel2], float)
    sec = SecondaryProcessor(secondary_config_of(processed['sv']))
    fixes = [(t, s) for t, ok, s in ref['fix_ok'] if ok]
    from limu_damping.offline.linked_bag import open_processed
    with open_processed(processed['out']) as r:         # the GPS is in the input bag it references
        from limu_damping.offline.process import read_gps_messages
        fix, vel = read_gps_messages(r)
        nav = r.read_navsatfix('/limu/nav/fix')
    ok = np.array([o for _, o, _ in ref['fix_ok']])
    sec.add_gps_fix(fix['t_ns'][ok], fix['lla'][ok], np.array([s for _, s in fixes]),
                    fix['status'][ok])
    vok = np.array([o for o, _ in ref['vel_ok']])
    vsig = np.array([s for _, s in ref['vel_ok']])
    sec.add_gps_vel(vel['t_ns'][vok], vel['vel_n'][vok], vsig[vok])
    dt = (dt2 * 1e-9)[:, None]
    for a in range(0, t2.size, BLOCK):
        sec.add_imu(t2[a:a + BLOCK], (w2 * dt)[a:a + BLOCK], (a2 * dt)[a:a + BLOCK])
    sec.flush()
    o = sec.outputs()
    assert o.t_ns.size > 200                               # navigating through the faults
    np.testing.assert_array_equal(nav['t_ns'], o.t_ns)
    np.testing.assert_array_equal(nav['lla'][:, 2], o.lla[:, 2])
    # lat/lon go through degrees in the bag: equal to 1e-15 rad (6 nm)
    np.testing.assert_allclose(nav['lla'][:, :2], o.lla[:, :2], rtol=0, atol=1e-15)


def _stream(seed: int, n: int = 6000):
    """IMU messages with every kind of stamp and value fault the path handles."""
    rng = np.random.default_rng(seed)
    t = np.arange(1, n + 1, dtype=np.int64) * 1_000_000 + 10**12
    w = rng.normal(0.0, 0.05, (n, 3))
    a = rng.normal(0.0, 0.5, (n, 3)) + [0.0, 0.0, 9.8]
    t[500] += 10**14                          # a lone corrupt stamp ahead
    t[900] -= 3 * 10**9                       # ... and one behind
    t[1500:1510] = t[1500]                    # duplicated stamps
    t[2000:] += 2 * 10**9                     # a real gap (2 s) ...
    t[3000:] -= 5 * 10**9                     # ... and a real jump back
    t[5999] += 10**13                         # held at the end (stays held)
    w[1200:1205, 1] = np.radians(450.0)       # saturated
    w[4000:4700, 2] = w[3999, 2]              # stuck for 0.7 s
    w[4800, 0] = np.nan
    return t, w, a


@pytest.mark.parametrize('seed', [1, 2])
def test_array_path_equals_per_message_path_for_any_split(seed):
    from limu_damping.core.input.health import DEFAULT_CONFIG
    t, w, a = _stream(seed)
    cfg = dict(DEFAULT_CONFIG)
    ref = ImuInputPath(cfg, 1_000_000, 5_000_000)
    out = []
    for k in range(t.size):
        _, rel = ref.push(int(t[k]), tuple(w[k].tolist()), tuple(a[k].tolist()), k)
        out += [(tt, dt, it) for tt, dt, it, _, _ in rel]
    rng = np.random.default_rng(seed)
    cuts = np.sort(rng.choice(np.arange(1, t.size), 12, replace=False))
    for bounds in ([0, t.size], [0, *cuts.tolist(), t.size]):
        arr = ImuInputPath(cfg, 1_000_000, 5_000_000)
        got_t, got_dt, got_i = [], [], []
        for lo, hi in zip(bounds[:-1], bounds[1:]):
            r = arr.process(t[lo:hi], w[lo:hi], a[lo:hi])
            got_t += r.t_ns.tolist()
            got_dt += r.dt_ns.tolist()
            got_i += [lo + i if i >= 0 else -1 for i in r.index.tolist()]
        assert got_t == [o[0] for o in out]
        assert got_dt == [o[1] for o in out]
        # a sample held over a call boundary is reported as -1: the others by position
        assert [i for i in got_i if i >= 0] == [o[2] for o, i in zip(out, got_i) if i >= 0]
        assert arr.counts == ref.counts
        assert arr.prev_t_ns == ref.prev_t_ns
    assert ref.counts['stamp_outlier'] == 2 and ref.counts['saturated'] == 5
    assert ref.counts['stuck_axis'] > 100


def test_reader_keeps_log_order_frames_and_counts_undecodable_records(tmp_path):
    """Records of several sizes and frame_ids are read per message in log-time order (not sorted by
    stamp); oversized and truncated records are counted as the nodes count them, not decoded."""
    from limu_damping.core.sim.faults import malformed_cdr
    from limu_damping.offline.process import read_imu_messages

    n = 3000
    t = np.arange(1, n + 1, dtype=np.int64) * 1_000_000
    stamps = t.copy()
    stamps[100] += 10**12                                  # header stamp out of order
    w = np.zeros((n, 3))
    a = np.tile([0.0, 0.0, 9.8], (n, 1))
    rec = imu_bulk.encode_imu(stamps, w, a)
    other = imu_bulk.encode_imu(stamps, w, a, frame_id='other')
    big = imu_bulk.encode_imu(stamps[:1], w[:1], a[:1], frame_id='x' * 5000)[0].tobytes()
    with BagWriter(tmp_path / 'b') as wr:
        for k in range(n):
            data = other[k] if 2000 <= k < 2010 else rec[k]
            data = big if k == 1500 else malformed_cdr(data.tobytes(), k) if k == 1600 else data
            wr.write_raw('/limu/imu/raw', int(t[k]), bytes(data), imu_bulk.IMU_MSGTYPE)
    with BagReader(tmp_path / 'b') as r:
        m = read_imu_messages(r, '/limu/imu/raw')
    assert m.counts == {'oversized_message': 1, 'malformed_message': 1}
    keep = np.setdiff1d(np.arange(n), [1500, 1600])
    np.testing.assert_array_equal(m.log_ns, t[keep])
    np.testing.assert_array_equal(m.t_ns, stamps[keep])     # arrival order, not stamp order
    frames = np.array(m.frame_ids)[m.frame_index]
    assert (frames == 'other').sum() == 10 and m.frame_id == 'limu_link'
    assert frames[np.searchsorted(t[keep], t[2005])] == 'other'


@pytest.mark.live
@pytest.mark.slow
def test_live_nodes_equal_offline_on_the_faulty_bag(faulty_bag, tmp_path):
    """The faulty bag replayed through the two nodes (OS processes, DDS, rate 4 with flow control
    in a 3 s window): the corrected Imu and the navigation equal :func:`process_bag`'s, with the
    tolerances of ``test_equivalence.py`` (the chain of that test, reused). The slowest test
    here: ~25 s wall at load 4-7 on 2 cores (the file's 8 tests: 37 s wall, 31 s CPU there)."""
    pytest.importorskip('rclpy')
    import os

    import test_equivalence as eq
    import yaml

    from limu_damping.offline.process import process_bag, read_gps_messages

    with BagReader(faulty_bag['bag']) as r:
        fix, _ = read_gps_messages(r)
    good = np.flatnonzero(np.isfinite(fix['lla']).all(axis=1) & (fix['status'] >= 0))
    lla0 = fix['lla'][good[0]]
    params = {'/**/primary_processing': {'ros__parameters': {}},
              '/**/secondary_processing': {'ros__parameters': {
                  'alignment_duration_s': 8.0, 'imu_lag_s': eq.IMU_LAG_S,
                  'initial_lat_deg': float(np.degrees(lla0[0])),
                  'initial_lon_deg': float(np.degrees(lla0[1])), 'initial_alt_m': float(lla0[2])}}}
    params_file = tmp_path / 'params.yaml'
    params_file.write_text(yaml.safe_dump(params))
    summary = process_bag(faulty_bag['bag'], tmp_path / 'offline', params_file=params_file,
                          variants=False, progress=False)
    assert summary['input_checks']['primary']['wrong_frame_id'] > 0
    logs, rc = eq._run_live(faulty_bag['bag'], tmp_path / 'live', params_file, dict(os.environ),
                            flow_window_s=FAULTY_FLOW_WINDOW_S)
    text = '\n'.join(f'--- {k}\n{v[-3000:]}' for k, v in logs.items())
    assert rc.get('replay') == 0, text
    with BagReader(tmp_path / 'offline') as r:
        off_imu = r.read_imu('/limu/imu/corrected')
        off = r.read_odometry('/limu/nav/odometry')
    with BagReader(tmp_path / 'live') as r:
        live_imu = r.read_imu('/limu/imu/corrected')
        live = r.read_odometry('/limu/nav/odometry')
    # the same samples rejected live and offline: equal corrected streams
    np.testing.assert_array_equal(live_imu.t_ns, off_imu.t_ns)
    np.testing.assert_allclose(live_imu.angular_velocity, off_imu.angular_velocity,
                               rtol=eq.RATE_RTOL, atol=0.0)
    np.testing.assert_array_equal(live_imu.linear_acceleration, off_imu.linear_acceleration)
    # navigation: the node holds the last imu_lag_s of the stream when the input ends
    t_end = int(live_imu.t_ns.max()) - int(round(eq.IMU_LAG_S * 1e9))
    off = {k: v[off['t_ns'] <= t_end] for k, v in off.items()}
    live = {k: v[live['t_ns'] <= t_end] for k, v in live.items()}
    assert off['t_ns'].size > 200
    np.testing.assert_array_equal(live['t_ns'], off['t_ns'])
    print(text)                                     # the nodes' logs, shown if the next ones fail
    np.testing.assert_allclose(live['pos_n'], off['pos_n'], rtol=0, atol=eq.POS_ATOL_M)
    np.testing.assert_allclose(live['vel_b'], off['vel_b'], rtol=0, atol=eq.VEL_ATOL_MPS)
