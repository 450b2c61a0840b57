"""Reliability (docs/reliability.md): exit codes, atomic outputs, the stamp timeline rule, the GPS
velocity frame, the summary of every rejection, diagnostics under a backlog."""
from __future__ import annotations

import errno
import json

import numpy as np
import pytest

from limu_damping.cli.main import main
from limu_damping.core.input.health import GpsInputCheck, StampGuard
from limu_damping.core.input.path import ImuInputPath
from limu_damping.io.bag import BagReader, BagWriter, OutputRefusedError
from limu_damping.params import exit_codes
from limu_damping.params.exit_codes import WriteFailedError

MS = 1_000_000
S = 1_000_000_000


def _err(capsys):
    return [ln for ln in capsys.readouterr().err.strip().splitlines() if ln]


def _siblings(path):
    return sorted(p.name for p in path.parent.iterdir() if p.name.startswith(f'.{path.name}.'))


# ---------------------------------------------------------------------------------- exit codes

def test_exit_codes_are_distinct_and_in_the_help(capsys):
    codes = list(exit_codes.EXIT_CODES)
    assert len(set(codes)) == len(codes)
    assert {exit_codes.BAD_INPUT, exit_codes.CAMPAIGN_RUNS_FAILED, exit_codes.NO_OUTPUT,
            exit_codes.NOT_ACKNOWLEDGED, exit_codes.WRITE_FAILED} == {2, 3, 4, 5, 6}
    with pytest.raises(SystemExit):
        main(['--help'])
    out = capsys.readouterr().out
    for code, text in exit_codes.EXIT_CODES.items():
        assert f'{code:>3}  {text.split()[0]}' in out
    from pathlib import Path
    doc = (Path(__file__).resolve().parents[1] / 'docs' / 'reliability.md').read_text()
    for code in codes:
        assert f'\n| {code} |' in doc


# ------------------------------------------------------------------------------ atomic outputs

def _write(path, n=10, overwrite=False, fail_after=None):
    with BagWriter(path, overwrite=overwrite) as w:
        for k in range(n):
            if fail_after is not None and k == fail_after:
                raise KeyboardInterrupt
            w.write_clock([k * MS])


def test_bag_appears_only_when_complete(tmp_path):
    path = tmp_path / 'bag'
    with pytest.raises(KeyboardInterrupt):
        _write(path, fail_after=5)
    assert not path.exists() and _siblings(path) == []
    _write(path, n=3)
    with BagReader(path) as r:
        assert r.message_count == 3
    assert _siblings(path) == []
    # an interrupted --overwrite keeps the earlier bag whole
    with pytest.raises(KeyboardInterrupt):
        _write(path, n=10, overwrite=True, fail_after=7)
    with BagReader(path) as r:
        assert r.message_count == 3
    _write(path, n=4, overwrite=True)
    with BagReader(path) as r:
        assert r.message_count == 4
    assert _siblings(path) == []


def test_bag_write_failure_names_the_path_and_leaves_nothing(tmp_path, monkeypatch):
    path = tmp_path / 'full'
    from limu_damping.io.bag import mcap_fast

    def disk_full(self, *a, **k):
        raise OSError(errno.ENOSPC, 'No space left on device')
    monkeypatch.setattr(mcap_fast.BulkWriter, 'write_many', disk_full)
    with pytest.raises(WriteFailedError, match=f'cannot write bag {path}: No space left'):
        _write(path)
    assert not path.exists() and _siblings(path) == []
    assert WriteFailedError.code == exit_codes.WRITE_FAILED


def test_output_checked_before_the_work(tmp_path):
    (tmp_path / 'ro').mkdir()
    (tmp_path / 'ro').chmod(0o555)
    try:
        import os
        if os.access(tmp_path / 'ro', os.W_OK):
            pytest.skip('running as a user who can write anywhere')
        with pytest.raises(OutputRefusedError, match='not writable'):
            BagWriter(tmp_path / 'ro' / 'bag')
    finally:
        (tmp_path / 'ro').chmod(0o755)


@pytest.fixture(scope='module')
def small_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp('rel') / 'sim'
    assert main(['simulate', '--scenario', 'static', '--duration', '3', '--seed', '3', '--out',
                 str(out), '--no-progress']) == 0
    return out


def test_process_refuses_its_input_and_a_bad_out_before_work(small_bag, tmp_path, capsys,
                                                             monkeypatch):
    before = sorted(p.name for p in small_bag.iterdir())
    from limu_damping.offline import process as proc

    def no_work(*a, **k):
        raise AssertionError('the work started')
    monkeypatch.setattr(proc, 'run_primary', no_work)
    capsys.readouterr()
    for out in (small_bag, small_bag / 'inside', small_bag.parent):
        assert main(['process', str(small_bag), '--out', str(out), '--overwrite', '--quiet']) == 2
        err = _err(capsys)
        assert len(err) == 1 and 'input bag' in err[0], err
    assert sorted(p.name for p in small_bag.iterdir()) == before
    taken = tmp_path / 'taken'
    taken.mkdir()
    (taken / 'notes.txt').write_text('x')
    assert main(['process', str(small_bag), '--out', str(taken), '--overwrite', '--quiet']) == 2
    assert 'does not look like a bag' in _err(capsys)[0]
    assert main(['process', str(small_bag), '--out', str(tmp_path / 'no' / 'x'), '--quiet']) == 2
    assert 'does not exist' in _err(capsys)[0]


def test_process_interrupted_leaves_nothing(small_bag, tmp_path, monkeypatch):
    from limu_damping.offline import process as proc
    out = tmp_path / 'out'

    def interrupt(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(proc, 'write_secondary', interrupt)
    monkeypatch.setattr(proc, 'write_primary', interrupt)
    assert main(['process', str(small_bag), '--out', str(out), '--quiet', '--no-variants']) == 130
    assert not out.exists() and _siblings(out) == []


def test_process_summary_names_processor_rejections(tmp_path, capsys):
    """A duplicated stamp and a NaN sample: counted by the primary and named in the line and the
    metadata (``processors``)."""
    from limu_damping.io.cdr import imu_bulk
    from limu_damping.offline.process import PROCESSING_KEY
    n = 3000
    t = (np.arange(1, n + 1) * MS).astype(np.int64)
    t[1000] = t[999]                                   # duplicated stamp
    rate = np.zeros((n, 3))
    rate[2000, 1] = np.nan
    acc = np.tile([0.0, 0.0, 9.81], (n, 1))
    bag = tmp_path / 'in'
    with BagWriter(bag) as w:
        w.write_records('/limu/imu/raw', t, imu_bulk.encode_imu(t, rate, acc), imu_bulk.IMU_MSGTYPE)
    capsys.readouterr()
    out = tmp_path / 'out'
    assert main(['process', str(bag), '--out', str(out), '--quiet', '--no-variants']) == 0
    cap = capsys.readouterr()
    line = cap.err.strip().splitlines()[-1]
    summary = json.loads(cap.out)
    assert summary['processors']['primary'] == {'duplicate': 1, 'nonfinite': 1}
    assert line.endswith('| processors: primary: duplicate 1, nonfinite 1')
    with BagReader(out) as r:
        assert json.loads(r.custom_data[PROCESSING_KEY])['processors'] == summary['processors']


@pytest.mark.parametrize('topic,expected', [('/limu/imu/raw', 'sensor_msgs/msg/Imu'),
                                            ('/gps/fix', 'sensor_msgs/msg/NavSatFix'),
                                            ('/gps/vel', 'geometry_msgs/msg/TwistWithCovarianceStamped')])
def test_wrong_message_type_is_one_line(tmp_path, capsys, topic, expected):
    from limu_damping.io.cdr import imu_bulk
    bag = tmp_path / 'in'
    t = np.arange(1, 101, dtype=np.int64) * MS
    with BagWriter(bag) as w:
        if topic != '/limu/imu/raw':
            w.write_records('/limu/imu/raw', t, imu_bulk.encode_imu(t, np.zeros((100, 3)), np.tile(
                [0.0, 0.0, 9.81], (100, 1))), imu_bulk.IMU_MSGTYPE)
        if topic == '/gps/vel':                           # read beside the fixes only
            w.write_navsatfix([MS, 2 * MS], np.tile(np.radians([55.0, 37.0, 0.0]) + [0, 0, 150.0],
                                                    (2, 1)), np.ones((2, 3)), np.zeros(2, np.int64))
        w.write_vector3([MS, 2 * MS], np.zeros((2, 3)), topic=topic)
    capsys.readouterr()
    assert main(['process', str(bag), '--out', str(tmp_path / 'o'), '--quiet']) == 2
    err = _err(capsys)
    assert len(err) == 1 and (f"topic '{topic}' has type geometry_msgs/msg/Vector3Stamped, "
                              f'not {expected}') in err[0]
    assert not (tmp_path / 'o').exists()


def test_process_refuses_a_misspelled_node_section_in_one_line(small_bag, tmp_path, capsys):
    """A params file section that applies to no node (``primary_procesing:``) would leave every
    value at its default without a word: one line naming it, exit 2, before any work."""
    typo = tmp_path / 'typo.yaml'
    typo.write_text('/**:\n  ros__parameters:\n    use_sim_time: false\n'
                    'primary_procesing:\n  ros__parameters:\n    K_omega: 0.5\n')
    capsys.readouterr()
    assert main(['process', str(small_bag), '--out', str(tmp_path / 'o'), '--quiet',
                 '--params', str(typo)]) == exit_codes.BAD_INPUT == 2
    err = _err(capsys)
    assert len(err) == 1 and err[0].startswith('limu-damping process: error: ')
    assert "section 'primary_procesing' applies to no node" in err[0]
    assert "did you mean 'primary_processing'?" in err[0] and not (tmp_path / 'o').exists()


@pytest.mark.slow
def test_report_failure_leaves_no_folder(small_bag, tmp_path, monkeypatch):
    from limu_damping.offline import report
    out = tmp_path / 'proc'
    assert main(['process', str(small_bag), '--out', str(out), '--quiet', '--no-variants',
                 '--no-secondary']) == 0

    def broken(*a, **k):
        raise RuntimeError('renderer failed')
    monkeypatch.setattr(report, 'build_report', broken)
    rep = tmp_path / 'rep'
    assert main(['report', str(out), '--out', str(rep), '--no-html']) == 1
    assert not rep.exists() and _siblings(rep) == []


@pytest.mark.slow
def test_evaluate_plots_are_not_overwritten_silently(small_bag, tmp_path, capsys):
    out = tmp_path / 'proc'
    assert main(['process', str(small_bag), '--out', str(out), '--quiet', '--no-variants',
                 '--no-secondary']) == 0
    plots = tmp_path / 'plots'
    plots.mkdir()
    (plots / 'earlier.png').write_bytes(b'png')
    capsys.readouterr()
    assert main(['evaluate', str(out), '--json', str(tmp_path / 'm.json'), '--plots',
                 str(plots)]) == 2
    err = _err(capsys)
    assert len(err) == 1 and 'already holds *.png' in err[0]
    assert not (tmp_path / 'm.json').exists()
    assert main(['evaluate', str(out), '--json', str(tmp_path / 'm.json'), '--plots', str(plots),
                 '--overwrite']) == 0
    assert (plots / 'earlier.png').read_bytes() == b'png' and len(list(plots.glob('*.png'))) > 1
    assert _siblings(plots) == []


# ------------------------------------------------------------------------ the stamp timeline

def _guard_both(t, cfg=None):
    """Kept positions by :meth:`StampGuard.filter` and by :meth:`push` per sample (must agree)."""
    g1 = StampGuard(cfg)
    keep = g1.filter(np.asarray(t, np.int64))
    g2 = StampGuard(cfg)
    rel = []
    for i, tt in enumerate(t):
        rel += [j for _, j in g2.push(int(tt), i)]
    g2.flush()
    assert rel == sorted(rel) and rel == np.flatnonzero(keep).tolist()
    assert g1.counts == g2.counts
    return keep, g1.counts['stamp_outlier']


@pytest.mark.parametrize('garbage', [[0, 7 * 10**18], [0, 0], [0, 0, 0, 0, 0, 0, 0],
                                     [10**15, 10**15 + MS, 10**15 + 2 * MS, 10**15 + 3 * MS],
                                     [-5 * S, 10**18, 0, 2 * 10**18]])
def test_consecutive_corrupt_stamps_are_all_dropped(garbage):
    t = list(range(100 * S, 100 * S + 2000 * MS, MS))
    bad = t[:1000] + garbage + t[1000:]
    keep, n_out = _guard_both(bad)
    assert n_out == len(garbage)
    assert np.array_equal(np.asarray(bad)[keep], t)


def test_interleaved_garbage_never_takes_over():
    """Wall-clock stamps between sensor-time ones (a second publisher on the topic)."""
    t = np.arange(1, 3001) * MS + 50 * S
    wall = 1_700_000_000 * S + np.arange(3000) * MS
    mixed = np.empty(6000, np.int64)
    mixed[0::2], mixed[1::2] = t, wall
    keep, n_out = _guard_both(mixed)
    assert n_out == 3000 and np.array_equal(mixed[keep], t)


@pytest.mark.parametrize('jump', [5 * S, -30 * S])
def test_a_real_new_timeline_is_taken_after_confirmation(jump):
    t = np.arange(1, 2001) * MS + 100 * S
    t[1000:] += jump
    keep, n_out = _guard_both(t, {'stamp_confirm_samples': 5})
    assert keep.all() and n_out == 0
    # a new timeline that does not last is dropped
    short = np.concatenate([t[:1000], t[1000:1003], t[:1000] + 1000 * MS])
    short[1003:] = np.arange(1003, 2003) * MS + 100 * S
    keep, n_out = _guard_both(short, {'stamp_confirm_samples': 5})
    assert n_out == 3 and not keep[1000:1003].any() and keep[1003:].all()


def test_input_path_split_invariant_across_held_samples():
    """Held candidates that span array calls: the same released samples and intervals for any
    split (the node's per-message path included)."""
    rng = np.random.default_rng(5)
    t = np.arange(1, 6001) * MS + 10 * S
    t[2000:] += 7 * S                                  # a real gap
    t[4000:4003] = [0, 0, 7 * 10**18]                  # garbage
    w = rng.normal(0, 1e-3, (6000, 3))
    a = np.tile([0.0, 0.0, 9.81], (6000, 1)) + rng.normal(0, 1e-3, (6000, 3))
    cfg = {'nominal_dt_s': 1e-3, 'stamp_confirm_samples': 5}
    ref = ImuInputPath(cfg, MS, 4 * MS).process(t, w, a)
    for cuts in ([2002, 2004, 4001], [1999, 2001, 2003, 2005, 4002], list(range(0, 6000, 997))):
        p = ImuInputPath(cfg, MS, 4 * MS)
        parts = [p.process(t[lo:hi], w[lo:hi], a[lo:hi])
                 for lo, hi in zip([0] + cuts, cuts + [6000])]
        assert np.array_equal(np.concatenate([r.t_ns for r in parts]), ref.t_ns)
        assert np.array_equal(np.concatenate([r.dt_ns for r in parts]), ref.dt_ns)
        assert np.array_equal(np.vstack([r.rate_b for r in parts]), ref.rate_b)
        assert p.counts == {'stamp_outlier': 3, 'stamp_jitter': 0}
    node = ImuInputPath(cfg, MS, 4 * MS)
    out = []
    for k in range(6000):
        out += [r[0] for r in node.push(int(t[k]), w[k].tolist(), a[k].tolist())[1]]
    assert out == ref.t_ns.tolist()


# ------------------------------------------------------------------------------- stamp jitter

@pytest.mark.parametrize('jitter_ns,flagged', [(0, False), (2_000, False), (10_000, True),
                                               (200_000, True)])
def test_stamp_jitter_flagged_the_same_per_message_and_over_arrays(jitter_ns, flagged):
    """Stamps jittered against a 1 kHz period while the rates stay the sensor's: windows of 256
    intervals whose median deviation exceeds 0.5 % of the period are counted (+/-10 us: 0.59 %,
    the smallest jitter that leaves the primary no stationary epoch), the samples go on; the same
    count for a per-message run and any array split (a lost sample's long interval is ignored)."""
    from limu_damping.core.input.jitter import WINDOW_SAMPLES
    rng = np.random.default_rng(7)
    n = 10 * WINDOW_SAMPLES + 17
    t = np.arange(1, n + 1) * MS + rng.integers(-jitter_ns, jitter_ns + 1, n)
    t = np.delete(t, [300, 301, 1500])                    # lost samples: long intervals
    w = rng.normal(0, 1e-3, (t.size, 3))
    a = np.tile([0.0, 0.0, 9.81], (t.size, 1))
    cfg = {'nominal_dt_s': 1e-3}
    ref = ImuInputPath(cfg, MS, 4 * MS)
    rel = ref.process(t, w, a)
    assert len(rel) == t.size                             # flagged, nothing dropped
    n_windows = t.size // WINDOW_SAMPLES
    assert ref.counts['stamp_jitter'] == (n_windows if flagged else 0)
    for cuts in ([1, 255, 256, 700], list(range(0, t.size, 97))):
        p = ImuInputPath(cfg, MS, 4 * MS)
        for lo, hi in zip([0] + cuts, cuts + [t.size]):
            p.process(t[lo:hi], w[lo:hi], a[lo:hi])
        assert p.counts == ref.counts
    node = ImuInputPath(cfg, MS, 4 * MS)
    for k in range(t.size):
        node.push(int(t[k]), w[k].tolist(), a[k].tolist())
    assert node.counts == ref.counts
    if flagged:
        assert f'over {WINDOW_SAMPLES} samples (limit 0.5 %)' in node.jitter.describe()


# -------------------------------------------------------------------------- GPS velocity frame

def test_gps_velocity_in_a_body_frame_is_rejected():
    from limu_damping.offline.process import secondary_values
    from limu_damping.params import input_health
    v = secondary_values()
    g = GpsInputCheck(input_health.to_core(v, 1e-3))
    for frame in ('base_link', 'limu_link'):
        ok, _, kinds = g.check_vel([1.0, 2.0, 0.0], [0.01] * 3, frame)
        assert not ok and kinds == ['gps_vel_wrong_frame']
    for frame in ('map', 'enu', 'gps'):
        assert g.check_vel([1.0, 2.0, 0.0], [0.01] * 3, frame)[0]
    g2 = GpsInputCheck(input_health.to_core(dict(v, gps_vel_frame_id='enu'), 1e-3))
    assert g2.check_vel([1.0, 0, 0], [0.01] * 3, 'enu')[0]
    assert g2.check_vel([1.0, 0, 0], [0.01] * 3, 'map')[2] == ['gps_vel_wrong_frame']


def test_sustained_gps_latency_is_taken_into_the_late_threshold():
    """A stream whose every fix trails the IMU by 0.8 s (more than gps_max_late_s 0.5): the first
    gps_latency_messages - 1 are dropped as late, the rest accepted and counted; one fix late by
    0.8 s in an on-time stream is dropped; a latency beyond gps_max_latency_s (1 s) is not taken."""
    from limu_damping.offline.process import secondary_values
    from limu_damping.params import input_health
    v = secondary_values()
    n_window = int(v['gps_latency_messages'])

    def run(lateness_s):
        g = GpsInputCheck(input_health.to_core(v, 1e-3))
        oks = []
        for k, late in enumerate(lateness_s):
            t = (k + 1) * S
            oks.append(g.check_fix(t, [0.7, 0.2, 100.0], [1.0] * 3, 0, 'gps',
                                   newest_imu_ns=t + int(round(late * S)))[0])
        return np.array(oks), g.counts

    ok, counts = run([0.8] * 20)
    assert not ok[:n_window - 1].any() and ok[n_window - 1:].all()
    assert counts['gps_late'] == n_window - 1 and counts['gps_latency_applied'] == 20 - n_window + 1
    ok, counts = run([0.0] * 10 + [0.8] + [0.0] * 10)
    assert ok.sum() == 20 and counts == {'gps_late': 1}
    ok, counts = run([1.6] * 20)                         # 1.6 > 1.0 + 0.5: never within the cap
    assert not ok.any() and counts['gps_late'] == 20
    g = GpsInputCheck(input_health.to_core(v, 1e-3))     # velocities keep their own latency
    for k in range(n_window):
        g.check_fix((k + 1) * S, [0.7, 0.2, 100.0], [1.0] * 3, 0, 'gps', newest_imu_ns=int((k + 1.8) * S))
    assert not g.check_vel([1.0, 0, 0], [0.01] * 3, 'enu', t_ns=10 * S, newest_imu_ns=int(10.8 * S))[0]


# ------------------------------------------------------------------- diagnostics under backlog

def test_diagnostics_from_the_data_path_when_the_timer_is_starved(monkeypatch):
    pytest.importorskip('rclpy')
    from limu_damping.nodes import common
    now = [100.0]
    monkeypatch.setattr(common.time, 'monotonic', lambda: now[0])
    sent = []
    d = common.DiagnosticsSchedule(1.0, lambda: sent.append(now[0]))
    for _ in range(5000):                 # 1 kHz of queued messages, no timer callback
        now[0] += 1e-3
        d.poll()
    assert 3 <= len(sent) <= 4 and np.all(np.diff(sent) <= 1.5 + 1e-9)
    d.publish()                            # the timer: resets the schedule
    n = len(sent)
    now[0] += 1.0
    d.poll()
    assert len(sent) == n


@pytest.mark.live
@pytest.mark.slow
def test_primary_diagnostics_keep_coming_under_a_backlog(ros_env):
    """8000 Imu messages published at once into the primary node (diagnostics every 0.05 s): while
    it works through them (>= 0.46 s at its 58 us per message) /diagnostics keep coming with
    samples_in between the first and the last count, and the last one reports every sample.
    The observable property only: this backlog does not starve the timer here either (the test
    also passes with the data-path poll disabled); the sustained overload below does."""
    from live_nodes import Probe, diag_values, start, stop
    from sensor_msgs.msg import Imu

    from limu_damping.nodes import common
    n = 8000                                         # within the node's queue (qos_depth 10000)
    t = np.arange(1, n + 1) * MS
    w, f = np.zeros(3), np.array([0.0, 0.0, 9.81])
    msgs = [common.imu_msg(int(t[k]), w, f) for k in range(n)]
    probe = Probe('backlog_probe')
    pub = probe.publisher(Imu, '/limu/imu/raw', common.stream_qos(n))
    diags = probe.subscribe_diagnostics(common.stream_qos(1000))
    proc = start('primary_processing', {'diagnostics_period_s': 0.05}, ros_env)
    try:
        probe.wait_matched({'/limu/imu/raw': 1}, {'primary': proc})
        for m in msgs:
            pub.publish(m)

        def seen():
            d = diag_values(diags, 'primary_processing')
            return d and int(d[-1][2]['samples_in']) >= n
        probe.spin_until(seen, 120, 'every sample', {'primary': proc})
        counts = [int(v['samples_in']) for _, _, v in diag_values(diags, 'primary_processing')]
    finally:
        out = stop(proc)
        probe.close()
    assert counts[-1] == n, (counts, out)
    during = [c for c in counts if 0 < c < n]
    assert len(set(during)) >= 2, (counts, out)


@pytest.mark.live
@pytest.mark.slow
def test_primary_diagnostics_are_not_starved_by_a_sustained_overload(ros_env):
    """A publisher faster than the primary node for the whole run (200 000 serialized Imu,
    ~10 000-13 000/s here against the node's ~5 000-8 000/s at load 7-8 on 2 cores): the node
    falls behind by more than its input queue (qos_depth 10 000; 57 000-94 000 measured) and loses
    the oldest. The executor runs the diagnostics timer behind the queued messages, so without
    the data-path poll (DiagnosticsSchedule.poll) a diagnostic now and then waits for thousands of
    samples: checked by a temporary local mutation (poll() returning at once), 8 runs of 8 failed
    here, with 2-15 advances of samples_in over 2 000 between consecutive diagnostics (largest
    3 516-7 847; over 2 500, the bound asserted, 5 runs of 6 failed). With the poll a diagnostic
    goes out whenever 1.5 periods (0.075 s) pass without one, so the advance is bounded by the
    node's own speed: 9 runs of 9 passed, none over 2 000 (largest 963-1 618). Asserted:
    diagnostics keep arriving during the overload with non-decreasing samples_in, never ahead of
    what was published, and at most one advance between consecutive diagnostics (by the node's
    diagnostics_seq, so a lost one is no gap) over qos_depth / 4 (2 500: a margin over the 1 618
    seen with the poll); skipped, saying so, if the publisher does not outrun the node. No
    wall-clock threshold."""
    import struct

    from diagnostic_msgs.msg import DiagnosticArray
    from live_nodes import Probe, start, stop
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu

    from limu_damping.nodes import common
    from limu_damping.params.primary import PRIMARY_SPECS
    depth = next(s.default for s in PRIMARY_SPECS if s.name == 'qos_depth')
    n = 200_000
    template = serialize_message(common.imu_msg(MS, np.zeros(3), np.array([0.0, 0.0, 9.81])))
    head, tail = template[:4], template[12:]          # CDR header, then stamp sec (int32), nanosec
    probe = Probe('overload_probe')
    pub = probe.publisher(Imu, '/limu/imu/raw', common.stream_qos(depth))
    sent, got = [0], []              # (published so far, diagnostics_seq, samples_in) per diagnostic

    def on_diag(m):
        for st in m.status:
            if st.name.startswith('primary_processing'):
                v = {kv.key: kv.value for kv in st.values}
                got.append((sent[0], int(v['diagnostics_seq']), int(v['samples_in'])))
    probe.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, common.stream_qos(1000))
    proc = start('primary_processing', {'diagnostics_period_s': 0.05}, ros_env)
    try:
        probe.wait_matched({'/limu/imu/raw': 1}, {'primary': proc})
        for k in range(1, n + 1):
            t = k * MS
            pub.publish(head + struct.pack('<iI', t // S, t % S) + tail)
            sent[0] = k
            if k % 500 == 0:
                probe.ex.spin_once(timeout_sec=0)
        probe.spin(1.0)
    finally:
        out = stop(proc)
        probe.close()
    during = [(q, c) for s, q, c in got if s < n]
    lag = max((s - c for s, _, c in got if s < n), default=0)
    if lag <= depth:
        pytest.skip(f'the publisher did not outrun the node (largest lag {lag} <= qos_depth '
                    f'{depth}): no overload to starve the timer')
    assert all(c <= s for s, _, c in got), got
    seq, counts = np.array(during).T
    assert len(set(counts)) >= 20 and np.all(np.diff(counts) >= 0), (during, out)
    # between consecutive diagnostics as the node numbered them (one lost in transit is no gap)
    advance = np.diff(counts)[np.diff(seq) == 1]
    assert (advance > depth // 4).sum() <= 1, (sorted(advance)[-5:], during, out)


# ------------------------------------------------------------------------------- the IMU rate

def _static_bag(path, rate_hz, n, jitter_ns=0, seed=0):
    from limu_damping.io.cdr import imu_bulk
    rng = np.random.default_rng(seed)
    dt = int(round(1e9 / rate_hz))
    t = (np.arange(1, n + 1) * dt + rng.integers(-jitter_ns, jitter_ns + 1, n)).astype(np.int64)
    rate = rng.normal(0, 1e-5, (n, 3))
    acc = np.tile([0.0, 0.0, 9.81], (n, 1)) + rng.normal(0, 1e-3, (n, 3))
    with BagWriter(path) as w:
        w.write_records('/limu/imu/raw', t, imu_bulk.encode_imu(t, rate, acc), imu_bulk.IMU_MSGTYPE)
    return t


@pytest.mark.slow
def test_rate_from_the_stamps_by_default_and_a_wrong_rate_refused(tmp_path, capsys):
    bag = tmp_path / 'imu100'
    _static_bag(bag, 100.0, 3000, jitter_ns=200_000)
    capsys.readouterr()
    assert main(['process', str(bag), '--out', str(tmp_path / 'a'), '--quiet', '--no-variants']) == 0
    summary = json.loads(capsys.readouterr().out)
    import re
    assert re.match(r'imu_rate_hz 100\.\d+ Hz \(auto: median interval 9\.9\d+ ms\)$',
                    summary['imu_rate'])
    assert 'gaps' not in summary['processors']['primary']          # 10 ms is the rate, not a gap
    with BagReader(tmp_path / 'a') as r:
        from limu_damping.offline.process import PROCESSING_KEY
        assert json.loads(r.custom_data[PROCESSING_KEY])['primary']['imu_rate_hz'] == \
            pytest.approx(100.0, rel=0.01)
    assert main(['process', str(bag), '--out', str(tmp_path / 'b'), '--quiet', '--set',
                 'imu_rate_hz=1000']) == 2
    err = _err(capsys)
    assert len(err) == 1 and "parameter 'imu_rate_hz' = 1000 Hz disagrees with the stamps" in err[0]
    assert 'set it to 0 (auto) or 100.' in err[0] and not (tmp_path / 'b').exists()
    # within 10 %: the configured rate is used
    assert main(['process', str(bag), '--out', str(tmp_path / 'c'), '--quiet', '--no-variants',
                 '--set', 'imu_rate_hz=95']) == 0
    assert json.loads(capsys.readouterr().out)['imu_rate'].startswith('imu_rate_hz 95 Hz (configured')


def test_rate_probe_node_rule_equals_the_array_rule():
    from limu_damping.core.common.imu_rate import PROBE_INTERVALS, RateProbe, probe_stamps
    rng = np.random.default_rng(1)
    for t in (np.arange(1, 500) * MS, np.arange(1, 500) * 10 * MS,
              np.r_[[5 * MS] * 10, np.arange(1, 300) * MS],              # duplicates first
              np.sort(rng.integers(0, 10**9, 400))):
        p = RateProbe()
        k = next(i for i, tt in enumerate(t) if p.add(int(tt)))
        assert np.array_equal(probe_stamps(t), t[:k + 1])
    assert probe_stamps(np.arange(1, 500) * MS).size == PROBE_INTERVALS + 1


@pytest.mark.live
@pytest.mark.slow
def test_primary_node_measures_the_rate_and_refuses_a_wrong_one(ros_env):
    """100 Hz input: with the default (auto) the node takes 100 Hz from the stamps (no gaps); with
    ``imu_rate_hz:=1000`` it ends with exit code 2 and one line naming the parameter."""
    from live_nodes import Probe, diag_values, start, stop
    from sensor_msgs.msg import Imu

    from limu_damping.nodes import common
    n = 300
    t = np.arange(1, n + 1) * 10 * MS
    w, f = np.zeros(3), np.array([0.0, 0.0, 9.81])
    for params, want in (({}, 0), ({'imu_rate_hz': 1000.0}, 2)):
        probe = Probe('rate_probe')
        pub = probe.publisher(Imu, '/limu/imu/raw', common.stream_qos(1000))
        diags = probe.subscribe_diagnostics(common.stream_qos(100))
        proc = start('primary_processing', params, ros_env)
        try:
            probe.wait_matched({'/limu/imu/raw': 1}, {'primary': proc})
            for k in range(n):
                pub.publish(common.imu_msg(int(t[k]), w, f))
            if want:
                probe.spin_until(lambda p=proc: p.poll() is not None, 90, 'the node to exit')
                out = stop(proc)
                assert proc.returncode == 2, out
                err = [ln for ln in out.splitlines() if ln.startswith('primary_processing: error:')]
                assert len(err) == 1 and "parameter 'imu_rate_hz' = 1000 Hz disagrees" in err[0]
            else:
                def seen(diags=diags):
                    d = diag_values(diags, 'primary_processing')
                    return d and int(d[-1][2]['samples_in']) >= n
                probe.spin_until(seen, 90, 'every sample', {'primary': proc})
                vals = diag_values(diags, 'primary_processing')[-1][2]
                assert vals['imu_rate'].startswith('imu_rate_hz 100 Hz (auto') and vals['gaps'] == '0'
                stop(proc)
        finally:
            if proc.poll() is None:
                stop(proc)
            probe.close()
