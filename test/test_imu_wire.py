"""io/cdr/imu_wire.py: the raw (CDR bytes) Imu path of the 1 kHz nodes equals rclpy's own messages."""
import math

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402

from limu_damping.io.cdr import imu_wire  # noqa: E402
from limu_damping.nodes import common  # noqa: E402


def _random_imu(rng, frame_id):
    m = common.imu_msg(int(rng.integers(0, 2**31 - 1)) * 1_000_000_000 + int(rng.integers(0, 10**9)),
                       rng.normal(size=3), rng.normal(size=3), frame_id=frame_id,
                       angular_velocity_covariance=rng.normal(size=9),
                       linear_acceleration_covariance=rng.normal(size=9))
    m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w = rng.normal(size=4).tolist()
    m.orientation_covariance = rng.normal(size=9).tolist()
    return m


@pytest.mark.parametrize('frame_len', range(0, 13))
def test_parse_and_patch_equal_rclpy(frame_len):
    rng = np.random.default_rng(frame_len)
    frame_id = ''.join('abcdefghijklm'[:frame_len])
    msg = _random_imu(rng, frame_id)
    data = serialize_message(msg)
    view = imu_wire.parse(data)
    assert view is not None
    assert view.t_ns == common.ns_from_time(msg.header.stamp)
    assert view.frame_id_raw.decode() == frame_id
    w, a = msg.angular_velocity, msg.linear_acceleration
    assert view.gyro == (w.x, w.y, w.z)
    assert view.accel == (a.x, a.y, a.z)

    rate, var = rng.normal(size=3).tolist(), rng.random(3).tolist()
    patched = view.with_gyro(rate, var)
    assert len(patched) == len(data)
    got = deserialize_message(patched, Imu)
    # what the typed path builds: the input with the new gyro and diagonal covariance
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = rate
    cov = np.zeros(9)
    cov[[0, 4, 8]] = var
    msg.angular_velocity_covariance = cov
    assert got == msg
    # padding between frame_id and the doubles is zero (serializers may leave garbage)
    assert patched[view.pad:view.offset] == bytes(view.offset - view.pad)


@pytest.mark.parametrize('frame_len', [0, 3, 9])
def test_checked_fields_are_the_typed_fields(frame_len):
    rng = np.random.default_rng(100 + frame_len)
    msg = _random_imu(rng, 'f' * frame_len)
    view = imu_wire.parse(serialize_message(msg))
    o = msg.orientation
    ori, ori_cov, gyro_cov, acc_cov = view.checked_fields()
    assert ori == (o.x, o.y, o.z, o.w)
    assert ori_cov == tuple(msg.orientation_covariance)
    assert gyro_cov == tuple(msg.angular_velocity_covariance)
    assert acc_cov == tuple(msg.linear_acceleration_covariance)
    # the key covers exactly those fields: new rates leave it, a covariance changes it
    msg.angular_velocity.x, msg.linear_acceleration.z = 1.0, 2.0
    same = imu_wire.parse(serialize_message(msg))
    assert same.checked_fields_key() == view.checked_fields_key()
    msg.linear_acceleration_covariance[4] += 1.0
    assert imu_wire.parse(serialize_message(msg)).checked_fields_key() != view.checked_fields_key()


def test_fields_plainly_valid():
    good = common.imu_msg(5, [1, 2, 3], [4, 5, 6], frame_id='limu_link')
    assert imu_wire.parse(serialize_message(good)).fields_plainly_valid()
    for field, index, value in (('angular_velocity_covariance', 4, -1.0),
                                ('linear_acceleration_covariance', 3, math.nan),
                                ('orientation_covariance', 0, -0.5)):
        bad = common.imu_msg(5, [1, 2, 3], [4, 5, 6], frame_id='limu_link')
        cov = list(getattr(bad, field))
        cov[index] = value
        setattr(bad, field, cov)
        assert not imu_wire.parse(serialize_message(bad)).fields_plainly_valid(), field


def test_oversized_is_the_record_size_against_the_limit():
    msg = common.imu_msg(5, [1, 2, 3], [4, 5, 6], frame_id='x' * 100)
    assert imu_wire.imu_record_size('x' * 100) == len(serialize_message(msg))
    assert not imu_wire.oversized('limu_link')
    assert imu_wire.oversized('x' * imu_wire.MAX_IMU_BYTES)
    big = serialize_message(common.imu_msg(5, [1, 2, 3], [4, 5, 6], frame_id='x' * 5000))
    assert imu_wire.decode(big)[2] == 'oversized_message'


def test_parse_refuses_other_layouts():
    data = serialize_message(common.imu_msg(5, [1, 2, 3], [4, 5, 6]))
    assert imu_wire.parse(data[:-8]) is None              # truncated
    assert imu_wire.parse(data + bytes(8)) is None        # too long
    assert imu_wire.parse(b'\x00\x00' + data[2:]) is None  # big-endian encapsulation
    assert imu_wire.parse(b'') is None


@pytest.mark.live
def test_primary_node_raw_path_equals_typed_path():
    """Same published messages from the raw subscription callback as from the typed one, over clean
    samples and bad ones (NaN, duplicate stamp, out of range)."""
    from limu_damping.nodes.primary_processing import PrimaryProcessing

    rclpy.init()
    try:
        a = PrimaryProcessing()
        b = PrimaryProcessing()
        out_a, out_b = [], []
        a.pub_imu.publish = out_a.append
        b.pub_imu.publish = out_b.append
        rng = np.random.default_rng(3)
        t0 = 1_000 * 1_000_000_000
        n = 1500
        rates = rng.normal(scale=1e-3, size=(n, 3))
        rates[700, 1] = math.nan
        rates[900, 0] = 1e6
        stamps = t0 + np.arange(n, dtype=np.int64) * 1_000_000
        stamps[1000] = stamps[999]                       # duplicate
        for k in range(n):
            m = common.imu_msg(int(stamps[k]), rates[k], [0.0, 0.0, 9.8], frame_id='imu_x')
            a._on_imu(m)
            b._on_imu_raw(serialize_message(m))
        assert a.n_out == b.n_out == len(out_a) == len(out_b)
        assert n - 3 <= len(out_a) < n                   # the three bad samples are not published
        assert [deserialize_message(x, Imu) for x in out_b] == out_a
        assert a.frame_id == b.frame_id == 'imu_x'
        assert a.proc.counts == b.proc.counts
        a.destroy_node()
        b.destroy_node()
    finally:
        rclpy.try_shutdown()
