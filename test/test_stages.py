"""core/stages.py: the fault names a processor call produces, the same for one sample or a block."""
from types import SimpleNamespace

import numpy as np

from limu_damping.core.primary.processor import PrimaryProcessor
from limu_damping.core.stages import GPS_KINDS, GpsEvents, GpsInput, PrimaryEvents, SecondaryImuEvents
from limu_damping.params.primary import primary_config

DT_NS = 1_000_000


def _stream(n=3000):
    """A resting IMU at 1 kHz with one NaN sample, a duplicate stamp, a 100 ms gap and a jump back."""
    t = np.arange(1, n + 1, dtype=np.int64) * DT_NS
    t[2000:] += 100 * DT_NS                    # gap before sample 2000
    t[1500] = t[1499]                          # duplicate
    t = np.r_[t, t[-1] - 2_000_000_000 + np.arange(1, 11) * DT_NS]   # 2 s back: reset
    dth = np.tile([1e-8, -2e-8, 7e-8], (t.size, 1))
    dv = np.tile([0.0, 0.0, 9.81e-3], (t.size, 1))
    dth[1000] = np.nan
    return t, dth, dv


def _names(blocks):
    proc, ev, names = PrimaryProcessor(primary_config()), PrimaryEvents(), []
    t, dth, dv = _stream()
    for sl in blocks(t.size):
        ev.before(proc)
        proc.process(t[sl], dth[sl], dv[sl])
        names += ev.after(proc)
    return names


def test_primary_events_name_each_fault_once_per_call():
    one = _names(lambda n: [slice(i, i + 1) for i in range(n)])
    assert sorted(one) == ['duplicate', 'gap', 'nonfinite', 'time_jump']
    assert one.index('nonfinite') < one.index('duplicate') < one.index('gap') < one.index('time_jump')
    block = _names(lambda n: [slice(0, n)])
    assert sorted(block) == sorted(one)


def test_new_spikes_counts_only_increases():
    ev = PrimaryEvents()
    proc = SimpleNamespace(n_spikes_since_reset=3)
    assert ev.new_spikes(proc) == 3
    assert ev.new_spikes(proc) == 0
    proc.n_spikes_since_reset = 0                 # a reset restarts the processor's count
    assert ev.new_spikes(proc) == 0
    proc.n_spikes_since_reset = 2
    assert ev.new_spikes(proc) == 2


def test_secondary_imu_events():
    counts = {'imu_nonfinite': 0, 'imu_dropped_bad_dt': 0, 'imu_gaps': 0, 'resets': 0, 'divergences': 0}
    proc, ev = SimpleNamespace(counts=counts), SecondaryImuEvents()
    ev.before(proc)
    counts['imu_gaps'] += 1
    counts['resets'] += 2
    assert ev.after(proc) == ['imu_gaps', 'resets']
    ev.before(proc)
    assert ev.after(proc) == []


def test_gps_events_read_once_per_epoch():
    kf = SimpleNamespace(counts={'pos_rejected': 0, 'pos_outliers': 0, 'reacquisitions': 0})
    counts = {'epochs': 0, 'gps_late': 0, 'gps_stale_dropped': 0}
    proc, ev = SimpleNamespace(counts=counts, kf=None), GpsEvents()
    assert ev.poll(proc) == []                   # first epoch read: nothing yet
    proc.kf = kf
    counts['gps_late'] = 2
    kf.counts.update(pos_rejected=1, pos_outliers=2, reacquisitions=1)
    assert ev.poll(proc) == []                   # no epoch closed since the last read
    counts['epochs'] = 1
    assert ev.poll(proc) == [('gps_late', 2, 2), ('gps_outlier', 3, 3), ('gps_reacquired', 1, 1)]
    counts['epochs'] = 2
    counts['gps_stale_dropped'] = 1
    assert ev.poll(proc) == [('gps_stale_dropped', 1, 1)]
    assert [k for k, _, _ in ev.poll(SimpleNamespace(counts={**counts, 'epochs': 3}, kf=kf))] == []
    assert set(GPS_KINDS) == {'gps_late', 'gps_stale_dropped', 'gps_outlier', 'gps_reacquired'}


class _Recorder:
    def __init__(self):
        self.fixes, self.vels = [], []

    def add_gps_fix(self, t_ns, lla, sigma, status):
        self.fixes.append((t_ns, lla.copy(), sigma.copy(), status))

    def add_gps_vel(self, t_ns, vel_n, sigma):
        self.vels.append((t_ns, vel_n.copy(), sigma.copy()))


def test_gps_input_passes_accepted_messages_with_their_sigmas():
    from limu_damping.core.input.health import FALLBACK_SIGMA_ENU_M, FALLBACK_SIGMA_VEL_MPS, GpsInputCheck
    stage, proc = GpsInput(GpsInputCheck({})), _Recorder()
    lla = [0.97, 0.66, 150.0]
    assert stage.fix(proc, 1_000, lla, [4.0, 4.0, 9.0], 0) == (True, [])
    ok, kinds = stage.fix(proc, 2_000, lla, [np.nan, 4.0, -1.0], 0)
    assert ok and kinds == ['gps_bad_covariance']
    assert stage.fix(proc, 3_000, lla, [4.0, 4.0, 9.0], -1) == (False, ['gps_no_fix'])
    assert stage.fix(proc, 4_000, [np.nan, 0.66, 150.0], [4.0, 4.0, 9.0], 0) == (False, ['gps_nonfinite'])
    assert [f[0] for f in proc.fixes] == [1_000, 2_000]
    np.testing.assert_array_equal(proc.fixes[0][2], [[2.0, 2.0, 3.0]])
    np.testing.assert_array_equal(proc.fixes[1][2], [[FALLBACK_SIGMA_ENU_M[0], 2.0, FALLBACK_SIGMA_ENU_M[2]]])
    np.testing.assert_array_equal(proc.fixes[0][1], [lla])
    assert stage.vel(proc, 1_000, [1.0, 2.0, 0.0], [0.01, 0.01, 0.04]) == (True, [])
    assert stage.vel(proc, 2_000, [np.nan, 2.0, 0.0], [0.01, 0.01, 0.04])[0] is False
    assert stage.vel(proc, 3_000, [1.0, 2.0, 0.0], [0.01, 0.01, 0.04], frame_id='x' * 300)[1] == \
        ['oversized_message']
    assert len(proc.vels) == 1
    np.testing.assert_allclose(proc.vels[0][2], [[0.1, 0.1, 0.2]])
    assert FALLBACK_SIGMA_VEL_MPS > 0
