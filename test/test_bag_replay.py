"""``limu-damping replay`` as its own OS process: every message arrives bit-identical, /clock,
rate scaling, topic selection, remapping, loop with the backwards jump, refusal of bad bags."""
import subprocess
import sys
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from limu_damping.io.bag import BagReader, BagWriter  # noqa: E402

REPLAY = [sys.executable, '-m', 'limu_damping.cli.main', 'replay']
IMU_RATE_HZ = 200            # a short, low-rate bag keeps the test process' subscriber well ahead
DURATION_S = 3.0
TOPICS = ('/limu/imu/raw', '/gps/fix', '/gps/vel', '/limu/truth/drift')


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory):
    """A bag written like ``limu-damping simulate`` does: Imu, GPS fix/vel, truth drift, /clock."""
    from limu_damping.core.sim.simulator import simulate_all
    from limu_damping.params.simulator import simulator_config

    ch = simulate_all(simulator_config({'duration_s': DURATION_S, 'imu_rate_hz': IMU_RATE_HZ,
                                   'seed': 7}))
    path = tmp_path_factory.mktemp('replay') / 'sim'
    dt = 1.0 / IMU_RATE_HZ
    with BagWriter(path) as w:
        w.write_imu_increments(ch.imu.t_ns, ch.imu.dtheta_b, ch.imu.dv_b, dt)
        w.write_navsatfix(ch.gps.t_ns, ch.gps.lla, ch.gps.sigma_pos_enu, ch.gps.status)
        w.write_twist_cov(ch.gps.t_ns, ch.gps.vel_n, ch.gps.sigma_vel)
        w.write_vector3(ch.truth.t_ns, ch.truth.gyro_drift_b, topic='/limu/truth/drift')
        w.write_clock(ch.imu.t_ns[::10])
    return path


def _bag_raw(path):
    with BagReader(path) as r:
        return {t: r.read_raw(t)[1] for t in TOPICS}


def _same_cdr(received, recorded):
    """Equal message for message; DDS pads a payload to a multiple of 4 bytes with zeros (RTPS),
    rosbags does not: only such a tail may differ."""
    if len(received) != len(recorded):
        return False
    for a, b in zip(received, recorded):
        tail = a[len(b):]
        if a[:len(b)] != b or len(tail) > 3 or any(tail) or len(a) % 4:
            return False
    return True


def _live(recorded: str) -> str:
    """Where the replayer (namespace /limu) publishes the bag topic ``recorded``."""
    from limu_damping.params.topics import DEFAULT_NAMESPACE, relative_name
    name = relative_name(recorded)
    return name if name.startswith('/') else f'{DEFAULT_NAMESPACE}/{name}'


def test_live_names_of_the_bag_layout():
    assert [_live(t) for t in TOPICS] == ['/limu/imu/raw', '/limu/gps/fix', '/limu/gps/vel',
                                          '/limu/truth/drift']
    assert _live('/clock') == '/clock' and _live('/replayed/imu') == '/replayed/imu'


def _replay_into_probe(ros_env, argv, listen, timeout_s=600.0, subscribe_after_s=0.0):
    """Run ``limu-damping replay`` while raw subscriptions in this process collect ``listen``
    (bag names; each on the name the replayer publishes it under, :func:`_live`), created
    ``subscribe_after_s`` after the replayer logged that it waits for subscribers.

    Returns ({topic: [bytes]}, {topic: [arrival monotonic s]}, [clock ns], returncode, output).
    """
    from live_nodes import Probe, stop
    from rosgraph_msgs.msg import Clock

    from limu_damping.io.bag import TOPICS as TYPES
    from limu_damping.nodes.bag_replay import message_class
    from limu_damping.nodes.common import ns_from_time, stream_qos

    assert set(listen.values()) <= set(TYPES.values())
    proc, head = None, ''
    if subscribe_after_s:
        proc = subprocess.Popen(REPLAY + argv, env=ros_env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        while 'waiting for' not in head and proc.poll() is None:
            head += proc.stdout.readline()
        time.sleep(subscribe_after_s)
        assert proc.poll() is None, head + stop(proc)
    probe = Probe('replay_probe')
    arrival = {t: [] for t in listen}
    got = {t: probe.subscribe(message_class(msgtype), _live(t), stream_qos(5000),
                              lambda _d, _a=arrival[t]: _a.append(time.monotonic()), raw=True)
           for t, msgtype in listen.items()}
    clock = []
    probe.subscribe(Clock, '/clock', stream_qos(5000), lambda m: clock.append(ns_from_time(m.clock)))
    # the replayer waits until every subscriber the graph shows on its topics has matched
    if proc is None:
        proc = subprocess.Popen(REPLAY + argv, env=ros_env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
    try:
        probe.spin_until(lambda: proc.poll() is not None, timeout_s, 'the end of the replay')
        probe.drain_quiet(quiet_s=1.0)          # what is still in flight
        rc = proc.returncode
    finally:
        out = head + stop(proc)
        probe.close()
    got = {t: [bytes(d) for d in v] for t, v in got.items()}
    return got, arrival, clock, rc, out


@pytest.mark.live
@pytest.mark.slow
def test_replay_delivers_every_message_bit_identical_with_clock(ros_env, sim_bag):
    from limu_damping.io.bag import TOPICS as TYPES

    rate = 5.0
    expected = _bag_raw(sim_bag)
    got, arrival, clock, rc, out = _replay_into_probe(
        ros_env, [str(sim_bag), '--rate', str(rate)], {t: TYPES[t] for t in TOPICS})
    assert rc == 0, out
    for t in TOPICS:
        # Counts exact, order kept, bytes (so header stamps and every field) equal to the bag's.
        assert len(got[t]) == len(expected[t]), (t, len(got[t]), len(expected[t]), out)
        assert _same_cdr(got[t], expected[t]), t
    # The summary reports what was published per topic, under the names it was published.
    for t in TOPICS:
        assert f'published {len(expected[t]):9d} {_live(t)}' in out, out
    # /clock from bag time: non-decreasing, within the bag, to its end (the bag's own /clock is not
    # replayed). /clock is KEEP_LAST 1 (as rclpy's TimeSource reads it): a reader that falls behind
    # gets the newest, so the first value is not asserted; the last one is acknowledged at the end.
    with BagReader(sim_bag) as r:
        start, end = r.start_ns, r.end_ns
    c = np.array(clock)
    assert c.size >= 2 and np.all(np.diff(c) >= 0)
    assert c[0] >= start and c[-1] <= end and c[-1] >= end - 20_000_000
    # Timing scaled by the rate: the replayer never plays faster than the schedule (bag span / rate
    # on its wall clock, at most schedule_slack_s early), from its own summary line -- arrival
    # times in this process would add its scheduling delays on a loaded machine. How close to the
    # schedule it keeps is a speed figure (the achieved rate in the same line; bench/bench_live.py).
    span_bag_s = (len(expected['/limu/imu/raw']) - 1) / IMU_RATE_HZ
    played = [ln.split() for ln in out.splitlines() if ln.startswith('played ')]
    assert played, out
    wall_s = float(played[-1][played[-1].index('wall') - 2])
    assert wall_s >= span_bag_s / rate - 0.002, (wall_s, out)
    assert len(arrival['/limu/imu/raw']) == len(expected['/limu/imu/raw'])


@pytest.mark.live
@pytest.mark.slow
def test_replay_waits_for_a_late_first_subscriber(ros_env, sim_bag):
    """The primary of a first start subscribes after compiling its kernels (49 s measured): by
    default the replayer waits as long as it takes; then every message from the first one."""
    from limu_damping.io.bag import TOPICS as TYPES

    expected = _bag_raw(sim_bag)
    got, _, _, rc, out = _replay_into_probe(
        ros_env, [str(sim_bag), '--rate', '5.0', '--topics', '/limu/imu/raw'],
        {'/limu/imu/raw': TYPES['/limu/imu/raw']}, subscribe_after_s=21.0)
    assert rc == 0, out
    assert 'starting anyway' not in out, out
    assert _same_cdr(got['/limu/imu/raw'], expected['/limu/imu/raw']), out


@pytest.mark.live
@pytest.mark.slow
def test_replay_selection_remap_and_loop_jump(ros_env, sim_bag):
    expected = _bag_raw(sim_bag)['/limu/imu/raw']
    got, _, clock, rc, out = _replay_into_probe(
        ros_env, [str(sim_bag), '--rate', '10', '--topics', '/limu/imu/raw', '/gps/fix',
                  '--remap', '/limu/imu/raw:=/replayed/imu', '--loop', '--loops', '2'],
        {'/replayed/imu': 'sensor_msgs/msg/Imu', '/limu/imu/raw': 'sensor_msgs/msg/Imu',
         '/gps/vel': 'geometry_msgs/msg/TwistWithCovarianceStamped'})
    assert rc == 0, out
    # Remapped: all of it twice on the new name, nothing on the old one; unselected topic silent.
    assert _same_cdr(got['/replayed/imu'], expected + expected)
    assert got['/limu/imu/raw'] == [] and got['/gps/vel'] == []
    # The loop sends bag time backwards exactly once, from the end to the start.
    c = np.array(clock)
    jumps = np.flatnonzero(np.diff(c) < 0)
    assert jumps.size == 1, c
    # (/clock is KEEP_LAST 1: a reader behind gets the newest, not every value; the jump goes from
    # the end half of the bag back into its start half)
    with BagReader(sim_bag) as r:
        mid = (r.start_ns + r.end_ns) // 2
        assert c[jumps[0]] >= mid and r.start_ns <= c[jumps[0] + 1] < mid
    assert 'published' in out and '/replayed/imu' in out


@pytest.mark.live
def test_rate_zero_is_lossless_flow_control(ros_env, sim_bag):
    # rate 0: no schedule, RELIABLE + KEEP_ALL writer; every sample still arrives, in order.
    expected = _bag_raw(sim_bag)['/limu/imu/raw']
    got, _, _, rc, out = _replay_into_probe(
        ros_env, [str(sim_bag), '--rate', '0', '--topics', '/limu/imu/raw'],
        {'/limu/imu/raw': 'sensor_msgs/msg/Imu'})
    assert rc == 0, out
    assert _same_cdr(got['/limu/imu/raw'], expected)


# a reliable reader in its own process that says when it has received 20 messages (then the test
# stops it with SIGSTOP: matched, but it acknowledges nothing more)
_STALLING_READER = r"""
import rclpy
from sensor_msgs.msg import Imu
from limu_damping.nodes.common import stream_qos
rclpy.init()
node = rclpy.create_node('stalling_reader')
n = [0]
def received(_msg):
    n[0] += 1
    if n[0] == 20:
        print('received 20', flush=True)
node.create_subscription(Imu, '/limu/imu/raw', received, stream_qos(5000))
print('subscribed', flush=True)
rclpy.spin(node)
"""


class _Lines:
    """The stdout lines of a process, read by one thread (readline blocks)."""

    def __init__(self, proc):
        import queue
        import threading

        self.q: queue.Queue = queue.Queue()
        self.seen = ''
        threading.Thread(target=lambda: [self.q.put(ln) for ln in proc.stdout], daemon=True).start()

    def wait_for(self, text: str, timeout_s: float) -> None:
        """Until a line containing ``text``; ``timeout_s`` is a liveness bound on a process that
        must print it (sized for start-up at load 15), not a speed threshold."""
        import queue

        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                ln = self.q.get(timeout=0.5)
            except queue.Empty:
                continue
            self.seen += ln
            if text in ln:
                return
        raise AssertionError(f'no {text!r} within {timeout_s} s: {self.seen}')


@pytest.mark.live
@pytest.mark.slow
def test_unacknowledged_tail_is_exit_5_naming_the_writer(ros_env, sim_bag):
    """A reader that stops acknowledging in the middle of the replay: the replayer waits
    ack_timeout_s for the tail, then names the writer and how many messages may be lost on one
    stderr line and in its summary, and exits 5 (never 0 with the tail silently dropped)."""
    import os
    import signal

    from limu_damping.params.exit_codes import NOT_ACKNOWLEDGED

    n_imu = len(_bag_raw(sim_bag)['/limu/imu/raw'])
    reader = subprocess.Popen([sys.executable, '-c', _STALLING_READER], env=ros_env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    replay = None
    said = _Lines(reader)
    try:
        said.wait_for('subscribed', 120.0)
        replay = subprocess.Popen(REPLAY + [str(sim_bag), '--rate', '1', '--topics', '/limu/imu/raw',
                                            '--no-clock', '--ros-args', '-p', 'ack_timeout_s:=2.0'],
                                  env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True)
        said.wait_for('received 20', 120.0)
        os.kill(reader.pid, signal.SIGSTOP)
        out, err = replay.communicate(timeout=180)
    finally:
        if replay is not None and replay.poll() is None:
            replay.kill()
            replay.wait()
        os.kill(reader.pid, signal.SIGCONT)
        reader.terminate()
        try:
            reader.wait(timeout=20)
        except subprocess.TimeoutExpired:
            reader.kill()
            reader.wait()
    assert replay.returncode == NOT_ACKNOWLEDGED == 5, (replay.returncode, out, err)
    lines = [ln for ln in err.splitlines() if ln.startswith('bag_replay: error:')]
    assert len(lines) == 1, err
    assert ('1 writer(s) not acknowledged by every reader within ack_timeout_s (2 s): /limu/imu/raw '
            f'(published {n_imu}, up to {n_imu} of the last not acknowledged)') in lines[0], lines[0]
    assert f'published {n_imu:9d} /limu/imu/raw' in out, out
    assert f'unacknowledged /limu/imu/raw (up to {n_imu})' in out, out


def _refusal(ros_env, bag):
    return subprocess.Popen(REPLAY + [str(bag), '--wait-for-subscribers', '0'], env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.live
def test_refuses_unreadable_bags_with_one_line(ros_env, sim_bag, tmp_path):
    import shutil

    cases = {}
    no_meta = tmp_path / 'no_meta'
    shutil.copytree(sim_bag, no_meta)
    (no_meta / 'metadata.yaml').unlink()
    cases['metadata.yaml'] = no_meta
    bad_storage = tmp_path / 'bad_storage'
    shutil.copytree(sim_bag, bad_storage)
    meta = (bad_storage / 'metadata.yaml').read_text()
    assert 'storage_identifier: mcap' in meta
    (bad_storage / 'metadata.yaml').write_text(meta.replace('storage_identifier: mcap',
                                                            'storage_identifier: floppy'))
    cases['floppy'] = bad_storage
    truncated = tmp_path / 'truncated'
    shutil.copytree(sim_bag, truncated)
    mcap = next(truncated.glob('*.mcap'))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    cases['truncated'] = truncated
    procs = {k: _refusal(ros_env, p) for k, p in cases.items()}   # in parallel: start-up dominates
    for key, proc in procs.items():
        out, err = proc.communicate(timeout=60)
        assert proc.returncode != 0, (key, out, err)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1, (key, err)                        # one clear line, no traceback
        assert 'error' in lines[0] and str(cases[key]) in lines[0], (key, lines[0])
        if key != 'truncated':
            assert key in lines[0], (key, lines[0])


class _Log:
    def __init__(self):
        self.lines = []

    def warning(self, text):
        self.lines.append(text)


def test_flow_gate_holds_the_lead_to_the_window():
    """FlowGate (pure Python): a message waits while it leads the slowest flow topic that has
    published by more than the window; progress from another thread releases it; stamps above the
    pass' newest published time (a previous pass) are ignored; no progress -> opens with a warning."""
    import threading

    from limu_damping.nodes.bag_replay import FlowGate

    s = 1_000_000_000
    stop, log = threading.Event(), _Log()
    gate = FlowGate(3 * s, timeout_s=2.0, stop=stop, logger=log)
    gate.new_pass()
    gate.published(100 * s)                      # first message of the pass: no progress yet
    gate.wait_until(103 * s)                     # within the window of the start: no wait
    assert gate.n_waits == 0
    gate.published(103 * s)
    gate.on_stamp('/limu/drift', 500 * s)        # above the newest published: previous pass
    assert gate.progress() == 100 * s
    gate.on_stamp('/limu/drift', 102 * s)
    gate.on_stamp('/limu/nav/odometry', 101 * s)
    assert gate.progress() == 101 * s            # the slowest topic paces
    done = []

    def release():
        time.sleep(0.3)
        gate.on_stamp('/limu/nav/odometry', 102 * s)     # still 3.5 s behind 105.5: keep waiting
        time.sleep(0.3)
        done.append(time.monotonic())
        gate.on_stamp('/limu/nav/odometry', 103 * s)     # drift 102 is now the slowest: 3.5 s
        time.sleep(0.3)
        done.append(time.monotonic())
        gate.on_stamp('/limu/drift', 103 * s)            # both at 103: 105.5 is within 3 s
    th = threading.Thread(target=release)
    th.start()
    gate.wait_until(int(105.5 * s))
    t_released = time.monotonic()
    th.join()
    assert gate.n_waits == 1 and len(done) == 2 and t_released >= done[1]
    assert not gate.open and log.lines == []
    # no progress at all for timeout_s: the gate opens for good, with one warning
    gate.published(int(105.5 * s))
    t1 = time.monotonic()
    gate.wait_until(200 * s)
    assert gate.open and len(log.lines) == 1 and 'no progress' in log.lines[0]
    assert time.monotonic() - t1 >= 2.0
    gate.wait_until(300 * s)                     # open: no further wait
    assert gate.n_waits == 2
    # a new pass forgets the old progress
    gate.new_pass()
    assert gate.progress() is None and gate.latest == {}
