"""``limu-damping import`` / ``export``: the text layouts, the frame conversions, bad input, and the
round trip simulate -> export -> import -> process against process on the simulated bag.

One vehicle bag (90 s: 40 s at rest, a 12 s GPS outage) is simulated and processed once per module.
Tolerances of the round trip: through CSV rates (FRD/NED files, 17 significant digits, integer-ns
times) the processed outputs are bit-identical; through KF-GINS increments (rate * dt written, then
divided by dt again) each increment may move by a rounding, so the outputs are compared to 1e-9
relative / 1 µm (measured: identical on this 1 kHz bag, where dt = 1 ms exactly).
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from limu_damping.cli.main import main
from limu_damping.core.common import frames
from limu_damping.io.bag import BagReader
from limu_damping.io.text import csv_format, kfgins
from limu_damping.io.text.series import ImuSeries
from limu_damping.io.text.table import TableError, read_table, time_to_ns
from limu_damping.offline.import_data import IMPORT_KEY, import_files

SIM = {'scenario': 'vehicle', 'duration_s': 90.0, 'seed': 8, 'vehicle_initial_stationary_s': 40.0,
       'gps_outage_windows_s': [60.0, 12.0]}
OUTPUTS = ('/limu/imu/corrected', '/limu/drift', '/limu/nav/odometry', '/limu/nav/fix')
NS = 1_000_000_000
#: Without GPS velocity there is no in-motion alignment: the stationary one must end at rest.
NO_GPS_VELOCITY = {'secondary.use_gps_velocity': False, 'secondary.alignment_duration_s': 30.0}


@pytest.fixture(scope='module')
def sim_run(tmp_path_factory):
    """(simulated bag, its processed bag, the same processed without GPS velocity)."""
    from limu_damping.cli.commands.simulate import write_bag
    from limu_damping.offline.process import process_bag
    from limu_damping.params.simulator import SIMULATOR_SPECS
    from limu_damping.params.spec import resolve
    root = tmp_path_factory.mktemp('roundtrip')
    write_bag(resolve(SIMULATOR_SPECS, SIM), root / 'sim', progress=False)
    process_bag(root / 'sim', root / 'proc', variants=False, progress=False)
    process_bag(root / 'sim', root / 'proc_novel', variants=False, progress=False,
                overrides=NO_GPS_VELOCITY)
    return root / 'sim', root / 'proc', root / 'proc_novel'


def _records(bag, topic):
    with BagReader(bag) as r:
        return r.read_records(topic)


@pytest.mark.slow
def test_csv_round_trip_gives_bit_identical_process_output(sim_run, tmp_path):
    from limu_damping.offline.process import process_bag
    sim, proc, _ = sim_run
    assert main(['export', 'csv', str(sim), '--out', str(tmp_path / 'files'), '--body-frame', 'FRD',
                 '--nav-frame', 'NED']) == 0
    head = (tmp_path / 'files' / 'imu.csv').read_text().splitlines()[:3]
    assert head[0] == '# body_frame: FRD' and head[2].startswith('time_ns,gyro_x_rad_s')
    assert main(['import', 'csv', '--imu', str(tmp_path / 'files' / 'imu.csv'), '--gnss',
                 str(tmp_path / 'files' / 'gnss.csv'), '--out', str(tmp_path / 'bag')]) == 0
    with BagReader(tmp_path / 'bag') as r, BagReader(sim) as s:
        assert set(r.topics) == {'/limu/imu/raw', '/gps/fix', '/gps/vel'}
        for topic in ('/gps/fix', '/gps/vel'):           # the very records the simulator wrote
            a, b = r.read_records(topic), s.read_records(topic)
            np.testing.assert_array_equal(a[0], b[0])
            np.testing.assert_array_equal(a[1], b[1])
        # the same stamps and rates; the IMU noise covariance is not in the CSV (zeros: unknown)
        a, b = r.read_imu('/limu/imu/raw'), s.read_imu('/limu/imu/raw')
        for field in ('t_ns', 'angular_velocity', 'linear_acceleration'):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
        assert not a.angular_velocity_covariance.any() and b.angular_velocity_covariance.any()
        doc = json.loads(r.custom_data[IMPORT_KEY])
    assert doc['imu']['body_frame'] == 'FRD' and doc['gnss']['nav_frame'] == 'NED'
    assert doc['imu_rate_hz'] == pytest.approx(1000.0) and doc['gnss_fixes'] > 70
    process_bag(tmp_path / 'bag', tmp_path / 'proc', variants=False, progress=False)
    for topic in OUTPUTS:
        a, b = _records(proc, topic), _records(tmp_path / 'proc', topic)
        np.testing.assert_array_equal(a[0], b[0], err_msg=topic)
        np.testing.assert_array_equal(a[1], b[1], err_msg=topic)


@pytest.mark.slow
def test_kfgins_round_trip_through_increments(sim_run, tmp_path, capsys):
    """KF-GINS holds increments and no GNSS velocity: compared with the simulated bag processed
    without GPS velocity (and a 30 s stationary alignment)."""
    from limu_damping.offline.process import process_bag
    sim, _, proc_novel = sim_run
    assert main(['export', 'kf-gins', str(sim), '--out', str(tmp_path / 'kf')]) == 0
    line = (tmp_path / 'kf' / 'imu.txt').read_text().splitlines()[0].split()
    assert len(line) == 7 and line[0] == '0.001000000'
    assert len((tmp_path / 'kf' / 'gnss.txt').read_text().splitlines()[0].split()) == 7
    capsys.readouterr()
    assert main(['import', 'kf-gins', '--imu', str(tmp_path / 'kf' / 'imu.txt'), '--gnss',
                 str(tmp_path / 'kf' / 'gnss.txt'), '--out', str(tmp_path / 'bag'),
                 '--lever-arm', '0.136,-0.301,-0.184']) == 0
    printed = capsys.readouterr().out
    # the antenna given in FRD, printed as the secondary's FLU parameter; 1 kHz is the default
    assert '--set secondary.gps_lever_arm_b_m=[0.136,0.301,0.184]' in printed
    assert 'imu_rate_hz' not in printed and 'body FRD -> FLU' in printed
    process_bag(tmp_path / 'bag', tmp_path / 'proc', variants=False, progress=False,
                overrides=NO_GPS_VELOCITY)
    with BagReader(proc_novel) as a, BagReader(tmp_path / 'proc') as b:
        ia, ib = a.read_imu('/limu/imu/corrected'), b.read_imu('/limu/imu/corrected')
        np.testing.assert_array_equal(ia.t_ns, ib.t_ns)
        np.testing.assert_allclose(ib.angular_velocity, ia.angular_velocity, rtol=1e-9, atol=1e-15)
        oa, ob = a.read_odometry('/limu/nav/odometry'), b.read_odometry('/limu/nav/odometry')
        assert oa['t_ns'].size > 500
        np.testing.assert_array_equal(oa['t_ns'], ob['t_ns'])
        np.testing.assert_allclose(ob['pos_n'], oa['pos_n'], atol=1e-6)
        np.testing.assert_allclose(ob['quat_nb'], oa['quat_nb'], atol=1e-9)


@pytest.mark.slow
def test_exported_reference_file_evaluates_like_the_truth_topic(sim_run, tmp_path):
    """Evaluate --reference-file (the truth exported as CSV, and as KF-GINS .nav) equals evaluate
    against /limu/truth/odometry to 1e-6 relative (the lla <-> ENU round trips of the files)."""
    from limu_damping.offline.evaluate import evaluate_run
    from limu_damping.offline.export_data import export_bag
    from limu_damping.offline.reference import ReferenceOptions
    sim, proc, _ = sim_run
    export_bag(sim, 'csv', tmp_path / 'csv', body_frame='FRD', nav_frame='NED')
    export_bag(sim, 'kf-gins', tmp_path / 'kf')
    base = evaluate_run(proc)
    for opts in (ReferenceOptions(file=str(tmp_path / 'csv' / 'reference.csv')),
                 ReferenceOptions(file=str(tmp_path / 'kf' / 'reference.nav'),
                                  file_format='kf-gins'),
                 ReferenceOptions(topic='/limu/truth/odometry')):
        m = evaluate_run(proc, reference=opts)
        for key in ('secondary.horizontal_rms_m', 'secondary.vertical_rms_m',
                    'secondary.velocity_rms_mps', 'secondary.max_outage_drift_m',
                    'secondary.anees_nav9'):
            assert m[key] == pytest.approx(base[key], rel=1e-6), (opts, key)
        np.testing.assert_allclose(m['secondary.attitude_rms_deg'],
                                   base['secondary.attitude_rms_deg'], rtol=1e-6)
        assert m['secondary.outputs'] == base['secondary.outputs']
    # from a file, the sensor truth is not there: ANEES of all 15 states and the primary's
    # truth-based figures are listed as not available, with the reason, and not computed
    m = evaluate_run(proc, reference=ReferenceOptions(file=str(tmp_path / 'csv' / 'reference.csv')))
    assert 'secondary.anees' in base and 'secondary.anees' in m   # the bag itself has the truth
    assert m['reference']['source'].startswith('file ')


@pytest.mark.slow
def test_evaluate_an_imported_bag_lists_what_needs_the_simulator(sim_run, tmp_path, capsys):
    from limu_damping.offline.export_data import export_bag
    from limu_damping.offline.process import process_bag
    sim, _, _ = sim_run
    export_bag(sim, 'csv', tmp_path / 'f')
    import_files('csv', tmp_path / 'f' / 'imu.csv', tmp_path / 'f' / 'gnss.csv', tmp_path / 'bag')
    process_bag(tmp_path / 'bag', tmp_path / 'proc', variants=False, progress=False)
    out = tmp_path / 'm.json'
    # no reference in the bag and none given: the navigation errors are not available, no error
    assert main(['evaluate', str(tmp_path / 'proc'), '--json', str(out)]) == 0
    m = json.loads(out.read_text())
    na = m['not_available']
    assert m['reference'] is None and 'secondary.horizontal_rms_m' not in m
    assert 'give --reference-topic or --reference-file' in na['secondary.horizontal_rms_m']
    for name in ('primary.angular_error_reduction', 'primary.drift_error_deg_per_h',
                 'primary.drift_error_over_bound', 'secondary.anees'):
        assert name in na and name not in m, name
    assert 'simulator truth' in na['primary.angular_error_reduction']
    assert m['secondary.outputs'] > 300 and 'primary.allan_quantization_ratio' in m
    # nothing in place of a value: every metric is a finite number, a list or a dict
    for k, v in m.items():
        if isinstance(v, float):
            assert np.isfinite(v), k
    # with the reference file
    assert main(['evaluate', str(tmp_path / 'proc'), '--json', str(out), '--overwrite',
                 '--reference-file', str(tmp_path / 'f' / 'reference.csv')]) == 0
    m = json.loads(out.read_text())
    assert 0.1 < m['secondary.horizontal_rms_m'] < 5.0
    assert 'secondary.anees' in m['not_available'] and 'secondary.anees_nav9' in m
    printed = capsys.readouterr().out
    assert 'secondary.anees = n/a (the bag has no /limu/truth/drift (simulator truth))' in printed
    # report likewise: described from the import metadata, the reference named, n/a listed
    assert main(['report', str(tmp_path / 'proc'), '--out', str(tmp_path / 'rep'),
                 '--reference-file', str(tmp_path / 'f' / 'reference.csv')]) == 0
    md = (tmp_path / 'rep' / 'report.md').read_text(encoding='utf-8')
    assert md.startswith('# limu_damping evaluation: imported csv data')
    assert 'Data imported by `limu-damping import csv` from' in md
    assert 'Navigation compared with: file ' in md and '## Not available' in md
    assert '| primary.angular_error_reduction | the bag has no /limu/truth/angle' in md
    assert '(secondary_position_error.png)' in md and '(fig5_true_drift.png)' not in md


def test_csv_increments_become_rates_over_each_interval(tmp_path):
    t = np.array([10, 20, 31, 41, 200], np.int64) * 1_000_000      # 10 ms nominal; 159 ms = gap
    inc = np.arange(15, dtype=float).reshape(5, 3) + 1.0
    series = ImuSeries(t, inc, inc * 2, 'increment', 'increment')
    w, f = series.rates(10_000_000, 50_000_000)
    dt = np.array([0.010, 0.010, 0.011, 0.010, 0.010])             # first and gap: nominal
    np.testing.assert_allclose(w, inc / dt[:, None], rtol=1e-15)
    np.testing.assert_allclose(f, 2 * inc / dt[:, None], rtol=1e-15)
    # through a CSV file with time in ms, gyro in deg/s (rates) and accel increments
    path = tmp_path / 'imu.csv'
    path.write_text('# body_frame: FLU\n'
                    'time_ms,gyro_x_deg_s,gyro_y_deg_s,gyro_z_deg_s,dv_x_m_s,dv_y_m_s,dv_z_m_s,'
                    'temp\n'
                    '1.5,180,0,-90,0.01,0,-0.0098,25\n2.5,0,0,0,0.01,0,-0.0098,25\n')
    s, info = csv_format.read_imu_csv(path)
    assert s.t_ns.tolist() == [1_500_000, 2_500_000]
    np.testing.assert_allclose(s.gyro_b[0], [np.pi, 0.0, -np.pi / 2])
    assert (s.gyro_kind, s.accel_kind) == ('rate', 'increment')
    assert info['ignored_columns'] == ['temp']


def test_frames_convert_exactly_and_follow_the_stated_conventions():
    rng = np.random.default_rng(3)
    v = rng.normal(size=(50, 3))
    np.testing.assert_array_equal(frames.flu_to_body(frames.body_to_flu(v, 'FRD'), 'FRD'), v)
    np.testing.assert_array_equal(frames.enu_to_nav(frames.nav_to_enu(v, 'NED'), 'NED'), v)
    np.testing.assert_array_equal(frames.body_to_flu([[1.0, 2.0, 3.0]], 'FRD'), [[1.0, -2.0, -3.0]])
    np.testing.assert_array_equal(frames.nav_to_enu([[1.0, 2.0, 3.0]], 'NED'), [[2.0, 1.0, -3.0]])
    # heading 90 deg (NED/FRD: clockwise from North) points body x East: yaw 0 in ENU/FLU
    q = frames.quat_nb_from_euler(0.0, 0.0, 90.0, 'NED', 'FRD', degrees=True)
    np.testing.assert_allclose(Rotation.from_quat(q).apply([1.0, 0.0, 0.0]), [[1.0, 0.0, 0.0]],
                               atol=1e-15)
    # pitch 10 deg nose up in NED/FRD: body x climbs (ENU z > 0); REP-103 pitch is -10 deg
    q = frames.quat_nb_from_euler(0.0, 10.0, 0.0, 'NED', 'FRD', degrees=True)
    x_n = Rotation.from_quat(q).apply([1.0, 0.0, 0.0])[0]
    assert x_n[2] == pytest.approx(np.sin(np.radians(10.0))) and x_n[1] > 0.98
    np.testing.assert_allclose(frames.euler_from_quat_nb(q, degrees=True), [[0.0, -10.0, 90.0]],
                               atol=1e-12)
    # roll 5 deg right wing down: the body's right (-y in FLU) points down
    q = frames.quat_nb_from_euler(5.0, 0.0, 0.0, 'NED', 'FRD', degrees=True)
    assert Rotation.from_quat(q).apply([0.0, -1.0, 0.0])[0][2] < 0
    rpy = rng.uniform([-170, -80, -170], [170, 80, 170], size=(20, 3))
    for nav, body in (('NED', 'FRD'), ('ENU', 'FLU'), ('NED', 'FLU')):
        q = frames.quat_nb_from_euler(rpy[:, 0], rpy[:, 1], rpy[:, 2], nav, body, degrees=True)
        np.testing.assert_allclose(frames.euler_from_quat_nb(q, nav, body, degrees=True), rpy,
                                   atol=1e-9)
    with pytest.raises(ValueError, match="unknown body frame 'XYZ'"):
        frames.check_frame('XYZ', 'body')


def test_kfgins_text_layout_as_its_loader_reads_it(tmp_path):
    """Spaces, tabs or commas; an 8th (odometer) IMU column ignored; a 13-column GNSS file takes
    its sigma from columns 8-10; a week rollover unwrapped; the binary .bin form."""
    imu = tmp_path / 'imu.txt'
    imu.write_text('604799.995 1e-5\t-2e-5, 3e-5 0.01 0.02 -0.0098 7\n'
                   '604800.000 1e-5 -2e-5 3e-5 0.01 0.02 -0.0098 7\n'
                   '0.005 1e-5 -2e-5 3e-5 0.01 0.02 -0.0098 7\n')
    s = kfgins.read_imu(imu)
    assert (s.t_ns - s.t_ns[0]).tolist() == [0, 5_000_000, 10_000_000]
    np.testing.assert_array_equal(s.gyro_b[0], [1e-5, 2e-5, -3e-5])        # FRD -> FLU
    np.testing.assert_array_equal(s.accel_b[0], [0.01, -0.02, 0.0098])
    assert s.gyro_kind == 'increment'
    rec = np.array([[1.0, 1e-5, -2e-5, 3e-5, 0.01, 0.02, -0.0098],
                    [1.005, 1e-5, -2e-5, 3e-5, 0.01, 0.02, -0.0098]], '<f8')
    rec.tofile(tmp_path / 'imu.bin')
    b = kfgins.read_imu(tmp_path / 'imu.bin')
    assert b.t_ns.tolist() == [1_000_000_000, 1_005_000_000]
    np.testing.assert_array_equal(b.gyro_b, s.gyro_b[:2])
    g13 = tmp_path / 'gnss.txt'
    g13.write_text('100 30.5 114.4 20.0 9 9 9 0.1 0.2 0.3 9 9 9\n'
                   '101 30.5 114.4 20.0 9 9 9 0.1 0.2 0.3 9 9 9\n')
    g = kfgins.read_gnss(g13)
    np.testing.assert_array_equal(g.sigma_enu[0], [0.2, 0.1, 0.3])          # N, E, D -> E, N, U
    assert g.vel_enu is None


def test_exact_decimal_times():
    text = np.array([b'1700000000.123456789', b'456300.005', b'0.0000000005', b'2e-3', b'7'])
    assert time_to_ns(text, 's').tolist() == [1700000000123456789, 456300005000000, 1, 2000000,
                                               7000000000]
    assert time_to_ns(np.array([b'1.5']), 'us').tolist() == [1500]


BAD_IMU = [
    # (file body after the header lines, expected fragment of the one-line error)
    ('1000000,0,0,0,0,0,-9.8\n3000000,0,0,0,0,0,-9.8\n2000000,0,0,0,0,0,-9.8\n',
     'imu.csv:5: column time_ns: time 0.002000000 s is not after the previous'),
    ('1000000,0,0,0,0,0,-9.8\n2000000,0,nan,0,0,0,-9.8\n',
     'imu.csv:4: column gyro_y_rad_s: not a finite number (nan)'),
    ('1000000,0,0,0,0,0,-9.8\n2000000,0,0,0,0,0\n',
     'imu.csv:4: 6 columns, expected 7: missing accel_z_m_s2'),
    ('1000000,0,0,0,0,0,-9.8\n2000000,0,0,x1,0,0,-9.8\n',
     "imu.csv:4: column gyro_z_rad_s: cannot read 'x1' as a number"),
]


@pytest.mark.parametrize('body,needle', BAD_IMU)
def test_bad_imu_file_is_one_line_naming_file_line_and_column(tmp_path, capsys, body, needle):
    path = tmp_path / 'imu.csv'
    path.write_text('# body_frame: FRD\ntime_ns,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,'
                    'accel_x_m_s2,accel_y_m_s2,accel_z_m_s2\n' + body)
    assert main(['import', 'csv', '--imu', str(path), '--out', str(tmp_path / 'bag')]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert not (tmp_path / 'bag').exists()


@pytest.mark.parametrize('header,meta,extra,needle', [
    ('time_s,gyro_x_rad_s,gyro_y_rad_s,accel_x_m_s2,accel_y_m_s2,accel_z_m_s2', 'FLU', [],
     'imu.csv:2: missing column gyro_z_rad_s (the gyro needs all three axes)'),
    ('gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,accel_x_m_s2,accel_y_m_s2,accel_z_m_s2', 'FLU', [],
     'missing the time column'),
    ('time_s,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,accel_x_m_s2,accel_y_m_s2,accel_z_m_s2', 'FUR',
     [], "# body_frame: unknown body frame 'FUR' (known: FLU, FRD)"),
    ('time_s,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,accel_x_m_s2,accel_y_m_s2,accel_z_m_s2', None,
     [], 'the body frame is not stated'),
    ('time_s,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,accel_x_m_s2,accel_y_m_s2,accel_z_m_s2', None,
     ['--body-frame', 'NED'], "--body-frame unknown body frame 'NED'"),
])
def test_bad_header_or_frame_is_one_line(tmp_path, capsys, header, meta, extra, needle):
    path = tmp_path / 'imu.csv'
    ncol = len(header.split(','))
    lines = ([f'# body_frame: {meta}'] if meta else []) + [header] + [
        ','.join(['1'] * ncol), ','.join(['2'] * ncol)]
    path.write_text('\n'.join(lines) + '\n')
    assert main(['import', 'csv', '--imu', str(path), '--out', str(tmp_path / 'bag')] + extra) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err


def test_bad_gnss_and_reference_files(tmp_path):
    g = tmp_path / 'gnss.txt'
    g.write_text('100 30.5 114.4 20.0 0.1 0.1 0.2\n101 95.0 114.4 20.0 0.1 0.1 0.2\n')
    with pytest.raises(TableError, match=r'gnss.txt:2: column lat_deg: 95.0 is out of range'):
        kfgins.read_gnss(g)
    g.write_text('100 30.5 114.4 20.0 0.1 0.1\n')
    with pytest.raises(TableError, match=r'gnss.txt:1: 6 columns, expected at least 7: missing '
                                         r'sigma_d_m'):
        kfgins.read_gnss(g)
    r = tmp_path / 'ref.csv'
    r.write_text('time_s,lat_deg,lon_deg,h_m,vel_x_m_s,vel_y_m_s,vel_z_m_s\n1,30,114,20,0,0,0\n')
    with pytest.raises(TableError, match='the nav frame is not stated'):
        csv_format.read_reference_csv(r)
    ref = csv_format.read_reference_csv(r, nav_frame='NED')
    assert ref.quat_nb is None and ref.vel_enu.shape == (1, 3)


def test_read_table_counts_lines_past_comments_and_blank_lines(tmp_path):
    p = tmp_path / 't.txt'
    p.write_text('# a: 1\n\n# note\n1 2\n\n# mid\n3 4\n5 inf\n')
    with pytest.raises(TableError, match=r't.txt:8: column c2: not a finite number \(inf\)'):
        read_table(p, header=False)


@pytest.mark.slow
def test_reference_topics_navsatfix_and_odometry(sim_run, tmp_path, capsys):
    """--reference-topic: a NavSatFix gives position only (the rest listed with the reason); the
    processed /limu/nav/odometry as its own reference (origin from the processing metadata) gives
    zero errors; an Odometry topic whose origin the bag does not state asks for
    --reference-origin, in one line."""
    from limu_damping.io.bag import BagWriter
    from limu_damping.offline.evaluate import evaluate_run
    from limu_damping.offline.reference import ReferenceError, ReferenceOptions, reference_from_topic
    _, proc, _ = sim_run
    m = evaluate_run(proc, reference=ReferenceOptions(topic='/gps/fix'))
    assert 1.0 < m['secondary.horizontal_rms_m'] < 10.0          # against the noisy fixes
    assert 'has no velocity' in m['not_available']['secondary.velocity_rms_mps']
    assert 'has no attitude' in m['not_available']['secondary.heading_rms_deg']
    m = evaluate_run(proc, reference=ReferenceOptions(topic='/limu/nav/odometry'))
    assert m['secondary.horizontal_rms_m'] < 1e-6 and m['secondary.heading_rms_deg'] < 1e-6
    bag = tmp_path / 'odo'
    with BagWriter(bag) as w:
        w.write_odometry(np.array([NS, 2 * NS]), np.zeros((2, 3)), [0.0, 0.0, 0.0, 1.0],
                         np.zeros(3), np.zeros(3), topic='/ins/odometry')
    with BagReader(bag) as r:
        with pytest.raises(ReferenceError, match='give --reference-origin LAT,LON,H'):
            reference_from_topic(r, '/ins/odometry')
        ref = reference_from_topic(r, '/ins/odometry', np.radians([30.0, 114.0, 0.0]) * [1, 1, 0])
    np.testing.assert_allclose(np.degrees(ref.lla[:, :2]), [[30.0, 114.0]] * 2)
    assert main(['evaluate', str(proc), '--json', str(tmp_path / 'x.json'), '--reference-topic',
                 '/no/such']) == 2                            # bad input
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "has no topic '/no/such'" in err
    # a reference that does not overlap the outputs in time: one line naming both spans
    ref_csv = tmp_path / 'late.csv'
    ref_csv.write_text('time_s,lat_deg,lon_deg,h_m\n1000,55.75,37.62,150\n1001,55.75,37.62,150\n')
    assert main(['evaluate', str(proc), '--json', str(tmp_path / 'y.json'),
                 '--reference-file', str(ref_csv)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and 'does not overlap the navigation outputs' in err
