"""Fault injection into the live nodes (bad input): primary_processing and
secondary_processing as separate OS processes over DDS, fed by a publisher in this test.

A simulated vehicle run at 50 Hz (stationary start, 10 s alignment) is published at up to 20x real
time (1000 messages per wall second; lossless writer) at an acknowledged pace (at most 15 s of data
ahead of the nodes' progress), so that the 140 s run takes ~7 s of wall time unloaded. Injected: IMU
messages with NaN/Inf data, jittered stamps (rates still the sensor's), a wrong frame_id, NaN and
negative covariances, a NaN orientation, an
oversized (1 MiB frame_id) and a malformed (truncated) record; GPS fixes with NaN position, NO_FIX,
NaN/negative covariances, a 100 m jump, a 20 m step lasting 20 s and the 300 s outage shortened to
60 s (the node flags an outage after gps_outage_s = 5 s; the 300 s length is the offline fault
suite's, test_faults.py). Asserted: both
nodes stay up (and exit 0 on SIGINT), nothing they publish holds NaN/Inf, their /diagnostics carry
WARN/ERROR messages naming each fault, each fault is logged once per burst (not per message), and
GPS is used again after the outage (the fix covariance the secondary publishes shrinks back).
"""
import subprocess
import sys
import time

import numpy as np
import pytest

pytestmark = [pytest.mark.live]

rclpy = pytest.importorskip('rclpy')

from live_nodes import CHAIN_HOPS, Feed, Probe, start, stop_all  # noqa: E402

from limu_damping.core.sim.faults import (  # noqa: E402
    Fault,
    GpsStream,
    apply_gps,
    imu_message_mask,
    malformed_cdr,
    mutate_imu_fields,
)
from limu_damping.core.sim.simulator import simulate_all  # noqa: E402
from limu_damping.params.simulator import simulator_config  # noqa: E402

RATE_HZ = 50
OUTAGE_START_S = 65.0
OUTAGE_S = 60.0
DURATION_S = OUTAGE_START_S + OUTAGE_S + 15.0
STATIONARY_S = 15.0
MSG_PER_S = 1000.0               # publishing pace (IMU messages per wall second)
IMU_FAULTS = [Fault('imu_nan', 16.0, 0.2), Fault('imu_inf', 16.5, 0.2),
              Fault('stamp_jitter', 44.0, 6.0, magnitude=1.0)]     # +/-1 ms at 50 Hz: 5 %
MSG_FAULTS = [Fault('wrong_frame_id', 17.0, 0.3), Fault('imu_cov_nan', 17.5, 0.3),
              Fault('imu_cov_negative', 18.0, 0.3), Fault('imu_orientation_nan', 18.5, 0.3),
              Fault('oversized', 19.0, 0.3), Fault('malformed', 19.5, 0.3)]
GPS_FAULTS = [Fault('gps_nan', 22.0, 3.0), Fault('gps_no_fix', 26.0, 3.0),
              Fault('gps_cov_nan', 30.0, 2.0), Fault('gps_cov_negative', 33.0, 2.0),
              Fault('gps_jump_100m', 37.0), Fault('gps_step_20s', 40.0, 20.0),
              Fault('gps_outage_300s', OUTAGE_START_S, OUTAGE_S)]
PRIMARY_NAMES = {'nonfinite', 'wrong_frame_id', 'bad_covariance', 'nonfinite_orientation',
                 'oversized_message', 'malformed_message', 'stamp_jitter'}
SECONDARY_NAMES = {'gps_nonfinite', 'gps_no_fix', 'gps_bad_covariance', 'gps_outlier', 'gps_outage'}


def _finite_msg(m) -> bool:
    """Every float of an Imu / Odometry / NavSatFix message is finite."""
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Imu, NavSatFix
    if isinstance(m, Imu):
        o, w, a = m.orientation, m.angular_velocity, m.linear_acceleration
        vals = [o.x, o.y, o.z, o.w, w.x, w.y, w.z, a.x, a.y, a.z, *m.orientation_covariance,
                *m.angular_velocity_covariance, *m.linear_acceleration_covariance]
    elif isinstance(m, Odometry):
        p, q = m.pose.pose.position, m.pose.pose.orientation
        v, r = m.twist.twist.linear, m.twist.twist.angular
        vals = [p.x, p.y, p.z, q.x, q.y, q.z, q.w, v.x, v.y, v.z, r.x, r.y, r.z, *m.pose.covariance,
                *m.twist.covariance]
    elif isinstance(m, NavSatFix):
        vals = [m.latitude, m.longitude, m.altitude, *m.position_covariance]
    else:
        vals = [m.vector.x, m.vector.y, m.vector.z]
    return bool(np.all(np.isfinite(vals)))


@pytest.mark.slow
def test_live_nodes_survive_and_flag_injected_faults(ros_env):
    from geometry_msgs.msg import TwistWithCovarianceStamped, Vector3Stamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu, NavSatFix

    from limu_damping.nodes import common

    sim = simulate_all(simulator_config({
        'scenario': 'vehicle', 'duration_s': DURATION_S, 'seed': 5, 'imu_rate_hz': RATE_HZ,
        'vehicle_initial_stationary_s': STATIONARY_S, 'gps_outlier_probability': 0.0,
        'gps_outage_windows_s': [0.0, 0.0]}))
    imu = sim.imu
    dt = 1.0 / RATE_HZ
    w, f = imu.dtheta_b / dt, imu.dv_b / dt
    t_ns = imu.t_ns
    for fl in IMU_FAULTS:                       # NaN / Inf in the data fields (rates = increments)
        from limu_damping.core.sim.faults import apply_imu
        t_ns, th, dvv = apply_imu(t_ns, w * dt, f * dt, fl, 0)
        w, f = th / dt, dvv / dt
    masks = [(fl, imu_message_mask(t_ns, fl, 0)) for fl in MSG_FAULTS]
    gps = GpsStream.from_simulator(sim.gps)
    for fl in GPS_FAULTS:
        gps = apply_gps(gps, fl, 0)

    probe = Probe('fault_injector')
    got = {'imu': probe.subscribe(Imu, '/limu/imu/corrected', common.lossless_qos(20000)),
           'odom': probe.subscribe(Odometry, '/limu/nav/odometry', common.lossless_qos(5000)),
           'fix': probe.subscribe(NavSatFix, '/limu/nav/fix', common.lossless_qos(5000)),
           'bias': probe.subscribe(Vector3Stamped, '/limu/nav/gyro_bias', common.lossless_qos(5000))}
    diags = probe.subscribe_diagnostics(common.lossless_qos(1000))
    pub_imu = probe.publisher(Imu, '/limu/imu/raw', common.lossless_qos(20000))
    pub_fix = probe.publisher(NavSatFix, '/limu/gps/fix', common.low_rate_qos())
    pub_vel = probe.publisher(TwistWithCovarianceStamped, '/limu/gps/vel', common.low_rate_qos())

    def items():
        k_gps = 0
        for k in range(t_ns.size):
            t = int(t_ns[k])
            m = common.imu_msg(t, w[k], f[k])
            data = None
            for fl, mask in masks:
                if mask[k]:
                    if fl.name == 'malformed':
                        data = malformed_cdr(serialize_message(m), k)
                        continue
                    fields = mutate_imu_fields({'frame_id': m.header.frame_id,
                                                'orientation': [0.0, 0.0, 0.0, 1.0],
                                                'orientation_covariance': m.orientation_covariance,
                                                'angular_velocity_covariance': m.angular_velocity_covariance,
                                                'linear_acceleration_covariance':
                                                    m.linear_acceleration_covariance}, fl)
                    m.header.frame_id = fields['frame_id']
                    o = fields['orientation']
                    m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w = (float(v) for v in o)
                    m.orientation_covariance = [float(v) for v in fields['orientation_covariance']]
                    m.angular_velocity_covariance = [float(v) for v in fields['angular_velocity_covariance']]
                    m.linear_acceleration_covariance = [
                        float(v) for v in fields['linear_acceleration_covariance']]
            yield t, pub_imu, data if data is not None else m
            # a receiver's fix arrives just after the IMU sample of its stamp
            while k_gps < gps.t_ns.size and gps.t_ns[k_gps] <= t:
                g = k_gps
                tg = int(gps.t_ns[g])
                fx = common.navsatfix_msg(tg, gps.lla[g], 1.0, status=int(gps.status[g]))
                fx.position_covariance = [float(gps.pos_var_enu[g, 0]), 0.0, 0.0, 0.0,
                                          float(gps.pos_var_enu[g, 1]), 0.0, 0.0, 0.0,
                                          float(gps.pos_var_enu[g, 2])]
                yield tg, pub_fix, fx
                if gps.has_vel[g]:
                    yield tg, pub_vel, common.twist_cov_msg(tg, gps.vel_n[g],
                                                            np.sqrt(np.abs(gps.vel_var[g])))
                k_gps += 1

    # Acknowledged pace: at most 15 s of data ahead of the slower node's progress (its outputs and
    # its 1 Hz diagnostics), within the nodes' GPS queues (20 fixes at 1 Hz)
    feed = Feed(probe, items(), hops=CHAIN_HOPS, lead_s=15.0)
    procs = {'primary': start('primary_processing', {'imu_rate_hz': float(RATE_HZ)}, ros_env),
             'secondary': start('secondary_processing', {
                 'alignment_duration_s': 10.0, 'nominal_imu_rate_hz': float(RATE_HZ),
                 'gps_outage_s': 5.0}, ros_env)}
    alive = []
    try:
        probe.wait_chain_ready(diags, procs, nav_topic='/limu/nav/odometry')
        t0 = time.monotonic()
        feed.run(pace=MSG_PER_S / RATE_HZ, procs=procs)
        # the nodes drain their queues: the secondary's output reaches the end, then a last
        # diagnostics round
        probe.drain(got['fix'], int((DURATION_S - 10.0) * 1e9), then=2.5, procs=procs)
        alive = [p.poll() is None for p in procs.values()]
    finally:
        logs = stop_all(procs)
        probe.close()
    codes = [p.returncode for p in procs.values()]
    logs = list(logs.values())
    log = '\n'.join(logs)
    print(f'published {t_ns.size} IMU messages in {time.monotonic() - t0:.1f} s wall; received '
          f'{len(got["imu"])} corrected, {len(got["fix"])} nav fixes, {len(diags)} diagnostics')
    # the nodes stayed up and exit cleanly
    assert alive == [True, True], log
    assert codes == [0, 0], (codes, log)
    assert 'Traceback' not in log and 'internal error' not in log, log
    # nothing published holds NaN/Inf
    for key, msgs in got.items():
        assert msgs, key
        assert all(_finite_msg(m) for m in msgs), key
    # the corrected stream went on through the IMU faults (the bad ones are missing, not garbled)
    assert len(got['imu']) > 0.9 * t_ns.size, (len(got['imu']), t_ns.size)
    # /diagnostics named every fault at WARN/ERROR
    named = {'primary_processing': set(), 'secondary_processing': set()}
    final = {}
    for d in diags:
        for st in d.status:
            who = st.name.split(':')[0]
            lvl = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
            final[who] = {kv.key: kv.value for kv in st.values}
            if lvl >= 1 and st.message.startswith('input faults: '):
                named.setdefault(who, set()).update(st.message[len('input faults: '):].split(', '))
    assert PRIMARY_NAMES <= named['primary_processing'], named
    assert SECONDARY_NAMES <= named['secondary_processing'], named
    # once per burst: each fault name appears in a handful of log lines, not once per message
    for name in PRIMARY_NAMES | SECONDARY_NAMES:
        n_lines = sum(f'({name})' in line for line in log.splitlines())
        assert 1 <= n_lines <= 4, (name, n_lines)
    sec = final['secondary_processing']
    prim = final['primary_processing']
    # counted (exactly, when no message was lost on the way: the writer is lossless, the node's
    # queue 10 s deep; measured equal)
    assert 1 <= int(prim['input_wrong_frame_id']) <= masks[0][1].sum() == 15
    assert 1 <= int(prim['malformed_messages']) <= masks[5][1].sum() == 3
    assert 1 <= int(prim['rejected_nonfinite']) <= 20     # 0.2 s NaN + 0.2 s Inf at 50 Hz
    assert 1 <= int(prim['oversized_messages']) <= masks[4][1].sum() == 3
    # 6 s of jitter at 50 Hz: one or two windows of 256 intervals, in both nodes
    assert 1 <= int(prim['input_stamp_jitter']) <= 2
    assert 1 <= int(sec['input_stamp_jitter']) <= 2
    print({k: prim[k] for k in ('input_wrong_frame_id', 'malformed_messages', 'rejected_nonfinite',
                                'input_bad_covariance', 'input_nonfinite_orientation',
                                'oversized_messages') if k in prim})
    assert int(sec['gps_invalid_input']) >= 6                # NaN and NO_FIX fixes ignored
    # GPS used again after the outage: fixes after it were applied (the filter's horizontal sigma,
    # grown over the outage, shrinks: only a GPS update does that), position back near truth
    def stamp_ns(m):
        return int(m.header.stamp.sec) * 10 ** 9 + m.header.stamp.nanosec
    t_last = stamp_ns(got['fix'][-1])
    assert t_last > (DURATION_S - 10.0) * 1e9
    outage_end_ns = (OUTAGE_START_S + OUTAGE_S) * 1e9
    in_outage = [m for m in got['fix'] if stamp_ns(m) <= outage_end_ns]
    sigma_end_m = np.sqrt(in_outage[-1].position_covariance[0] + in_outage[-1].position_covariance[4])
    sigma_last_m = np.sqrt(got['fix'][-1].position_covariance[0] + got['fix'][-1].position_covariance[4])
    print(f'horizontal sigma {sigma_end_m:.2f} m at the outage end, {sigma_last_m:.2f} m at the end')
    assert sigma_last_m < 0.5 * sigma_end_m, (sigma_end_m, sigma_last_m)
    last = got['fix'][-1]
    from limu_damping.core.secondary.error_model import position_error_enu
    truth_lla = np.array([np.interp(t_last, sim.truth.t_ns, sim.truth.lla[:, i]) for i in range(3)])
    err = position_error_enu(np.array([[np.radians(last.latitude), np.radians(last.longitude),
                                        last.altitude]]), truth_lla[None, :])[0]
    print(f'horizontal error {np.hypot(err[0], err[1]):.1f} m at {t_last / 1e9:.1f} s '
          '(15 s after the outage)')
    assert np.hypot(err[0], err[1]) < 30.0, err


@pytest.mark.parametrize('node,param', [('primary_processing', 'stuck_window_s:=-1.0'),
                                        ('secondary_processing', 'gps_outage_s:=0.0')])
def test_input_check_parameters_out_of_range_exit_naming_them(ros_env, node, param):
    """The input-check parameters (params/input_health.py) are validated like the others."""
    proc = subprocess.run([sys.executable, '-m', f'limu_damping.nodes.{node}', '--ros-args', '-p', param],
                          env=ros_env, capture_output=True, text=True, timeout=60)
    name = param.split(':=')[0]
    assert proc.returncode == 2 and name in proc.stderr, (proc.returncode, proc.stderr)
    assert 'Traceback' not in proc.stderr
