"""Bag writer/reader: exact round trip, bulk paths equal rosbags' own, refusals with clear text."""
import numpy as np
import pytest
from rosbags.rosbag2 import Reader, StoragePlugin, Writer

from limu_damping.io.bag import TOPICS, TYPESTORE, BagError, BagReader, BagWriter
from limu_damping.io.cdr import imu_bulk

N_IMU = 5000


def _write_sample_bag(path, rng, chunk_bytes=64 * 1024):
    """5 s of 1 kHz Imu in uneven blocks, interleaved with every low-rate topic."""
    t_imu = np.arange(1, N_IMU + 1, dtype=np.int64) * 1_000_000 + 1_700_000_000 * 10**9
    w = rng.normal(size=(N_IMU, 3)) * 1e-4
    a = rng.normal(size=(N_IMU, 3)) + [0, 0, 9.81]
    t_low = t_imu[99::100]
    n_low = t_low.size
    data = dict(t_imu=t_imu, w=w, a=a, t_low=t_low,
                lla=np.c_[np.radians(55.75) + rng.normal(size=n_low) * 1e-7,
                          np.radians(37.62) + rng.normal(size=n_low) * 1e-7,
                          150 + rng.normal(size=n_low)],
                sig=np.abs(rng.normal(size=(n_low, 3))) + 1, vel=rng.normal(size=(n_low, 3)),
                pos=rng.normal(size=(n_low, 3)), quat=rng.normal(size=(n_low, 4)),
                drift=rng.normal(size=(n_low, 3)) * 1e-6)
    data['quat'] /= np.linalg.norm(data['quat'], axis=1, keepdims=True)
    bounds = [0, 1, 250, 1999, 2000, 3777, N_IMU]      # blocks of odd sizes, one of length 1
    cov9 = np.diag([1e-8, 2e-8, 3e-8]).ravel()
    with BagWriter(path, chunk_bytes=chunk_bytes) as bw:
        for lo, hi in zip(bounds[:-1], bounds[1:]):
            bw.write_imu(t_imu[lo:hi], w[lo:hi], a[lo:hi], angular_velocity_covariance=cov9)
            sel = (t_low > t_imu[lo] - 1) & (t_low <= t_imu[hi - 1])
            if sel.any():
                bw.write_navsatfix(t_low[sel], data['lla'][sel], data['sig'][sel])
                bw.write_twist_cov(t_low[sel], data['vel'][sel], 0.05)
                bw.write_odometry(t_low[sel], data['pos'][sel], data['quat'][sel],
                                  data['vel'][sel], data['drift'][sel])
                bw.write_vector3(t_low[sel], data['drift'][sel], topic='/limu/truth/drift')
                bw.write_clock(t_low[sel])
        bw.write_diagnostics(t_imu[-1], [{'name': 'sim', 'level': 1, 'message': 'warn',
                                          'values': {'k': 3}}])
    return data


def test_round_trip_counts_types_stamps_exact(tmp_path):
    rng = np.random.default_rng(3)
    path = tmp_path / 'bag'
    d = _write_sample_bag(path, rng)
    assert (path / 'metadata.yaml').is_file() and list(path.glob('*.mcap'))
    with BagReader(path) as br:
        topics = br.topics
        n_low = d['t_low'].size
        expect = {'/limu/imu/raw': N_IMU, '/gps/fix': n_low, '/gps/vel': n_low,
                  '/limu/truth/odometry': n_low, '/limu/truth/drift': n_low, '/clock': n_low,
                  '/diagnostics': 1}
        assert {k: v.count for k, v in topics.items()} == expect
        assert all(topics[k].msgtype == TOPICS[k] for k in expect)
        assert br.start_ns == d['t_imu'][0] and br.end_ns == d['t_imu'][-1]

        imu = br.read_imu()
        assert np.array_equal(imu.t_ns, d['t_imu'])
        assert np.array_equal(imu.angular_velocity, d['w'])
        assert np.array_equal(imu.linear_acceleration, d['a'])
        assert imu.frame_id == 'limu_link' and np.all(imu.orientation_covariance[:, 0] == -1)
        assert np.allclose(imu.angular_velocity_covariance[:, 4], 2e-8, rtol=0, atol=0)

        fix = br.read_navsatfix()
        assert np.array_equal(fix['t_ns'], d['t_low'])
        # degrees on the wire: the rad -> deg -> rad round trip is exact to a few ulp
        assert np.allclose(fix['lla'], d['lla'], rtol=1e-15, atol=0)
        assert np.array_equal(fix['position_covariance'][:, [0, 4, 8]], d['sig'] ** 2)
        vel = br.read_twist_cov()
        assert np.array_equal(vel['linear'], d['vel'])
        assert np.all(vel['covariance'][:, 0] == 0.05**2)
        odo = br.read_odometry()
        assert np.array_equal(odo['quat_nb'], d['quat']) and np.array_equal(odo['pos_n'], d['pos'])
        assert np.array_equal(odo['omega_b'], d['drift'])
        assert np.array_equal(br.read_vector3('/limu/truth/drift')['xyz'], d['drift'])
        assert np.array_equal(br.read_clock(), d['t_low'])
        (_, _, diag), = br.messages(['/diagnostics'])
        assert diag.status[0].values[0].value == '3' and diag.status[0].level == 1

        # Generic iteration is in log-time order across topics and chunks.
        ts = [t for _, _, t, _ in br.raw_messages()]
        assert ts == sorted(ts) and len(ts) == br.message_count


def test_bulk_read_equals_rosbags_per_message_decode(tmp_path):
    rng = np.random.default_rng(5)
    path = tmp_path / 'bag'
    _write_sample_bag(path, rng, chunk_bytes=20_000)        # many chunks, records split across them
    with BagReader(path) as br:
        ts_fast, rec_fast = br._fast_records(br._conns(['/limu/imu/raw']))
        ts_ref, raws = br.read_raw('/limu/imu/raw')           # rosbags' own reader
    assert np.array_equal(ts_fast, ts_ref)
    assert [r.tobytes() for r in rec_fast] == [bytes(r) for r in raws]
    for i in (0, 1, 2500, N_IMU - 1):
        m = TYPESTORE.deserialize_cdr(raws[i], 'sensor_msgs/msg/Imu')
        assert m.angular_velocity.y == imu_bulk.decode_imu(rec_fast[i:i + 1]).angular_velocity[0, 1]


def test_bulk_writer_equals_rosbags_writer(tmp_path):
    """Same messages through rosbags' Writer and through BagWriter read back identical."""
    rng = np.random.default_rng(9)
    n = 3000
    t = np.sort(rng.integers(0, 10**10, size=n))
    rec = imu_bulk.encode_imu(t, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)))
    ref = tmp_path / 'ref'
    with Writer(ref, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection('/limu/imu/raw', 'sensor_msgs/msg/Imu', typestore=TYPESTORE)
        for i in range(n):
            w.write(c, int(t[i]), rec[i].tobytes())
    ours = tmp_path / 'ours'
    with BagWriter(ours, chunk_bytes=50_000) as bw:
        bw.write_records('/limu/imu/raw', t[:1234], rec[:1234])
        for i in range(1234, 1240):
            bw.write_raw('/limu/imu/raw', t[i], rec[i].tobytes())     # single path mixed in
        bw.write_records('/limu/imu/raw', t[1240:], rec[1240:])

    def read_all(p):
        with Reader(p) as r:
            return [(c.topic, c.msgtype, ts, bytes(raw)) for c, ts, raw in r.messages()]
    assert read_all(ours) == read_all(ref)


def test_writer_refuses_to_overwrite(tmp_path):
    path = tmp_path / 'bag'
    _write_sample_bag(path, np.random.default_rng(1))
    with pytest.raises(BagError, match='exists; not overwriting'):
        BagWriter(path)
    # overwrite=True replaces a bag
    with BagWriter(path, overwrite=True) as bw:
        bw.write_clock([5])
    with BagReader(path) as br:
        assert br.message_count == 1
    # ... but never a directory that is not a bag
    other = tmp_path / 'notes'
    other.mkdir()
    (other / 'thesis.txt').write_text('precious')
    with pytest.raises(BagError, match='does not look like a bag'):
        BagWriter(other, overwrite=True)
    assert (other / 'thesis.txt').exists()
    with pytest.raises(BagError, match='parent directory'):
        BagWriter(tmp_path / 'missing' / 'bag')


def test_reader_refuses_unreadable_bags(tmp_path):
    path = tmp_path / 'bag'
    _write_sample_bag(path, np.random.default_rng(2))
    meta = (path / 'metadata.yaml').read_text()

    with pytest.raises(BagError, match='not a directory'):
        BagReader(tmp_path / 'nothing')

    (path / 'metadata.yaml').write_text(meta.replace('storage_identifier: mcap',
                                                     'storage_identifier: parquet'))
    with pytest.raises(BagError, match='parquet') as exc:
        BagReader(path)
    assert '\n' not in str(exc.value)

    (path / 'metadata.yaml').unlink()
    with pytest.raises(BagError, match='metadata.yaml is missing'):
        BagReader(path)
    (path / 'metadata.yaml').write_text(meta)

    mcap = next(path.glob('*.mcap'))
    blob = mcap.read_bytes()
    mcap.write_bytes(blob[: len(blob) // 2])                  # truncated (e.g. killed recorder)
    with pytest.raises(BagError, match='cannot read bag') as exc:
        with BagReader(path) as br:
            br.read_imu()
    assert '\n' not in str(exc.value)


def test_reader_type_and_topic_errors(tmp_path):
    path = tmp_path / 'bag'
    _write_sample_bag(path, np.random.default_rng(4))
    with BagReader(path) as br:
        with pytest.raises(BagError, match='is geometry_msgs/msg/Vector3Stamped, not sensor_msgs'):
            br.read_imu('/limu/truth/drift')
        with pytest.raises(BagError, match="no topic '/nope'"):
            br.read_vector3('/nope')


def test_bulk_encoded_low_rate_topics_decode_with_rosbags(tmp_path):
    """Vector3Stamped, TwistWithCovarianceStamped and Clock are bulk-encoded: rosbags must agree."""
    rng = np.random.default_rng(6)
    path = tmp_path / 'bag'
    d = _write_sample_bag(path, rng)
    with BagReader(path) as br:
        drift = [m for _, _, m in br.messages(['/limu/truth/drift'])]
        vel = [m for _, _, m in br.messages(['/gps/vel'])]
        clock = [m for _, _, m in br.messages(['/clock'])]
    assert [m.header.frame_id for m in drift] == ['limu_link'] * len(drift)
    assert np.array_equal([[m.vector.x, m.vector.y, m.vector.z] for m in drift], d['drift'])
    assert np.array_equal([[m.twist.twist.linear.x, m.twist.twist.linear.y,
                            m.twist.twist.linear.z] for m in vel], d['vel'])
    cov = np.array([m.twist.covariance for m in vel])
    assert np.all(cov[:, [0, 7, 14]] == 0.05**2) and np.all(cov[:, [21, 28, 35]] == 1e12)
    assert [m.clock.sec * 10**9 + m.clock.nanosec for m in clock] == d['t_low'].tolist()
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in vel] == d['t_low'].tolist()


def test_compressed_bag_round_trip(tmp_path):
    """Zstd chunk compression: the bulk reader decompresses and equals rosbags' own reading."""
    rng = np.random.default_rng(12)
    n = 4000
    t = np.arange(1, n + 1, dtype=np.int64) * 1_000_000
    w = np.round(rng.normal(size=(n, 3)), 3)                # compressible, like quantized gyros
    with BagWriter(tmp_path / 'z', compress=True, chunk_bytes=100_000) as bw:
        bw.write_imu(t, w, w)
        bw.write_odometry(t[::100], w[::100], [0, 0, 0, 1], w[::100], w[::100])
    with BagReader(tmp_path / 'z') as br:
        imu = br.read_imu()
        odo = br.read_odometry()
        _, raws = br.read_raw('/limu/imu/raw')
    assert np.array_equal(imu.t_ns, t) and np.array_equal(imu.angular_velocity, w)
    assert np.array_equal(odo['pos_n'], w[::100]) and np.all(odo['quat_nb'][:, 3] == 1)
    assert imu_bulk.decode_imu(raws).angular_velocity.tobytes() == w.tobytes()
    size = sum(p.stat().st_size for p in (tmp_path / 'z').iterdir())
    assert size < 0.5 * n * imu_bulk.imu_record_size('limu_link')


def test_iter_imu_streams_chunks_equal_to_per_message_decode(tmp_path):
    rng = np.random.default_rng(13)
    path = tmp_path / 'bag'
    d = _write_sample_bag(path, rng, chunk_bytes=30_000)
    with BagReader(path) as br:
        blocks = list(br.iter_imu())
        _, raws = br.read_raw('/limu/imu/raw')
    assert len(blocks) > 10                                   # one per chunk: bounded memory
    assert max(len(b) for b in blocks) < N_IMU / 5
    ref = imu_bulk.decode_imu(raws)                            # rosbags' per-message reader
    assert np.array_equal(np.concatenate([b.t_ns for b in blocks]), ref.t_ns)
    assert np.array_equal(np.concatenate([b.linear_acceleration for b in blocks]),
                          ref.linear_acceleration)
    assert np.array_equal(ref.t_ns, d['t_imu'])
