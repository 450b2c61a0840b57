"""Property-based fuzzing of ``limu-damping process`` (hypothesis): Imu and NavSatFix field values
and IMU stamp sequences drawn at random over a short clean bag.

For every drawn bag: no exception other than a one-line coded error (bad input, exit code 2); no
non-finite value in any output; every IMU message that is not in the corrected output is counted
by name (input checks or processors). Fixed seed (``derandomize``), few examples, no deadline:
the examples are the same on every run and CI stays fast.
"""
from __future__ import annotations

import numpy as np
import pytest

hypothesis = pytest.importorskip('hypothesis')
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from limu_damping.io.bag import BagReader, BagWriter  # noqa: E402
from limu_damping.io.cdr import imu_bulk  # noqa: E402
from limu_damping.params.exit_codes import CodedError  # noqa: E402

pytestmark = [pytest.mark.slow]

N_IMU = 1500                      # 1.5 s at 1 kHz
DT_NS = 1_000_000
T0_NS = 5_000_000_000
N_FIX = 4
#: the largest stamp a header holds (int32 seconds)
MAX_STAMP_NS = (2 ** 31 - 1) * 1_000_000_000

any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
odd_float = st.one_of(any_float, st.sampled_from([0.0, -0.0, 1e-308, 5e-324, 1e308, -1e308,
                                                  float('nan'), float('inf'), -float('inf')]))
stamp = st.one_of(st.integers(0, MAX_STAMP_NS), st.sampled_from([0, 1, T0_NS, MAX_STAMP_NS]))
# one change of the clean bag: (message index, what, value)
imu_change = st.one_of(
    st.tuples(st.integers(0, N_IMU - 1), st.sampled_from(['gyro', 'accel', 'gyro_cov', 'accel_cov']),
              st.integers(0, 2), odd_float),
    st.tuples(st.integers(0, N_IMU - 1), st.just('stamp'), st.just(0), stamp),
    st.tuples(st.integers(0, N_IMU - 1), st.just('stamp_shift'), st.just(0),
              st.integers(-10 ** 10, 10 ** 10)),
    st.tuples(st.integers(0, N_IMU - 1), st.just('stamp_dup'), st.just(0), st.just(0)),
)
fix_change = st.tuples(st.integers(0, N_FIX - 1),
                       st.sampled_from(['lat', 'lon', 'alt', 'sigma', 'status', 'stamp']),
                       odd_float)


def _bag(path, imu_changes, fix_changes):
    rng = np.random.default_rng(1)
    t = T0_NS + np.arange(N_IMU, dtype=np.int64) * DT_NS
    w = np.array([1e-5, 2e-5, 5e-5]) + rng.standard_normal((N_IMU, 3)) * 1e-4
    f = np.array([0.0, 0.0, 9.81]) + rng.standard_normal((N_IMU, 3)) * 1e-3
    cov = {'gyro_cov': np.full((N_IMU, 9), 0.0), 'accel_cov': np.full((N_IMU, 9), 0.0)}
    for k, what, axis, value in imu_changes:
        if what == 'gyro':
            w[k, axis] = value
        elif what == 'accel':
            f[k, axis] = value
        elif what in cov:
            cov[what][k, 4 * axis] = value
        elif what == 'stamp':
            t[k] = value
        elif what == 'stamp_shift':
            t[k:] = np.clip(t[k:] + value, 0, MAX_STAMP_NS)
        elif what == 'stamp_dup' and k > 0:
            t[k] = t[k - 1]
    tg = T0_NS + np.arange(N_FIX, dtype=np.int64) * 400_000_000
    lla = np.tile([55.75, 37.62, 150.0], (N_FIX, 1))
    sigma, status = np.full((N_FIX, 3), 2.5), np.zeros(N_FIX, np.int8)
    for k, what, value in fix_changes:
        if what in ('lat', 'lon', 'alt'):
            lla[k, ('lat', 'lon', 'alt').index(what)] = value
        elif what == 'sigma':
            sigma[k] = value
        elif what == 'status':
            status[k] = int(np.clip(np.nan_to_num(value), -128, 127))
        elif what == 'stamp' and np.isfinite(value):
            tg[k] = int(np.clip(value, 0, MAX_STAMP_NS))
    # arrival (log time) in file order, whatever the header stamps say
    log = T0_NS + np.arange(N_IMU, dtype=np.int64) * DT_NS
    rec = imu_bulk.encode_imu(t, w, f, angular_velocity_covariance=cov['gyro_cov'],
                              linear_acceleration_covariance=cov['accel_cov'])
    with np.errstate(all='ignore'), BagWriter(path) as bw:
        bw.write_records('/limu/imu/raw', log, rec, imu_bulk.IMU_MSGTYPE)
        bw.write_navsatfix_deg(tg, lla, sigma, status)
        bw.write_twist_cov(tg, np.zeros((N_FIX, 3)), np.full((N_FIX, 3), 0.1))
    return t


def _finite_outputs(path) -> None:
    with BagReader(path) as r:
        for topic, info in r.topics.items():
            if info.msgtype == imu_bulk.IMU_MSGTYPE:
                imu = r.read_imu(topic)
                assert np.isfinite(imu.angular_velocity).all(), topic
                assert np.isfinite(imu.linear_acceleration).all(), topic
            elif info.msgtype == 'sensor_msgs/msg/NavSatFix':
                fix = r.read_navsatfix(topic)
                assert np.isfinite(fix['lla']).all(), topic
            elif info.msgtype == 'nav_msgs/msg/Odometry':
                od = r.read_odometry(topic)
                for key in ('pos_n', 'quat_nb', 'vel_b'):
                    assert np.isfinite(od[key]).all(), (topic, key)


@settings(max_examples=25, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(imu_changes=st.lists(imu_change, max_size=12), fix_changes=st.lists(fix_change, max_size=6))
def test_process_survives_any_field_values_and_stamps(tmp_path_factory, imu_changes, fix_changes):
    from limu_damping.offline.process import process_bag
    root = tmp_path_factory.mktemp('fuzz')
    bag, out = root / 'in', root / 'out'
    _bag(bag, imu_changes, fix_changes)
    try:
        summary = process_bag(bag, out, variants=False, progress=False)
    except CodedError as exc:                    # a one-line error with its exit code
        msg = str(exc)
        assert msg and '\n' not in msg, msg
        return
    _finite_outputs(out)
    lost = summary['samples'] - summary['accepted']
    counted = (sum(summary['input_checks'].get('primary', {}).values())
               + sum(summary['processors'].get('primary', {}).values()))
    assert lost <= counted, (lost, summary['input_checks'], summary['processors'])
