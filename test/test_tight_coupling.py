"""Tight coupling: the primary applies the secondary's drift corrections exactly once.

In process (no DDS): the two core objects (PrimaryProcessor, SecondaryProcessor) exchange the real
request/echo messages of :mod:`limu_damping.nodes.feedback` (encoded to DiagnosticStatus and decoded
again) with a delivery latency, lost echoes and the primary's periodic re-echo, on a short simulated
vehicle run (stationary start: the primary's invariant is used while corrections arrive; then the
base moves and its drift is held). Checked against the loose-coupling run of the same data.
"""
import numpy as np
import pytest

from limu_damping.core.common.coupling import FeedbackEcho, FeedbackRequest, PrimaryFeedback
from limu_damping.core.primary.processor import PrimaryProcessor
from limu_damping.core.secondary.processor import SecondaryProcessor
from limu_damping.core.sim.simulator import simulate_all
from limu_damping.nodes import feedback as fb
from limu_damping.params.primary import primary_config
from limu_damping.params.secondary import secondary_config
from limu_damping.params.simulator import simulator_config

DURATION = 150.0
STATIONARY = 90.0          # the secondary aligns over the first 60 s; requests start at ~60 s
BLOCK = 100                 # samples per delivery step (100 ms)
SESSION = 'test-session'
DEG_H = np.radians(1.0) / 3600.0


@pytest.fixture(scope='module')
def sim():
    return simulate_all(simulator_config({'scenario': 'vehicle', 'duration_s': DURATION, 'seed': 11,
                                          'vehicle_initial_stationary_s': STATIONARY}))


def _sec_cfg(sim, **over):
    lla0 = sim.truth.lla[0]
    base = {'initial_lat_deg': float(np.degrees(lla0[0])), 'initial_lon_deg': float(np.degrees(lla0[1])),
            'initial_alt_m': float(lla0[2])}
    base.update(over)
    return secondary_config(base)


def _primary_blocks(proc, imu):
    for a in range(0, imu.t_ns.size, BLOCK):
        b = min(a + BLOCK, imu.t_ns.size)
        yield a, b, proc.process(imu.t_ns[a:b], imu.dtheta_b[a:b], imu.dv_b[a:b])


@pytest.fixture(scope='module')
def loose(sim):
    """Primary alone and the loose-coupled secondary over its output."""
    prim = PrimaryProcessor(primary_config())
    sec = SecondaryProcessor(_sec_cfg(sim))
    g = sim.gps
    sec.add_gps_fix(g.t_ns, g.lla, g.sigma_pos_enu, g.status)
    sec.add_gps_vel(g.t_ns, g.vel_n, g.sigma_vel)
    outs, drift = [], []
    for _, _, out in _primary_blocks(prim, sim.imu):
        outs.append(out.dtheta_b)
        drift.extend(e.drift_b for e in out.drift_events)
        sec.add_imu(out.t_ns, out.dtheta_b, out.dv_b)
    sec.flush()
    return {'sec': sec, 'dtheta': np.concatenate(outs), 'drift': np.array(drift),
            'nav': sec.outputs(clear=False)}


def _run_tight(sim, latency_blocks, drop_echoes):
    """The exchange as the nodes do it, through encoded messages; ``drop_echoes(k, echo)`` says
    whether the k-th echo message is lost."""
    prim = PrimaryProcessor(primary_config())
    pf = PrimaryFeedback()
    sec = SecondaryProcessor(_sec_cfg(sim, coupling='tight', feedback_period_s=5.0))
    g, imu = sim.gps, sim.imu
    sec.add_gps_fix(g.t_ns, g.lla, g.sigma_pos_enu, g.status)
    sec.add_gps_vel(g.t_ns, g.vel_n, g.sigma_vel)
    to_primary, to_secondary = [], []          # (deliver at block index, encoded message)
    history = []                               # the primary's truth: (t_from_ns, applied totals)
    n_echo = [0]
    outs, drift = [], []

    def send_echo(k):
        msg = fb.encode_echo(pf.echo())
        if not drop_echoes(n_echo[0], pf.echo()):
            to_secondary.append((k + latency_blocks, msg))
        n_echo[0] += 1

    send_echo(0)                               # start-up echo (nothing applied)
    n_blocks = -(-imu.t_ns.size // BLOCK)
    for k in range(n_blocks + 4 * latency_blocks + 25):  # then 2.5 s of echoes only
        for q, handler in ((to_primary, 'p'), (to_secondary, 's')):
            due = [m for m in q if m[0] <= k]
            for m in due:
                q.remove(m)
                if handler == 'p':
                    pf.on_request(*fb.decode_request(m[1]))
                else:
                    sec.add_echo(fb.decode_echo(m[1]), SESSION)
        if k >= n_blocks:                      # end of data: only the periodic echo goes on
            if k % 10 == 0:
                send_echo(k)
            continue
        a, b = k * BLOCK, min((k + 1) * BLOCK, imu.t_ns.size)
        # the first sample at or after t_apply gets the new totals (the block is split there)
        parts = []
        for applied, out in pf.process_block(prim, imu.t_ns[a:b], imu.dtheta_b[a:b], imu.dv_b[a:b]):
            if applied is not None:
                history.append(applied)
                send_echo(k)
            parts.append(out)
            drift.extend(e.drift_b for e in out.drift_events)
        for out in parts:
            outs.append(out.dtheta_b)
            sec.add_imu(out.t_ns, out.dtheta_b, out.dv_b)
        if k % 10 == 0:
            send_echo(k)                       # periodic re-echo, every 1 s of data
        req = sec.feedback_request()
        if req is not None:
            to_primary.append((k + latency_blocks, fb.encode_request(req, SESSION)))
    sec.flush()
    return {'sec': sec, 'prim': prim, 'pf': pf, 'history': history, 'dtheta': np.concatenate(outs),
            'drift': np.array(drift), 'nav': sec.outputs(clear=False), 'n_echo': n_echo[0]}


def _applied_by_primary(history, t_ns):
    out = np.zeros((t_ns.size, 3))
    for t_from, g in history:
        out[t_ns >= t_from] = g
    return out


def _applied_per_secondary(sec, t_ns):
    return np.array([sec.coupling.applied_at(int(t))[0] for t in t_ns])


@pytest.mark.parametrize('latency_blocks,drop', [
    (1, 'none'),           # 100 ms each way
    (3, 'first'),          # 300 ms: t_apply (200 ms ahead) is passed; the first real echo lost
    (2, 'all_of_one'),     # every echo of one application lost: recovered from the next echo's prev.*
])
def test_tight_applies_each_correction_once_and_equals_loose(sim, loose, latency_blocks, drop):
    state = {'lost_seq': None}

    def drop_echoes(k, echo):
        if drop == 'first':
            return echo.seq == 1 and state.setdefault('n1', 0) == 0 and not state.update(n1=1)
        if drop == 'all_of_one':
            if state['lost_seq'] is None and echo.seq == 2:
                state['lost_seq'] = 2
            return echo.seq == 2
        return False

    r = _run_tight(sim, latency_blocks, drop_echoes)
    sec, imu = r['sec'], sim.imu
    assert r['pf'].n_applied >= 15                                # a request every 5 s from ~60 s
    # (1) never twice, never lost: for every sample the secondary's view of what the primary applied
    # equals what the primary really applied (exact), after the periodic echoes have arrived
    t = imu.t_ns[::7]
    np.testing.assert_array_equal(_applied_per_secondary(sec, t), _applied_by_primary(r['history'], t))
    # (2) the primary's own drift filter is untouched by the external correction (stationary epochs
    # use the invariant up to 100 s, then the drift is held): same estimates as without coupling
    np.testing.assert_allclose(r['drift'], loose['drift'], rtol=0, atol=1e-9 * DEG_H)
    # the primary's external total is the sum of the increments it applied (rounding only)
    np.testing.assert_allclose(r['prim'].external_drift_b, r['history'][-1][1], rtol=0, atol=1e-12 * DEG_H)
    # (3) the primary's output is the loose one minus the applied correction, sample by sample
    dt = np.diff(np.concatenate([[imu.t_ns[0] - 1_000_000], imu.t_ns])) * 1e-9
    expect = loose['dtheta'] - _applied_by_primary(r['history'], imu.t_ns) * dt[:, None]
    np.testing.assert_allclose(r['dtheta'], expect, rtol=0, atol=1e-15)
    # (4) total gyro correction = primary compensation + SINS residual = the secondary's estimate;
    # the navigation equals the loose run's (tolerance: rounding, and the late-echo fix-ups when
    # an echo came after the samples it covers were processed)
    nav, ref = r['nav'], loose['nav']
    assert np.array_equal(nav.t_ns, ref.t_ns)
    from limu_damping.core.secondary.error_model import position_error_enu
    dpos = position_error_enu(nav.lla, ref.lla)
    tol_m = 1e-6 if sec.counts['late_echo_fixups'] == 0 else 0.05
    assert np.abs(dpos).max() < tol_m, (np.abs(dpos).max(), sec.counts)
    np.testing.assert_allclose(nav.gyro_bias_b, ref.gyro_bias_b, rtol=0,
                               atol=1e-9 * DEG_H if tol_m < 1e-3 else 0.005 * DEG_H)
    if drop == 'first':
        # the held samples waited for the periodic re-echo (< feedback_timeout_s): still exact
        assert state['n1'] == 1 and sec.counts['late_echo_fixups'] == 0 and tol_m < 1e-3
    if drop == 'all_of_one':
        # the secondary timed out, assumed the old value, and reconciled from the next echo's prev.*
        assert sec.counts['feedback_timeouts'] >= 1 and sec.counts['late_echo_fixups'] >= 1


def test_primary_external_drift_survives_its_own_damping(sim, loose):
    """While stationary with the invariant in use (K_omega = 1), an external correction stays applied:
    the own filter does not see it as a drift change (moved into the filter's residual, it would be
    compensated away by the next stationary update)."""
    imu = sim.imu
    prim = PrimaryProcessor(primary_config())
    d = np.array([0.05, -0.03, 0.02]) * DEG_H
    k_apply = int(70.3e3)                     # mid-epoch, stationary (invariant epochs around it)
    out1 = prim.process(imu.t_ns[:k_apply], imu.dtheta_b[:k_apply], imu.dv_b[:k_apply])
    prim.apply_external_drift(d)
    prim.apply_external_drift(d)              # two requests: cumulative, each once
    k_end = int(99e3)
    out2 = prim.process(imu.t_ns[k_apply:k_end], imu.dtheta_b[k_apply:k_end], imu.dv_b[k_apply:k_end])
    assert sum(e.updated for e in out2.drift_events) > 5    # the invariant was used after the apply
    np.testing.assert_array_equal(prim.external_drift_b, 2 * d)
    comp = np.array(prim.status()['compensation_rad_s'])
    own = np.array([f.compensation for f in prim.drift.filters])
    np.testing.assert_allclose(comp - own, 2 * d, rtol=0, atol=1e-12 * DEG_H)
    # the output over the stationary span equals the uncoupled one minus 2 d dt
    dt = 1e-3
    got = np.concatenate([out1.dtheta_b, out2.dtheta_b])
    exp = loose['dtheta'][:k_end].copy()
    exp[k_apply:] -= 2 * d * dt
    np.testing.assert_allclose(got, exp, rtol=0, atol=1e-15)


def test_messages_round_trip_exactly_and_reject_bad_input():
    g = np.array([1.2345678901234567e-7, -np.pi * 1e-9, 0.0])
    a = np.array([1e-4, -2e-4, 3e-300])
    req = FeedbackRequest(7, 1_700_000_000_123_456_789, g, a)
    session, back = fb.decode_request(fb.encode_request(req, 's1'))
    assert session == 's1' and back.seq == 7 and back.t_apply_ns == req.t_apply_ns
    assert np.array_equal(back.gyro_drift_b, g) and np.array_equal(back.accel_bias_b, a)
    prev = FeedbackEcho('s1', 6, 5, g / 2, np.zeros(3))
    echo = fb.decode_echo(fb.encode_echo(FeedbackEcho('s1', 7, 2 ** 62, g, np.zeros(3), prev)))
    assert [s.seq for s in echo.steps()] == [6, 7] and echo.t_from_ns == 2 ** 62
    assert np.array_equal(echo.previous.gyro_drift_b, g / 2)
    msg = fb.encode_request(req, 's1')
    with pytest.raises(ValueError):
        fb.decode_echo(msg)                                   # wrong message
    msg.values = [kv for kv in msg.values if kv.key != 't_apply_ns']
    with pytest.raises(ValueError, match='t_apply_ns'):
        fb.decode_request(msg)
    msg = fb.encode_request(req, 's1')
    msg.values[3].value = 'nan'
    with pytest.raises(ValueError, match='non-finite'):
        fb.decode_request(msg)


def test_primary_feedback_rules():
    pf = PrimaryFeedback()
    r = lambda seq, t, x: FeedbackRequest(seq, t, np.array([x, 0, 0]), np.zeros(3))  # noqa: E731
    assert pf.on_request('A', r(1, 100, 1.0))
    assert not pf.on_request('A', r(1, 100, 5.0))            # duplicate seq ignored
    assert pf.before_sample(99) is None                      # not before t_apply
    np.testing.assert_array_equal(pf.before_sample(100), [1.0, 0, 0])
    assert pf.before_sample(101) is None                     # once
    assert pf.on_request('A', r(3, 90, 4.0))                  # t_apply already passed: next sample
    np.testing.assert_array_equal(pf.before_sample(120), [3.0, 0, 0])
    e = pf.echo()
    assert (e.seq, e.t_from_ns, e.previous.seq, e.previous.t_from_ns) == (3, 120, 1, 100)
    assert np.all(e.accel_bias_b == 0)
    assert pf.on_request('B', r(1, 130, 2.0))                 # restarted secondary: new session
    np.testing.assert_array_equal(pf.before_sample(130), [-2.0, 0, 0])
    pf.on_reset(140)                                          # primary reset: re-applied in full
    assert pf.echo().seq == 0 and np.all(pf.echo().gyro_drift_b == 0)
    np.testing.assert_array_equal(pf.before_sample(141), [2.0, 0, 0])
    assert pf.echo().seq_for('B') == 1 and pf.echo().seq_for('A') == 0


def test_a_request_with_a_sigma_is_an_observation_and_the_echo_says_what_was_taken():
    """With ``gyro_sigma_b`` the primary passes what it has not applied yet (the drift the secondary
    still sees) to ``observe_drift`` and echoes what that compensated, not the requested totals;
    the sigma survives the wire form exactly."""
    class Proc:
        def __init__(self):
            self.seen = []

        def observe_drift(self, residual, sigma):
            self.seen.append((residual.copy(), sigma.copy()))
            return 0.5 * residual

    pf, proc = PrimaryFeedback(), Proc()
    sig = np.array([1e-7, 2e-7, 3e-7])
    req = FeedbackRequest(1, 100, np.array([4e-6, 0.0, -2e-6]), np.zeros(3), sig)
    session, back = fb.decode_request(fb.encode_request(req, 'A'))
    assert np.array_equal(back.gyro_sigma_b, sig)
    assert fb.decode_request(fb.encode_request(FeedbackRequest(1, 100, np.zeros(3), np.zeros(3)),
                                               'A'))[1].gyro_sigma_b is None
    assert pf.on_request(session, back)
    assert not pf.apply(proc, 99) and pf.apply(proc, 100) and not pf.apply(proc, 101)
    np.testing.assert_array_equal(pf.echo().gyro_drift_b, [2e-6, 0.0, -1e-6])
    assert pf.on_request('A', FeedbackRequest(2, 200, np.array([4e-6, 0.0, -2e-6]), np.zeros(3), sig))
    assert pf.apply(proc, 200)
    np.testing.assert_array_equal(proc.seen[1][0], [2e-6, 0.0, -1e-6])    # the rest, not the total
    np.testing.assert_array_equal(pf.echo().gyro_drift_b, [3e-6, 0.0, -1.5e-6])
    assert not pf.on_request('A', FeedbackRequest(3, 300, np.zeros(3), np.zeros(3), -sig))



def test_process_block_applies_from_the_same_sample_as_the_per_sample_rule(sim):
    """:meth:`PrimaryFeedback.process_block` (a block split at ``t_apply_ns``) gives the same bits
    as the node's rule applied sample by sample, across two requests inside one block."""
    n = 2000
    t, th, dv = sim.imu.t_ns[:n], sim.imu.dtheta_b[:n], sim.imu.dv_b[:n]
    req = lambda seq, k, x: FeedbackRequest(seq, int(t[k]) - 1, np.array([x, -x, 2 * x]) * DEG_H,  # noqa: E731
                                            np.zeros(3))
    runs = []
    for per_sample in (True, False):
        prim, pf = PrimaryProcessor(primary_config()), PrimaryFeedback()
        outs, applied = [], []
        pf.on_request(SESSION, req(1, 700, 3.0))
        for a in range(0, n, 500):
            if a == 1000:
                pf.on_request(SESSION, req(2, 1234, -5.0))
            if per_sample:
                for k in range(a, a + 500):
                    delta = pf.before_sample(int(t[k]))
                    if delta is not None:
                        prim.apply_external_drift(delta)
                        applied.append(int(t[k]))
                    outs.append(prim.process(t[k:k + 1], th[k:k + 1], dv[k:k + 1]).dtheta_b)
            else:
                for got, out in pf.process_block(prim, t[a:a + 500], th[a:a + 500], dv[a:a + 500]):
                    if got is not None:
                        applied.append(got[0])
                    outs.append(out.dtheta_b)
        runs.append((np.concatenate(outs), applied, pf.echo()))
    (d1, a1, e1), (d2, a2, e2) = runs
    assert a1 == a2 == [int(t[700]), int(t[1234])]
    assert np.array_equal(d1, d2)
    assert (e1.seq, e1.t_from_ns) == (e2.seq, e2.t_from_ns)
    assert np.array_equal(e1.gyro_drift_b, e2.gyro_drift_b)


# ------------------------------------------------------------------ live: both nodes as processes

LIVE_RATE_HZ = 200
LIVE_DURATION_S = 30.0
LIVE_PACE = 4.0             # simulated seconds per wall second


_LIVE_SIM = {'scenario': 'vehicle', 'duration_s': LIVE_DURATION_S, 'seed': 3, 'imu_rate_hz': LIVE_RATE_HZ,
             'vehicle_initial_stationary_s': 18.0}


def _live_stream():
    return simulate_all(simulator_config(_LIVE_SIM))


@pytest.mark.live
@pytest.mark.slow
def test_live_nodes_tight_coupling(ros_env, tmp_path):
    """primary_processing (feedback_enabled) and secondary_processing (coupling tight) as separate OS
    processes over DDS, fed a 30 s simulated vehicle stream at 200 Hz (4x real time) from this
    process. The primary's output is the batch core's minus exactly the echoed totals (every sample);
    each request is applied once with the requested totals; the navigation equals the loose core run
    over the same data within 0.05 m (measured 1.4e-9 m: every echo arrived before the held samples
    were released; a late one would cost a small attitude/velocity fix-up), and so does
    ``limu-damping process`` closing the loop offline over a bag of the same stream."""
    pytest.importorskip('rclpy')
    from diagnostic_msgs.msg import DiagnosticStatus
    from live_nodes import CHAIN_HOPS, Feed, Probe, imu_gps_items, start, stop_all
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu, NavSatFix

    from limu_damping.core.common.imu_stream import increments_from_rates
    from limu_damping.core.secondary.error_model import position_error_enu
    from limu_damping.nodes import common

    sim = _live_stream()
    imu, gps = sim.imu, sim.gps
    dt = 1.0 / LIVE_RATE_HZ
    w, f = imu.dtheta_b / dt, imu.dv_b / dt
    # feedback_timeout_s 5 s of data (1.25 s wall at 4x): echoes are waited for, not assumed
    sec_over = {'coupling': 'tight', 'alignment_duration_s': 10.0, 'feedback_period_s': 2.0,
                'nominal_imu_rate_hz': float(LIVE_RATE_HZ), 'imu_lag_s': 0.3, 'feedback_timeout_s': 5.0}
    probe = Probe('tight_probe')
    keep = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
    got = probe.subscribe(Imu, '/limu/imu/corrected', common.lossless_qos(20000))
    reqs = probe.subscribe(DiagnosticStatus, '/limu/feedback/request', keep)
    echoes = probe.subscribe(DiagnosticStatus, '/limu/feedback/applied', keep)
    fixes = probe.subscribe(NavSatFix, '/limu/nav/fix', common.lossless_qos(2000))
    diags = probe.subscribe_diagnostics(common.stream_qos(1000))
    # acknowledged pace, at most 4x: the lead (8 s of data) stays above what the secondary holds
    # back waiting for an echo (feedback_timeout_s + imu_lag_s), so the pace never waits on it
    feed = Feed(probe, imu_gps_items(probe, imu.t_ns, w, f, gps, common.lossless_qos(20000)),
                hops=CHAIN_HOPS,
                lead_s=8.0)
    procs = {'primary': start('primary_processing', {'feedback_enabled': True,
                                                     'imu_rate_hz': float(LIVE_RATE_HZ)}, ros_env),
             'secondary': start('secondary_processing', sec_over, ros_env)}
    logs = {}
    try:
        probe.wait_chain_ready(diags, procs,
                               extra={'/limu/feedback/request': 1, '/limu/feedback/applied': 1})
        feed.run(pace=LIVE_PACE, procs=procs)
        probe.drain(got, int(imu.t_ns[-1]), then=2.5, procs=procs)   # held samples, echoes (1 s)
        # the secondary's outputs to the end of its input (it holds imu_lag_s back and may wait for
        # an echo): however far behind the load left it
        probe.drain(fixes, int(imu.t_ns[-1]) - int(1e9), then=1.0, procs=procs)
    finally:
        logs = stop_all(procs)
        probe.close()
    logs = list(logs.values())
    log = '\n'.join(logs)

    # what the primary applied, from its echoes (exact: repr floats)
    decoded = [fb.decode_echo(m) for m in echoes]
    steps = {}
    for e in decoded:
        for s in e.steps():
            steps[s.t_from_ns] = (s.seq, s.gyro_drift_b)
    history = [(t, g) for t, (_, g) in sorted(steps.items())]
    requests = [fb.decode_request(m)[1] for m in reqs]
    assert len(requests) >= 6, log                    # every 2 s from ~10 s on
    # each request (except possibly the newest) was applied once, with its own totals, at or after
    # t_apply
    by_seq = {}
    for t_from, (seq, g) in steps.items():
        assert seq not in by_seq or seq == 0, (seq, steps)
        by_seq[seq] = (t_from, g)
    for req in requests[:-1]:
        t_from, g = by_seq[req.seq]
        assert t_from >= req.t_apply_ns and np.array_equal(g, req.gyro_drift_b)

    # the primary's output: the batch core on the same messages minus exactly the echoed totals
    from limu_damping.offline.process import primary_config_of, primary_values
    vals = primary_values(overrides={'imu_rate_hz': float(LIVE_RATE_HZ)})
    nominal = int(round(1e9 / LIVE_RATE_HZ))
    gap = int(vals['gap_factor'] * nominal)
    th_in = increments_from_rates(imu.t_ns, w, nominal, gap)
    dv_in = increments_from_rates(imu.t_ns, f, nominal, gap)
    ref = PrimaryProcessor(primary_config_of(vals)).process(imu.t_ns, th_in, dv_in)
    stamps = np.array([common.ns_from_time(m.header.stamp) for m in got], np.int64)
    assert np.array_equal(stamps, imu.t_ns), (stamps.size, imu.t_ns.size)
    rates = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for m in got])
    ext = _applied_by_primary(history, stamps)
    np.testing.assert_allclose(rates * dt + ext * dt, ref.dtheta_b, rtol=0, atol=1e-15)
    assert np.abs(ext).max() > 0                      # corrections were really applied

    # navigation: the loose core run over the batch primary output and the same GPS
    loose_sec = SecondaryProcessor(secondary_config({k: v for k, v in sec_over.items()
                                                     if k != 'coupling'} | {'imu_lag_s': 0.0}))
    loose_sec.add_gps_fix(gps.t_ns, gps.lla, gps.sigma_pos_enu, gps.status)
    loose_sec.add_gps_vel(gps.t_ns, gps.vel_n, gps.sigma_vel)
    loose_sec.add_imu(ref.t_ns, ref.dtheta_b, ref.dv_b)
    loose_sec.flush()
    out = loose_sec.outputs()
    t_fix = np.array([common.ns_from_time(m.header.stamp) for m in fixes], np.int64)
    lla_fix = np.array([[np.radians(m.latitude), np.radians(m.longitude), m.altitude] for m in fixes])
    common_t, i_live, i_ref = np.intersect1d(t_fix, out.t_ns, return_indices=True)
    assert common_t.size > 0.9 * out.t_ns.size, (t_fix.size, out.t_ns.size, t_fix[:4], out.t_ns[:4])
    dpos = position_error_enu(lla_fix[i_live], out.lla[i_ref])
    print(f'live tight vs loose core: max |dpos| = {np.abs(dpos).max():.2e} m over {common_t.size} '
          f'outputs; {len(requests)} requests, {len(history)} applied steps')
    assert np.abs(dpos).max() < 0.05

    # live tight == offline tight: `process` closing the loop over a bag of the same stream
    from limu_damping.offline.process import process_bag
    from limu_damping.offline.simulate import resolve_simulator_values, write_bag
    bag, out_bag = tmp_path / 'live_stream', tmp_path / 'offline_tight'
    write_bag(resolve_simulator_values(_LIVE_SIM), bag, progress=False)
    process_bag(bag, out_bag, overrides={'primary.imu_rate_hz': float(LIVE_RATE_HZ),
                                         **{f'secondary.{k}': v for k, v in sec_over.items()}},
                variants=False, progress=False)
    off = _corrected_and_fix(out_bag)
    assert np.array_equal(off['t'], stamps)
    ext_off = np.array(off['doc']['primary_estimates']['external_drift_rad_s'])
    assert np.abs(ext_off).max() > 0
    common_t, i_live, i_off = np.intersect1d(t_fix, off['fix_t'], return_indices=True)
    assert common_t.size > 0.9 * off['fix_t'].size
    dpos = position_error_enu(lla_fix[i_live], off['lla'][i_off])
    print(f'live tight vs offline tight: max |dpos| = {np.abs(dpos).max():.2e} m')
    assert np.abs(dpos).max() < 0.05


# -- tight coupling across a looped bag ------------------------------------------------------------

def _run_tight_looped(sim, passes, imu_delay_blocks=0, drop_echo=None):
    """The exchange over a stream made of ``passes`` = [(first_sample, latency_blocks), ...], each pass
    the simulated data from ``first_sample`` to the end (a looped bag: the stamps jump back). The
    primary resets on the jump and the harness does what the primary node does then
    (``PrimaryFeedback.on_reset`` and an echo at once). The corrected IMU reaches the secondary
    ``imu_delay_blocks`` after the primary produced it (messages on different topics are not
    ordered); ``drop_echo(echo)`` loses an echo."""
    prim = PrimaryProcessor(primary_config())
    pf = PrimaryFeedback()
    sec = SecondaryProcessor(_sec_cfg(sim, coupling='tight', feedback_period_s=5.0))
    g, imu = sim.gps, sim.imu
    to_primary, to_secondary, imu_q = [], [], []
    history = [[]]                             # per pass: (t_from_ns, applied totals) of the primary
    outs_per_pass, nav_per_pass, pass_of_block = [], [[]], []
    n = imu.t_ns.size
    for p, (a0, latency) in enumerate(passes):
        pass_of_block += [(p, a, min(a + BLOCK, n), latency) for a in range(a0, n, BLOCK)]

    def add_gps(a0):
        m = g.t_ns >= imu.t_ns[a0]
        sec.add_gps_fix(g.t_ns[m], g.lla[m], g.sigma_pos_enu[m], g.status[m])
        sec.add_gps_vel(g.t_ns[m], g.vel_n[m], g.sigma_vel[m])

    def send_echo(k, latency):
        e = pf.echo()
        if drop_echo is None or not drop_echo(e):
            to_secondary.append((k + latency, fb.encode_echo(e)))

    add_gps(passes[0][0])
    gps_pass = -1
    n_steps = len(pass_of_block)
    latency = passes[0][1]
    send_echo(0, latency)
    for k in range(n_steps + 4 * max(lat for _, lat in passes) + imu_delay_blocks + 25):
        if k < n_steps:
            p, a, b, latency = pass_of_block[k]
            if p != gps_pass:                  # a bag's GPS replays with it (after our reset)
                gps_pass = p
                pending_gps = True
        for q, handler in ((to_primary, 'p'), (to_secondary, 's')):
            for m in [m for m in q if m[0] <= k]:
                q.remove(m)
                if handler == 'p':
                    pf.on_request(*fb.decode_request(m[1]))
                else:
                    sec.add_echo(fb.decode_echo(m[1]), SESSION)
        for m in [m for m in imu_q if m[0] <= k]:
            imu_q.remove(m)
            out, p_out, first = m[1], m[2], m[3]
            nav_per_pass[-1].append(sec.outputs())    # as the node: drained after every message
            if first:                          # the jumped sample reaches us: we reset, GPS again
                nav_per_pass.append([])
                sec.add_imu(out.t_ns[:1], out.dtheta_b[:1], out.dv_b[:1])
                add_gps(passes[p_out][0])
                sec.add_imu(out.t_ns[1:], out.dtheta_b[1:], out.dv_b[1:])
            else:
                sec.add_imu(out.t_ns, out.dtheta_b, out.dv_b)
            outs_per_pass[p_out].append(out.dtheta_b)
        if k >= n_steps:
            if k % 10 == 0:
                send_echo(k, latency)
            continue
        t = imu.t_ns[a:b]
        cut = b - a
        if pf.newest is not None and (pf.newest[0], pf.newest[1].seq) != pf.applied_id:
            cut = int(np.searchsorted(t, pf.newest[1].t_apply_ns, side='left'))
        for lo, hi in ((0, cut), (cut, b - a)):
            if hi <= lo:
                continue
            resets = prim.n_resets
            delta = pf.before_sample(int(t[lo]))
            if delta is not None:
                prim.apply_external_drift(delta)
                history[-1].append((int(t[lo]), pf.applied_g.copy()))
                send_echo(k, latency)
            out = prim.process(t[lo:hi], imu.dtheta_b[a + lo:a + hi], imu.dv_b[a + lo:a + hi])
            if prim.n_resets != resets:        # the node: forget the external part, echo at once
                pf.on_reset(int(t[lo]))
                history.append([])
                send_echo(k, latency)
            if pending_gps:
                outs_per_pass.append([])
            imu_q.append((k + imu_delay_blocks, out, p, pending_gps and p > 0))
            pending_gps = False
        if k % 10 == 0:
            send_echo(k, latency)
        req = sec.feedback_request()
        if req is not None:
            to_primary.append((k + latency, fb.encode_request(req, SESSION)))
    sec.flush()
    nav_per_pass[-1].append(sec.outputs())
    nav = [{k: np.concatenate([getattr(o, k) for o in parts]) for k in ('t_ns', 'lla', 'gyro_bias_b')}
           for parts in nav_per_pass]
    return {'sec': sec, 'prim': prim, 'pf': pf, 'history': history,
            'dtheta': [np.concatenate(o) for o in outs_per_pass], 'nav': nav}


@pytest.mark.parametrize('case', ['echo_overtakes_imu', 'reset_echoes_lost_partial_loop'])
@pytest.mark.slow
def test_tight_across_a_looped_bag(sim, case):
    """Across a backwards jump both levels reset and each pass is exactly a fresh run: for every
    sample the secondary's view of the primary's compensation is what the primary applied (nothing
    twice, nothing lost), and the navigation of each pass equals a single tight run of the same data
    with the same timing. Cases: the primary's reset echo arrives before the jumped IMU (IMU 2 blocks
    late: it must not be reconciled into the old pass); the loop goes back to 20 s (the old pass's
    corrections at 65..145 s are ahead), every echo of the primary's reset state is lost and the
    delivery latency changes from 100 to 500 ms (the old pass's echoes must not be used: the old
    code assumed its 75 s correction over 75..80 s of the new pass). About 40 s (4 runs of 150-280 s
    of data)."""
    if case == 'echo_overtakes_imu':
        passes, delay, drop = [(0, 1), (0, 1)], 2, None
    else:
        passes, delay = [(0, 1), (20_000, 5)], 0
        drop = lambda e: e.seq == 0 and e.t_from_ns > 0          # noqa: E731 - the reset state
    r = _run_tight_looped(sim, passes, delay, drop)
    sec, imu = r['sec'], sim.imu
    assert r['prim'].n_resets == 1 and sec.counts['resets'] == 1 and len(r['history']) == 2
    assert all(len(h) >= 10 for h in r['history'])             # corrections applied in both passes
    t = imu.t_ns[::7]
    # what the secondary now assumes for the stamps of the second pass = what the primary applied
    np.testing.assert_array_equal(_applied_per_secondary(sec, t), _applied_by_primary(r['history'][1], t))
    refs = [_run_tight_looped(sim, [p], delay, drop) for p in
            ([passes[0]] if passes[0] == passes[1] else passes)]
    refs = refs * (3 - len(refs))
    from limu_damping.core.secondary.error_model import position_error_enu
    assert len(r['nav']) == 2
    for p, nav in enumerate(r['nav']):
        ref = refs[p]['nav'][0]
        m = min(nav['t_ns'].size, ref['t_ns'].size)    # pass 1: samples still staged at the jump are lost
        assert m > 600 and ref['t_ns'].size - m <= 1
        assert np.array_equal(nav['t_ns'][:m], ref['t_ns'][:m])
        assert np.abs(position_error_enu(nav['lla'][:m], ref['lla'][:m])).max() < 1e-9, p
        np.testing.assert_allclose(nav['gyro_bias_b'][:m], ref['gyro_bias_b'][:m], rtol=0,
                                   atol=1e-12 * DEG_H)
        # the primary's output of the pass equals the single run's, sample by sample
        np.testing.assert_array_equal(r['dtheta'][p], refs[p]['dtheta'][0])
    assert sec.counts['late_echo_fixups'] == refs[0]['sec'].counts['late_echo_fixups'] + \
        refs[1]['sec'].counts['late_echo_fixups']
    if case == 'echo_overtakes_imu':
        assert sec.counts['echo_skipped_jump'] >= 1



def _corrected_and_fix(bag):
    from limu_damping.io.bag import BagReader
    from limu_damping.offline.process import PROCESSING_KEY, read_custom_json
    with BagReader(bag) as r:
        doc = read_custom_json(r, PROCESSING_KEY)
        imu = [m for _, _, m in r.messages(['/limu/imu/corrected'])]
        fix = [m for _, _, m in r.messages(['/limu/nav/fix'])]
    from limu_damping.nodes import common
    return {'doc': doc,
            't': np.array([common.ns_from_time(m.header.stamp) for m in imu], np.int64),
            'w': np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                           for m in imu]),
            'fix_t': np.array([common.ns_from_time(m.header.stamp) for m in fix], np.int64),
            'lla': np.array([[np.radians(m.latitude), np.radians(m.longitude), m.altitude]
                             for m in fix]).reshape(-1, 3)}


@pytest.mark.slow
def test_process_closes_the_loop_with_tight_coupling(tmp_path):
    """``process`` with ``coupling: tight`` runs both levels as one loop: the corrected stream is
    the loose one minus the secondary's requested totals, applied from a stamp on (every step is
    one of the requests, the last one the primary's final external total); the secondary, which
    subtracts only what the primary has not applied, navigates as in the loose run."""
    from limu_damping.cli.main import main
    from limu_damping.core.secondary.error_model import position_error_enu
    raw = tmp_path / 'raw'
    assert main(['simulate', '--scenario', 'vehicle', '--duration', '100', '--seed', '3', '--out',
                 str(raw), '--no-progress']) == 0
    runs = {}
    for case in ('loose', 'tight'):
        assert main(['process', str(raw), '--out', str(tmp_path / case), '--quiet',
                     '--set', f'secondary.coupling={case}']) == 0
        runs[case] = _corrected_and_fix(tmp_path / case)
    lo, ti = runs['loose'], runs['tight']
    assert np.array_equal(lo['t'], ti['t'])
    ext = np.array(ti['doc']['primary_estimates']['external_drift_rad_s'])
    assert np.abs(ext).max() > 0.01 * DEG_H                       # the loop carried requests
    diff = lo['w'] - ti['w']                                      # what the primary applied
    steps = np.unique(np.round(diff / DEG_H, 6), axis=0)
    assert 2 <= len(steps) <= 10                                  # zero, then one per request
    np.testing.assert_allclose(diff[-1], ext, rtol=0, atol=1e-12 * DEG_H)
    assert np.array_equal(lo['fix_t'], ti['fix_t'])
    assert np.abs(position_error_enu(lo['lla'], ti['lla'])).max() < 1e-6


def test_the_loop_refuses_when_the_secondary_accepts_other_stamps(sim):
    """The GPS is checked on the uncoupled pass's stamps: a loop whose secondary accepted other
    stamps stops (TightLoopError) instead of running on checks that do not hold."""
    from limu_damping.core.input.path import Released
    from limu_damping.offline.process import secondary_input_path, secondary_values
    from limu_damping.offline.tight_loop import TightLoopError, run_tight
    n = 3000
    imu = sim.imu
    dt_ns = np.full(n, 1_000_000, np.int64)
    rel = Released(imu.t_ns[:n], dt_ns, imu.dtheta_b[:n] / 1e-3, imu.dv_b[:n] / 1e-3,
                   np.arange(n), np.arange(n))
    vals = secondary_values(overrides={'coupling': 'tight'})
    path, _ = secondary_input_path(vals)
    with pytest.raises(TightLoopError, match='uncoupled pass'):
        run_tight(primary_config(), SecondaryProcessor(_sec_cfg(sim, coupling='tight')), path, rel,
                  imu.dtheta_b[:n], imu.dv_b[:n], imu.t_ns[:n], imu.t_ns[1:n], 100, 500_000_000)


def test_a_drift_observation_is_one_estimate(sim):
    """``feedback_fusion: filter``: the secondary's residual drift is an observation of the primary's
    drift filters. Sharper than the filter's own estimate, it wins (the filter's variance becomes the
    observation's, as covariance intersection gives for one state), K_omega = 1 compensates it from
    the next sample on, and the invariant that follows sees it (the estimate stays where the
    observation put it instead of being pulled back: the levels do not estimate it twice). Less
    sharp, it changes nothing (bit for bit)."""
    imu, truth = sim.imu, sim.truth
    k1, k2 = 30_000, 80_000                                  # both inside the 90 s stop
    runs = {}
    for case in ('none', 'sharp', 'vague'):
        prim = PrimaryProcessor(primary_config())
        out1 = prim.process(imu.t_ns[:k1], imu.dtheta_b[:k1], imu.dv_b[:k1])
        before = np.array(prim.status()['drift_rad_s'])
        sig_p = np.array(prim.status()['drift_sigma_rad_s'])
        true = truth.gyro_drift_b[np.searchsorted(truth.t_ns, imu.t_ns[k1])]
        # an observation 0.05 deg/h off the estimate towards the truth on each axis
        resid = before + 0.05 * DEG_H * np.sign(true - before) - before
        dc = np.zeros(3)
        if case != 'none':
            sig = sig_p / 10 if case == 'sharp' else sig_p * 2
            dc = prim.observe_drift(resid, sig)
            after_sig = np.array(prim.status()['drift_sigma_rad_s'])
        out2 = prim.process(imu.t_ns[k1:k2], imu.dtheta_b[k1:k2], imu.dv_b[k1:k2])
        runs[case] = {'dth': np.concatenate([out1.dtheta_b, out2.dtheta_b]), 'dc': dc,
                      'drift': np.array(prim.status()['drift_rad_s']), 'before': before,
                      'resid': resid, 'sig': after_sig if case != 'none' else sig_p, 'sig_p': sig_p}
    none, sharp, vague = runs['none'], runs['sharp'], runs['vague']
    assert np.array_equal(vague['dth'], none['dth']) and np.all(vague['dc'] == 0)
    np.testing.assert_allclose(sharp['sig'], sharp['sig_p'] / 10, rtol=1e-6)
    np.testing.assert_allclose(sharp['dc'], sharp['resid'], rtol=0.02)   # gain ~0.99, K_omega 1
    # from the next sample on the output carries the new compensation (increments of 1 ms)
    d = none['dth'][k1:k1 + 1000] - sharp['dth'][k1:k1 + 1000]
    np.testing.assert_allclose(d, np.broadcast_to(sharp['dc'] * 1e-3, d.shape), rtol=1e-6, atol=1e-18)
    # 50 s of invariant later the estimate is still nearer the observation than the old estimate
    # (the invariant weighs in with 50 s of new data; compensated outside the filters, as
    # ``external`` does, the estimate would not have moved at all)
    moved = (sharp['drift'] - none['drift']) / sharp['dc']
    assert np.all(moved > 0.3) and np.all(moved < 1.1), moved


def _chain_run(bag, out, overrides):
    """``process`` + ``evaluate`` as ``bench/bench_chain.py`` runs one case: the metrics, the
    corrected rates and the primary's final status."""
    from limu_damping.offline.evaluate import evaluate_run
    from limu_damping.offline.process import process_bag
    process_bag(bag, out, overrides=overrides, variants=False, progress=False, overwrite=True)
    m = evaluate_run(out)
    c = _corrected_and_fix(out)
    return {'m': m, 'w': c['w'], 'status': c['doc']['primary_estimates']}


@pytest.mark.slow
@pytest.mark.parametrize('scenario', ['turntable', 'vehicle'])
def test_tight_against_loose_on_the_turntable_and_at_vehicle_stops(tmp_path, scenario):
    """What closing the loop changes, on the navigation-grade RLG of the defaults (900 s, seed 1:
    ``bench_chain.py --duration-scale 0.5``, a development seed; figures in
    bench/results/chain_coupling.md). Where it should differ, it does:

    * ``feedback_fusion: external`` compensates the secondary's GPS-aided drift estimate at the
      sensor level in place of the primary's: the corrected stream differs from the loose one, and
      it is worse: with the invariant at the stops the primary's estimate is the sharper one, so the
      residual drift of the corrected stream (RMS over the run, the norm over the axes) is larger
      (measured: turntable 0.237 against 0.175 deg/h, vehicle 0.180 against 0.091 deg/h);
    * ``feedback_fusion: filter`` takes the secondary's estimate only where its sigma is below the
      primary's; here it never is (no observation taken on any axis), so the corrected stream is the
      loose one bit for bit;
    * with ``attitude_from_secondary`` the secondary's attitude reaches the primary's invariant at
      the stops (attitude fixes used);

    and the navigation is the same within 5 % in horizontal RMS whichever runs. This is why
    ``coupling: loose`` is the default."""
    from limu_damping.offline.simulate import resolve_simulator_values, write_bag
    bag = tmp_path / 'raw'
    write_bag(resolve_simulator_values({'scenario': scenario, 'duration_s': 900.0, 'seed': 1}), bag,
              progress=False)
    cases = {'loose': {},
             'external': {'secondary.coupling': 'tight'},
             'filter': {'secondary.coupling': 'tight', 'secondary.feedback_fusion': 'filter'}}
    if scenario == 'vehicle':
        cases['closed'] = {**cases['filter'], 'primary.attitude_from_secondary': True}
    runs = {k: _chain_run(bag, tmp_path / k, v) for k, v in cases.items()}

    def residual(k):
        return float(np.linalg.norm(runs[k]['m']['primary.residual_drift_deg_per_h']))
    lo, ext, fil = runs['loose'], runs['external'], runs['filter']
    assert not np.array_equal(ext['w'], lo['w'])
    assert residual('loose') < 0.9 * residual('external'), (residual('loose'), residual('external'))
    assert fil['status']['secondary_drift_observations'] == [0, 0, 0]
    assert np.array_equal(fil['w'], lo['w'])
    if 'closed' in runs:
        assert runs['closed']['status']['attitude_fixes_used'] > 0
        assert lo['status']['attitude_fixes_used'] == 0
    h0 = lo['m']['secondary.horizontal_rms_m']
    for k, r in runs.items():
        assert abs(r['m']['secondary.horizontal_rms_m'] - h0) <= 0.05 * h0, (k, r['m'])
