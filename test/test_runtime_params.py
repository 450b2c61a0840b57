"""Runtime parameter changes on the live nodes through a real parameter service client.

``primary_processing`` -> ``secondary_processing`` as OS processes over DDS, fed a simulated static
bench at 200 Hz (4x real time) from this process; the parameters are set with
:class:`rclpy.parameter_client.AsyncParameterClient` (the SetParameters service ``ros2 param set``
calls). Checked: invalid values (out of range, wrong type) and read-only parameters are refused with
a reason naming the parameter and change nothing; ``K_omega`` 1 -> 0 on the primary and
``damping_mode`` open_loop -> full on the secondary are accepted, logged, shown in /diagnostics and
take effect from the next epoch (the primary's output equals the batch core given the same change at
the same sample; its compensation is frozen from the first epoch after the change).
"""
import json

import numpy as np
import pytest

pytestmark = [pytest.mark.live, pytest.mark.slow]

rclpy = pytest.importorskip('rclpy')

from live_nodes import CHAIN_HOPS, Feed, Probe, diag_values, imu_gps_items, start, stop  # noqa: E402

RATE_HZ = 200
DURATION_S = 20.0
PACE = 4.0                  # simulated seconds per wall second
K_CHANGE_S = 6.0            # K_omega 1 -> 0 here (primary epochs of 1 s)
MODE_CHANGE_S = 12.0        # damping_mode open_loop -> full here
PRIMARY = {'imu_rate_hz': float(RATE_HZ), 'epoch_s': 1.0, 'diagnostics_period_s': 0.25}


def _simulate():
    from limu_damping.core.sim.simulator import simulate_all
    from limu_damping.params.simulator import simulator_config
    return simulate_all(simulator_config({'scenario': 'static', 'duration_s': DURATION_S, 'seed': 21,
                                     'imu_rate_hz': RATE_HZ}))


def _secondary_params(sim):
    lat, lon, alt = sim.truth.lla[0]
    return {'nominal_imu_rate_hz': float(RATE_HZ), 'alignment': 'parameters',
            'initial_lat_deg': float(np.degrees(lat)), 'initial_lon_deg': float(np.degrees(lon)),
            'initial_alt_m': float(alt), 'damping_mode': 'open_loop', 'imu_lag_s': 0.3}


def _set(probe, client, name, value):
    from rclpy.parameter import Parameter
    res = probe.wait_future(client.set_parameters([Parameter(name, value=value)]))
    return res.results[0]


def test_runtime_parameter_changes_refused_or_applied_safely(ros_env):
    """~15 s wall unloaded (two node start-ups, 5 s of data, settling). Acknowledged pace: the feed
    stays within 6 s of data of the nodes' progress (at most 4x real time)."""
    from rclpy.parameter_client import AsyncParameterClient
    from sensor_msgs.msg import Imu, NavSatFix

    from limu_damping.core.secondary.error_model import position_error_enu
    from limu_damping.nodes import common

    sim = _simulate()
    imu, gps = sim.imu, sim.gps
    dt = 1.0 / RATE_HZ
    w, f = imu.dtheta_b / dt, imu.dv_b / dt
    probe = Probe('runtime_param_probe')
    got = probe.subscribe(Imu, '/limu/imu/corrected', common.lossless_qos(10000))
    diags = probe.subscribe_diagnostics(common.stream_qos(1000))
    fixes = probe.subscribe(NavSatFix, '/limu/nav/fix', common.stream_qos(1000))
    feed = Feed(probe, imu_gps_items(probe, imu.t_ns, w, f, gps),
                hops=CHAIN_HOPS, lead_s=6.0)
    imu_pub = probe.pubs['/limu/imu/raw']
    procs = {'primary': start('primary_processing', PRIMARY, ros_env),
             'secondary': start('secondary_processing', _secondary_params(sim), ros_env)}
    pc = AsyncParameterClient(probe.node, '/limu/primary_processing')
    sc = AsyncParameterClient(probe.node, '/limu/secondary_processing')
    logs = {}
    refused = []
    try:
        probe.wait_chain_ready(diags, procs)
        assert pc.wait_for_services(timeout_sec=60) and sc.wait_for_services(timeout_sec=60)
        k_k, k_mode = int(K_CHANGE_S * RATE_HZ), int(MODE_CHANGE_S * RATE_HZ)
        feed.run(lambda fd: fd.sent(imu_pub) > k_k // 2, pace=PACE, procs=procs)
        # the window the node runs (the profile's window in seconds at this rate)
        window_before = probe.wait_future(pc.get_parameters(['window_length'])).values[0]
        # refused: out of range (ROS range / our open bound), wrong type, read-only
        for client, name, value in ((pc, 'K_omega', 1.5), (pc, 'K_omega', -0.25),
                                    (pc, 'K_omega', 'half'), (pc, 'window_length', 301),
                                    (pc, 'epoch_s', 0.5), (sc, 'damping_mode', 'fast'),
                                    (sc, 'damping_mode', 2), (sc, 'coupling', 'tight'),
                                    (sc, 'imu_lag_s', 0.0)):
            refused.append((name, value, _set(probe, client, name, value)))
        feed.run(lambda fd: fd.sent(imu_pub) > k_k, pace=PACE, procs=procs)
        ok_k = _set(probe, pc, 'K_omega', 0.0)
        feed.run(lambda fd: fd.sent(imu_pub) > k_mode, pace=PACE, procs=procs)
        ok_mode = _set(probe, sc, 'damping_mode', 'full')
        feed.run(pace=PACE, procs=procs)
        probe.drain(got, int(imu.t_ns[-1]))            # the tail and diagnostics periods
        now = probe.wait_future(pc.get_parameters(['K_omega', 'window_length']))
        now_s = probe.wait_future(sc.get_parameters(['damping_mode']))
    finally:
        for name, p in procs.items():
            logs[name] = stop(p)
        probe.close()

    for name, value, res in refused:
        assert not res.successful and name in res.reason, (name, value, res.reason)
    assert ok_k.successful and ok_mode.successful, (ok_k.reason, ok_mode.reason)
    assert [v.double_value for v in now.values[:1]] == [0.0]
    assert now.values[1].integer_value == window_before.integer_value == round(0.257 * RATE_HZ)
    assert now_s.values[0].string_value == 'full'
    assert 'parameter K_omega set to 0.0' in logs['primary'], logs['primary']
    assert 'parameter damping_mode set to full' in logs['secondary'], logs['secondary']

    # ---- primary: the change is at a sample boundary, used from the next epoch close
    pd = diag_values(diags, 'primary_processing')
    last = pd[-1][2]
    assert float(last['K_omega']) == 0.0
    t_change = int(last['K_omega_from_ns'])
    i_change = int(np.searchsorted(imu.t_ns, t_change))
    assert imu.t_ns[i_change] == t_change and i_change >= int(K_CHANGE_S * RATE_HZ)
    # the batch core with K_omega set to 0 before the same sample gives the node's output exactly
    from limu_damping.core.common.imu_stream import increments_from_rates
    from limu_damping.core.primary.processor import PrimaryProcessor
    from limu_damping.offline.process import primary_config_of, primary_values, stream_intervals
    vals = primary_values(overrides=PRIMARY)
    nominal, gap = stream_intervals(vals)
    th = increments_from_rates(imu.t_ns, w, nominal, gap)
    dv = increments_from_rates(imu.t_ns, f, nominal, gap)
    cfg = primary_config_of(vals)

    def run(change):
        proc, outs, comp = PrimaryProcessor(cfg), [], []
        for a in range(0, imu.t_ns.size, RATE_HZ // 4):         # 4 chunks per epoch
            b = min(a + RATE_HZ // 4, imu.t_ns.size)
            if change and a <= i_change < b:                      # split at the change
                outs.append(proc.process(imu.t_ns[a:i_change], th[a:i_change], dv[a:i_change]))
                proc.set_K_omega(0.0)
                a = i_change
            outs.append(proc.process(imu.t_ns[a:b], th[a:b], dv[a:b]))
            comp.append((int(imu.t_ns[b - 1]), proc.status()['compensation_rad_s']))
        return np.concatenate([o.dtheta_b for o in outs]), comp
    ref, comp = run(True)
    ref_k1, comp_k1 = run(False)
    stamps = np.array([common.ns_from_time(m.header.stamp) for m in got], np.int64)
    assert np.array_equal(stamps, imu.t_ns), (stamps.size, imu.t_ns.size)   # nothing lost
    rates = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for m in got])
    np.testing.assert_allclose(rates, ref / dt, rtol=1e-12, atol=1e-18)
    # the compensation moved at every epoch before; frozen from the first epoch close after (1 s)
    t_frozen = t_change + 1_000_000_000
    after = np.array([c for t, c in comp if t >= t_frozen])
    before = np.array([c for t, c in comp if t < t_change])
    assert np.all(after == after[0]) and after.shape[0] >= 40
    assert np.any(np.diff(before, axis=0) != 0)
    after_k1 = np.array([c for t, c in comp_k1 if t >= t_frozen])
    assert np.any(after_k1 != after_k1[0])            # with K_omega = 1 it kept moving
    np.testing.assert_allclose(json.loads(last['compensation_rad_s']), after[-1], rtol=1e-12)

    # ---- secondary: open loop until the change, full from the next filter epoch; no jump, no NaN
    sd = diag_values(diags, 'secondary_processing')
    modes = [v['mode'] for _, _, v in sd]
    assert modes[0] == 'open_loop' and modes[-1] == 'full'
    i = modes.index('full')
    assert all(m == 'open_loop' for m in modes[:i]) and all(m == 'full' for m in modes[i:])
    lam_before, lam_after = json.loads(sd[i - 1][2]['lambda']), json.loads(sd[-1][2]['lambda'])
    assert len(lam_before) >= 15 and set(lam_before) == {1.0} and set(lam_after) == {0.0}
    t_mode = int(sd[-1][2]['damping_mode_from_ns'])
    # (the newest IMU stamp the secondary had when the change came: at most the one just sent)
    assert (MODE_CHANGE_S - 10.0) * 1e9 < t_mode <= imu.t_ns[int(MODE_CHANGE_S * RATE_HZ)]
    t_fix = np.array([common.ns_from_time(m.header.stamp) for m in fixes], np.int64)
    lla = np.array([[np.radians(m.latitude), np.radians(m.longitude), m.altitude] for m in fixes])
    late = t_fix > (MODE_CHANGE_S - 4.0) * 1e9
    assert np.all(np.isfinite(lla)) and late.sum() > 0.9 * (DURATION_S - MODE_CHANGE_S + 3.0) * 10
    err = np.abs(position_error_enu(lla, np.broadcast_to(sim.truth.lla[0], lla.shape)))
    # static bench: GPS-aided error per axis within 10 m (GPS sigma 1.8 m horizontal, 2.8 m
    # vertical, correlated over 60 s; measured up to 5.0 m)
    assert err.max() < 10.0, err.max()
    # the switch does not make the corrected solution Y - x jump: at rest the 10 Hz outputs move
    # < 2 cm between GPS updates (measured 3 mm); around the change there is no step of 2 cm or more
    # beyond one per GPS fix (1 Hz; measured 0.4 m), and none larger than the updates elsewhere
    step = np.linalg.norm(np.diff(position_error_enu(lla, np.broadcast_to(lla[0], lla.shape)),
                                  axis=0), axis=1)
    ts = t_fix[1:]
    near = (ts > t_mode - 2e9) & (ts < t_mode + 4e9)
    n_fixes = int(((gps.t_ns > t_mode - 2.5e9) & (gps.t_ns < t_mode + 4.5e9)).sum())
    assert near.sum() >= 50 and (step[near] >= 0.02).sum() <= n_fixes, (step[near], n_fixes)
    assert step[near].max() <= max(step[~near & (ts > 5e9)].max(), 0.5)
