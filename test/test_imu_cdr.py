"""Bulk Imu CDR encode/decode equals rosbags' own serialize_cdr / deserialize_cdr."""
import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from limu_damping.io.cdr.imu_bulk import decode_imu, encode_imu, imu_record_size, stamp_split

TS = get_typestore(Stores.ROS2_JAZZY)
IMU = 'sensor_msgs/msg/Imu'
FRAME_IDS = ['', 'a', 'abc', 'abcd', 'abcde', 'limu_link', 'imu_link_long_name_17']


def _random_fields(rng, n):
    # Stamps span negative and large times, and nanosecond values near the second boundary.
    t_ns = np.sort(rng.integers(-5 * 10**9, 2**31 * 10**9 - 1, size=n))
    t_ns[:3] = [-1, 0, 999_999_999]
    return dict(
        t_ns=t_ns,
        angular_velocity=rng.normal(size=(n, 3)),
        linear_acceleration=rng.normal(size=(n, 3)) * 10,
        orientation=rng.normal(size=(n, 4)),
        orientation_covariance=rng.normal(size=(n, 9)),
        angular_velocity_covariance=rng.normal(size=(n, 9)),
        linear_acceleration_covariance=rng.normal(size=(n, 9)),
    )


def _to_msg(f, i, frame_id):
    c = TS.types
    sec, nsec = divmod(int(f['t_ns'][i]), 10**9)
    return c[IMU](
        header=c['std_msgs/msg/Header'](
            stamp=c['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec), frame_id=frame_id),
        orientation=c['geometry_msgs/msg/Quaternion'](*f['orientation'][i]),
        orientation_covariance=f['orientation_covariance'][i].copy(),
        angular_velocity=c['geometry_msgs/msg/Vector3'](*f['angular_velocity'][i]),
        angular_velocity_covariance=f['angular_velocity_covariance'][i].copy(),
        linear_acceleration=c['geometry_msgs/msg/Vector3'](*f['linear_acceleration'][i]),
        linear_acceleration_covariance=f['linear_acceleration_covariance'][i].copy(),
    )


@pytest.mark.parametrize('little_endian', [True, False])
@pytest.mark.parametrize('frame_id', FRAME_IDS)
def test_encode_equals_rosbags_serialize(frame_id, little_endian):
    rng = np.random.default_rng(7)
    n = 40
    f = _random_fields(rng, n)
    rec = encode_imu(frame_id=frame_id, little_endian=little_endian, **f)
    assert rec.shape == (n, imu_record_size(frame_id))
    for i in range(n):
        ref = bytes(TS.serialize_cdr(_to_msg(f, i, frame_id), IMU, little_endian=little_endian))
        assert rec[i].tobytes() == ref, f'record {i} differs'


@pytest.mark.parametrize('little_endian', [True, False])
@pytest.mark.parametrize('frame_id', FRAME_IDS)
def test_decode_equals_rosbags_deserialize(frame_id, little_endian):
    rng = np.random.default_rng(11)
    n = 30
    f = _random_fields(rng, n)
    raws = [bytes(TS.serialize_cdr(_to_msg(f, i, frame_id), IMU, little_endian=little_endian))
            for i in range(n)]
    out = decode_imu(raws)
    assert out.frame_id == frame_id and len(out) == n
    for i, raw in enumerate(raws):
        m = TS.deserialize_cdr(raw, IMU)
        assert out.t_ns[i] == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        v = m.angular_velocity
        a = m.linear_acceleration
        q = m.orientation
        # Bit-exact: the decoder only reinterprets bytes.
        assert np.array_equal(out.angular_velocity[i], [v.x, v.y, v.z])
        assert np.array_equal(out.linear_acceleration[i], [a.x, a.y, a.z])
        assert np.array_equal(out.orientation[i], [q.x, q.y, q.z, q.w])
        assert np.array_equal(out.orientation_covariance[i], m.orientation_covariance)
        assert np.array_equal(out.angular_velocity_covariance[i], m.angular_velocity_covariance)
        assert np.array_equal(out.linear_acceleration_covariance[i],
                              m.linear_acceleration_covariance)
    assert np.array_equal(out.t_ns, f['t_ns'])


def test_defaults_follow_rep145():
    rec = encode_imu(np.array([5]), np.ones((1, 3)), np.ones((1, 3)))
    m = TS.deserialize_cdr(rec[0].tobytes(), IMU)
    assert m.header.frame_id == 'limu_link'
    assert m.orientation_covariance[0] == -1.0
    assert (m.orientation.x, m.orientation.w) == (0.0, 1.0)


def test_stamp_split_floor_semantics():
    sec, nsec = stamp_split(np.array([-1, 0, 1_500_000_000]))
    assert sec.tolist() == [-1, 0, 1] and nsec.tolist() == [999_999_999, 0, 500_000_000]
    with pytest.raises(ValueError, match='int32'):
        stamp_split(np.array([2**31 * 10**9]))


def test_decode_refuses_bad_input():
    a = encode_imu(np.arange(3), np.zeros((3, 3)), np.zeros((3, 3)), frame_id='abcd')
    b = encode_imu(np.arange(3), np.zeros((3, 3)), np.zeros((3, 3)), frame_id='abcde')
    assert a.shape == b.shape     # same size after padding: only the length field tells them apart
    with pytest.raises(ValueError, match='frame_id lengths'):
        decode_imu(np.vstack([a, b]))
    c = encode_imu(np.arange(3), np.zeros((3, 3)), np.zeros((3, 3)), frame_id='abce')
    with pytest.raises(ValueError, match='different frame_ids'):
        decode_imu(np.vstack([a, c]))
    with pytest.raises(ValueError, match='does not match'):
        decode_imu(a[:, :-8])                      # truncated
    with pytest.raises(ValueError, match='differ in length'):
        decode_imu([a[0].tobytes(), a[1, :-8].tobytes()])
    be = encode_imu(np.arange(3), np.zeros((3, 3)), np.zeros((3, 3)), frame_id='abcd',
                    little_endian=False)
    with pytest.raises(ValueError, match='byte order'):
        decode_imu(np.vstack([a, be]))
    with pytest.raises(ValueError, match='shape'):
        encode_imu(np.arange(3), np.zeros((2, 3)), np.zeros((3, 3)))


@pytest.mark.parametrize('frame_id', ['', 'ab', 'enu', 'limu_link'])
def test_stamped_doubles_equal_rosbags_for_vector3_and_twist(frame_id):
    from limu_damping.io.cdr.imu_bulk import decode_stamped_doubles, encode_stamped_doubles
    c = TS.types
    rng = np.random.default_rng(2)
    n = 10
    t_ns = np.sort(rng.integers(0, 10**12, size=n))
    v = rng.normal(size=(n, 3))
    tw = rng.normal(size=(n, 42))
    rec_v = encode_stamped_doubles(t_ns, frame_id, v)
    rec_t = encode_stamped_doubles(t_ns, frame_id, tw)
    for i in range(n):
        sec, nsec = divmod(int(t_ns[i]), 10**9)
        stamp = c['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec)
        hdr = c['std_msgs/msg/Header'](stamp=stamp, frame_id=frame_id)
        V = c['geometry_msgs/msg/Vector3']
        mv = c['geometry_msgs/msg/Vector3Stamped'](header=hdr, vector=V(*v[i]))
        mt = c['geometry_msgs/msg/TwistWithCovarianceStamped'](
            header=hdr, twist=c['geometry_msgs/msg/TwistWithCovariance'](
                twist=c['geometry_msgs/msg/Twist'](linear=V(*tw[i, :3]), angular=V(*tw[i, 3:6])),
                covariance=tw[i, 6:].copy()))
        assert rec_v[i].tobytes() == bytes(TS.serialize_cdr(mv, mv.__msgtype__))
        assert rec_t[i].tobytes() == bytes(TS.serialize_cdr(mt, mt.__msgtype__))
    t2, fid, d2 = decode_stamped_doubles(rec_t, 42)
    assert fid == frame_id and np.array_equal(t2, t_ns) and np.array_equal(d2, tw)
    with pytest.raises(ValueError, match='does not match'):
        decode_stamped_doubles(rec_v, 42)


@pytest.mark.parametrize('frame_id, child', [('', ''), ('map', 'limu_link'), ('enu', 'a'),
                                             ('abcd', 'abcde')])
def test_stamped_doubles_equal_rosbags_for_odometry(frame_id, child):
    from limu_damping.io.cdr.imu_bulk import decode_stamped_doubles, encode_stamped_doubles
    c = TS.types
    rng = np.random.default_rng(4)
    n = 6
    t_ns = np.sort(rng.integers(0, 10**12, size=n))
    d = rng.normal(size=(n, 85))
    rec = encode_stamped_doubles(t_ns, frame_id, d, child_frame_id=child)
    for i in range(n):
        sec, nsec = divmod(int(t_ns[i]), 10**9)
        stamp = c['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec)
        hdr = c['std_msgs/msg/Header'](stamp=stamp, frame_id=frame_id)
        V, x = c['geometry_msgs/msg/Vector3'], d[i]
        m = c['nav_msgs/msg/Odometry'](
            header=hdr, child_frame_id=child,
            pose=c['geometry_msgs/msg/PoseWithCovariance'](
                pose=c['geometry_msgs/msg/Pose'](
                    position=c['geometry_msgs/msg/Point'](*x[0:3]),
                    orientation=c['geometry_msgs/msg/Quaternion'](*x[3:7])),
                covariance=x[7:43].copy()),
            twist=c['geometry_msgs/msg/TwistWithCovariance'](
                twist=c['geometry_msgs/msg/Twist'](linear=V(*x[43:46]), angular=V(*x[46:49])),
                covariance=x[49:85].copy()))
        assert rec[i].tobytes() == bytes(TS.serialize_cdr(m, m.__msgtype__))
    t2, fids, d2 = decode_stamped_doubles(rec, 85, child_frame_id=True)
    assert fids == (frame_id, child) and np.array_equal(t2, t_ns) and np.array_equal(d2, d)


@pytest.mark.parametrize('little_endian', [True, False])
@pytest.mark.parametrize('frame_id', ['', 'g', 'gp', 'gps', 'gps_', 'gps_l', 'gps_link1'])
def test_navsatfix_encode_equals_rosbags(frame_id, little_endian):
    from limu_damping.io.cdr.imu_bulk import encode_navsatfix
    c = TS.types
    rng = np.random.default_rng(3)
    n = 5
    t_ns = np.sort(rng.integers(0, 10**12, size=n))
    status = np.array([0, -1, 2, 1, 0], np.int8)
    lla = rng.normal(size=(n, 3)) * [30, 60, 100]
    cov = rng.normal(size=(n, 9))
    rec = encode_navsatfix(t_ns, frame_id, status, 1, lla, cov, 2, little_endian=little_endian)
    for i in range(n):
        sec, nsec = divmod(int(t_ns[i]), 10**9)
        m = c['sensor_msgs/msg/NavSatFix'](
            header=c['std_msgs/msg/Header'](
                stamp=c['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec), frame_id=frame_id),
            status=c['sensor_msgs/msg/NavSatStatus'](status=int(status[i]), service=1),
            latitude=lla[i, 0], longitude=lla[i, 1], altitude=lla[i, 2],
            position_covariance=cov[i].copy(), position_covariance_type=2)
        ref = bytes(TS.serialize_cdr(m, m.__msgtype__, little_endian=little_endian))
        assert rec[i].tobytes() == ref


def test_navsatfix_decode_inverts_encode():
    from limu_damping.io.cdr.imu_bulk import decode_navsatfix, encode_navsatfix
    rng = np.random.default_rng(5)
    n = 7
    t_ns, lla, cov = np.arange(n) * 10**8, rng.normal(size=(n, 3)), rng.normal(size=(n, 9))
    st = np.array([0, -1, 0, 1, 2, 0, -1], np.int8)
    for le in (True, False):
        d = decode_navsatfix(encode_navsatfix(t_ns, 'gps', st, 1, lla, cov, 2, little_endian=le))
        assert np.array_equal(d['t_ns'], t_ns) and d['frame_id'] == 'gps'
        assert np.array_equal(d['status'], st) and np.all(d['service'] == 1)
        assert np.array_equal(d['lat_lon_alt_deg'], lla)
        assert np.array_equal(d['position_covariance'], cov)
        assert np.all(d['covariance_type'] == 2)
