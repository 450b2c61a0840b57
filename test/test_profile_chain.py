"""Per sensor profile: simulate -> process -> evaluate through the default path.

Each profile's bag is simulated at the profile's own rate with its own error model and processed with
nothing set but ``--sensor-profile``. The vehicle starts after a short rest, so every profile aligns
in motion, by the GPS-velocity fit within its first window (measured: 13-16 s). The navigation must
stay within bounds derived from the profile's noise and the simulated GPS, and the primary level must
either improve the stream or be bypassed by the profile: the same bag processed again with the
primary level off (``smoothing_bypass`` true, ``K_omega`` 0: the secondary on the raw increments) is
never better.

Bounds (the simulator's GPS: fixes and velocities every T = 1 s, sigma_h = 2.5 m per horizontal
axis, sigma_v = 0.05 m/s per axis; the profile's accelerometer in-run bias b_a and VRW, gyro in-run
bias b_g and ARW N, accepted in-motion heading sigma s_psi): the navigation is at least as good as
the GPS alone and the heading at least as good as the alignment accepted, each grown by what the
profile's noise adds over one interval without the observation.

* horizontal position RMS <= sqrt(2) sigma_h + (b_a + g * 1 mrad) T^2 / 2: the RMS of the fixes
  themselves, plus the INS error grown between two fixes from the accelerometer bias and a 1 mrad
  tilt (below 1 cm);
* velocity RMS (3-D) <= sqrt(3) sigma_v + VRW sqrt(T) + (b_a + g * 1 mrad) T: the RMS of the GPS
  velocities, plus the INS growth over one fix interval;
* heading RMS <= sqrt(s_psi^2 + (b_g T_c)^2 + N^2 T_c) with T_c = 60 s: the alignment's accepted
  one-sigma, then the heading drift over a minute without heading observability (straight driving).

Raw against corrected: the corrected stream may be worse than the raw one by no more than 5 % (and
1 cm, 1 mm/s, 0.01 deg: rounding-level differences of the two passes); with the primary level bypassed
both passes must agree to 1e-9.
"""
from __future__ import annotations

import json
import math

import pytest
import yaml

from limu_damping.cli.main import main
from limu_damping.io.bag import BagReader
from limu_damping.offline.process import PROCESSING_KEY
from limu_damping.params.profiles import load_profile
from limu_damping.params.simulator import SIMULATOR_SPECS

pytestmark = [pytest.mark.slow]

DURATION_S = 200
SEEDS = {'navigation_rlg': 11, 'tactical_fog': 12, 'industrial_mems': 13, 'consumer_mems': 14}
G = 9.80665
_GPS = {s.name: s.default for s in SIMULATOR_SPECS}          # no profile sets the GPS
GPS_T_S = 1.0 / _GPS['gps_rate_hz']
SIGMA_H_M, SIGMA_V_MPS = _GPS['gps_pos_sigma_h_m'], _GPS['gps_vel_sigma_mps']
T_C_S = 60.0
#: raw vs corrected: the corrected stream may not be worse than this (relative, absolute)
NOT_WORSE = {'horizontal_rms_m': (0.05, 0.01), 'velocity_rms_mps': (0.05, 0.001),
             'heading_rms_deg': (0.05, 0.01)}


def _bounds(name: str) -> dict:
    p = load_profile(name)
    d = p.datasheet
    b_a = d['accel_bias_instability_ug'] * 1e-6 * G
    vrw = d['accel_vrw_mps_per_sqrt_h'] / 60.0                      # m/s/sqrt(s)
    b_g = d['gyro_bias_instability_deg_per_h'] / 3600.0              # deg/s
    n = d['gyro_arw_deg_per_sqrt_h'] / 60.0                          # deg/sqrt(s)
    s_psi = p.values['secondary_processing']['motion_alignment_heading_sigma_deg']
    da = b_a + G * 1e-3
    return {'horizontal_rms_m': math.sqrt(2) * SIGMA_H_M + 0.5 * da * GPS_T_S ** 2,
            'velocity_rms_mps': math.sqrt(3) * SIGMA_V_MPS + vrw * math.sqrt(GPS_T_S) + da * GPS_T_S,
            'heading_rms_deg': math.sqrt(s_psi ** 2 + (b_g * T_C_S) ** 2 + n ** 2 * T_C_S)}


def _run(tmp_path, name: str, extra=()) -> tuple[dict, dict]:
    tag = 'raw' if extra else 'default'
    out, js = tmp_path / f'{tag}_out', tmp_path / f'{tag}.json'
    assert main(['process', str(tmp_path / 'sim'), '--out', str(out), '--quiet', '--no-variants',
                 '--sensor-profile', name, *extra]) == 0
    assert main(['evaluate', str(out), '--json', str(js)]) == 0
    with BagReader(out) as r:
        doc = json.loads(r.custom_data[PROCESSING_KEY])
    return json.loads(js.read_text()), doc


def _profile_chain(tmp_path, name, capsys):
    sim_params = tmp_path / 'sim.yaml'
    # a short rest: every profile aligns in motion (the stationary aligner needs 60 s at rest)
    sim_params.write_text(yaml.safe_dump({'rlg_simulator': {'ros__parameters': {
        'vehicle_initial_stationary_s': 5.0}}}))
    assert main(['simulate', '--scenario', 'vehicle', '--duration', str(DURATION_S), '--seed',
                 str(SEEDS[name]), '--sensor-profile', name, '--params', str(sim_params),
                 '--out', str(tmp_path / 'sim'), '--no-progress']) == 0
    with BagReader(tmp_path / 'sim') as r:
        rate = load_profile(name).datasheet['imu_rate_hz']
        assert r.topics['/limu/imu/raw'].count == DURATION_S * rate
    corrected, doc = _run(tmp_path, name)
    capsys.readouterr()
    # the default path: the profile and nothing else
    assert doc['primary']['sensor_profile'] == doc['secondary']['sensor_profile'] == name
    first = doc['alignment']['first']
    assert doc['alignment']['state'] == 'aligned' and first['stationary'] is False, first
    # the velocity fit (the drift estimated with the attitude) within its first window; the GPS
    # course is only the last resort of a window without heading
    assert first['method'] == 'velocity_integration' and first['restarts']['unobservable'] == 0, first
    assert first['duration_s'] <= 60.0 + 1e-6, first
    m = {k.split('.', 1)[1]: v for k, v in corrected.items() if k.startswith('secondary.')}
    for metric, bound in _bounds(name).items():
        assert m[metric] <= bound, (name, metric, m[metric], bound)
    raw, _ = _run(tmp_path, name, ['--set', 'smoothing_bypass=true', '--set', 'K_omega=0'])
    r = {k.split('.', 1)[1]: v for k, v in raw.items() if k.startswith('secondary.')}
    bypassed = doc['primary']['smoothing_bypass'] and doc['primary']['K_omega'] == 0.0
    if bypassed:
        # bypassed by the profile: the secondary saw the raw increments
        for metric in NOT_WORSE:
            assert m[metric] == pytest.approx(r[metric], rel=1e-9), (name, metric)
        return
    for metric, (rel, abs_) in NOT_WORSE.items():
        assert m[metric] <= r[metric] * (1 + rel) + abs_, (name, metric, m[metric], r[metric])


@pytest.mark.parametrize('name', sorted(SEEDS))
def test_profile_default_path_aligns_in_motion_navigates_within_bounds(tmp_path, name, capsys):
    _profile_chain(tmp_path, name, capsys)
