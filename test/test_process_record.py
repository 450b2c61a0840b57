"""What ``limu-damping process`` writes for a user to trust the result: the outputs only, with a
reference to the input bag (``--copy-inputs`` embeds the input topics); ``evaluate`` following the
reference, also after both bags moved together; one line (exit 2) when the referenced bag is gone
or has changed; and in the metadata the first alignment, every re-alignment and the levels' noise
estimates.

One vehicle drive (seed 1, 70 s at rest, so the first alignment is the stationary one at 60 s; 260 s,
no GPS outage) with the IMU lost for 60 s while driving (130-190 s): the secondary drops its
navigation and re-aligns in motion after the gap (measured: by the velocity fit at 223 s), as
test_motion_alignment checks on the core objects. Process with --no-variants: ~3 s CPU per run.
"""
from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pytest

from limu_damping.cli.main import main
from limu_damping.io.bag import BagReader, BagWriter
from limu_damping.offline.process import PROCESSING_KEY

pytestmark = [pytest.mark.slow]

NS = 1_000_000_000
SIM = {'scenario': 'vehicle', 'duration_s': 260.0, 'seed': 1, 'vehicle_initial_stationary_s': 70.0,
       'gps_outlier_probability': 0.0, 'gps_outage_windows_s': [0.0, 0.0]}
GAP_S = (130.0, 190.0)
#: the navigation metrics compared between the output alone and the output with embedded inputs
NAV_METRICS = ('secondary.horizontal_rms_m', 'secondary.velocity_rms_mps', 'secondary.heading_rms_deg',
               'secondary.outputs')


def _bag_bytes(path) -> int:
    return sum(f.stat().st_size for f in path.iterdir() if f.is_file())


def _copy(src, dst, imu_gap_s=None, stop_s=None) -> None:
    """``src`` copied to ``dst``, without the IMU messages inside ``imu_gap_s`` and without any
    message after ``stop_s``."""
    with BagReader(src) as r, BagWriter(dst) as w:
        for key, value in r.custom_data.items():
            w.set_custom_data(key, value)
        for topic, info in r.topics.items():
            t_ns, rec = r.read_records(topic)
            keep = np.ones(len(t_ns), bool)
            if topic == '/limu/imu/raw' and imu_gap_s is not None:
                keep = (t_ns <= imu_gap_s[0] * NS) | (t_ns > imu_gap_s[1] * NS)
            if stop_s is not None:
                keep &= t_ns <= stop_s * NS
            if isinstance(rec, np.ndarray):
                w.write_records(topic, t_ns[keep], rec[keep], info.msgtype)
            else:
                for t, data in zip(t_ns[keep], [d for d, k in zip(rec, keep) if k]):
                    w.write_raw(topic, int(t), data, info.msgtype)


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    """A folder with the gapped input bag ``in``, its output ``out`` and the output with the inputs
    embedded ``out_copied``, and process's printout of ``out``."""
    from limu_damping.offline.simulate import write_bag
    from limu_damping.params.simulator import SIMULATOR_SPECS
    from limu_damping.params.spec import resolve
    root = tmp_path_factory.mktemp('record')
    write_bag(resolve(SIMULATOR_SPECS, SIM), root / 'sim', progress=False)
    (root / 'data').mkdir()
    _copy(root / 'sim', root / 'data' / 'in', imu_gap_s=GAP_S)
    printed = {}
    for name, extra in (('out', []), ('out_copied', ['--copy-inputs'])):
        with contextlib.redirect_stderr(io.StringIO()) as err, contextlib.redirect_stdout(io.StringIO()):
            assert main(['process', str(root / 'data' / 'in'), '--out', str(root / 'data' / name),
                         '--no-variants', '--quiet', *extra]) == 0
        printed[name] = err.getvalue()
    return root, printed['out']


def _doc(bag) -> dict:
    with BagReader(bag) as r:
        return json.loads(r.custom_data[PROCESSING_KEY])


def _evaluate(bag, js) -> dict:
    assert main(['evaluate', str(bag), '--json', str(js), '--overwrite']) == 0
    return json.loads(js.read_text())


def test_outputs_only_with_a_reference_and_copy_inputs_embeds_them(runs):
    data = runs[0] / 'data'
    with BagReader(data / 'in') as i, BagReader(data / 'out') as o, \
            BagReader(data / 'out_copied') as c:
        assert {'/limu/imu/raw', '/gps/fix', '/gps/vel', '/limu/truth/odometry'} <= set(i.topics)
        assert not set(o.topics) & set(i.topics), sorted(o.topics)
        assert set(c.topics) == set(i.topics) | set(o.topics)
        for topic in i.topics:                       # the inputs embedded unchanged
            a, b = i.read_records(topic), c.read_records(topic)
            np.testing.assert_array_equal(a[0], b[0], err_msg=topic)
            if isinstance(a[1], np.ndarray):
                np.testing.assert_array_equal(a[1], b[1], err_msg=topic)
            else:
                assert [bytes(x) for x in a[1]] == [bytes(x) for x in b[1]], topic
        for topic in o.topics:                       # and the same outputs
            a, b = o.read_records(topic), c.read_records(topic)
            np.testing.assert_array_equal(a[0], b[0], err_msg=topic)
        n_in, start_ns = i.message_count, i.start_ns
    ref = _doc(data / 'out')['inputs']
    assert ref['copied'] is False and ref['relative_path'] == '../in'
    assert (ref['message_count'], ref['start_ns']) == (n_in, start_ns)
    assert _doc(data / 'out_copied')['inputs']['copied'] is True
    # outputs only: smaller than the input (the corrected IMU is as large as the raw one); the
    # embedded copy holds both
    assert _bag_bytes(data / 'out') < _bag_bytes(data / 'in')
    assert _bag_bytes(data / 'out_copied') > _bag_bytes(data / 'in') + 0.9 * _bag_bytes(data / 'out')


def test_evaluate_follows_the_reference_and_says_when_it_is_gone(runs, tmp_path, capsys):
    root = runs[0]
    base = _evaluate(root / 'data' / 'out_copied', tmp_path / 'c.json')
    assert base['reference']['source'] == 'simulator truth (/limu/truth/odometry)'
    m = _evaluate(root / 'data' / 'out', tmp_path / 'o.json')
    for key in NAV_METRICS:                          # the truth found in the referenced bag
        assert m[key] == base[key], key
    # both bags moved together: found by the relative path
    moved = root / 'moved'
    (root / 'data').rename(moved)
    try:
        assert _evaluate(moved / 'out', tmp_path / 'o.json')['secondary.horizontal_rms_m'] == \
            base['secondary.horizontal_rms_m']
        # the input gone: one line, exit 2, naming the way out; the embedded copy still evaluates
        (moved / 'in').rename(moved / 'elsewhere')
        capsys.readouterr()
        assert main(['evaluate', str(moved / 'out'), '--json', str(tmp_path / 'x.json')]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and 'which is missing' in err[0] and '--copy-inputs' in err[0], err
        assert _evaluate(moved / 'out_copied', tmp_path / 'c.json')[NAV_METRICS[0]] == \
            base[NAV_METRICS[0]]
        # another bag in its place (the first 100 s): refused, not evaluated against other data
        _copy(moved / 'elsewhere', moved / 'in', stop_s=100.0)
        assert main(['evaluate', str(moved / 'out'), '--json', str(tmp_path / 'x.json')]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and 'has changed since it was processed' in err[0], err
    finally:
        moved.rename(root / 'data')


def test_alignments_and_noise_estimates_are_recorded(runs):
    root, printed = runs
    doc = _doc(root / 'data' / 'out')
    a = doc['alignment']
    assert a['state'] == 'aligned'
    first = a['first']
    assert first['method'] == 'stationary' and first['stationary'] is True
    assert first['t_s'] == pytest.approx(60.0, abs=0.01)
    # the attitude and its sigmas, in degrees, and where
    for key in ('roll_deg', 'pitch_deg', 'heading_deg', 'sigma_tilt_deg', 'sigma_heading_deg',
                'lat_deg', 'lon_deg', 'alt_m'):
        assert math.isfinite(first[key]), key
    assert 0.0 < first['sigma_tilt_deg'] < first['sigma_heading_deg']
    # the re-alignment after the gap: in motion, by the velocity fit with its residual, keeping the
    # sensor-error estimates
    (re,) = a['realignments']
    assert re['method'] == 'velocity_integration' and re['stationary'] is False
    assert GAP_S[1] < re['t_s'] < GAP_S[1] + 61.0, re['t_s']
    assert re['kept_sensor_errors'] is True and re['restarts']['gap'] == 1
    assert 0.0 < re['residual_rms_mps'] < 0.5 and re['sigma_heading_deg'] < 1.0
    assert doc['processors']['secondary']['realigns'] == 1
    assert 'alignment: stationary at 60.0 s' in printed and '; 1 re-alignment(s)' in printed
    # the noise estimates: the secondary's GPS noise (covariance matching) and the primary's
    # smoothing residual, with the navigation origin in degrees
    g = doc['secondary_estimates']['gps_noise']
    assert g['updates_used'] > 100
    assert all(0.1 < s < 10.0 for s in g['sigma_white_enu_m']), g
    assert all(math.isfinite(x) and x >= 0.0 for x in doc['primary_estimates']['residual_rms_rad'])
    assert all(math.isfinite(s) for s in doc['primary_estimates']['drift_sigma_rad_s'])
    assert doc['nav_origin']['lat_deg'] == pytest.approx(55.75, abs=0.01)
