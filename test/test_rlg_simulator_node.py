"""The simulator node as its own OS process: 1 kHz on the wire, stamps exact, bad params refused."""
import subprocess
import sys
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

NODE = [sys.executable, '-m', 'limu_damping.nodes.rlg_simulator', '--ros-args']


def _collect(ros_env, extra, depth=1000, keep_all=False, callback_s=0.0, subscribe_after_s=0.0):
    """Start the node, subscribe to /limu/imu/raw in this process (``subscribe_after_s`` after the
    node logged that it waits for a subscriber), return (stamps, arrival, rc, output)."""
    from live_nodes import Probe, start, stop
    from sensor_msgs.msg import Imu

    from limu_damping.nodes.common import lossless_qos, ns_from_time, stream_qos

    probe = Probe('imu_probe')
    stamps, arrival = [], []

    def cb(m):
        stamps.append(ns_from_time(m.header.stamp))
        arrival.append(time.monotonic())
        if callback_s:
            time.sleep(callback_s)                 # a deliberately slow consumer
    qos = lossless_qos(depth) if keep_all else stream_qos(depth)
    proc, head = None, ''
    if subscribe_after_s:
        proc = start('rlg_simulator', None, ros_env, extra)
        while 'waiting for' not in head and proc.poll() is None:
            head += proc.stdout.readline()
        time.sleep(subscribe_after_s)
        assert proc.poll() is None, head + stop(proc)
    probe.subscribe(Imu, '/limu/imu/raw', qos, cb)
    if proc is None:
        proc = start('rlg_simulator', None, ros_env, extra)
    try:
        # no wall bound on the run itself beyond a generous one: the node ends by itself
        probe.spin_until(lambda: proc.poll() is not None, 600, 'the simulator to finish')
        # Drain what DDS already holds for us (a KEEP_ALL reader history can be far ahead of the
        # callbacks): until nothing new arrives for 2 s.
        probe.drain_quiet(lambda: len(stamps))
        rc = proc.returncode
    finally:
        out = head + stop(proc)
        probe.close()
    return np.array(stamps, np.int64), np.array(arrival), rc, out


@pytest.mark.live
@pytest.mark.slow
def test_publishes_1khz_no_gaps_exact_stamps(ros_env):
    """Real time (real_time_factor 1): no gap, no duplicate, no reordering from the first sample
    received to the last one (the node waits for this subscriber, ``min_subscribers``; that wait
    has its own test below). A 10 s writer history and a KEEP_ALL reader: this process starved for seconds
    by a loaded machine (load 15) must not turn into a gap. The rate on the wire is a speed figure:
    bench/bench_live.py prints it."""
    duration = 7.0
    stamps, arrival, rc, out = _collect(
        ros_env, ['-p', f'duration_s:={duration}', '-p', 'seed:=3', '-p', 'qos_depth:=10000'],
        keep_all=True)
    assert rc == 0, out
    assert stamps.size > 0, out
    # Strictly increasing, exactly 1 ms apart: no gap, no duplicate, no reordering.
    d = np.diff(stamps)
    assert np.all(d == 1_000_000), f'gaps/dups: {np.unique(d)[:10]}'
    # ... to the last one.
    assert stamps[-1] == int(duration * 1e9)


@pytest.mark.live
@pytest.mark.slow
def test_lossless_mode_delivers_every_sample(ros_env):
    """real_time_factor 0 with a RELIABLE KEEP_ALL reader: a consumer limited to < 2 kHz (0.5 ms per
    callback) still gets every sample (DDS flow control holds them in the reader's history)."""
    duration = 3.0
    stamps, arrival, rc, out = _collect(
        ros_env, ['-p', f'duration_s:={duration}', '-p', 'real_time_factor:=0.0',
                  '-p', 'publish_truth:=false'], keep_all=True, callback_s=0.0005)
    assert rc == 0, out
    # It waited for this subscriber: every sample from the first one, none dropped.
    assert stamps.size == int(duration * 1000), (stamps.size, out)
    assert stamps[0] == 1_000_000 and np.all(np.diff(stamps) == 1_000_000)
    assert arrival[-1] - arrival[0] > 1.4           # the consumer really was the slow end


@pytest.mark.live
@pytest.mark.slow
def test_waits_for_its_first_subscriber_at_real_time(ros_env):
    """real_time_factor 1 (the launch default), nothing subscribed for 3 s after the node is up (the
    primary compiling its kernels at a first start): nothing is published meanwhile, then every
    sample from the first one (without the wait the 2 s run would be over, all of it lost)."""
    duration = 2.0
    stamps, _, rc, out = _collect(ros_env, ['-p', f'duration_s:={duration}', '-p',
                                            'publish_truth:=false'],
                                  keep_all=True, subscribe_after_s=3.0)
    assert rc == 0, out
    assert 'waiting for 1 subscriber(s) on /limu/imu/raw' in out, out
    assert stamps.size == int(duration * 1000), (stamps.size, out)
    assert stamps[0] == 1_000_000 and np.all(np.diff(stamps) == 1_000_000)


@pytest.mark.parametrize('arg, name', [
    ('imu_rate_hz:=-1000', 'imu_rate_hz'),
    ('scenario:=moon', 'scenario'),
    ('gyro_pulse_weight_arcsec:=0.0', 'gyro_pulse_weight_arcsec'),
    ('no_such_parameter:=1.0', 'no_such_parameter'),
])
@pytest.mark.live
def test_bad_parameters_exit_nonzero_naming_the_parameter(ros_env, arg, name):
    r = subprocess.run(NODE + ['-p', arg], env=ros_env, capture_output=True, text=True, timeout=60)
    assert r.returncode != 0
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr           # one clear line, no traceback
    assert f"'{name}'" in lines[0] and 'error' in lines[0]


@pytest.mark.live
def test_params_file_is_read_and_validated(ros_env, tmp_path):
    good = tmp_path / 'good.yaml'
    good.write_text('/**/rlg_simulator:\n  ros__parameters:\n    duration_s: 0.3\n'
                    '    scenario: turntable\n    real_time_factor: 3.0\n    min_subscribers: 0\n')
    r = subprocess.run(NODE + ['--params-file', str(good)], env=ros_env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert 'turntable' in r.stderr and 'finished: 300 IMU samples' in r.stderr


@pytest.mark.live
@pytest.mark.slow
def test_sigterm_shuts_down_cleanly(ros_env):
    """SIGTERM while publishing: exit 0, no traceback (SIGINT takes the same handler)."""
    import signal
    proc = subprocess.Popen(NODE + ['-p', 'duration_s:=100.0'], env=ros_env,
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()              # the node's start-up log line
        assert 'scenario' in line, line
        time.sleep(0.5)                            # publishing now
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=120)               # exits within ~0.6 s unloaded
        rest = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == 0
    assert 'Traceback' not in rest and 'Error' not in rest, rest


@pytest.mark.live
@pytest.mark.slow
def test_repeated_sigint_still_exits_cleanly(ros_env):
    """SIGINT again and again until the node is gone, as a terminal's Ctrl-C plus the SIGINT that
    ``ros2 launch`` forwards: exit 0 however late in the shutdown a repeat lands."""
    import signal
    proc = subprocess.Popen(NODE + ['-p', 'duration_s:=100.0'], env=ros_env,
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()              # the node's start-up log line
        assert 'scenario' in line, line
        time.sleep(0.5)
        sent = 0
        while proc.poll() is None and sent < 6000:     # a bound on repeats, not on time
            proc.send_signal(signal.SIGINT)
            sent += 1
            time.sleep(0.02)
        rc = proc.wait(timeout=10)
        rest = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert sent >= 2, 'the node was gone after the first SIGINT: nothing repeated'
    assert rc == 0, (rc, sent, rest)
    assert 'Traceback' not in rest, rest


# --------------------------------------------------- the shared shell helpers (nodes/common.py)

def test_message_helpers_round_trip():
    from limu_damping.nodes import common
    rng = np.random.default_rng(8)
    t = 1_700_000_123_456_789_012
    w, a = rng.normal(size=3), rng.normal(size=3)
    m = common.imu_msg(t, w, a, angular_velocity_covariance=np.eye(3).ravel() * 2.0)
    t2, w2, a2 = common.imu_to_arrays(m)
    assert t2 == t and np.array_equal(w2, w) and np.array_equal(a2, a)
    assert m.orientation_covariance[0] == -1.0 and m.angular_velocity_covariance[4] == 2.0
    assert common.ns_from_time(common.time_from_ns(-1)) == -1          # floor semantics
    assert common.time_from_ns(-1).nanosec == 999_999_999

    lla = np.array([np.radians(55.75), np.radians(37.62), 150.0])
    t2, lla2, cov, status = common.navsatfix_to_arrays(
        common.navsatfix_msg(t, lla, [2.5, 2.5, 4.0], status=0))
    assert t2 == t and np.allclose(lla2, lla, rtol=1e-15, atol=0) and status == 0
    assert np.array_equal(np.diag(cov), [6.25, 6.25, 16.0])

    t2, v2, cov = common.twist_cov_to_arrays(common.twist_cov_msg(t, [1.0, 2.0, 3.0], 0.05))
    assert np.array_equal(v2, [1.0, 2.0, 3.0]) and cov[0, 0] == 0.05**2 and cov[5, 5] == 1e12

    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    o = common.odometry_to_arrays(common.odometry_msg(t, [1, 2, 3], q, [4, 5, 6], [7, 8, 9]))
    assert o['t_ns'] == t and np.array_equal(o['quat_nb'], q)
    assert np.array_equal(o['vel_b'], [4, 5, 6]) and np.array_equal(o['omega_b'], [7, 8, 9])

    assert common.vector3_to_array(common.vector3_msg(t, [1e-6, 2e-6, 3e-6]))[1][2] == 3e-6


def test_diagnostics_and_qos_helpers():
    from rclpy.qos import HistoryPolicy, ReliabilityPolicy

    from limu_damping.nodes import common
    st = common.diagnostic_status('primary', 'WARN', 'spikes', {'rms': 1.23456789, 'n': 3})
    arr = common.diagnostics_msg(5, [st])
    assert arr.status[0].level in (b'\x01', 1) and arr.status[0].values[0].value == '1.23457'
    with pytest.raises(ValueError, match='level'):
        common.diagnostic_status('x', 7, '')
    q = common.stream_qos()
    assert q.reliability == ReliabilityPolicy.RELIABLE and q.depth >= 100
    assert q.history == HistoryPolicy.KEEP_LAST


@pytest.mark.live
def test_runtime_parameter_changes_in_process():
    """real_time_factor is writable (validated), the physics is read-only; use_sim_time is safe."""
    from rclpy.parameter import Parameter

    from limu_damping.nodes.rlg_simulator import RlgSimulator
    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=['x', '--ros-args', '-p', 'duration_s:=1.0',
                                  '-p', 'use_sim_time:=true', '-p', 'min_subscribers:=0'])
    try:
        node = RlgSimulator(context=ctx)
        try:
            period0 = node._timer.timer_period_ns
            r, = node.set_parameters([Parameter('real_time_factor', value=4.0)])
            assert r.successful and node._rtf == 4.0
            assert node._timer.timer_period_ns < period0          # ticks faster
            r, = node.set_parameters([Parameter('real_time_factor', value=-1.0)])
            assert not r.successful and node._rtf == 4.0
            r, = node.set_parameters([Parameter('seed', value=7)])
            assert not r.successful
            # With use_sim_time the publishing timer still runs (steady clock): samples go out.
            from rclpy.executors import SingleThreadedExecutor
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            ex.spin_until_future_complete(node.done, timeout_sec=120.0)   # liveness only
            assert node.done.done() and node._published == 1000
            ex.shutdown()
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
