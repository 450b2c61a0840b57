"""Sensor profiles (config/profiles/, limu_damping/params/profiles.py): one parameter layered onto the
ParamSpec tables, the default profile equal to the tables, explicit values winning, errors naming the
profile; the known calibration of the input path."""
from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from limu_damping.core.input.calibration import KnownCalibration
from limu_damping.offline.process import primary_input_path, primary_values, secondary_values
from limu_damping.params import input_health as health_params
from limu_damping.params import primary as primary_params
from limu_damping.params import secondary as secondary_params
from limu_damping.params.profiles import (
    DATASHEET_MAP,
    DATASHEET_SPECS,
    DEFAULT_PROFILE,
    SENSOR_PROFILE_SPEC,
    load_profile,
    profile_names,
)
from limu_damping.params.simulator import SIMULATOR_SPECS, simulator_values
from limu_damping.params.spec import ParameterError
from limu_damping.params.topics import bag_names

SHIPPED = ('consumer_mems', 'industrial_mems', 'navigation_rlg', 'tactical_fog')


def _values(profile, **explicit):
    over = {'sensor_profile': profile, **explicit}
    return {'rlg_simulator': simulator_values(None, over),
            'primary_processing': primary_values(None, over),
            'secondary_processing': secondary_values(None, over)}


def test_the_four_profiles_are_shipped():
    assert profile_names() == SHIPPED
    assert SENSOR_PROFILE_SPEC.default == DEFAULT_PROFILE == 'navigation_rlg'


def test_default_profile_is_the_tables_defaults():
    """navigation_rlg sets every value to the table's own default: the default path is unchanged."""
    tables = {'rlg_simulator': SIMULATOR_SPECS,
              'primary_processing': [*primary_params.PRIMARY_SPECS, *health_params.IMU_HEALTH_SPECS],
              'secondary_processing': [*secondary_params.SECONDARY_SPECS,
                                       *health_params.IMU_HEALTH_SPECS,
                                       *health_params.GPS_HEALTH_SPECS]}
    prof = load_profile(DEFAULT_PROFILE)
    for node, specs in tables.items():
        # the offline tools name topic parameters as the bag does (params/topics.bag_names)
        defaults = bag_names({s.name: s.default for s in specs})
        got = _values(DEFAULT_PROFILE)[node]
        assert {k: v for k, v in got.items() if k in defaults} == defaults, node
        assert set(prof.values[node]) - {'smoothing_window_s'} <= set(defaults), node
    assert primary_values() == _values(DEFAULT_PROFILE)['primary_processing']
    assert primary_values()['window_length'] == 257


@pytest.mark.parametrize('name', SHIPPED)
def test_each_profile_is_consistent_across_the_nodes(name):
    prof = load_profile(name)
    assert prof.description and set(prof.datasheet) == {s.name for s in DATASHEET_SPECS}
    v = _values(name)
    rate = prof.datasheet['imu_rate_hz']
    assert v['rlg_simulator']['imu_rate_hz'] == rate
    # the primary measures its rate from the stamps; the profile's rate sizes its window
    assert v['primary_processing']['imu_rate_hz'] == 0.0
    window_s = prof.values['primary_processing'].get('smoothing_window_s')
    if window_s is not None:
        assert v['primary_processing']['window_length'] == max(3, round(window_s * rate))
    assert v['secondary_processing']['nominal_imu_rate_hz'] == rate
    # the major (attitude/velocity) update stays at 100 Hz whatever the sample rate
    assert rate / v['secondary_processing']['minor_per_major'] == 100.0
    window_s = prof.values['primary_processing']['smoothing_window_s']
    assert v['primary_processing']['window_length'] == round(window_s * rate)
    # the simulated truth and both filters' noise models are the same datasheet numbers
    sim, pri, sec = v['rlg_simulator'], v['primary_processing'], v['secondary_processing']
    assert sim['gyro_arw_deg_per_sqrt_h'] == pri['arw_deg_per_sqrt_h'] == sec['gyro_arw_deg_per_sqrt_h']
    assert sim['gyro_gm_sigma_deg_per_h'] == pri['drift_gm_sigma_deg_per_h'] \
        == sec['gyro_drift_gm_sigma_deg_per_h']
    assert sim['accel_vrw_ug_per_sqrt_hz'] == sec['accel_vrw_ug_per_sqrt_hz']
    assert sim['gyro_pulse_weight_arcsec'] == pri['angle_quantum_arcsec']


def test_every_profile_sets_the_same_parameters():
    """Switching profiles never leaves one profile's choice in force under another."""
    keys = {name: {node: set(vals) for node, vals in load_profile(name).values.items()}
            for name in SHIPPED}
    for name in SHIPPED:
        assert keys[name] == keys[DEFAULT_PROFILE], name
    assert all(DATASHEET_MAP[k] for k in DATASHEET_MAP)


def test_mems_profiles_pass_the_increments_through_and_align_in_motion():
    for name in ('industrial_mems', 'consumer_mems'):
        v = _values(name)
        assert v['primary_processing']['smoothing_bypass'] is True
        assert v['primary_processing']['K_omega'] == 0.0
        assert v['secondary_processing']['alignment'] == 'in_motion'


def test_datasheet_units_are_converted():
    """0.029 m/s/sqrt(h) is 49.3 ug/sqrt(Hz); 16 g is 156.9 m/s^2."""
    convert = {node: f for node, _, f in DATASHEET_MAP['accel_vrw_mps_per_sqrt_h']}
    assert convert['secondary_processing'](0.029) == pytest.approx(49.29, abs=0.01)
    assert convert['rlg_simulator'](0.01177) == 20.0
    g = {node: f for node, _, f in DATASHEET_MAP['accel_range_g']}
    assert g['primary_processing'](16.0) == pytest.approx(16 * 9.80665)


def test_explicit_values_override_the_profile(tmp_path):
    v = primary_values(None, {'sensor_profile': 'consumer_mems', 'K_omega': 0.5, 'imu_rate_hz': 50.0})
    assert v['K_omega'] == 0.5
    # an explicit rate sizes the window given in seconds
    assert v['window_length'] == round(0.25 * 50)
    assert v['smoothing_bypass'] is True                              # the rest from the profile
    # the simulator runs at the profile's rate unless a rate is set
    assert simulator_values(None, {'sensor_profile': 'consumer_mems'})['imu_rate_hz'] == 100
    sim = simulator_values(None, {'sensor_profile': 'consumer_mems', 'imu_rate_hz': 200,
                                  'gyro_arw_deg_per_sqrt_h': 0.5})
    assert (sim['imu_rate_hz'], sim['gyro_arw_deg_per_sqrt_h']) == (200, 0.5)
    assert sim['gyro_gm_sigma_deg_per_h'] == 10.0                      # the rest from the profile
    # a parameter file may choose the profile and override it
    f = tmp_path / 'p.yaml'
    f.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'sensor_profile': 'industrial_mems'}},
                                 'primary_processing': {'ros__parameters': {'K_omega': 0.25}}}))
    p = primary_values(f)
    assert p['sensor_profile'] == 'industrial_mems' and p['K_omega'] == 0.25
    assert p['imu_rate_hz'] == 0.0 and p['window_length'] == round(0.25 * 200)   # at 200 Hz
    assert secondary_values(f)['alignment'] == 'in_motion'
    # --set sensor_profile=... reaches both levels
    from limu_damping.offline.process import split_overrides
    prim, sec = split_overrides({'sensor_profile': 'tactical_fog'})
    assert prim == sec == {'sensor_profile': 'tactical_fog'}


def _profile_file(tmp_path, **changes):
    doc = yaml.safe_load((load_profile('industrial_mems').path).read_text())
    for section, items in changes.items():
        if items is None:
            doc.pop(section)
            continue
        for key, value in items.items():
            if value is None:
                doc[section].pop(key)
            else:
                doc.setdefault(section, {})[key] = value
    f = tmp_path / 'my_imu.yaml'
    f.write_text(yaml.safe_dump(doc))
    return str(f)


def test_a_user_profile_file_works(tmp_path):
    f = _profile_file(tmp_path, datasheet={'imu_rate_hz': 250})
    v = _values(f)
    assert v['primary_processing']['window_length'] == round(0.25 * 250)
    assert v['rlg_simulator']['imu_rate_hz'] == 250


@pytest.mark.parametrize('changes, needle', [
    ({'primary_processing': {'K_omega': 3.0}}, "parameter 'K_omega' = 3.0 is outside"),
    ({'primary_processing': {'K_omgea': 1.0}}, "has no parameter 'K_omgea'"),
    ({'datasheet': {'gyro_arw_deg_per_sqrt_h': None}}, "figure 'gyro_arw_deg_per_sqrt_h' is missing"),
    ({'datasheet': {'gyro_arw_deg_per_sqrt_h': -1.0}}, "'gyro_arw_deg_per_sqrt_h' = -1.0"),
    ({'datasheet': {'gyro_noise': 1.0}}, "unknown datasheet figure 'gyro_noise'"),
    ({'secondary_processing': {'gyro_arw_deg_per_sqrt_h': 0.1}}, 'which the datasheet sets'),
    ({'datasheet': None}, "has no 'datasheet'"),
])
def test_a_bad_profile_names_the_profile_and_the_parameter(tmp_path, changes, needle):
    f = _profile_file(tmp_path, **changes)
    with pytest.raises(ParameterError) as exc:
        _values(f)
    text = str(exc.value)
    assert f"profile '{f}'" in text and needle in text, text
    assert '\n' not in text


def test_an_unknown_profile_is_refused_naming_the_choices():
    with pytest.raises(ParameterError, match=r"'sensor_profile' = 'mems' is not one of .*consumer_mems"):
        primary_values(None, {'sensor_profile': 'mems'})
    with pytest.raises(ParameterError, match='no such profile file'):
        primary_values(None, {'sensor_profile': '/nonexistent/imu.yaml'})


# --------------------------------------------------------------------------- known calibration

def test_known_calibration_identity_passes_the_arrays_unchanged():
    cal = KnownCalibration()
    w, a = np.ones((4, 3)), np.ones((4, 3))
    out_w, out_a = cal.apply(w, a)
    assert cal.identity and out_w is w and out_a is a


def test_known_calibration_inverts_bias_and_scale_factor():
    rng = np.random.default_rng(3)
    w_true, f_true = rng.normal(size=(100, 3)), rng.normal(size=(100, 3)) * 9.8
    b_g, s_g = np.array([1e-4, -2e-4, 3e-5]), np.array([1e-3, -5e-4, 2e-4])
    b_a, s_a = np.array([0.01, -0.02, 0.005]), np.array([2e-3, 1e-3, -1e-3])
    cal = KnownCalibration(b_g, s_g, b_a, s_a)
    w_c, f_c = cal.apply(w_true * (1 + s_g) + b_g, f_true * (1 + s_a) + b_a)
    np.testing.assert_allclose(w_c, w_true, rtol=0, atol=1e-14)
    np.testing.assert_allclose(f_c, f_true, rtol=0, atol=1e-13)
    with pytest.raises(ValueError, match='scale-factor'):
        KnownCalibration(gyro_scale_factor_b=(-1.0, 0.0, 0.0))


def test_calibration_parameters_reach_the_input_path_per_message_and_in_arrays():
    values = primary_values(None, {'gyro_bias_b_deg_per_h': [36.0, -72.0, 0.0],
                                   'accel_bias_b_ug': [1000.0, 0.0, -500.0],
                                   'gyro_scale_factor_b_ppm': [100.0, 0.0, 0.0]})
    n = 50
    t = 1_000_000_000 + np.arange(n, dtype=np.int64) * 1_000_000
    w = np.full((n, 3), 0.01)
    a = np.tile([0.0, 0.0, 9.8], (n, 1))
    batch = primary_input_path(values).process(t, w, a)
    path = primary_input_path(values)
    one = [r for k in range(n) for r in path.push(int(t[k]), w[k], a[k])[1]]
    np.testing.assert_array_equal(np.array([r[3] for r in one]), batch.rate_b)
    np.testing.assert_array_equal(np.array([r[4] for r in one]), batch.accel_b)
    want_w = (0.01 - np.radians([36.0, -72.0, 0.0]) / 3600.0) / np.array([1.0001, 1.0, 1.0])
    np.testing.assert_allclose(batch.rate_b[0], want_w, rtol=1e-15)
    np.testing.assert_allclose(batch.accel_b[0], np.array([0, 0, 9.8]) - np.array([1000, 0, -500])
                               * 1e-6 * 9.80665, rtol=1e-15)
    assert math.isclose(values['gyro_bias_b_deg_per_h'][0], 36.0)


# ---------------------------------------------------------------------------------- tools

@pytest.mark.slow
def test_simulate_and_process_take_the_profile(tmp_path, capsys):
    import json

    from limu_damping.cli.main import main
    from limu_damping.io.bag import BagReader
    from limu_damping.params.exit_codes import NO_OUTPUT
    raw, out = tmp_path / 'raw', tmp_path / 'out'
    assert main(['simulate', '--scenario', 'static', '--duration', '3', '--sensor-profile',
                 'consumer_mems', '--out', str(raw), '--no-progress']) == 0
    with BagReader(raw) as r:
        assert r.topics['/limu/imu/raw'].count == 300                # 100 Hz
        sim = json.loads(r.custom_data['limu_damping.simulator_params'])
    assert sim['sensor_profile'] == 'consumer_mems'
    # 3 s never align (exit NO_OUTPUT); the output still records both levels' parameters
    assert main(['process', str(raw), '--out', str(out), '--quiet', '--no-variants',
                 '--sensor-profile', 'consumer_mems', '--set', 'primary.K_omega=0.5']) == NO_OUTPUT
    with BagReader(out) as r:
        doc = json.loads(r.custom_data['limu_damping.processing'])
    assert doc['primary']['sensor_profile'] == doc['secondary']['sensor_profile'] == 'consumer_mems'
    assert doc['primary']['K_omega'] == 0.5 and doc['primary']['imu_rate_hz'] == 100.0
    capsys.readouterr()
    assert main(['simulate', '--duration', '1', '--sensor-profile', 'nope', '--out',
                 str(tmp_path / 'x'), '--no-progress']) == 2
    assert "'sensor_profile' = 'nope'" in capsys.readouterr().err


@pytest.mark.live
def test_the_nodes_take_the_profile_and_explicit_values_win():
    rclpy = pytest.importorskip('rclpy')
    from rclpy.parameter import Parameter

    from limu_damping.nodes.primary_processing import PrimaryProcessing
    from limu_damping.nodes.rlg_simulator import RlgSimulator
    from limu_damping.nodes.secondary_processing import SecondaryProcessing
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    nodes = []
    try:
        profile = Parameter('sensor_profile', value='industrial_mems')
        nodes.append(PrimaryProcessing(context=ctx, parameter_overrides=[
            profile, Parameter('K_omega', value=0.25)]))
        p = nodes[-1].params
        assert (p['imu_rate_hz'], p['window_length'], p['smoothing_bypass'], p['K_omega']) == \
            (0.0, 50, True, 0.25)
        nodes.append(SecondaryProcessing(context=ctx, parameter_overrides=[profile]))
        s = nodes[-1].params
        assert (s['nominal_imu_rate_hz'], s['alignment'], s['minor_per_major']) == (200.0, 'in_motion', 2)
        nodes.append(RlgSimulator(context=ctx, parameter_overrides=[
            Parameter('sensor_profile', value='consumer_mems'), Parameter('duration_s', value=2.0)]))
        assert nodes[-1].dt_ns == 10_000_000 and nodes[-1].params['gyro_arw_deg_per_sqrt_h'] == 0.3
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.shutdown(context=ctx)
