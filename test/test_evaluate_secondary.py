"""Secondary level in the offline tools: simulate -> process (primary + secondary) -> evaluate.

One short simulated vehicle bag (300 s at 1 kHz: 70 s at rest, a 31 s GPS outage at 200 s) is
simulated and processed once per module; the metrics are checked against stated tolerances and the
helpers against exact properties."""
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from limu_damping.io.bag import BagReader
from limu_damping.offline.evaluate_secondary import (
    attitude_errors_rph,
    evaluate_secondary,
    gps_outages,
    in_windows,
    nees,
)
from limu_damping.offline.linked_bag import open_processed
from limu_damping.offline.process import (
    PROCESSING_KEY,
    SECONDARY_EPOCH_TOPIC,
    SECONDARY_LAMBDA_TOPIC,
    process_bag,
    read_float64_records,
    split_overrides,
)

SIM = {'scenario': 'vehicle', 'duration_s': 300.0, 'seed': 5, 'vehicle_initial_stationary_s': 70.0,
       'gps_outage_windows_s': [200.0, 30.0, 0.0, 0.0]}


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory):
    from limu_damping.cli.commands.simulate import write_bag
    from limu_damping.params.simulator import SIMULATOR_SPECS
    from limu_damping.params.spec import resolve
    path = tmp_path_factory.mktemp('sec') / 'sim'
    write_bag(resolve(SIMULATOR_SPECS, SIM), path, progress=False)
    return path


@pytest.fixture(scope='module')
def processed(sim_bag):
    out = sim_bag.parent / 'proc'
    summary = process_bag(sim_bag, out, variants=False, progress=False)
    return out, summary


@pytest.mark.slow
def test_process_writes_the_secondary_outputs(processed):
    out, summary = processed
    assert summary['secondary']['outputs'] > 2000          # 10 Hz over the 240 s after alignment
    with BagReader(out) as r:
        for topic in ('/limu/nav/odometry', '/limu/nav/fix', '/limu/nav/gyro_bias',
                      '/limu/nav/accel_bias', SECONDARY_EPOCH_TOPIC, SECONDARY_LAMBDA_TOPIC):
            assert topic in r.topics, topic
        od = r.read_odometry('/limu/nav/odometry')
        # ENU about the first solution
        np.testing.assert_allclose(od['pos_n'][0], 0.0, atol=1e-9)
        doc = json.loads(r.custom_data[PROCESSING_KEY])
        assert doc['secondary']['damping_mode'] == 'full' and len(doc['nav_origin_lla']) == 3
        t, ep = read_float64_records(r, SECONDARY_EPOCH_TOPIC)
        P = ep[:, 16:].reshape(-1, 15, 15)
        assert t.size == summary['secondary']['epochs']
        np.testing.assert_allclose(P, np.transpose(P, (0, 2, 1)), atol=1e-15)
        assert np.all(np.linalg.eigvalsh(P) > 0)


@pytest.mark.slow
def test_metrics_against_truth_and_plots(processed, tmp_path):
    """Measured here: horizontal RMS ~1.0 m, vertical ~1.6 m, velocity ~0.02 m/s, heading ~0.2 deg,
    outage drift < 1 m over 31 s. Tolerances: a few times that."""
    out, _ = processed
    with open_processed(out) as r:                   # the truth is in the input bag it references
        m = evaluate_secondary(r, tmp_path)
    assert 0.1 < m['secondary.horizontal_rms_m'] < 3.0
    assert m['secondary.vertical_rms_m'] < 5.0
    assert m['secondary.velocity_rms_mps'] < 0.1
    roll, pitch, heading = m['secondary.attitude_rms_deg']
    assert roll < 0.05 and pitch < 0.05 and heading < 1.0
    assert m['secondary.outages_s'] == [pytest.approx(31.0, abs=0.01)]
    assert 0.0 < m['secondary.max_outage_drift_m'] < 15.0
    # measured 7.3 (15 when consistent: conservative over 300 s with the default 20 arcsec
    # misalignment noise, which makes the 1 h runs consistent); plain accel-bias truth 8.3. Without
    # that noise 16.1 and 30; the 15-state filter without it 16.2 and 58 (scale factors unmodelled)
    assert 15.0 / 3 < m['secondary.anees'] < 15.0 * 3
    assert m['secondary.anees_plain_bias_truth'] < 45.0
    for block in ('pos', 'vel', 'att', 'accel_bias', 'gyro_bias'):
        # gyro drift: measured 0.31 (0.98 without the misalignment noise: the attitude noise in the
        # turns leaves the drift less observable within 300 s, the filter says so)
        low = 3.0 / 20 if block == 'gyro_bias' else 3.0 / 4
        assert low < m['secondary.anees_blocks'][block] < 3.0 * 4, m['secondary.anees_blocks']
    # the navigation states are consistent to a factor ~2 (9 for a consistent filter)
    assert 9.0 / 3 < m['secondary.anees_nav9'] < 9.0 * 3
    for name in ('position', 'velocity', 'attitude'):
        assert (tmp_path / f'secondary_{name}_error.png').stat().st_size > 10_000
    assert (tmp_path / 'secondary_lambda.png').exists() and (tmp_path / 'secondary_nees.png').exists()


@pytest.mark.slow
def test_residual_drift_and_sensor_truth_follow_what_the_primary_compensated(processed, sim_bag,
                                                                              tmp_path):
    """The raw stream (K_omega = 0, smoothing bypassed): its residual drift is the raw one and the
    secondary's gyro-bias truth is the whole drift (measured: ANEES 15.6, gyro block 2.2; a truth
    taken as the drift minus the published estimate, as if K_omega were 1, gives ~1e5). The corrected stream
    hands on less drift than the raw one on every axis (measured [0.040, 0.072, 0.066] against
    [0.180, 0.160, 0.422] deg/h; with slow_pulses_per_window 4, y is 0.170: docs/algorithms.md)."""
    from limu_damping.offline.evaluate import evaluate_run
    from limu_damping.offline.process import PRIMARY_COMPENSATION_TOPIC
    out, _ = processed
    m = evaluate_run(out)
    raw_out = tmp_path / 'raw'
    process_bag(sim_bag, raw_out, variants=False, progress=False,
                overrides={'primary.K_omega': 0.0, 'primary.smoothing_bypass': True})
    m_raw = evaluate_run(raw_out)
    with BagReader(raw_out) as r:
        assert not np.any(r.read_vector3(PRIMARY_COMPENSATION_TOPIC)['xyz'])
    assert m_raw['primary.residual_drift_deg_per_h'] == m_raw['primary.raw_residual_drift_deg_per_h']
    assert m['primary.raw_residual_drift_deg_per_h'] == m_raw['primary.raw_residual_drift_deg_per_h']
    assert np.all(np.array(m['primary.residual_drift_deg_per_h'])
                  < np.array(m['primary.raw_residual_drift_deg_per_h']))
    assert 15.0 / 3 < m_raw['secondary.anees'] < 15.0 * 3
    assert 3.0 / 20 < m_raw['secondary.anees_blocks']['gyro_bias'] < 3.0 * 4


@pytest.mark.slow
def test_secondary_overrides_reach_the_secondary_pass(sim_bag, tmp_path):
    """--set damping_mode=open_loop (a secondary-only name) gives Lambda = 1 everywhere."""
    assert split_overrides({'damping_mode': 'open_loop', 'K_omega': 0.5, 'secondary.robust_kind': 'chi2',
                            'robust_kind': 'none'}) == (
        {'K_omega': 0.5, 'robust_kind': 'none'}, {'damping_mode': 'open_loop', 'robust_kind': 'chi2'})
    out = tmp_path / 'ol'
    process_bag(sim_bag, out, variants=False, progress=False,
                overrides={'damping_mode': 'open_loop', 'secondary.robust_kind': 'chi2'})
    with BagReader(out) as r:
        _, lam = read_float64_records(r, SECONDARY_LAMBDA_TOPIC)
        doc = json.loads(r.custom_data[PROCESSING_KEY])
    assert lam.shape[1] == 21 and np.all(lam == 1.0)       # 21 states (scale factors) by default
    assert doc['secondary']['robust_kind'] == 'chi2' and doc['primary']['robust_kind'] != 'chi2'


def test_gps_outages_are_gaps_longer_than_three_periods():
    t = np.arange(0, 100, dtype=np.int64) * 1_000_000_000
    t = np.delete(t, np.r_[10:13, 40:70])        # a 4 s gap (3 missing) and a 31 s gap
    assert gps_outages(t) == [(9 * 10 ** 9, 13 * 10 ** 9), (39 * 10 ** 9, 70 * 10 ** 9)]
    assert gps_outages(np.delete(t, [20, 21])) == gps_outages(t)   # a 3 s gap is not an outage
    mask = in_windows(np.array([9, 10, 13, 14]) * 10 ** 9, gps_outages(t))
    assert mask.tolist() == [False, True, True, False]


def test_attitude_errors_rph_of_known_rotations():
    rng = np.random.default_rng(2)
    rpy_true = np.c_[rng.uniform(-0.2, 0.2, 50), rng.uniform(-0.2, 0.2, 50), rng.uniform(-3, 3, 50)]
    d = np.array([1e-3, -2e-3, 5e-3])               # roll, pitch, heading errors (rad)
    q = lambda r, p, h: Rotation.from_euler('ZYX', np.c_[np.pi / 2 - h, p, r]).as_quat()  # noqa: E731
    qt = q(*rpy_true.T)
    qe = q(*(rpy_true + d).T)
    np.testing.assert_allclose(attitude_errors_rph(qe, qt), np.tile(d, (50, 1)), atol=1e-12)


def test_nees_of_consistent_samples_averages_the_dimension():
    rng = np.random.default_rng(7)
    A = rng.normal(size=(15, 15))
    P = A @ A.T + 0.1 * np.eye(15)
    e = rng.multivariate_normal(np.zeros(15), P, size=4000)
    val = nees(e, np.broadcast_to(P, (4000, 15, 15)))
    # mean of chi2(15) over 4000 samples: sigma of the mean sqrt(30/4000) = 0.087
    assert abs(val.mean() - 15.0) < 0.4
    assert nees(2 * e[:10], np.broadcast_to(P, (10, 15, 15))) == pytest.approx(4 * val[:10])


def test_params_file_secondary_section(tmp_path):
    """A --params file's secondary_processing section reaches the secondary level; the initial
    position defaults to the first GPS fix unless set."""
    from limu_damping.offline.process import secondary_values
    from limu_damping.params.spec import ParameterError
    f = tmp_path / 'p.yaml'
    f.write_text('primary_processing:\n  ros__parameters:\n    K_omega: 0.5\n'
                 'secondary_processing:\n  ros__parameters:\n    damping_mode: adaptive\n'
                 '    initial_lat_deg: 10.0\n')
    lla0 = np.array([np.radians(40.0), np.radians(20.0), 300.0])
    v = secondary_values(f, {'robust_kind': 'hampel'}, lla0)
    assert v['damping_mode'] == 'adaptive' and v['robust_kind'] == 'hampel'
    assert v['initial_lat_deg'] == 10.0                      # the file wins over the GPS default
    assert v['initial_lon_deg'] == pytest.approx(20.0) and v['initial_alt_m'] == pytest.approx(300.0)
    with pytest.raises(ParameterError):
        secondary_values(None, {'damping_mode': 'sideways'})


def test_initial_position_rule_from_params_to_the_processor():
    """The documented rule end to end: per parameter, an explicit value (file or --set) wins over the
    first GPS fix; alignment=parameters starts exactly at the resolved position; a stationary
    alignment starts at the mean of the fixes it received (the parameter is the fallback)."""
    from limu_damping.core.secondary.error_model import position_error_enu
    from limu_damping.core.secondary.mechanization import stationary_increments
    from limu_damping.core.secondary.processor import SecondaryProcessor
    from limu_damping.offline.process import secondary_config_of, secondary_values
    lla_gps = np.array([np.radians(40.0), np.radians(20.0), 300.0])
    v = secondary_values(None, {'alignment': 'parameters'}, lla_gps)
    assert (v['initial_lat_deg'], v['initial_lon_deg']) == pytest.approx((40.0, 20.0))
    v = secondary_values(None, {'alignment': 'parameters', 'initial_alt_m': 12.0}, lla_gps)
    assert v['initial_alt_m'] == 12.0 and v['initial_lat_deg'] == pytest.approx(40.0)
    q = Rotation.from_euler('ZYX', [90.0, 0.0, 0.0], degrees=True).as_quat()   # heading 0 (North)
    lla_par = np.array([np.radians(v['initial_lat_deg']), np.radians(v['initial_lon_deg']), 12.0])
    th, dv = stationary_increments(lla_par, q, 1e-3, 61_000)
    t = np.arange(1, th.shape[0] + 1, dtype=np.int64) * 1_000_000
    sec = SecondaryProcessor(secondary_config_of(v))
    sec.add_imu(t[:20], th[:20], dv[:20])
    assert np.allclose(sec.sd.lla, lla_par, rtol=0, atol=1e-12)        # parameters: exactly there
    # stationary alignment with fixes 5 m north of the parameter position: their mean wins
    v = secondary_values(None, {'alignment': 'stationary', 'initial_alt_m': 12.0}, lla_gps)
    sec = SecondaryProcessor(secondary_config_of(v))
    fixes = np.tile(lla_par + [5.0 / 6.36e6, 0.0, 0.0], (50, 1))
    sec.add_gps_fix(np.arange(1, 51, dtype=np.int64) * 1_000_000_000, fixes, [2.5, 2.5, 4.0])
    sec.add_imu(t, th, dv)
    assert sec.alignment['state'] == 'aligned' and sec.alignment['gps_fixes_used'] == 50
    assert np.linalg.norm(position_error_enu(sec.sd.lla, fixes[0])) < 0.01
    assert np.linalg.norm(position_error_enu(sec.sd.lla, lla_par)) > 4.9
