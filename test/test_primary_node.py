"""The primary node as its own OS process over DDS: same numbers as the batch core, bad input survived."""
import subprocess
import sys
import time

import numpy as np
import pytest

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


def _run_node(ros_env, t_ns, w, f, faults, settle_s=3.0, extra=()):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import Imu

    from limu_damping.nodes import common

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('primary_probe', context=ctx)
    got, drift, diags = [], [], []
    node.create_subscription(Imu, '/limu/imu/corrected', got.append, common.stream_qos(5000))
    node.create_subscription(Vector3Stamped, '/limu/drift', drift.append, common.stream_qos(100))
    node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, common.stream_qos(100))
    pub = node.create_publisher(Imu, '/limu/imu/raw', common.stream_qos(5000))
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    proc = subprocess.Popen(NODE + list(extra), env=ros_env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    sent = []
    try:
        t_end = time.monotonic() + 30
        while time.monotonic() < t_end and (pub.get_subscription_count() == 0
                                            or not node.get_publishers_info_by_topic(
                                                '/limu/imu/corrected')):
            ex.spin_once(timeout_sec=0.05)
        assert proc.poll() is None, proc.stdout.read()
        time.sleep(0.5)
        t0 = time.monotonic()
        for k in range(t_ns.size):
            m = common.imu_msg(int(t_ns[k]), w[k], f[k])
            if k in faults:
                faults[k](m)
            pub.publish(m)
            sent.append(m)
            while time.monotonic() - t0 < (k + 1) * 1e-3:
                ex.spin_once(timeout_sec=0.0002)
        t_end = time.monotonic() + settle_s
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
    finally:
        proc.send_signal(2)
        try:
            out = proc.communicate(timeout=10)[0]
        except subprocess.TimeoutExpired:
            proc.kill()
            out = proc.communicate()[0]
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    return got, drift, diags, out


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
    got, drift, diags, out = _run_node(ros_env, t_in, w_in, f_in, {})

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
