"""The primary node as its own OS process over DDS: same numbers as the batch core, bad input survived."""
import subprocess
import sys

import numpy as np
import pytest

pytestmark = [pytest.mark.live]

rclpy = pytest.importorskip('rclpy')

from limu_damping.core.common.imu_stream import increments_from_rates  # noqa: E402
from limu_damping.core.primary.processor import PrimaryProcessor  # noqa: E402
from limu_damping.offline.process import primary_config_of, primary_values  # noqa: E402

NODE = [sys.executable, '-m', 'limu_damping.nodes.primary_processing', '--ros-args']
ARCSEC = np.pi / 180 / 3600


def _static_stream(n, seed=4):
    """Earth-rate-like ramp + drift, ARW, quantized accumulated angle, as average rates."""
    rng = np.random.default_rng(seed)
    dt = 1e-3
    q = 3.3 * ARCSEC
    true_rate = np.array([2.3e-5, 3.1e-5, 6.0e-5]) + 1.5e-6
    theta = np.cumsum(true_rate * dt + rng.standard_normal((n, 3)) * 8.7e-7 * np.sqrt(dt), axis=0)
    out = q * np.floor(theta / q + rng.random((n, 3)))
    dtheta = np.diff(np.vstack([np.zeros((1, 3)), out]), axis=0)
    t_ns = np.arange(1, n + 1, dtype=np.int64) * 1_000_000
    f = np.tile([0.0, 0.0, 9.8155], (n, 1)) + rng.standard_normal((n, 3)) * 1e-4
    return t_ns, dtheta / dt, f


def _run_node(ros_env, t_ns, w, f, extra=()):
    """Feed the messages to a primary node process at an acknowledged pace (at most 2 s of data
    ahead of its output); return what it published and its log."""
    from geometry_msgs.msg import Vector3Stamped
    from live_nodes import PRIMARY_HOPS, Feed, Probe, diag_values, start, stop_all
    from sensor_msgs.msg import Imu

    from limu_damping.nodes import common

    probe = Probe('primary_probe')
    got = probe.subscribe(Imu, '/limu/imu/corrected', common.stream_qos(5000))
    drift = probe.subscribe(Vector3Stamped, '/limu/drift', common.stream_qos(100))
    diags = probe.subscribe_diagnostics(common.stream_qos(100))
    pub = probe.publisher(Imu, '/limu/imu/raw', common.stream_qos(5000))
    feed = Feed(probe, ((int(t), pub, common.imu_msg(int(t), w[k], f[k])) for k, t in enumerate(t_ns)),
                hops=PRIMARY_HOPS, lead_s=2.0)
    procs = {'primary': start('primary_processing', None, ros_env, list(extra))}

    def samples_in():
        d = diag_values(diags[-1:], 'primary_processing')
        return int(d[-1][2]['samples_in']) if d else -1
    try:
        probe.wait_matched({'/limu/imu/raw': 1, '/limu/imu/corrected': 1}, procs)
        probe.wait_node_outputs(diags, {'primary_processing': ('output_subscribers', 1)}, procs)
        feed.run(procs=procs)
        probe.spin_until(lambda: samples_in() >= len(t_ns), 90, 'the node to take every sample',
                         procs)
        probe.drain_quiet(lambda: len(got) + len(drift))
    finally:
        out = stop_all(procs)['primary']
        probe.close()
    return got, drift, diags, out


@pytest.mark.slow
def test_node_equals_batch_core_and_survives_bad_input(ros_env):
    """NaN, Inf, zero and negative intervals (duplicate / out-of-order stamps), a 100 ms gap, a spike
    and a backwards time jump of 3 s (looped bag): the node rejects, resynchronises or resets exactly
    as the batch core does on the same messages, publishes every accepted sample and no NaN."""
    from limu_damping.nodes.common import ns_from_time

    n = 6000
    t_ns, w, f = _static_stream(n)
    t_in, w_in, f_in = t_ns.copy(), w.copy(), f.copy()
    w_in[1200, 1] = np.nan                          # NaN rate
    f_in[1300, 2] = np.inf                          # Inf specific force
    t_in[1500] = t_in[1499]                         # duplicated stamp: zero interval
    t_in[1700] = t_in[1690]                         # out of order: negative interval
    w_in[3000, 2] += 400 * 3.3 * ARCSEC / 1e-3      # spike of 400 pulses on one axis
    t_in[4500:] -= 3_000_000_000                    # backwards jump (looped bag): reset
    keep = np.ones(n, bool)
    keep[2100:2200] = False                         # 100 ms gap: window resynchronised
    t_in, w_in, f_in = t_in[keep], w_in[keep], f_in[keep]
    got, drift, diags, out = _run_node(ros_env, t_in, w_in, f_in)

    values = primary_values()
    proc = PrimaryProcessor(primary_config_of(values))
    nominal, gap = 1_000_000, int(values['gap_factor'] * 1_000_000)
    ref = proc.process(t_in, increments_from_rates(t_in, w_in, nominal, gap),
                       increments_from_rates(t_in, f_in, nominal, gap))
    stamps = np.array([ns_from_time(m.header.stamp) for m in got], np.int64)
    rates = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for m in got])
    # Rejected: NaN, Inf, duplicate, out of order; nothing accepted is lost.
    assert ref.t_ns.size == t_in.size - 4
    assert stamps.size == ref.t_ns.size, out
    np.testing.assert_array_equal(stamps, ref.t_ns)
    assert np.all(np.isfinite(rates))
    dt_in = np.diff(t_in, prepend=0)
    dt_in = np.where((dt_in > 0) & (dt_in <= gap), dt_in, nominal)
    accepted = np.isfinite(w_in).all(1) & np.isfinite(f_in).all(1)
    accepted[[1500, 1700]] = False
    ref_rates = ref.dtheta_b / (dt_in[accepted][:, None] * 1e-9)   # the node divides by the same
    np.testing.assert_allclose(rates, ref_rates, rtol=1e-12, atol=1e-18)
    # One drift estimate per closed epoch, equal to the batch core's.
    assert len(drift) == len(ref.drift_events) >= 2
    np.testing.assert_allclose([[d.vector.x, d.vector.y, d.vector.z] for d in drift],
                               [e.drift_b for e in ref.drift_events], rtol=1e-12)
    # Diagnostics count each fault; the log has one line per burst, naming it.
    last = {kv.key: kv.value for kv in diags[-1].status[0].values}
    assert int(last['rejected_nonfinite']) == 2 and int(last['rejected_duplicate']) == 1
    assert int(last['rejected_out_of_order']) == 1
    assert int(last['resets']) == 1 and int(last['gaps']) >= 1
    assert int(last['samples_in']) == t_in.size
    assert out.count('rejected an input sample (nonfinite)') == 1, out
    assert 'backwards time jump' in out and 'window resynchronised' in out


def test_bad_parameter_exits_nonzero_naming_it(ros_env):
    res = subprocess.run(NODE + ['-p', 'window_length:=2'], env=ros_env, capture_output=True,
                         text=True, timeout=60)
    assert res.returncode != 0
    assert 'window_length' in (res.stdout + res.stderr)


@pytest.mark.slow
def test_secondary_attitude_reaches_the_invariant_and_bad_fixes_are_counted(ros_env):
    """attitude_from_secondary: the secondary's odometry (here from the test: the bench attitude,
    every 0.5 s, three with a NaN quaternion) becomes the attitude of the invariant; the NaN ones are
    rejected and counted in /diagnostics, and the node takes every sample."""
    from live_nodes import PRIMARY_HOPS, Feed, Probe, diag_values, start, stop_all
    from nav_msgs.msg import Odometry
    from scipy.spatial.transform import Rotation
    from sensor_msgs.msg import Imu

    from limu_damping.core.primary.attitude import bench_C_nb
    from limu_damping.nodes import common

    n = 8000
    t_ns, w, f = _static_stream(n)
    q = Rotation.from_matrix(bench_C_nb(0.0, 0.0, 0.0)).as_quat()
    cov = np.diag([1e-8] * 3 + [(1e-4) ** 2, (1e-4) ** 2, (1e-3) ** 2])
    probe = Probe('attitude_probe')
    diags = probe.subscribe_diagnostics(common.stream_qos(100))
    pub = probe.publisher(Imu, '/limu/imu/raw', common.stream_qos(5000))
    pub_odom = probe.publisher(Odometry, '/limu/nav/odometry', common.low_rate_qos())
    t_odom = t_ns[499::500]
    bad = {int(t_odom[4]), int(t_odom[8]), int(t_odom[12])}

    def items():
        k = 0
        for i, t in enumerate(t_ns):
            yield int(t), pub, common.imu_msg(int(t), w[i], f[i])
            if k < t_odom.size and t == t_odom[k]:
                qq = (np.nan, 0.0, 0.0, 1.0) if int(t) in bad else q
                yield int(t), pub_odom, common.odometry_msg(int(t), np.zeros(3), qq, np.zeros(3),
                                                            np.zeros(3), pose_covariance=cov)
                k += 1
    feed = Feed(probe, items(), hops=PRIMARY_HOPS, lead_s=2.0)
    procs = {'primary': start('primary_processing', {'attitude_from_secondary': True}, ros_env)}

    def last():
        d = diag_values(diags[-1:], 'primary_processing')
        return d[-1][2] if d else {}
    try:
        probe.wait_matched({'/limu/imu/raw': 1, '/limu/nav/odometry': 1}, procs)
        probe.wait_node_outputs(diags, {'primary_processing': ('output_subscribers', 0)}, procs)
        feed.run(procs=procs)
        probe.spin_until(lambda: int(last().get('samples_in', -1)) >= n
                         and int(last().get('attitude_messages', -1)) >= t_odom.size, 90,
                         'the node to take every sample and attitude message', procs)
    finally:
        out = stop_all(procs)['primary']
        probe.close()
    v = last()
    assert int(v['attitude_messages']) == t_odom.size, out
    assert int(v['attitude_fix_rejected_nonfinite']) == len(bad)
    assert int(v['attitude_fixes_used']) > 0 and v['attitude_in_use'] == 'fix'
