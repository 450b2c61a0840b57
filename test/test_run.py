"""``limu-damping run``: the nodes composed in one process, recording every topic to a bag."""
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip('rclpy')

from limu_damping.io.bag import BagReader  # noqa: E402

RUN = [sys.executable, '-m', 'limu_damping.cli.main', 'run']


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    import os
    bag = tmp_path_factory.mktemp('run') / 'live'
    r = subprocess.run(RUN + ['--scenario', 'static', '--duration', '5', '--seed', '4',
                              '--record', str(bag)], env=dict(os.environ),
                       capture_output=True, text=True, timeout=600)
    return bag, r


@pytest.mark.live
@pytest.mark.slow
def test_run_records_every_imu_sample_in_order(recorded):
    bag, r = recorded
    # 5 s at rest: the composed secondary never aligns (it needs 60 s), so exit 4 with the reason
    assert r.returncode == 4, r.stdout + r.stderr
    err = [ln for ln in r.stderr.splitlines() if ln.startswith('limu-damping run: error:')]
    assert len(err) == 1 and 'secondary never aligned' in err[0] and 'needs 60 s' in err[0], r.stderr
    assert 'the run had 5.0 s' in err[0] or 'the run had 4.9' in err[0], err[0]
    with BagReader(bag) as reader:
        topics = reader.topics
        imu = reader.read_imu('/limu/imu/raw')
        log_t, _ = reader.read_raw('/limu/imu/raw')
        fix = reader.read_navsatfix('/gps/fix')
        drift = reader.read_vector3('/limu/truth/drift')
    # 5 s at 1 kHz: exactly 5000 samples, 1 ms apart from the first to the last: none lost,
    # none duplicated, none reordered (the recorder matched before the simulator started).
    assert imu.t_ns.size == 5000
    assert np.all(np.diff(imu.t_ns) == 1_000_000)
    assert imu.t_ns[0] == 1_000_000 and imu.t_ns[-1] == 5_000_000_000
    # Bag time = header stamp (log_time 'header'), as `limu-damping simulate` writes it.
    assert np.array_equal(log_t, imu.t_ns)
    # The low-rate topics are there with their counts: GPS 1 Hz, truth 10 Hz.
    assert fix['t_ns'].size == 5 and np.all(np.diff(fix['t_ns']) == 1_000_000_000)
    assert drift['t_ns'].size == 50 and np.all(np.diff(drift['t_ns']) == 100_000_000)
    for t in ('/limu/imu/raw', '/gps/fix', '/gps/vel', '/limu/truth/odometry', '/clock'):
        assert topics[t].count > 0, t
    # The summary line of the IMU topic: published == recorded, drops 0.
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith('/limu/imu/raw'))
    assert line.split()[1:] == ['5000', '5000', '0'], line
    # What was not composed is said (or, once they exist, that they were composed).
    assert 'primary:' in r.stdout and 'secondary:' in r.stdout


@pytest.mark.live
@pytest.mark.slow
def test_composed_primary_output_covers_every_raw_sample(recorded):
    bag, r = recorded
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith('primary:'))
    if 'composed' not in line or 'not' in line:
        pytest.skip(line)
    with BagReader(bag) as reader:
        raw = reader.read_imu('/limu/imu/raw').t_ns
        corrected = reader.read_imu('/limu/imu/corrected').t_ns
    # Over real topics inside one process: one corrected sample per raw one, same stamps.
    assert np.array_equal(corrected, raw)


@pytest.mark.live
@pytest.mark.slow
def test_run_refuses_existing_bag_and_missing_params_file(recorded, tmp_path):
    import os
    bag, _ = recorded
    env = dict(os.environ)
    procs = [subprocess.Popen(RUN + ['--duration', '1', '--record', str(bag)], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True),
             subprocess.Popen(RUN + ['--duration', '1', '--params', str(tmp_path / 'nope.yaml')],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)]
    for proc, word in zip(procs, ('exists', 'does not exist')):
        out, err = proc.communicate(timeout=300)
        assert proc.returncode != 0, (out, err)
        lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith('[INFO]')]
        assert len(lines) == 1 and word in lines[0] and 'error' in lines[0], err
    # The refused run did not touch the recorded bag.
    with BagReader(bag) as reader:
        assert reader.topics['/limu/imu/raw'].count == 5000


@pytest.mark.live
@pytest.mark.slow
def test_sigint_closes_the_bag_cleanly(tmp_path):
    import os
    import signal
    import time

    bag = tmp_path / 'stopped'
    proc = subprocess.Popen(RUN + ['--duration', '600', '--no-primary', '--no-secondary',
                                   '--record', str(bag)], env=dict(os.environ),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        t_end = time.monotonic() + 300     # start-up: seconds unloaded, much more at load 15
        # The recorder writes into a hidden sibling (renamed into place when closed): once its
        # .mcap exists the run is recording.
        while time.monotonic() < t_end and not any(tmp_path.glob(f'.{bag.name}.partial-*/*/*.mcap')):
            assert proc.poll() is None, proc.communicate()[0]
            time.sleep(0.2)
        assert any(tmp_path.glob(f'.{bag.name}.partial-*/*/*.mcap')), 'the recorder never opened its bag'
        time.sleep(2.0)                # some recording (how much depends on the load)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, out
    assert 'Traceback' not in out and out.splitlines()[-1] == f'bag: {bag}', out
    # Readable, and what it holds is contiguous from the first sample: nothing torn at the end.
    with BagReader(bag) as reader:
        t_ns = reader.read_imu('/limu/imu/raw').t_ns
    assert 0 < t_ns.size < 600_000
    assert t_ns[0] == 1_000_000 and np.all(np.diff(t_ns) == 1_000_000)


def test_recorder_log_time_is_the_stamp_of_every_topic_type():
    # The recorder reads the header stamp straight from the CDR bytes: equal to rosbags' own
    # decoding for every type of the topic table, odd frame_id lengths included.
    from limu_damping.io.bag import TOPICS, TYPESTORE, stamp
    from limu_damping.nodes.recorder import stamp_from_cdr

    rng = np.random.default_rng(11)
    for msgtype in sorted(set(TOPICS.values())):
        for frame in ('', 'a', 'abc', 'limu_link'):
            t_ns = int(rng.integers(0, 2**31 - 1)) * 1_000_000_000 + int(rng.integers(0, 10**9))
            msg = _default_msg(TYPESTORE, msgtype)
            if msgtype == 'rosgraph_msgs/msg/Clock':
                msg.clock = stamp(t_ns)
            else:
                msg.header.stamp = stamp(t_ns)
                msg.header.frame_id = frame
            data = bytes(TYPESTORE.serialize_cdr(msg, msgtype))
            assert stamp_from_cdr(data) == t_ns, (msgtype, frame)
    # Not CDR little-endian, or too short: no stamp (the recorder then uses the receive time).
    assert stamp_from_cdr(b'\x00\x00\x00\x00' + bytes(8)) is None
    assert stamp_from_cdr(b'\x00\x01\x00\x00\x01') is None


def _default_msg(store, msgtype):
    """A rosbags message of ``msgtype`` with every field at its zero value (recursively)."""
    cls = store.types[msgtype]
    fields = {}
    for name, (kind, arg) in _fields(store, msgtype):
        fields[name] = _zero(store, kind, arg)
    return cls(**fields)


def _fields(store, msgtype):
    return store.fielddefs[msgtype][1]


def _zero(store, kind, arg):
    from rosbags.typesys.base import Nodetype
    if kind == Nodetype.BASE:
        base = arg[0]
        return '' if base == 'string' else (False if base == 'bool' else 0)
    if kind == Nodetype.NAME:
        return _default_msg(store, arg)
    if kind == Nodetype.ARRAY:
        (sub_kind, sub_arg), length = arg
        if sub_kind == Nodetype.BASE and sub_arg[0] not in ('string',):
            return np.zeros(length, dtype=np.float64 if sub_arg[0] in ('float64', 'float32')
                            else np.uint8)
        return [_zero(store, sub_kind, sub_arg) for _ in range(length)]
    if kind == Nodetype.SEQUENCE:
        (sub_kind, sub_arg), _ = arg
        if sub_kind == Nodetype.BASE and sub_arg[0] != 'string':
            return np.zeros(0, dtype=np.float64 if sub_arg[0].startswith('float') else np.uint8)
        return []
    raise TypeError(kind)


def test_demo_evaluation_bag_merges_inputs_outputs_and_parameters(tmp_path):
    """demo.evaluation_bag: the simulated bag's topics, the live outputs (they win over a topic of
    the same name), the simulator parameters and the nodes' parameters + nav origin; evaluate reads
    it (the live nodes publish no evaluation records: those metrics are absent, not an error)."""
    import json

    import yaml

    from limu_damping.cli import demo
    from limu_damping.cli.commands.simulate import write_bag
    from limu_damping.io.bag import BagWriter
    from limu_damping.offline.evaluate import evaluate_primary
    from limu_damping.offline.evaluate_secondary import evaluate_secondary
    from limu_damping.offline.linked_bag import open_processed
    from limu_damping.offline.process import PROCESSING_KEY, SIMULATOR_KEY, process_bag
    from limu_damping.params.simulator import simulator_values

    values = simulator_values(overrides={'scenario': 'vehicle', 'duration_s': 20.0, 'seed': 2,
                                         'vehicle_initial_stationary_s': 8.0})
    sim = tmp_path / 'sim'
    write_bag(values, sim, progress=False)
    params = tmp_path / 'params.yaml'
    params.write_text(yaml.safe_dump({'/**/primary_processing': {'ros__parameters': {}},
                                      '/**/secondary_processing': {'ros__parameters': {
                                          'alignment_duration_s': 5.0}}}))
    demo.add_initial_position(params, sim)
    # stand-in for the live recording: the offline outputs, written as the recorder would
    off = tmp_path / 'offline'
    process_bag(sim, off, params_file=params, variants=False, progress=False)
    rec = tmp_path / 'recorded'
    with open_processed(off) as r, BagWriter(rec) as w:
        for topic in ('/limu/imu/corrected', '/limu/drift', '/limu/nav/odometry', '/gps/fix'):
            t, raws = r.read_raw(topic)
            for k, data in zip(t, raws):
                w.write_raw(topic, int(k), data, r.topics[topic].msgtype)
        origin = json.loads(r.custom_data[PROCESSING_KEY])['nav_origin_lla']
    live = {'rate': 0.0, 'received': {}, 'published': {}, 'nav_origin_lla': origin}
    out = tmp_path / 'eval'
    demo.evaluation_bag(sim, rec, out, params, live)
    with BagReader(sim) as s, BagReader(out) as e, open_processed(off) as o:
        assert set(s.topics) | {'/limu/imu/corrected', '/limu/drift', '/limu/nav/odometry'} \
            == set(e.topics)
        for topic in s.topics:                          # inputs and truth copied unchanged
            assert e.topics[topic].count == s.topics[topic].count, topic
        np.testing.assert_array_equal(e.read_imu('/limu/imu/corrected').angular_velocity,
                                      o.read_imu('/limu/imu/corrected').angular_velocity)
        assert e.custom_data[SIMULATOR_KEY] == s.custom_data[SIMULATOR_KEY]
        doc = json.loads(e.custom_data[PROCESSING_KEY])
        assert doc['nav_origin_lla'] == origin
        assert doc['secondary']['alignment_duration_s'] == 5.0
        na, na_off = {}, {}
        m = evaluate_secondary(e, None, na=na)
        m_off = evaluate_secondary(o, None, na=na_off)
        # the nodes' imu_rate_hz is 0 (auto, measured from the stamps): the rate of the inputs
        assert doc['primary']['imu_rate_hz'] == 0.0
        m_prim = evaluate_primary(e, None, na={})
        assert m_prim['primary.angular_error_reduction'] == evaluate_primary(
            o, None, na={})['primary.angular_error_reduction'] > 1.0
    assert m['secondary.outputs'] == m_off['secondary.outputs'] > 50
    assert m['secondary.horizontal_rms_m'] == m_off['secondary.horizontal_rms_m']
    # the live recording has no per-epoch records: no ANEES, with the reason, never NaN or 0
    assert 'secondary.anees' not in m and np.isfinite(m_off['secondary.anees'])
    assert 'a live recording has none' in na['secondary.anees']
    assert 'secondary.anees' not in na_off
