"""Across hosts: the primary and the secondary node in two network namespaces joined by a veth pair,
talking DDS over that link only, give the single-host outputs (``limu-damping process``).

The test makes namespaces ``A`` and ``B`` (``ip netns add``), a veth pair with one end in each
(10.213.1.1/24 in A, 10.213.1.2/24 in B: private addresses on that link only, no default route) and
brings loopback up inside each. Each namespace then has exactly two interfaces, ``lo`` and its veth
end, so the machine's outside interface cannot carry any of this DDS traffic (checked).

Processes (``ip netns exec``, one OS process each):

* A: ``limu-damping replay`` of a simulated vehicle bag -> ``primary_processing``;
* B: ``secondary_processing`` and a recorder of /limu/imu/corrected, /limu/drift and
  /limu/nav/odometry (this file run as a script, ``record`` mode), which ends by itself once it has
  the offline run's message counts (or after 10 s without a new message).

Discovery (rmw_fastrtps_cpp, Jazzy): ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` (multicast on the
namespace's own interfaces) plus ``ROS_STATIC_PEERS=<the other end's address>`` (unicast discovery
to the peer). Tried here: SUBNET alone works; ``LOCALHOST`` + static peers and ``OFF`` + static
peers do not discover across the link (LOCALHOST confines the participants to loopback). Fast DDS
could still pick its shared-memory transport between the namespaces (/dev/shm is shared): the veth
byte counters show that the corrected stream did cross the link (~20 MB for 20 000 Imu messages).

The secondary's alignment is shortened to 8 s (the vehicle rests 12 s) as in test_equivalence.py;
replay at 1x with the replayer's flow control on (it holds the playback while the chain lags 3 s of
data: lossless whatever the load), once both nodes report that their output writers have matched
their readers. 46-52 s wall measured at load average 4-15 (expected ~35 s unloaded). Skipped, with
the reason, where namespaces cannot be made (not root, no ``ip``, no netns support). The namespaces
(and with them the veth pair and anything still running inside) are removed in the fixture's
teardown, also on failure.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.live, pytest.mark.slow]

pytest.importorskip('rclpy')

HERE = Path(__file__).resolve()
sys.path.insert(0, str(HERE.parents[1] / 'bench'))
ADDR_A, ADDR_B, PREFIX = '10.213.1.1', '10.213.1.2', 24
DURATION_S = 20.0
STATIONARY_S = 12.0
REPLAY_RATE = 1.0
OUT_TOPICS = ('/limu/imu/corrected', '/limu/drift', '/limu/nav/odometry')
# A sensor_msgs/Imu is ~320 bytes of CDR (three 3x3 covariances, a quaternion, two vectors, header)
# before RTPS headers: the veth must carry at least that much per corrected sample from A to B.
IMU_CDR_BYTES_MIN = 300


# ------------------------------------------------------------------------ helpers run inside B / A

def _wait_linked(timeout_s: float) -> int:
    """Exit 0 once both nodes report (/diagnostics, seen from A) that their output writers have
    matched their readers: the primary's corrected Imu the secondary and the recorder in B, the
    secondary's odometry the recorder. The writer's own count, not this participant's view of the
    graph: a sample published before the writer has matched a reader is never sent to it."""
    from live_nodes import Probe
    probe = Probe('netns_wait_linked')
    try:
        probe.wait_node_outputs(probe.subscribe_diagnostics(),
                                {'primary_processing': ('output_subscribers', 2),
                                 'secondary_processing': ('odometry_subscribers', 1)},
                                timeout=timeout_s)
        return 0
    except AssertionError as exc:
        print(exc, flush=True)
        return 1
    finally:
        probe.close()


def _record(bag: str, expected_file: str, timeout_s: float) -> int:
    """Record OUT_TOPICS to ``bag`` until each has the message count of its line in
    ``expected_file`` (written by the test once the offline run is done; until then, no target),
    or 10 s pass without a new message after the first, or ``timeout_s``, or SIGINT; prints the
    counts."""
    import rclpy
    from live_nodes import Probe

    from limu_damping.io.bag import TOPICS
    from limu_damping.nodes.recorder import Recorder

    probe = Probe('netns_recorder')
    rec = Recorder(context=probe.ctx, parameter_overrides=[
        rclpy.parameter.Parameter('bag', value=bag),
        rclpy.parameter.Parameter('topics', value=','.join(OUT_TOPICS)),
        rclpy.parameter.Parameter('qos_depth', value=20000)],
        topic_types={t: TOPICS[t] for t in OUT_TOPICS})
    probe.ex.add_node(rec)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    expected = []

    def done():
        if not expected and os.path.exists(expected_file):
            expected.extend(int(x) for x in Path(expected_file).read_text().split())
        return bool(stop) or bool(expected) and all(rec.received[t] >= e
                                                    for t, e in zip(OUT_TOPICS, expected))

    def n():
        return sum(rec.received.values())
    t_end = time.monotonic() + timeout_s
    try:
        try:
            probe.spin_until(lambda: done() or n() > 0, timeout_s, 'the first output')
            probe.drain_quiet(n, quiet_s=10.0, timeout=max(0.0, t_end - time.monotonic()),
                              until=done)
        except AssertionError:
            pass                       # nothing arrived: the test reports the counts
    finally:
        counts = dict(rec.received)
        probe.ex.remove_node(rec)
        rec.destroy_node()           # finalizes the bag
        probe.close()
    print('recorded ' + ' '.join(f'{t}={n}' for t, n in counts.items()), flush=True)
    return 0


# ----------------------------------------------------------------------------------------- test

def _ip(*args, check=True):
    return subprocess.run(['ip', *args], capture_output=True, text=True, check=check)


def _netns_pids(ns: str) -> list[int]:
    res = _ip('netns', 'pids', ns, check=False)
    return [int(p) for p in res.stdout.split()] if res.returncode == 0 else []


@pytest.fixture
def netns_pair():
    """Two namespaces joined by a veth pair; yields (ns_a, ns_b, veth_a); removes them after."""
    reason = None
    if os.geteuid() != 0:
        reason = 'not root: cannot create network namespaces'
    elif shutil.which('ip') is None:
        reason = "no 'ip' command (iproute2)"
    if reason:
        print(f'test_netns skipped: {reason}')
        pytest.skip(reason)
    tag = f'{os.getpid() % 100000}'
    ns_a, ns_b = f'limu{tag}a', f'limu{tag}b'
    veth_a, veth_b = f'lm{tag}a', f'lm{tag}b'          # interface names <= 15 characters
    made = []
    try:
        for ns in (ns_a, ns_b):
            res = _ip('netns', 'add', ns, check=False)
            if res.returncode:
                reason = f'ip netns add failed: {res.stderr.strip()}'
                print(f'test_netns skipped: {reason}')
                pytest.skip(reason)
            made.append(ns)
        res = _ip('link', 'add', veth_a, 'type', 'veth', 'peer', 'name', veth_b, check=False)
        if res.returncode:
            reason = f'cannot make a veth pair: {res.stderr.strip()}'
            print(f'test_netns skipped: {reason}')
            pytest.skip(reason)
        _ip('link', 'set', veth_a, 'netns', ns_a)
        _ip('link', 'set', veth_b, 'netns', ns_b)
        for ns, dev, addr in ((ns_a, veth_a, ADDR_A), (ns_b, veth_b, ADDR_B)):
            _ip('-n', ns, 'addr', 'add', f'{addr}/{PREFIX}', 'dev', dev)
            _ip('-n', ns, 'link', 'set', 'lo', 'up')
            _ip('-n', ns, 'link', 'set', dev, 'up')
        # `ip netns exec` remounts /sys for the namespace: some containers refuse that.
        res = subprocess.run(['ip', 'netns', 'exec', ns_a, 'true'], capture_output=True,
                             text=True)
        if res.returncode:
            reason = f'ip netns exec failed: {res.stderr.strip()}'
            print(f'test_netns skipped: {reason}')
            pytest.skip(reason)
        yield ns_a, ns_b, veth_a
    finally:
        for ns in made:
            for pid in _netns_pids(ns):       # only this test's processes live there
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            _ip('netns', 'del', ns, check=False)      # takes the veth pair with it
        res = _ip('link', 'show', veth_a, check=False)
        if res.returncode == 0:                       # not moved yet when setup failed
            _ip('link', 'del', veth_a, check=False)


def _veth_bytes(ns: str, dev: str) -> tuple[int, int]:
    out = []
    for kind in ('tx_bytes', 'rx_bytes'):
        res = subprocess.run(['ip', 'netns', 'exec', ns, 'cat',
                              f'/sys/class/net/{dev}/statistics/{kind}'],
                             capture_output=True, text=True, check=True)
        out.append(int(res.stdout))
    return out[0], out[1]


def _stop(procs, timeout=10.0):
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()

def test_primary_and_secondary_in_two_namespaces_equal_single_host(netns_pair, tmp_path):
    import bench_soak
    from bench_offline import simulate

    from limu_damping.io.bag import BagReader

    ns_a, ns_b, veth_a = netns_pair
    # Each namespace sees only its loopback and its veth end: no path to the outside.
    for ns in (ns_a, ns_b):
        links = _ip('-n', ns, '-o', 'link', 'show').stdout.splitlines()
        names = sorted(line.split(':')[1].strip().split('@')[0] for line in links)
        assert len(names) == 2 and 'lo' in names, names

    bag, live, offline = tmp_path / 'sim', tmp_path / 'live', tmp_path / 'offline'
    simulate(bag, DURATION_S, STATIONARY_S, seed=7)
    params = bench_soak.write_params(bag, tmp_path / 'params.yaml')
    with BagReader(bag) as r:
        t_last_imu = int(r.read_imu('/limu/imu/raw').t_ns[-1])

    def env_for(peer):
        env = dict(os.environ)
        env.update({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'ROS_STATIC_PEERS': peer,
                    'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp',
                    'ROS_LOG_DIR': tempfile.mkdtemp(prefix='limu_netns_log_')})
        return env
    env_a, env_b = env_for(ADDR_B), env_for(ADDR_A)

    logs = {}

    def start(ns, env, name, cmd):
        f = open(tmp_path / f'{name}.log', 'w+')
        logs[name] = f
        return subprocess.Popen(['ip', 'netns', 'exec', ns, *cmd], env=env, stdout=f,
                                stderr=subprocess.STDOUT, text=True)

    def why():
        out = []
        for name, f in logs.items():
            f.flush()
            f.seek(0)
            out.append(f'--- {name}\n{f.read()[-2500:]}')
        return '\n'.join(out)

    py = sys.executable
    node = [py, '-m']
    tx0, rx0 = _veth_bytes(ns_a, veth_a)
    procs = []
    expected_file = tmp_path / 'expected_counts.txt'
    try:
        procs.append(start(ns_b, env_b, 'recorder', [
            py, str(HERE), 'record', str(live), str(expected_file), '180']))
        procs.append(start(ns_b, env_b, 'secondary', [
            *node, 'limu_damping.nodes.secondary_processing', '--ros-args', '--params-file',
            str(params)]))
        procs.append(start(ns_a, env_a, 'primary', [
            *node, 'limu_damping.nodes.primary_processing', '--ros-args', '--params-file',
            str(params)]))
        # Single-host reference while the nodes start: the offline tool, same bag and params.
        res = subprocess.run([py, '-m', 'limu_damping.cli.main', 'process', str(bag), '--out',
                              str(offline), '--params', str(params), '--no-variants',
                              '--quiet'], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
        with BagReader(offline) as r:
            n_nav = int(np.sum(r.read_odometry('/limu/nav/odometry')['t_ns']
                               <= t_last_imu - int(round(bench_soak.IMU_LAG_S * 1e9))))
            expected = [r.topics[t].count for t in OUT_TOPICS[:2]] + [n_nav]
        tmp = expected_file.with_suffix('.tmp')         # appears whole (rename is atomic)
        tmp.write_text(' '.join(map(str, expected)))
        tmp.rename(expected_file)
        wait = start(ns_a, env_a, 'wait_linked', [py, str(HERE), 'wait-linked', '120'])
        assert wait.wait(timeout=180) == 0, 'the nodes of the two namespaces did not match ' \
                                            'each other\n' + why()
        assert all(p.poll() is None for p in procs), why()
        rep = start(ns_a, env_a, 'replay', [
            py, '-m', 'limu_damping.cli.main', 'replay', str(bag), '--rate', str(REPLAY_RATE),
            '--topics', '/limu/imu/raw', '/gps/fix', '/gps/vel', '--wait-for-subscribers',
            '1', '--wait-topics', '/limu/imu/raw', '/gps/fix', '/gps/vel', '--wait-timeout', '60',
            '--flow', 'on'])
        procs.append(rep)
        # The recorder ends by itself once it has the expected counts (or on a stall).
        # (liveness bounds only: flow control slows the replay on a loaded machine)
        assert procs[0].wait(timeout=DURATION_S / REPLAY_RATE * 10 + 300) == 0, why()
        assert rep.wait(timeout=120) == 0, why()
    finally:
        _stop(procs)
    tx1, rx1 = _veth_bytes(ns_a, veth_a)
    text = why()
    for f in logs.values():
        f.close()

    cmp_ = bench_soak.compare_outputs(offline, live, t_last_imu)
    print(f'netns: veth A->B {tx1 - tx0} bytes, B->A {rx1 - rx0} bytes; {cmp_}')
    # Nothing lost across the link, and the stream really crossed it (not shared memory).
    assert cmp_['imu_counts'][0] == cmp_['imu_counts'][1] == DURATION_S * 1000, text
    assert tx1 - tx0 >= IMU_CDR_BYTES_MIN * cmp_['imu_counts'][0], (tx1 - tx0, text)
    assert cmp_['imu_ok'] and cmp_['drift_ok'], (cmp_, text)
    # The secondary aligned (8 s) and navigated the drive, equal to the single-host run.
    assert cmp_['nav_counts'][1] >= (DURATION_S - bench_soak.ALIGNMENT_S) * 10 - 10
    assert cmp_['travel_m'] > 5.0, cmp_       # it drove (from rest: ~7.5 m in 8 s)
    assert cmp_['nav_ok'], (cmp_, text)


if __name__ == '__main__':
    # Helper modes, run inside a namespace by the test above.
    sys.path.insert(0, str(HERE.parents[1]))
    mode = sys.argv[1]
    if mode == 'wait-linked':
        sys.exit(_wait_linked(float(sys.argv[2])))
    if mode == 'record':
        sys.exit(_record(sys.argv[2], sys.argv[3], float(sys.argv[4])))
    sys.exit(f'unknown mode {mode!r}')
