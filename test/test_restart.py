"""Faults in the process graph: nodes killed (SIGKILL) and restarted mid-run, a slow consumer.

Real OS processes over DDS. This process plays the sensors: a simulated vehicle (200 Hz IMU, 1 Hz
GPS) published at 4x real time, and at 1x while a node is down (the data keeps flowing in real time
while the node restarts: the outage in data time is the restart time, ~2-5 s).

* Primary killed and restarted (loose coupling): the secondary sees no IMU while the primary is down
  and publishes nothing (it holds: nothing to integrate), counts the gap when the IMU resumes and
  reports it in /diagnostics (WARN naming ``imu_gaps``), never publishes NaN, and is back within a
  stated distance of truth and of the uninterrupted core run within a stated time.
* Secondary killed and restarted with ``coupling: tight``: the new run (a new feedback session)
  re-aligns on the stationary vehicle, learns from the primary's re-echo what the primary already
  applies, and its requests replace (never add to) the primary's compensation: the primary's output
  equals the batch core minus exactly the echoed totals, sample by sample.
* Slow consumer: a subscriber of /limu/imu/corrected (another process) stalls 1 s; the primary still
  takes and publishes every input in time (its writer is KEEP_LAST: it never blocks on a reader), the
  stalled reader at the secondary's depth loses nothing, a reader with a 100-deep history loses
  the samples beyond its depth, and that loss is visible (stamps gap) and counted.
"""
import json
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from live_nodes import CHAIN_HOPS, Feed, Probe, diag_values, imu_gps_items, start, stop  # noqa: E402

RATE_HZ = 200
DT_NS = 1_000_000_000 // RATE_HZ
PACE = 4.0                       # simulated seconds per wall second (1.0 while a node is down)
OUTAGE_PACE = 1.0


def _simulate(duration_s, stationary_s, seed):
    from limu_damping.core.sim.simulator import simulate_all
    from limu_damping.params.simulator import simulator_config
    return simulate_all(simulator_config({'scenario': 'vehicle', 'duration_s': duration_s, 'seed': seed,
                                     'imu_rate_hz': RATE_HZ,
                                     'vehicle_initial_stationary_s': stationary_s}))


def _feed(probe, sim, lead_s=6.0):
    """The simulated IMU (raw, rates) and GPS at an acknowledged pace: at most ``lead_s`` of data
    ahead of the slower node's progress (its outputs and its diagnostics, 1 Hz wall: 4 s of data
    at PACE, hence 6 s)."""
    dt = 1.0 / RATE_HZ
    feed = Feed(probe, imu_gps_items(probe, sim.imu.t_ns, sim.imu.dtheta_b / dt, sim.imu.dv_b / dt,
                                     sim.gps), hops=CHAIN_HOPS, lead_s=lead_s)
    feed.imu = probe.pubs['/limu/imu/raw']
    return feed


def _imu_sent(n):
    """``until`` of :meth:`Feed.run`: stop once ``n`` IMU samples have been sent."""
    return lambda f: f.sent(f.imu) >= n


def _fix_arrays(fixes):
    from limu_damping.nodes import common
    t = np.array([common.ns_from_time(m.header.stamp) for m in fixes], np.int64)
    lla = np.array([[np.radians(m.latitude), np.radians(m.longitude), m.altitude] for m in fixes])
    return t, lla.reshape(-1, 3)


def _truth_at(sim, t_ns):
    tt = sim.truth.t_ns
    return np.stack([np.interp(t_ns, tt, sim.truth.lla[:, i]) for i in range(3)], axis=1)


def _horizontal_error(sim, t_ns, lla):
    from limu_damping.core.secondary.error_model import position_error_enu
    return np.linalg.norm(position_error_enu(lla, _truth_at(sim, t_ns))[:, :2], axis=1)


# ----------------------------------------------------------------------------- primary restart

PRIMARY = {'imu_rate_hz': float(RATE_HZ)}


def _secondary_loose(sim):
    lat, lon, alt = sim.truth.lla[0]
    return {'nominal_imu_rate_hz': float(RATE_HZ), 'alignment': 'parameters', 'imu_lag_s': 0.3,
            'initial_lat_deg': float(np.degrees(lat)), 'initial_lon_deg': float(np.degrees(lon)),
            'initial_alt_m': float(alt)}


@pytest.mark.live
@pytest.mark.slow
def test_primary_killed_and_restarted_secondary_holds_and_reconverges(ros_env):
    """~18 s wall unloaded: 15 s of data at 4x, the outage at 1x, 16 s of data at 4x after it.

    Acknowledged pace (at most 6 s of data ahead of the nodes' progress) except while the primary is down:
    then the data flows at 1x, so the outage in data time is the restart's wall time (~3 s
    unloaded; ~30 s at load 15, within the 0.5-60 s the test allows and the 90 s of data)."""
    from sensor_msgs.msg import Imu, NavSatFix

    from limu_damping.nodes import common
    # the vehicle rests for the first 40 s (the primary's bench case: the outage falls in it), then
    # drives: the recovery is checked standing and driving (the in-process test below covers an
    # outage while driving)
    sim = _simulate(90.0, 40.0, seed=31)
    probe = Probe('restart_probe')
    got = probe.subscribe(Imu, '/limu/imu/corrected', common.stream_qos(10000))
    fixes = probe.subscribe(NavSatFix, '/limu/nav/fix', common.stream_qos(2000))
    diags = probe.subscribe_diagnostics(common.stream_qos(1000))
    feed = _feed(probe, sim)
    prim = start('primary_processing', PRIMARY, ros_env)
    sec = start('secondary_processing', _secondary_loose(sim), ros_env)
    logs = {}
    k_kill = 15 * RATE_HZ
    try:
        procs = {'primary': prim, 'secondary': sec}
        probe.wait_chain_ready(diags, procs)
        feed.run(_imu_sent(k_kill), pace=PACE, procs=procs)
        feed.wait_caught_up(procs=procs)                 # both nodes have the data sent so far
        t_kill = int(sim.imu.t_ns[k_kill - 1])          # the last sample sent to the first primary
        known = probe.endpoint_gids('/limu/imu/raw')
        prim.kill()                                      # SIGKILL: no clean-up, no goodbye
        logs['primary_1'] = stop(prim)
        prim = start('primary_processing', PRIMARY, ros_env)
        n_diag = len(diags)
        # the data keeps flowing in real time (a real-time window: the outage in data time is the
        # restart's wall time) until our writer has matched the new primary's reader (the killed
        # one stays in the graph and matched until its lease expires: count against the graph)
        # and the new primary's output writer has matched the secondary and this probe
        feed.run(lambda f: prim.poll() is not None or (
            probe.new_endpoint('/limu/imu/raw', 'primary_processing', known)
            and f.imu.get_subscription_count() >= probe.subscribers('/limu/imu/raw')
            and any(int(v.get('output_subscribers', 0)) >= 2
                    for _, _, v in diag_values(diags[n_diag:], 'primary_processing'))),
            pace=OUTAGE_PACE, gated=False)
        assert prim.poll() is None, stop(prim)
        feed.run(_imu_sent(feed.sent(feed.imu) + 16 * RATE_HZ), pace=PACE,
                 procs={'primary': prim, 'secondary': sec})
        probe.drain(got, feed.t_last)
    finally:
        logs['primary_2'] = stop(prim)
        logs['secondary'] = stop(sec)
        probe.close()

    stamps = np.array([common.ns_from_time(m.header.stamp) for m in got], np.int64)
    # the restarted primary published what it received; the outage is one hole in its output
    # (what the first primary had queued but not processed died with it: under load it lags)
    before, after = stamps[stamps <= t_kill], stamps[stamps > t_kill]
    assert before.size > 0.5 * k_kill and after.size > 12 * RATE_HZ, (before.size, after.size)
    assert np.all(np.diff(before) == DT_NS)
    t_kill = int(before[-1])                            # the last corrected sample before
    t_back = int(after[0])                              # the first one after the outage
    outage_s = (t_back - t_kill) * 1e-9
    assert np.all(np.diff(after) == DT_NS) and after[-1] == sim.imu.t_ns[feed.sent(feed.imu) - 1]
    assert 0.5 < outage_s < 60.0, outage_s

    t_fix, lla = _fix_arrays(fixes)
    assert np.all(np.isfinite(lla)), 'NaN published'
    # holds: nothing is published for the time no IMU came (outputs are at IMU stamps)
    inside = (t_fix > t_kill + 0.1e9) & (t_fix < t_back)
    assert not inside.any(), t_fix[inside]
    err = _horizontal_error(sim, t_fix, lla)
    pre = t_fix <= t_kill
    assert err[pre].max() < 10.0, err[pre].max()                # GPS-aided
    # gap detected and counted, reported as WARN naming it
    sd = diag_values(diags, 'secondary_processing')
    later = [(lvl, msg, v) for lvl, msg, v in sd if int(v['imu_in']) > before.size + 2 * RATE_HZ]
    assert later and int(later[-1][2]['count_imu_gaps']) >= 1, sd[-1]
    assert any(lvl == 1 and 'imu_gaps' in msg for lvl, msg, _ in later), [s[:2] for s in later]
    # ... and while it lasts: no IMU for > 1 s is a WARN naming it (diagnostics every 1 s wall)
    silent = [(lvl, msg) for lvl, msg, v in sd if float(v.get('imu_silent_s', 0)) > 1.0]
    assert silent and all(lvl == 1 and 'imu_silent' in msg for lvl, msg in silent), sd[-1]
    # reconverges: within 10 s of data after the IMU resumed, back within 10 m of truth horizontally
    # and 5 m of the uninterrupted core run, and stays there to the end
    settled = t_fix >= t_back + 10_000_000_000
    assert settled.sum() > 40, settled.sum()
    print(f'primary outage {outage_s:.1f} s; horizontal error before {err[pre].max():.2f} m, '
          f'during recovery {err[t_fix >= t_back].max():.2f} m, after 10 s {err[settled].max():.2f} m')
    assert err[settled].max() < 10.0, err[settled].max()
    ref_t, ref_lla = _uninterrupted(sim)
    from limu_damping.core.secondary.error_model import position_error_enu
    # (the live output grid starts at the first sample the secondary received: interpolate the
    # reference, 10 Hz, to the live stamps; the interpolation error is centimetres)
    ref_at = np.stack([np.interp(t_fix[settled], ref_t, ref_lla[:, i]) for i in range(3)], axis=1)
    d_ref = np.linalg.norm(position_error_enu(lla[settled], ref_at)[:, :2], axis=1)
    print(f'after 10 s: {d_ref.max():.2f} m from the uninterrupted run')
    assert d_ref.max() < 5.0, d_ref.max()


def _uninterrupted(sim):
    """The batch core pipeline over the same data without an outage: (t_ns, lla) at the outputs."""
    from limu_damping.core.common.imu_stream import increments_from_rates
    from limu_damping.core.primary.processor import PrimaryProcessor
    from limu_damping.core.secondary.processor import SecondaryProcessor
    from limu_damping.offline.process import (
        primary_config_of,
        primary_values,
        secondary_config_of,
        secondary_values,
        stream_intervals,
    )
    vals = primary_values(overrides=PRIMARY)
    nominal, gap = stream_intervals(vals)
    imu, gps = sim.imu, sim.gps
    dt = 1.0 / RATE_HZ
    th = increments_from_rates(imu.t_ns, imu.dtheta_b / dt, nominal, gap)
    dv = increments_from_rates(imu.t_ns, imu.dv_b / dt, nominal, gap)
    out = PrimaryProcessor(primary_config_of(vals)).process(imu.t_ns, th, dv)
    sv = secondary_values(overrides={**_secondary_loose(sim), 'imu_lag_s': 0.0})
    sec = SecondaryProcessor(secondary_config_of(sv))
    sec.add_gps_fix(gps.t_ns, gps.lla, gps.sigma_pos_enu, gps.status)
    sec.add_gps_vel(gps.t_ns, gps.vel_n, gps.sigma_vel)
    sec.add_imu(out.t_ns, out.dtheta_b, out.dv_b)
    sec.flush()
    nav = sec.outputs()
    return nav.t_ns, nav.lla


def test_imu_gap_while_driving_core():
    """The secondary core over a 3 s hole in the corrected IMU while driving (what a restarted primary
    leaves): the gap is counted, the GPS stamped inside it is not applied, the vertical velocity does
    not pick up gravity over the gap (-g * 3 s if the gap's specific force were not held), and within
    5 s of data the horizontal error is back within 10 m (measured 3.6 m). Longer gaps while driving
    recover less well (measured up to ~40 m 10-20 s after a 1.5 s gap in a turn): the heading is not
    observed over the gap. ~2 s."""
    from limu_damping.core.secondary.processor import SecondaryProcessor
    from limu_damping.offline.process import secondary_config_of, secondary_values
    sim = _simulate(90.0, 10.0, seed=31)
    imu, gps = sim.imu, sim.gps
    g0, g1 = 20_000_000_000, 23_000_000_000
    keep = (imu.t_ns <= g0) | (imu.t_ns > g1)
    vals = secondary_values(overrides={**_secondary_loose(sim), 'imu_lag_s': 0.0})
    sec = SecondaryProcessor(secondary_config_of(vals))
    sec.add_gps_fix(gps.t_ns, gps.lla, gps.sigma_pos_enu, gps.status)
    sec.add_gps_vel(gps.t_ns, gps.vel_n, gps.sigma_vel)
    sec.add_imu(imu.t_ns[keep], imu.dtheta_b[keep], imu.dv_b[keep])
    sec.flush()
    nav = sec.outputs()
    assert sec.counts['imu_gaps'] == 1
    n_in_gap = int(((gps.t_ns > g0) & (gps.t_ns < g1 + DT_NS)).sum())       # fix + velocity each
    assert n_in_gap == 3 and sec.counts['gps_in_imu_gap'] == 2 * n_in_gap
    assert np.all(np.isfinite(nav.lla)) and np.all(np.isfinite(nav.vel_n))
    t_true = sim.truth.t_ns
    vel_true = np.stack([np.interp(nav.t_ns, t_true, sim.truth.vel_n[:, i]) for i in range(3)], 1)
    just_after = (nav.t_ns > g1) & (nav.t_ns < g1 + 1_000_000_000)
    assert just_after.any() and np.abs(nav.vel_n[just_after, 2] - vel_true[just_after, 2]).max() < 1.0
    err = _horizontal_error(sim, nav.t_ns, nav.lla)
    assert err[nav.t_ns <= g0].max() < 10.0
    settled = nav.t_ns >= g1 + 5_000_000_000
    print(f'3 s IMU gap while driving: horizontal error after 5 s {err[settled].max():.2f} m')
    assert err[settled].max() < 10.0, err[settled].max()


# --------------------------------------------------------------------------- secondary restart

@pytest.mark.live
@pytest.mark.slow
def test_secondary_killed_and_restarted_tight_coupling_applied_once(ros_env):
    """coupling: tight. The secondary is SIGKILLed after its requests were applied; the restarted
    one (a new session) re-aligns on the resting vehicle and takes over. The primary applies every
    request once with the requested totals (a new session's totals replace the old ones: never
    summed), and its output is the batch core minus exactly the echoed totals, sample by sample.
    ~20 s wall unloaded."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu, NavSatFix

    from limu_damping.core.common.imu_stream import increments_from_rates
    from limu_damping.core.primary.processor import PrimaryProcessor
    from limu_damping.nodes import common
    from limu_damping.nodes import feedback as fb
    from limu_damping.offline.process import primary_config_of, primary_values, stream_intervals

    sim = _simulate(90.0, 40.0, seed=32)
    prim_p = {**PRIMARY, 'feedback_enabled': True}
    sec_p = {'coupling': 'tight', 'alignment_duration_s': 6.0, 'feedback_period_s': 2.0,
             'nominal_imu_rate_hz': float(RATE_HZ), 'imu_lag_s': 0.3, 'feedback_timeout_s': 5.0}
    probe = Probe('restart_tight_probe')
    keep_all = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
    got = probe.subscribe(Imu, '/limu/imu/corrected', common.stream_qos(20000))
    reqs = probe.subscribe(DiagnosticStatus, '/limu/feedback/request', keep_all)
    echoes = probe.subscribe(DiagnosticStatus, '/limu/feedback/applied', keep_all)
    fixes = probe.subscribe(NavSatFix, '/limu/nav/fix', common.stream_qos(2000))
    diags = probe.subscribe_diagnostics(common.stream_qos(1000))
    # lead 8 s of data: above what the secondary holds back waiting for an echo (feedback_timeout_s
    # 5 s + imu_lag_s), so that the pace never waits on a wait of its own making
    feed = _feed(probe, sim, lead_s=8.0)
    prim = start('primary_processing', prim_p, ros_env)
    sec = start('secondary_processing', sec_p, ros_env)
    logs = {}
    k_kill = 13 * RATE_HZ
    try:
        procs = {'primary': prim, 'secondary': sec}
        probe.wait_chain_ready(diags, procs,
                               extra={'/limu/feedback/request': 1, '/limu/feedback/applied': 1})
        feed.run(_imu_sent(k_kill), pace=PACE, procs=procs)
        feed.wait_caught_up(procs=procs)                 # the requests up to the kill were made
        probe.spin(1.0)                                  # ... and reached this probe
        n_req_1 = len(reqs)
        known = probe.endpoint_gids('/limu/imu/corrected')
        sec.kill()
        logs['secondary_1'] = stop(sec)
        sec = start('secondary_processing', sec_p, ros_env)
        n_diag = len(diags)
        # real-time window while the secondary is down (as in the primary restart above), until the
        # new secondary's reader is in the graph, the primary's writer has matched it, and the new
        # secondary spins (its own diagnostics: no request sent yet, unlike the killed one's)
        feed.run(lambda f: sec.poll() is not None or (
            probe.new_endpoint('/limu/imu/corrected', 'secondary_processing', known)
            and any(int(v.get('output_subscribers', 0)) >= probe.subscribers('/limu/imu/corrected')
                    for _, _, v in diag_values(diags[n_diag:], 'primary_processing'))
            and any(int(v.get('feedback_requests_sent', -1)) == 0
                    for _, _, v in diag_values(diags[n_diag:], 'secondary_processing'))),
            pace=OUTAGE_PACE, gated=False)
        assert sec.poll() is None, stop(sec)
        k_restart = feed.sent(feed.imu)
        feed.run(_imu_sent(k_restart + 17 * RATE_HZ), pace=PACE,
                 procs={'primary': prim, 'secondary': sec})
        # then held samples and the periodic echoes (1 s)
        probe.drain(got, feed.t_last, then=2.5)
    finally:
        logs['secondary_2'] = stop(sec)
        logs['primary'] = stop(prim)
        probe.close()
    imu = sim.imu
    n_sent = feed.sent(feed.imu)
    for name, text in logs.items():                    # shown in full if an assertion fails
        print(f'--- {name} log\n{text}')

    requests = [fb.decode_request(m) for m in reqs]
    sessions = list(dict.fromkeys(s for s, _ in requests))
    assert len(sessions) == 2 and n_req_1 >= 3, (sessions, n_req_1, logs['secondary_1'][-2000:],
                                                 logs['secondary_2'][-4000:])
    by_id = {(s, r.seq): r for s, r in requests}
    assert sum(s == sessions[1] for s, _ in requests) >= 3, logs['secondary_2'][-3000:]
    # what the primary applied, from its echoes (exact floats): one step per (session, seq)
    steps = {}
    for e in (fb.decode_echo(m) for m in echoes):
        for st in e.steps():
            steps[st.t_from_ns] = (st.session, st.seq, st.gyro_drift_b)
    history = sorted(steps.items())
    applied = [(t, s, q, g) for t, (s, q, g) in history if q > 0]
    ids = [(s, q) for _, s, q, _ in applied]
    assert len(ids) == len(set(ids)), ids                       # each request applied at most once
    for t_from, s, q, g in applied:
        req = by_id[(s, q)]
        # the primary's total after applying a request is that request's total: never old + new
        assert t_from >= req.t_apply_ns and np.array_equal(g, req.gyro_drift_b), (s, q)
    new_applied = [a for a in applied if a[1] == sessions[1]]
    assert len(new_applied) >= 2 and any(a[1] == sessions[0] for a in applied)
    # the primary's output = the batch core on the same input minus exactly those totals
    vals = primary_values(overrides=prim_p)
    nominal, gap = stream_intervals(vals)
    dt = 1.0 / RATE_HZ
    t_in = imu.t_ns[:n_sent]
    th = increments_from_rates(t_in, imu.dtheta_b[:n_sent] / dt, nominal, gap)
    dv = increments_from_rates(t_in, imu.dv_b[:n_sent] / dt, nominal, gap)
    ref = PrimaryProcessor(primary_config_of(vals)).process(t_in, th, dv)
    stamps = np.array([common.ns_from_time(m.header.stamp) for m in got], np.int64)
    assert np.array_equal(stamps, t_in), (stamps.size, t_in.size)
    rates = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for m in got])
    ext = np.zeros((stamps.size, 3))
    for t_from, (_, _, g) in history:
        ext[stamps >= t_from] = g
    np.testing.assert_allclose(rates * dt + ext * dt, ref.dtheta_b, rtol=0, atol=1e-15)
    assert np.abs(ext).max() > 0
    # the restarted secondary re-aligned and navigates: finite, within 10 m of truth
    sd = diag_values(diags, 'secondary_processing')
    assert sd[-1][2]['alignment'] == 'aligned', sd[-1]
    t_fix, lla = _fix_arrays(fixes)
    assert np.all(np.isfinite(lla))
    new = t_fix > imu.t_ns[k_restart]
    assert new.sum() > 50, new.sum()
    err = _horizontal_error(sim, t_fix[new], lla[new])
    print(f'secondary restart: {len(new_applied)} requests of the new session applied once; '
          f'horizontal error after re-alignment {err.max():.2f} m')
    assert err.max() < 10.0, err.max()


@pytest.mark.live
@pytest.mark.slow
def test_secondary_killed_in_motion_realigns_within_the_stated_time(ros_env):
    """The secondary (auto alignment, loose coupling) is SIGKILLed while the vehicle drives (speeding
    up gently, 0.5 m/s^2 from 16 s to 48 s) and restarted: the data flows at 1x while it is down;
    the new one aligns in motion from GPS velocity and navigates again within
    ``motion_alignment_max_s`` (60 s) of data after its first sample (measured: 43 s live at load
    13, restarted at 31.8 s; offline from a start at 22-30 s: 29-31 s), within 10 m of truth, never
    NaN. ~40 s wall unloaded."""
    from sensor_msgs.msg import Imu, NavSatFix

    from limu_damping.core.sim.simulator import simulate_all
    from limu_damping.nodes import common
    from limu_damping.params.simulator import simulator_config
    sim = simulate_all(simulator_config({'scenario': 'vehicle', 'duration_s': 120.0, 'seed': 31,
                                         'imu_rate_hz': RATE_HZ, 'vehicle_initial_stationary_s': 10.0,
                                         'vehicle_max_accel_mps2': 0.5}))
    sec_p = {'nominal_imu_rate_hz': float(RATE_HZ), 'imu_lag_s': 0.3}
    probe = Probe('restart_motion_probe')
    probe.subscribe(Imu, '/limu/imu/corrected', common.stream_qos(10000))
    fixes = probe.subscribe(NavSatFix, '/limu/nav/fix', common.stream_qos(2000))
    diags = probe.subscribe_diagnostics(common.stream_qos(1000))
    feed = _feed(probe, sim)
    prim = start('primary_processing', PRIMARY, ros_env)
    sec = start('secondary_processing', sec_p, ros_env)
    logs = {}
    k_kill = 24 * RATE_HZ                                # 1.5 m/s, speeding up
    try:
        procs = {'primary': prim, 'secondary': sec}
        probe.wait_chain_ready(diags, procs)
        feed.run(_imu_sent(k_kill), pace=PACE, procs=procs)
        known = probe.endpoint_gids('/limu/imu/corrected')
        sec.kill()                                       # SIGKILL, in motion
        logs['secondary_1'] = stop(sec)
        sec = start('secondary_processing', sec_p, ros_env)
        n_diag = len(diags)
        feed.run(lambda f: sec.poll() is not None or (
            probe.new_endpoint('/limu/imu/corrected', 'secondary_processing', known)
            and any(int(v.get('output_subscribers', 0)) >= probe.subscribers('/limu/imu/corrected')
                    for _, _, v in diag_values(diags[n_diag:], 'primary_processing'))),
            pace=OUTAGE_PACE, gated=False)
        assert sec.poll() is None, stop(sec)
        k_restart = feed.sent(feed.imu)
        feed.run(pace=PACE, procs={'primary': prim, 'secondary': sec})
        probe.drain(fixes, int(sim.imu.t_ns[-1]) - 1_000_000_000, then=2.0,
                    procs={'primary': prim, 'secondary': sec})
    finally:
        logs['secondary_2'] = stop(sec)
        logs['primary'] = stop(prim)
        probe.close()
    t_fix, lla = _fix_arrays(fixes)
    assert np.all(np.isfinite(lla)), 'NaN published'
    t_restart = int(sim.imu.t_ns[k_restart])
    new = t_fix > t_restart
    assert new.any(), logs['secondary_2'][-3000:]
    first_s = (t_fix[new][0] - t_restart) * 1e-9
    err = _horizontal_error(sim, t_fix[new], lla[new])
    print(f'secondary restarted in motion at {t_restart * 1e-9:.1f} s: navigating {first_s:.1f} s '
          f'of data later, horizontal error {err.max():.2f} m at most')
    assert first_s <= 60.0, first_s
    assert err.max() < 10.0, err.max()


# ------------------------------------------------------------------------------- slow consumer

SLOW_RATE_HZ = 250
STALL_S = 4.0
# A stalled consumer, its own process: one reader of /limu/imu/corrected of a given depth whose
# callback of message STALL_AT sleeps STALL_S; writes what it received to a JSON file when quiet for 2 s.
# (Two such readers in one process, stalled together, delayed the primary's delivery to a third
# subscriber until the stall ended -- median 0.48 s -- while one reader per process did not: 0.5 ms.
# The secondary node has one IMU reader.)
_CONSUMER = textwrap.dedent("""
    import json, sys, time
    import rclpy
    from rclpy.event_handler import SubscriptionEventCallbacks
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import Imu
    from limu_damping.nodes import common
    out_path, stall_at, name, depth = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4])
    stall_s, last_stamp = float(sys.argv[5]), int(sys.argv[6])
    rclpy.init()
    node = rclpy.create_node('slow_consumer')
    res = {name: [], 'lost': {name: 0}, 'stall': None}
    def on(name):
        def cb(m):
            res[name].append(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)
            if len(res[name]) == stall_at and res['stall'] is None:
                t = time.time()
                time.sleep(stall_s)               # the stall: this executor serves nothing
                res['stall'] = [t, time.time()]
        return cb
    def lost(name):
        def cb(status):
            res['lost'][name] = int(status.total_count)
        return cb
    for name, depth in ((name, depth),):
        try:
            ev = SubscriptionEventCallbacks(message_lost=lost(name))
            node.create_subscription(Imu, '/limu/imu/corrected', on(name), common.stream_qos(depth),
                                     event_callbacks=ev)
        except Exception:                         # event not supported by the RMW: stamps only
            res['lost'][name] = None
            node.create_subscription(Imu, '/limu/imu/corrected', on(name), common.stream_qos(depth))
    ex = EventsExecutor()
    ex.add_node(node)
    # until the last sample (every reader gets it: a shallow one loses only inside the stall), or
    # a quiet spell long enough for start-up and starvation at load 15
    last = time.monotonic()
    n_prev = 0
    while time.monotonic() - last < 300.0 and not (res[name] and res[name][-1] >= last_stamp):
        ex.spin_once(timeout_sec=0.05)
        if len(res[name]) != n_prev:
            n_prev = len(res[name])
            last = time.monotonic()
    json.dump(res, open(out_path, 'w'))
""")


@pytest.mark.live
@pytest.mark.slow
def test_slow_consumer_does_not_make_the_primary_drop_input(ros_env, tmp_path):
    """QoS (nodes/common.py stream_qos): RELIABLE + KEEP_LAST(qos_depth = 10000) on the primary's
    input and output. A KEEP_LAST writer never blocks on a slow reader (it would overwrite its oldest
    unacknowledged sample once 10000 are outstanding, 10 s at 1 kHz), so a consumer stalled 4 s
    delays nobody else: the primary takes every input (samples_in == sent), publishes every one
    to the other subscriber (this process) while the stall lasts, and a stalled reader at the
    secondary's depth (10000) gets everything after the stall. What is lost is lost at a slow
    reader, beyond its own depth: a 100-deep reader (another process, stalled at the same time)
    keeps the newest 100 of the ~1000 that came during the stall and misses the rest, which shows
    only as a hole in its stamps -- Fast DDS reports no message_lost event for it (0) -- and the
    secondary node counts such a hole as imu_gaps and warns.

    Every reader has matched the primary's writer before the first sample (the primary's
    ``output_subscribers``), so a missing sample is a loss, not a late join. Real-time window: the
    feed runs at 1x (250 Hz) and the samples sent in the first second of the 4 s stall must reach
    this process before the stall ends (a writer blocked by the stalled reader would deliver them
    only after it); 3 s of margin for the primary and this process (1 s was not enough at load
    21), sized for load 15. ~16 s wall unloaded."""
    from sensor_msgs.msg import Imu

    from limu_damping.nodes import common
    n, stall_at = 8 * SLOW_RATE_HZ, SLOW_RATE_HZ          # 8 s of 250 Hz; the stall at 1 s
    dt_ns = 1_000_000_000 // SLOW_RATE_HZ
    rng = np.random.default_rng(7)
    t_ns = np.arange(1, n + 1, dtype=np.int64) * dt_ns
    w = np.array([2.3e-5, 3.1e-5, 6.0e-5]) + rng.standard_normal((n, 3)) * 1e-5
    f = np.array([0.0, 0.0, 9.8155]) + rng.standard_normal((n, 3)) * 1e-3
    probe = Probe('slow_consumer_probe')
    arrivals = {}
    sent_at = {}

    def on_corrected(m):
        arrivals[common.ns_from_time(m.header.stamp)] = time.time()
    probe.subscribe(Imu, '/limu/imu/corrected', common.stream_qos(10000), on_corrected)
    diags = probe.subscribe_diagnostics(common.stream_qos(100))
    pub = probe.publisher(Imu, '/limu/imu/raw', common.stream_qos(10000))

    def items():
        for k in range(n):
            sent_at[int(t_ns[k])] = time.time()
            yield int(t_ns[k]), pub, common.imu_msg(int(t_ns[k]), w[k], f[k])
    prim = start('primary_processing', {'imu_rate_hz': float(SLOW_RATE_HZ),
                                        'diagnostics_period_s': 0.25}, ros_env)
    cons = {name: subprocess.Popen([sys.executable, '-c', _CONSUMER, str(tmp_path / f'{name}.json'),
                                    str(stall_at), name, str(depth), str(STALL_S),
                                    str(int(t_ns[-1]))], env=ros_env,
                                   stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            for name, depth in (('deep', 10000), ('shallow', 100))}
    logs = {}
    try:
        procs = {'primary': prim, **cons}
        probe.wait_matched({'/limu/imu/raw': 1, '/limu/imu/corrected': 1}, procs)
        probe.wait_node_outputs(diags, {'primary_processing': ('output_subscribers', 3)}, procs)
        Feed(probe, items()).run(pace=1.0)
        probe.spin_until(lambda: len(arrivals) >= n, 90, 'every corrected sample', procs={'primary': prim})
        probe.spin(1.0)
        for name, c in cons.items():
            logs[name] = c.communicate(timeout=90)[0]
    finally:
        logs['primary'] = stop(prim)
        for name, c in cons.items():
            if c.poll() is None:
                logs[name] = stop(c)
        probe.close()
    res = {}
    for name in cons:
        r = json.loads((tmp_path / f'{name}.json').read_text())
        res[name], res.setdefault('lost', {})[name] = r[name], r['lost'][name]
        res.setdefault('stall', {})[name] = r['stall']
    assert all(v is not None for v in res['stall'].values()), logs
    # the primary took and published every input
    last = diag_values(diags, 'primary_processing')[-1][2]
    assert int(last['samples_in']) == n and int(last['samples_out']) == n, last
    assert sorted(arrivals) == t_ns.tolist()
    # ... while the consumer stalled: most samples sent in the first second of the stall reached
    # this process before the stall ended
    s0, s1 = res['stall']['deep']
    during = [t for t, ts in sent_at.items() if s0 <= ts <= s0 + 1.0]
    arrived = np.array([arrivals[t] for t in during])
    assert len(during) > 0.3 * SLOW_RATE_HZ, len(during)
    assert np.median(arrived) < s1, (np.median(arrived) - s0, s1 - s0)
    # the reader at the secondary's depth lost nothing, in order, from the first sample on
    assert res['deep'] == t_ns.tolist(), (len(res['deep']), res['deep'][:3])
    # the 100-deep one lost the samples beyond its depth during the stall: a hole in its stamps
    shallow = np.array(res['shallow'], np.int64)
    missing = n - shallow.size
    holes = int((np.diff(shallow) > dt_ns).sum())
    print(f'slow consumer ({STALL_S:g} s stall at {SLOW_RATE_HZ} Hz): depth 10000 lost 0; depth 100 '
          f'lost {missing} in {holes} hole(s); message_lost reported: {res["lost"]}; samples sent in '
          f'the stall reached the other subscriber {np.median(arrived) - s0:.2f} s into it (median)')
    # (a consumer starved by load beyond the stall loses more, in more holes)
    assert shallow[0] == t_ns[0] and np.all(np.diff(shallow) > 0)
    assert 0.5 * (STALL_S * SLOW_RATE_HZ - 100) < missing < n - stall_at
    assert holes >= 1
    assert res['lost']['deep'] in (0, None)
