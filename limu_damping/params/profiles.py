"""Sensor profiles: one parameter, ``sensor_profile``, sets every value that depends on the IMU.

A profile is a YAML file in ``config/profiles/`` (or any path a user gives) with three parts:

* ``datasheet``: the sensor's figures in datasheet units (:data:`DATASHEET_SPECS`: deg/h, deg/sqrt(h),
  ug, m/s/sqrt(h), ppm, Hz). Each figure is mapped onto the parameters of every node that models it
  (:data:`DATASHEET_MAP`): the simulator's truth model, the primary's drift filter and the secondary's
  noise model get the same numbers, converted to their units;
* one block per node (``rlg_simulator``, ``primary_processing``, ``secondary_processing``) in the
  nodes' own parameter names: the processing choices the grade calls for (smoothing on or off and its
  window in seconds, ``smoothing_window_s``; spike rejection; drift compensation; stationarity and
  alignment thresholds; the filters' priors) and the simulated unit's own errors;
* ``description``: one line.

The layers, last wins: the ParamSpec tables (``config/<node>.yaml`` repeats them) <- the profile
<- a user's parameter file <- ``-p`` / ``--set``. So an explicit parameter overrides the profile, and
the default profile (``navigation_rlg``) sets the tables' own defaults (a test checks it value by
value). A bad value in a profile raises :class:`ParameterError` naming the profile and the parameter.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import yaml

from limu_damping.params.spec import ParameterError, ParamSpec, config_dir

__all__ = ['PROFILE_PARAM', 'DEFAULT_PROFILE', 'ProfileSpec', 'SENSOR_PROFILE_SPEC', 'DATASHEET_SPECS',
           'DATASHEET_MAP', 'Profile', 'profile_names', 'load_profile', 'profile_overlay',
           'PROFILE_NODES']

PROFILE_PARAM = 'sensor_profile'
DEFAULT_PROFILE = 'navigation_rlg'
#: nodes a profile may have a block for
PROFILE_NODES = ('rlg_simulator', 'primary_processing', 'secondary_processing')
#: primary block only: the smoothing window in seconds, turned into ``window_length`` samples at the
#: node's explicit ``imu_rate_hz``, else at the profile's rate
WINDOW_S = 'smoothing_window_s'

G0 = 9.80665                                      # m/s^2 per g (conventional)
# (m/s/sqrt(h)) -> (ug/sqrt(Hz)): 1 m/s/sqrt(h) = 1/60 m/s/sqrt(s) = (1/60)/(1e-6 g0) ug/sqrt(Hz)
_UG_SQRT_HZ_PER_MPS_SQRT_H = 1.0 / 60.0 / (1e-6 * G0)


def profile_names() -> tuple[str, ...]:
    """The shipped profiles: the ``*.yaml`` files of ``config/profiles/``."""
    folder = config_dir() / 'profiles'
    return tuple(sorted(p.stem for p in folder.glob('*.yaml'))) if folder.is_dir() else ()


class ProfileSpec(ParamSpec):
    """A shipped profile's name or the path of a profile file (``.yaml``)."""

    def range_text(self) -> str:
        return ('one of ' + ', '.join(repr(n) for n in profile_names())
                + ' or the path of a profile file (.yaml)')

    def validate(self, value: Any) -> Any:
        where = f"parameter '{self.name}'"
        if not isinstance(value, str):
            raise ParameterError(f'{where} must be a string, got {value!r}')
        if value in profile_names():
            return value
        if value.endswith(('.yaml', '.yml')):
            if not Path(value).is_file():
                raise ParameterError(f'{where} = {value!r}: no such profile file')
            return value
        raise ParameterError(f'{where} = {value!r} is not {self.range_text()}')


SENSOR_PROFILE_SPEC = ProfileSpec(
    PROFILE_PARAM, DEFAULT_PROFILE,
    'Sensor profile (config/profiles/): sets the noise model, rate, smoothing, spike rejection, drift '
    'estimation and alignment thresholds for the IMU grade; a parameter set explicitly (parameter '
    'file, -p, --set) overrides it. navigation_rlg = the defaults listed here')

_P = ParamSpec
#: The datasheet figures of a profile (every one required), in datasheet units. Sign conventions:
#: per-axis values are along the body axes x forward, y left, z up (REP-103 FLU).
DATASHEET_SPECS = [
    _P('imu_rate_hz', 1000, 'IMU output rate, Hz (integer ns period)', low=1, high=100000),
    _P('gyro_bias_repeatability_deg_per_h', [0.1, 0.5], 'Turn-on bias, range of its magnitude '
       '[min, max], deg/h', low=0.0, high=1e5),
    _P('gyro_bias_instability_deg_per_h', 0.01, 'In-run bias (Gauss-Markov sigma), deg/h', low=0.0,
       high=1e5),
    _P('gyro_bias_correlation_s', 1800.0, 'Correlation time of the in-run bias, s', low=1.0,
       high=1e8),
    _P('gyro_arw_deg_per_sqrt_h', 0.003, 'Angle random walk, deg/sqrt(h)', low=0.0, high=100.0),
    _P('gyro_resolution_arcsec', 3.3, 'Angle quantum of the output (RLG pulse weight; a digital '
       "sensor's angle LSB), arcsec", low=0.0, low_open=True, high=3600.0),
    _P('gyro_range_deg_s', 400.0, 'Gyro full scale, deg/s', low=0.0, low_open=True),
    _P('accel_bias_repeatability_ug', 50.0, 'Accelerometer turn-on bias magnitude, ug', low=0.0),
    _P('accel_bias_instability_ug', 10.0, 'Accelerometer in-run bias (Gauss-Markov sigma), ug',
       low=0.0),
    _P('accel_bias_correlation_s', 600.0, 'Correlation time of the accelerometer in-run bias, s',
       low=1.0, high=1e8),
    _P('accel_vrw_mps_per_sqrt_h', 0.01177, 'Velocity random walk, m/s/sqrt(h) (1 m/s/sqrt(h) = '
       '1699.6 ug/sqrt(Hz))', low=0.0, high=100.0),
    _P('accel_range_g', 20.0, 'Accelerometer full scale, g', low=0.0, low_open=True),
]


def _sig(x: float, digits: int) -> float:
    """``x`` rounded to ``digits`` significant digits (datasheet figures carry 1-3)."""
    return float(f'{x:.{digits}g}')


#: datasheet figure -> [(node, parameter, conversion)]
DATASHEET_MAP = {
    # the primary measures its rate from the stamps (imu_rate_hz 0, auto): a profile does not set it
    'imu_rate_hz': [('rlg_simulator', 'imu_rate_hz', int),
                    ('secondary_processing', 'nominal_imu_rate_hz', float)],
    'gyro_bias_repeatability_deg_per_h': [('rlg_simulator', 'gyro_turn_on_drift_deg_per_h', list)],
    'gyro_bias_instability_deg_per_h': [('rlg_simulator', 'gyro_gm_sigma_deg_per_h', float),
                                        ('primary_processing', 'drift_gm_sigma_deg_per_h', float),
                                        ('secondary_processing', 'gyro_drift_gm_sigma_deg_per_h',
                                         float)],
    'gyro_bias_correlation_s': [('rlg_simulator', 'gyro_gm_tau_s', float),
                                ('primary_processing', 'drift_gm_tau_s', float),
                                ('secondary_processing', 'gyro_drift_tau_s', float)],
    'gyro_arw_deg_per_sqrt_h': [('rlg_simulator', 'gyro_arw_deg_per_sqrt_h', float),
                                ('primary_processing', 'arw_deg_per_sqrt_h', float),
                                ('secondary_processing', 'gyro_arw_deg_per_sqrt_h', float)],
    'gyro_resolution_arcsec': [('rlg_simulator', 'gyro_pulse_weight_arcsec', float),
                               ('primary_processing', 'angle_quantum_arcsec', float)],
    'gyro_range_deg_s': [('primary_processing', 'gyro_full_scale_deg_s', float),
                         ('secondary_processing', 'gyro_full_scale_deg_s', float)],
    'accel_bias_repeatability_ug': [('rlg_simulator', 'accel_bias_ug', float)],
    'accel_bias_instability_ug': [('rlg_simulator', 'accel_gm_sigma_ug', float),
                                  ('secondary_processing', 'accel_bias_gm_sigma_ug', float)],
    'accel_bias_correlation_s': [('rlg_simulator', 'accel_gm_tau_s', float),
                                 ('secondary_processing', 'accel_bias_tau_s', float)],
    'accel_vrw_mps_per_sqrt_h': [
        ('rlg_simulator', 'accel_vrw_ug_per_sqrt_hz', lambda x: _sig(x * _UG_SQRT_HZ_PER_MPS_SQRT_H, 4)),
        ('secondary_processing', 'accel_vrw_ug_per_sqrt_hz',
         lambda x: _sig(x * _UG_SQRT_HZ_PER_MPS_SQRT_H, 4))],
    'accel_range_g': [('primary_processing', 'accel_full_scale_mps2', lambda x: _sig(x * G0, 9)),
                      ('secondary_processing', 'accel_full_scale_mps2', lambda x: _sig(x * G0, 9))],
}


@dataclass(frozen=True)
class Profile:
    """A loaded profile: ``values[node]`` are its parameters for that node (datasheet figures mapped
    and the node's block), not yet validated against the node's table (:func:`profile_overlay`)."""

    name: str
    path: Path
    description: str
    datasheet: dict
    values: dict


def _path_of(name: str) -> Path:
    if name.endswith(('.yaml', '.yml')):
        return Path(name)
    return config_dir() / 'profiles' / f'{name}.yaml'


@functools.lru_cache(maxsize=32)
def _load(name: str, mtime: float) -> Profile:
    path = _path_of(name)
    where = f"profile '{name}' ({path})"
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ParameterError(f'{where}: cannot be read ({str(exc).splitlines()[0]})') from None
    if not isinstance(doc, dict):
        raise ParameterError(f'{where}: is not a mapping (description, datasheet, node blocks)')
    unknown = sorted(set(doc) - {'description', 'datasheet', *PROFILE_NODES})
    if unknown:
        raise ParameterError(f"{where}: unknown section '{unknown[0]}' (sections: description, "
                             f"datasheet, {', '.join(PROFILE_NODES)})")
    sheet = doc.get('datasheet')
    if not isinstance(sheet, dict):
        raise ParameterError(f"{where}: has no 'datasheet' mapping")
    table = {s.name: s for s in DATASHEET_SPECS}
    for key in sheet:
        if key not in table:
            raise ParameterError(f"{where}: unknown datasheet figure '{key}' "
                                 f"(known: {', '.join(table)})")
    datasheet = {}
    for key, spec in table.items():
        if key not in sheet:
            raise ParameterError(f"{where}: datasheet figure '{key}' is missing ({spec.description})")
        try:
            datasheet[key] = spec.validate(sheet[key])
        except ParameterError as exc:
            raise ParameterError(f'{where}: datasheet {exc}') from None
    values: dict[str, dict] = {node: {} for node in PROFILE_NODES}
    for key, targets in DATASHEET_MAP.items():
        for node, param, convert in targets:
            v = datasheet[key]
            values[node][param] = [float(x) for x in v] if convert is list else convert(v)
    for node in PROFILE_NODES:
        block = doc.get(node) or {}
        if not isinstance(block, dict):
            raise ParameterError(f"{where}: section '{node}' is not a mapping of parameters")
        clash = sorted(set(block) & set(values[node]))
        if clash:
            raise ParameterError(f"{where}: '{node}' sets '{clash[0]}', which the datasheet sets")
        values[node].update(block)
    return Profile(name=name, path=path, description=str(doc.get('description', '')).strip(),
                   datasheet=datasheet, values=values)


def load_profile(name: str) -> Profile:
    """The profile ``name`` (a shipped name or a path); :class:`ParameterError` names the problem."""
    SENSOR_PROFILE_SPEC.validate(name)
    path = _path_of(name)
    return _load(name, path.stat().st_mtime)


def profile_overlay(name: str, node: str, table: Mapping[str, ParamSpec],
                    explicit: Mapping[str, Any] = ()) -> dict[str, Any]:
    """The values profile ``name`` gives the parameters of ``node`` (``table``: its specs by name),
    validated; ``explicit``: the values set explicitly (they win over the profile, and an explicit
    ``imu_rate_hz`` sizes the smoothing window). A parameter the node's table does not have is an
    error naming the profile."""
    profile = load_profile(name)
    where = f"profile '{name}' ({profile.path})"
    wanted = dict(profile.values.get(node, {}))
    out: dict[str, Any] = {}
    if WINDOW_S in wanted:
        window_s = wanted.pop(WINDOW_S)
        if isinstance(window_s, bool) or not isinstance(window_s, (int, float)) or not window_s > 0:
            raise ParameterError(f"{where}: parameter '{WINDOW_S}' of '{node}' must be a number > 0 "
                                 f'(s), got {window_s!r}')
        # the window in samples at an explicit rate, else at the profile's (the node's own rate is
        # measured from the stamps only when it runs)
        rate = dict(explicit).get('imu_rate_hz') or profile.datasheet['imu_rate_hz']
        if 'window_length' in table:
            out['window_length'] = max(3, int(round(float(window_s) * float(rate))))
    for param, value in wanted.items():
        spec = table.get(param)
        if spec is None:
            raise ParameterError(f"{where}: '{node}' has no parameter '{param}'")
        try:
            out[param] = spec.validate(value)
        except ParameterError as exc:
            raise ParameterError(f'{where}: {exc}') from None
    if 'window_length' in out:
        try:
            out['window_length'] = table['window_length'].validate(out['window_length'])
        except ParameterError as exc:
            raise ParameterError(f"{where}: '{WINDOW_S}' gives {exc}") from None
    return out
