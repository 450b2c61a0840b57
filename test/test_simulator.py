"""Simulator: determinism, chunk invariance, grids and interfaces, parameter validation."""
import dataclasses

import numpy as np
import pytest

from limu_damping.core.sim.simulator import Simulator, concat, simulate_all
from limu_damping.params.simulator import SIMULATOR_SPECS, simulator_config
from limu_damping.params.spec import ParameterError, config_dir, load_yaml_params, resolve


def _equal(a, b):
    if a is None or b is None:
        return a is b
    if dataclasses.is_dataclass(a) and not hasattr(a, 'dtype'):
        return all(_equal(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    return np.array_equal(a, b)


@pytest.mark.parametrize('scenario', ['static', 'turntable', 'vehicle'])
def test_chunk_size_does_not_change_the_numbers(scenario):
    cfg = simulator_config({'scenario': scenario, 'duration_s': 45.0, 'seed': 4, 'gps_rate_hz': 10.0,
                       'vehicle_initial_stationary_s': 5.0, 'turntable_dwell_s': 5.0,
                       'gyro_ripple_arcsec': 1.0, 'gyro_warmup_deg_per_h': 1.0})
    one = simulate_all(cfg, full_rate_truth=True)
    sim = Simulator(cfg, full_rate_truth=True)
    rng = np.random.default_rng(0)
    parts = []
    while (c := sim.next_chunk(int(rng.choice([1, 7, 100, 1000, 23456])))) is not None:
        parts.append(c)
    assert sim.finished and sim.samples_done == 45000
    assert _equal(one, concat(parts))
    assert len(one.gps) > 0 and one.truth.t_ns.shape == (450,)


@pytest.mark.parametrize('scenario', ['static', 'vehicle'])
def test_internal_block_size_does_not_change_the_numbers(scenario):
    """Beyond the fixed-block guarantee: every stage is itself chunk-invariant, so a node may use
    small blocks (short generation stalls) and still get the bag writer's numbers."""
    cfg = simulator_config({'scenario': scenario, 'duration_s': 30.0, 'seed': 2, 'gps_rate_hz': 10.0,
                       'vehicle_initial_stationary_s': 5.0, 'gps_outlier_probability': 0.3})
    ref = Simulator(cfg, full_rate_truth=True).next_chunk(30000)
    for block in (1000, 777):
        assert _equal(ref, Simulator(cfg, full_rate_truth=True, block_samples=block).next_chunk(30000))


def test_same_seed_same_output_other_seed_differs():
    cfg = simulator_config({'duration_s': 20.0, 'seed': 8, 'scenario': 'vehicle'})
    a, b = simulate_all(cfg), simulate_all(cfg)
    assert _equal(a, b)
    c = simulate_all(simulator_config({'duration_s': 20.0, 'seed': 9, 'scenario': 'vehicle'}))
    assert not np.array_equal(a.imu.dtheta_b, c.imu.dtheta_b)
    assert not np.array_equal(a.gps.lla, c.gps.lla)


def test_noise_sources_are_independent_streams():
    """Switching one source off leaves the others' numbers unchanged (one generator per source)."""
    base = {'duration_s': 10.0, 'seed': 3}
    a = simulate_all(simulator_config(base), full_rate_truth=True)
    b = simulate_all(simulator_config({**base, 'gyro_arw_deg_per_sqrt_h': 0.0}), full_rate_truth=True)
    np.testing.assert_array_equal(a.imu.dv_b, b.imu.dv_b)
    np.testing.assert_array_equal(a.full.gyro_drift_b, b.full.gyro_drift_b)
    np.testing.assert_array_equal(a.gps.lla, b.gps.lla)


def test_grids_and_interface_fields():
    cfg = simulator_config({'duration_s': 12.5, 'truth_rate_hz': 20.0, 'gps_rate_hz': 2.0,
                       'gps_outage_windows_s': [0.0, 0.0]})
    sim = Simulator(cfg)
    assert sim.duration_s == 12.5 and sim.imu_rate_hz == 1000.0 and sim.dt_ns == 1_000_000
    np.testing.assert_allclose(sim.lla0, [np.deg2rad(55.75), np.deg2rad(37.62), 150.0])
    run = sim.next_chunk(10 ** 9)
    assert sim.next_chunk(10) is None
    np.testing.assert_array_equal(run.imu.t_ns, np.arange(1, 12501) * 1_000_000)
    assert run.imu.t_ns.dtype == np.int64
    np.testing.assert_array_equal(run.truth.t_ns, np.arange(1, 251) * 50_000_000)
    np.testing.assert_array_equal(run.gps.t_ns, np.arange(1, 26) * 500_000_000)
    assert run.imu.dtheta_b.shape == run.imu.dv_b.shape == (12500, 3)
    for name, width in [('lla', 3), ('vel_n', 3), ('quat_nb', 4), ('angle_b', 3),
                        ('gyro_drift_b', 3), ('accel_bias_b', 3)]:
        assert getattr(run.truth, name).shape == (250, width), name
    assert run.truth.stationary.dtype == bool and run.truth.stationary.all()
    assert run.gps.sigma_pos_enu.shape == (25, 3) and run.gps.outlier.dtype == bool
    lla, vel, quat = sim.initial_state()
    np.testing.assert_allclose(lla, sim.lla0)
    gyro_var, accel_var = sim.imu_noise_variances()
    assert gyro_var > 0 and accel_var > 0


def test_yaml_file_lists_every_parameter_with_the_defaults():
    from limu_damping.params.simulator import NODE_ONLY, simulator_values
    params = load_yaml_params(config_dir() / 'simulator.yaml', 'rlg_simulator')
    assert set(params) == {s.name for s in SIMULATOR_SPECS} | set(NODE_ONLY)
    from limu_damping.params.topics import bag_names
    # the offline tools' values: the topics as the bag names them
    assert simulator_values() == bag_names(resolve(SIMULATOR_SPECS))


@pytest.mark.parametrize('name,value', [
    ('imu_rate_hz', -1000), ('gps_rate_hz', -1.0), ('truth_rate_hz', 0.0), ('scenario', 'boat'),
    ('gyro_pulse_weight_arcsec', 0.0), ('duration_s', -5.0), ('gps_outlier_probability', 1.5),
    ('gyro_gm_tau_s', 0.0), ('gyro_turn_on_drift_deg_per_h', [0.5, 0.1]),
    ('gps_outage_windows_s', [600.0, 60.0, 1800.0]), ('gps_rate_hz', 3.0), ('truth_rate_hz', 7.0),
    ('imu_rate_hz', 999), ('gyro_scale_factor_ppm', [1.0, 2.0]), ('seed', 1.5)])
def test_bad_parameters_raise_parameter_error_naming_the_parameter(name, value):
    with pytest.raises(ParameterError, match=name):
        simulator_config({name: value})


def test_unknown_parameter_is_rejected():
    with pytest.raises(ParameterError, match='gyro_arw_deg_per_h'):
        simulator_config({'gyro_arw_deg_per_h': 0.003})


def test_simulator_config_converts_units_to_si():
    cfg = simulator_config({'gyro_arw_deg_per_sqrt_h': 0.003, 'gyro_pulse_weight_arcsec': 3.3,
                            'accel_bias_ug': 50.0, 'gyro_gm_sigma_deg_per_h': 0.01, 'heading_deg': 90.0})
    assert cfg.gyro.arw_rad_sqrt_s == pytest.approx(np.deg2rad(0.003) / 60.0, rel=1e-14)
    assert cfg.gyro.pulse_weight_rad == pytest.approx(np.deg2rad(3.3 / 3600.0), rel=1e-14)
    assert cfg.accel.turn_on_bias_mps2 == pytest.approx(50e-6 * 9.80665, rel=1e-14)
    assert cfg.gyro.gm_sigma_rad_s == pytest.approx(np.deg2rad(0.01) / 3600.0, rel=1e-14)
    assert cfg.trajectory.heading_rad == pytest.approx(np.pi / 2)
    assert cfg.gps.outage_windows_s == ((600.0, 60.0), (1800.0, 300.0))
    assert cfg.gps.step_windows_s == ()


def test_heading_parameter_points_body_x():
    """Heading 90 deg (clockwise from North) puts body x East: the x gyro sees no Earth rate."""
    cfg = simulator_config({'duration_s': 1.0, 'heading_deg': 90.0, 'gps_enabled': False})
    run = simulate_all(cfg, full_rate_truth=True)
    w = run.full.dtheta_b[0] * 1000.0
    assert abs(w[0]) < 1e-18 and w[1] > 4e-5          # y = North: Omega cos(lat)
