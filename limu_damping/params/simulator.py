"""Parameters of the simulator (node ``rlg_simulator`` and ``limu-damping simulate``).

Names carry their units (deg/h, arcsec, ug, ppm at this edge); :func:`simulator_config` validates
values against :data:`SIMULATOR_SPECS` and converts them into the frozen :class:`SimulatorConfig` in SI
units, the only form :class:`limu_damping.core.sim.simulator.Simulator` takes (the topic, frame and
publishing parameters concern the node and the bag writer and stay out of it). Window lists are flat
``[start_s, duration_s, start_s, duration_s, ...]`` (ROS parameters cannot be nested lists); a window of
duration 0 is ignored, so ``[0.0, 0.0]`` means "none".
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from limu_damping.params.lifetime import start_specs
from limu_damping.params.profiles import SENSOR_PROFILE_SPEC
from limu_damping.params.spec import ParameterError, ParamSpec, load_params, resolve

__all__ = ['SIMULATOR_SPECS', 'NODE_SPECS', 'NODE_ONLY', 'simulator_values', 'WindowListSpec', 'NODE_NAME',
           'SimulatorConfig', 'TrajectoryConfig',
           'StaticConfig', 'TurntableConfig', 'VehicleConfig', 'GyroConfig', 'AccelConfig', 'GpsConfig',
           'simulator_config', 'DEG_PER_H', 'ARCSEC', 'UG']

NODE_NAME = 'rlg_simulator'

DEG_PER_H = math.pi / 180.0 / 3600.0              # rad/s per deg/h
DEG_PER_SQRT_H = math.pi / 180.0 / 60.0           # rad/sqrt(s) per deg/sqrt(h)
ARCSEC = math.pi / 180.0 / 3600.0                 # rad per arcsec
G0 = 9.80665                                      # m/s^2 per g (conventional)
UG = 1e-6 * G0                                    # m/s^2 per micro-g
PPM = 1e-6



class WindowListSpec(ParamSpec):
    """A flat list of ``[start_s, duration_s]`` pairs of any (even) length, each number in range."""

    def validate(self, value: Any) -> Any:
        where = f"parameter '{self.name}'"
        if not isinstance(value, (list, tuple)):
            raise ParameterError(f'{where} must be a list of [start_s, duration_s] pairs, got {value!r}')
        out = [self._number(v, float, where) for v in value]
        if len(out) % 2:
            raise ParameterError(f'{where} must hold [start_s, duration_s] pairs, got {len(out)} numbers')
        for v in out:
            self._check_range(v, where)
        return out


_P = ParamSpec
SIMULATOR_SPECS = [
    SENSOR_PROFILE_SPEC,
    # run
    _P('scenario', 'static', 'Trajectory: static bench, turntable indexing or vehicle drive',
       choices=('static', 'turntable', 'vehicle')),
    _P('duration_s', 3600.0, 'Simulated duration, s (the node treats 0 as unbounded)', low=0.0),
    _P('seed', 1, 'Seed of every random source (same seed, bit-identical output)', low=0),
    _P('imu_rate_hz', 1000, 'IMU sample rate, Hz (must give an integer ns period)', low=0,
       low_open=True, high=100000),
    _P('truth_rate_hz', 10.0, 'Rate of the truth topics, Hz (must divide imu_rate_hz)', low=0.0,
       low_open=True),
    _P('real_time_factor', 1.0, 'Simulated seconds per wall second; 0 = as fast as subscribers accept',
       low=0.0, read_only=False),
    _P('publish_batch', 10, 'IMU samples published per timer tick (node)', low=1, high=1000),
    # site and attitude
    _P('lat0_deg', 55.75, 'Start latitude, deg (the paper bench: Moscow)', low=-89.0, high=89.0),
    _P('lon0_deg', 37.62, 'Start longitude, deg', low=-180.0, high=180.0),
    _P('alt0_m', 150.0, 'Start ellipsoidal height, m', low=-1000.0, high=10000.0),
    _P('heading_deg', 0.0, 'Initial heading of body x, clockwise from North, deg', low=-360.0,
       high=360.0),
    _P('static_roll_deg', 0.0, 'Static scenario: constant roll (REP-103 ENU/FLU, Z-Y-X: '
       'right-handed about body x forward, positive = right side down), deg', low=-90.0, high=90.0),
    _P('static_pitch_deg', 0.0, 'Static scenario: constant pitch (REP-103 ENU/FLU, Z-Y-X: '
       'right-handed about body y left, positive = nose down), deg', low=-89.0, high=89.0),
    _P('turntable_step_deg', 90.0, 'Turntable: rotation per index step about body z, deg',
       low=-360.0, high=360.0),
    _P('turntable_rotate_s', 4.0, 'Turntable: duration of one rotation (raised-cosine rate), s',
       low=0.0, low_open=True),
    _P('turntable_dwell_s', 60.0, 'Turntable: stationary dwell before each rotation, s', low=0.0),
    _P('vehicle_max_speed_mps', 20.0, 'Vehicle: maximum speed, m/s', low=0.0, low_open=True,
       high=100.0),
    _P('vehicle_max_accel_mps2', 1.5, 'Vehicle: peak longitudinal acceleration, m/s^2', low=0.0,
       low_open=True, high=10.0),
    _P('vehicle_max_yaw_rate_deg_s', 15.0, 'Vehicle: peak yaw rate, deg/s', low=0.0, low_open=True,
       high=90.0),
    _P('vehicle_max_lat_accel_mps2', 2.0, 'Vehicle: peak lateral acceleration in turns, m/s^2',
       low=0.0, low_open=True, high=10.0),
    _P('vehicle_initial_stationary_s', 120.0, 'Vehicle: rest at the start (alignment), s', low=1.0),
    _P('vehicle_body_rock_deg', 0.5, 'Vehicle: roll/pitch rocking amplitude at max speed, deg',
       low=0.0, high=10.0),
    # gyros
    _P('gyro_turn_on_drift_deg_per_h', [0.1, 0.5],
       'Turn-on drift magnitude range [min, max], deg/h: drawn uniformly per axis, random sign',
       low=0.0, high=36000.0),
    _P('gyro_turn_on_drift_explicit', False,
       'Use gyro_turn_on_drift_b_deg_per_h instead of drawing the turn-on drift'),
    _P('gyro_turn_on_drift_b_deg_per_h', [0.3, -0.2, 0.4],
       'Explicit signed turn-on drift per body axis x, y, z (FLU, REP-103; positive = a rate '
       'reading above the true rate about the axis, right-handed), deg/h (if '
       'gyro_turn_on_drift_explicit)', low=-36000.0, high=36000.0),
    _P('gyro_gm_sigma_deg_per_h', 0.01, 'Gauss-Markov drift stationary sigma, deg/h', low=0.0),
    _P('gyro_gm_tau_s', 1800.0, 'Gauss-Markov drift correlation time, s', low=0.0, low_open=True),
    _P('gyro_warmup_deg_per_h', 0.0, 'Warm-up transient amplitude (random sign per axis), deg/h',
       low=0.0),
    _P('gyro_warmup_tau_s', 300.0, 'Warm-up transient time constant, s', low=0.0, low_open=True),
    _P('gyro_arw_deg_per_sqrt_h', 0.003, 'Angle random walk N, deg/sqrt(h)', low=0.0),
    _P('gyro_pulse_weight_arcsec', 3.3, 'Pulse weight (quantum) of the accumulated angle, arcsec',
       low=0.0, low_open=True, high=3600.0),
    _P('gyro_random_readout', True,
       'Dithered (alternating-bias) readout randomizes the quantizer phase u per sample'),
    _P('gyro_readout_offset', 0.5, 'Constant quantizer phase u when the readout is not randomized',
       low=0.0, high=1.0, high_open=True),
    _P('gyro_ripple_arcsec', 0.0, 'Bias-switching ripple amplitude on the angle (0 = off), arcsec',
       low=0.0),
    _P('gyro_ripple_hz', 400.0, 'Bias-switching ripple (square wave) frequency, Hz', low=0.0,
       low_open=True),
    _P('gyro_scale_factor_ppm', [10.0, -5.0, 5.0], 'Gyro scale-factor errors x, y, z, ppm',
       low=-1e5, high=1e5),
    _P('gyro_misalignment_arcsec', [5.0, -3.0, 4.0, -6.0, 2.0, 3.0],
       'Gyro misalignment xy, xz, yx, yz, zx, zy (sensor axis i to body axis j), arcsec',
       low=-3600.0, high=3600.0),
    # accelerometers
    _P('accel_bias_ug', 50.0, 'Accelerometer turn-on bias magnitude (random sign per axis), ug',
       low=0.0),
    _P('accel_gm_sigma_ug', 10.0, 'Accelerometer Gauss-Markov bias sigma, ug', low=0.0),
    _P('accel_gm_tau_s', 600.0, 'Accelerometer Gauss-Markov correlation time, s', low=0.0,
       low_open=True),
    _P('accel_vrw_ug_per_sqrt_hz', 20.0, 'Velocity random walk, ug/sqrt(Hz)', low=0.0),
    _P('accel_scale_factor_ppm', [50.0, -30.0, 40.0], 'Accelerometer scale-factor errors, ppm',
       low=-1e5, high=1e5),
    _P('accel_misalignment_arcsec', [10.0, -8.0, 6.0, -5.0, 7.0, -9.0],
       'Accelerometer misalignment xy, xz, yx, yz, zx, zy, arcsec', low=-3600.0, high=3600.0),
    # GPS
    _P('gps_enabled', True, 'Simulate the GPS receiver'),
    _P('gps_rate_hz', 1.0, 'GPS fix rate, Hz (must divide imu_rate_hz)', low=0.0, low_open=True,
       high=100.0),
    _P('gps_pos_sigma_h_m', 2.5, 'Horizontal position noise sigma per axis (white + GM), m', low=0.0),
    _P('gps_pos_sigma_v_m', 4.0, 'Vertical position noise sigma (white + GM), m', low=0.0),
    _P('gps_pos_gm_fraction', 0.5, 'Share of the position noise variance that is Gauss-Markov',
       low=0.0, high=1.0),
    _P('gps_pos_gm_tau_s', 60.0, 'Position Gauss-Markov correlation time, s', low=0.0,
       low_open=True),
    _P('gps_vel_sigma_mps', 0.05, 'Velocity noise sigma per ENU axis, m/s', low=0.0),
    _P('gps_outlier_probability', 0.03, 'Probability of an outlier per fix', low=0.0, high=1.0),
    _P('gps_outlier_magnitude_m', 30.0, 'Outlier size (random 3-D direction), m', low=0.0),
    WindowListSpec('gps_step_windows_s', [0.0, 0.0],
       'Position steps as flat [start_s, duration_s, ...]; duration 0 = none', low=0.0),
    _P('gps_step_magnitude_enu_m', [20.0, 0.0, 0.0], 'Position offset during a step, ENU, m',
       low=-1e6, high=1e6),
    WindowListSpec('gps_outage_windows_s', [600.0, 60.0, 1800.0, 300.0],
       'Outages (no message sent) as flat [start_s, duration_s, ...]; duration 0 = none', low=0.0),
    _P('gps_lever_arm_b_m', [0.0, 0.0, 0.0], 'Antenna position in the body frame (FLU), m',
       low=-100.0, high=100.0),
    # topics and frames (node and bag writer)
    _P('imu_topic', 'imu/raw', 'IMU output topic (sensor_msgs/Imu)'),
    _P('gps_fix_topic', 'gps/fix', 'GPS fix topic (sensor_msgs/NavSatFix)'),
    _P('gps_vel_topic', 'gps/vel', 'GPS velocity topic (geometry_msgs/TwistWithCovarianceStamped)'),
    _P('truth_odometry_topic', 'truth/odometry', 'Truth odometry topic (nav_msgs/Odometry)'),
    _P('truth_drift_topic', 'truth/drift', 'True gyro drift topic (Vector3Stamped, rad/s)'),
    _P('truth_accel_bias_topic', 'truth/accel_bias',
       'True accelerometer bias topic (Vector3Stamped, m/s^2)'),
    _P('truth_angle_topic', 'truth/angle',
       'True integral of omega_ib_b per axis (Vector3Stamped, rad)'),
    _P('publish_truth', True, 'Publish the truth topics'),
    _P('publish_clock', True, 'Publish /clock with the simulated time'),
    _P('frame_id', 'limu_link', 'IMU body frame id (FLU)'),
    _P('gps_frame_id', 'gps_link', 'GPS antenna frame id'),
    _P('world_frame_id', 'map', 'Local ENU frame id (origin at the start point)'),
]

#: Parameters of the live node only (QoS, start-up), listed in config/simulator.yaml with the rest;
#: the offline tools (``limu-damping simulate``, bag writing) ignore them (:func:`simulator_values`).
NODE_SPECS = [
    _P('qos_depth', 10000, 'History depth of the reliable writers of every topic: a KEEP_LAST '
       'writer drops samples a reader has not acknowledged once this many are newer, so it covers '
       "a reader that stalls for 10 s at 1 kHz, as the processing nodes' input queues", low=1,
       high=1000000),
    *start_specs(0.5),
]
NODE_ONLY = tuple(s.name for s in NODE_SPECS)


def _windows(values: Mapping[str, Any], name: str) -> tuple[tuple[float, float], ...]:
    flat = values[name]
    if len(flat) % 2:
        raise ParameterError(f"parameter '{name}' must hold [start_s, duration_s] pairs, "
                             f'got {len(flat)} numbers')
    return tuple((float(flat[i]), float(flat[i + 1])) for i in range(0, len(flat), 2)
                 if flat[i + 1] > 0.0)


def _divides(values: Mapping[str, Any], name: str) -> None:
    ratio = values['imu_rate_hz'] / values[name]
    if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
        raise ParameterError(f"parameter '{name}' = {values[name]!r} must divide imu_rate_hz = "
                             f"{values['imu_rate_hz']!r} (integer number of IMU samples)")


@dataclass(frozen=True)
class StaticConfig:
    """Static bench attitude."""

    roll_rad: float
    pitch_rad: float


@dataclass(frozen=True)
class TurntableConfig:
    """Turntable indexing about body z: dwell, then a raised-cosine rotation of ``step_rad``."""

    step_rad: float
    rotate_s: float
    dwell_s: float


@dataclass(frozen=True)
class VehicleConfig:
    """Vehicle drive: limits of the random speed and turn profile, rest at the start, body rocking."""

    max_speed_mps: float
    max_accel_mps2: float
    max_yaw_rate_rad_s: float
    max_lat_accel_mps2: float
    initial_stationary_s: float
    body_rock_rad: float             # roll/pitch rocking amplitude at the maximum speed


@dataclass(frozen=True)
class TrajectoryConfig:
    """The truth trajectory: ``scenario`` (static, turntable, vehicle) and its parameters."""

    scenario: str
    heading_rad: float               # initial heading of body x, clockwise from North
    static: StaticConfig
    turntable: TurntableConfig
    vehicle: VehicleConfig


@dataclass(frozen=True)
class GyroConfig:
    """Ring-laser gyro errors, per axis."""

    turn_on_range_rad_s: tuple       # (min, max) magnitude of the turn-on drift, drawn with a random sign
    turn_on_b_rad_s: tuple | None    # explicit signed turn-on drift per axis instead (None: drawn)
    gm_sigma_rad_s: float
    gm_tau_s: float
    warmup_rad_s: float              # warm-up transient amplitude (random sign per axis)
    warmup_tau_s: float
    arw_rad_sqrt_s: float
    pulse_weight_rad: float          # quantum of the accumulated angle
    random_readout: bool             # dithered readout: random quantizer phase per sample
    readout_offset: float            # constant quantizer phase otherwise, in [0, 1)
    ripple_rad: float                # bias-switching ripple amplitude on the angle (0: off)
    ripple_hz: float
    scale_factor: tuple              # relative scale-factor errors x, y, z
    misalignment_rad: tuple          # xy, xz, yx, yz, zx, zy


@dataclass(frozen=True)
class AccelConfig:
    """Accelerometer errors, per axis."""

    turn_on_bias_mps2: float         # magnitude, random sign per axis
    gm_sigma_mps2: float
    gm_tau_s: float
    vrw_mps_sqrt_s: float
    scale_factor: tuple
    misalignment_rad: tuple


@dataclass(frozen=True)
class GpsConfig:
    """GPS receiver: noise, outliers, position steps, outages, antenna lever arm."""

    enabled: bool
    rate_hz: float
    pos_sigma_h_m: float             # per horizontal axis, white + Gauss-Markov
    pos_sigma_v_m: float
    pos_gm_fraction: float           # share of the position noise variance that is Gauss-Markov
    pos_gm_tau_s: float
    vel_sigma_mps: float             # per ENU axis
    outlier_probability: float       # per fix
    outlier_magnitude_m: float
    step_windows_s: tuple            # ((start_s, duration_s), ...)
    step_magnitude_enu_m: tuple
    outage_windows_s: tuple          # ((start_s, duration_s), ...): no fix sent
    lever_arm_b_m: tuple             # antenna position in the body frame (FLU)


@dataclass(frozen=True)
class SimulatorConfig:
    """Everything :class:`~limu_damping.core.sim.simulator.Simulator` runs with, in SI units."""

    duration_s: float
    seed: int
    imu_rate_hz: float
    truth_rate_hz: float
    lla0: tuple                      # start (lat rad, lon rad, h m)
    trajectory: TrajectoryConfig
    gyro: GyroConfig
    accel: AccelConfig
    gps: GpsConfig


def simulator_config(values: Mapping[str, Any] | None = None) -> SimulatorConfig:
    """The simulator configuration from parameter values (:data:`SIMULATOR_SPECS` names; defaults for
    the rest), validated, in SI units.

    Raises
    ------
    ParameterError
        On an unknown name, a value out of range, or a combination the per-parameter ranges cannot
        express (rates that do not divide the IMU rate, odd-length window lists, an inverted drift
        range), naming the parameter.
    """
    v = resolve(SIMULATOR_SPECS, values)
    if (1e9 / v['imu_rate_hz']) % 1.0:
        raise ParameterError(f"parameter 'imu_rate_hz' = {v['imu_rate_hz']!r} must give an integer "
                             'number of nanoseconds per sample')
    _divides(v, 'truth_rate_hz')
    _divides(v, 'gps_rate_hz')
    lo, hi = v['gyro_turn_on_drift_deg_per_h']
    if lo > hi:
        raise ParameterError("parameter 'gyro_turn_on_drift_deg_per_h' must be [min, max] with "
                             f'min <= max, got {[lo, hi]!r}')
    deg = math.pi / 180.0
    return SimulatorConfig(
        duration_s=v['duration_s'], seed=v['seed'],
        imu_rate_hz=float(v['imu_rate_hz']), truth_rate_hz=v['truth_rate_hz'],
        lla0=(v['lat0_deg'] * deg, v['lon0_deg'] * deg, v['alt0_m']),
        trajectory=TrajectoryConfig(
            scenario=v['scenario'],
            heading_rad=v['heading_deg'] * deg,
            static=StaticConfig(roll_rad=v['static_roll_deg'] * deg, pitch_rad=v['static_pitch_deg'] * deg),
            turntable=TurntableConfig(step_rad=v['turntable_step_deg'] * deg,
                                      rotate_s=v['turntable_rotate_s'], dwell_s=v['turntable_dwell_s']),
            vehicle=VehicleConfig(
                max_speed_mps=v['vehicle_max_speed_mps'],
                max_accel_mps2=v['vehicle_max_accel_mps2'],
                max_yaw_rate_rad_s=v['vehicle_max_yaw_rate_deg_s'] * deg,
                max_lat_accel_mps2=v['vehicle_max_lat_accel_mps2'],
                initial_stationary_s=v['vehicle_initial_stationary_s'],
                body_rock_rad=v['vehicle_body_rock_deg'] * deg)),
        gyro=GyroConfig(
            turn_on_range_rad_s=(lo * DEG_PER_H, hi * DEG_PER_H),
            turn_on_b_rad_s=(tuple(x * DEG_PER_H for x in v['gyro_turn_on_drift_b_deg_per_h'])
                             if v['gyro_turn_on_drift_explicit'] else None),
            gm_sigma_rad_s=v['gyro_gm_sigma_deg_per_h'] * DEG_PER_H,
            gm_tau_s=v['gyro_gm_tau_s'],
            warmup_rad_s=v['gyro_warmup_deg_per_h'] * DEG_PER_H,
            warmup_tau_s=v['gyro_warmup_tau_s'],
            arw_rad_sqrt_s=v['gyro_arw_deg_per_sqrt_h'] * DEG_PER_SQRT_H,
            pulse_weight_rad=v['gyro_pulse_weight_arcsec'] * ARCSEC,
            random_readout=v['gyro_random_readout'],
            readout_offset=v['gyro_readout_offset'],
            ripple_rad=v['gyro_ripple_arcsec'] * ARCSEC, ripple_hz=v['gyro_ripple_hz'],
            scale_factor=tuple(x * PPM for x in v['gyro_scale_factor_ppm']),
            misalignment_rad=tuple(x * ARCSEC for x in v['gyro_misalignment_arcsec'])),
        accel=AccelConfig(
            turn_on_bias_mps2=v['accel_bias_ug'] * UG,
            gm_sigma_mps2=v['accel_gm_sigma_ug'] * UG, gm_tau_s=v['accel_gm_tau_s'],
            vrw_mps_sqrt_s=v['accel_vrw_ug_per_sqrt_hz'] * UG,
            scale_factor=tuple(x * PPM for x in v['accel_scale_factor_ppm']),
            misalignment_rad=tuple(x * ARCSEC for x in v['accel_misalignment_arcsec'])),
        gps=GpsConfig(
            enabled=v['gps_enabled'], rate_hz=v['gps_rate_hz'],
            pos_sigma_h_m=v['gps_pos_sigma_h_m'], pos_sigma_v_m=v['gps_pos_sigma_v_m'],
            pos_gm_fraction=v['gps_pos_gm_fraction'], pos_gm_tau_s=v['gps_pos_gm_tau_s'],
            vel_sigma_mps=v['gps_vel_sigma_mps'],
            outlier_probability=v['gps_outlier_probability'],
            outlier_magnitude_m=v['gps_outlier_magnitude_m'],
            step_windows_s=_windows(v, 'gps_step_windows_s'),
            step_magnitude_enu_m=tuple(v['gps_step_magnitude_enu_m']),
            outage_windows_s=_windows(v, 'gps_outage_windows_s'),
            lever_arm_b_m=tuple(v['gps_lever_arm_b_m'])),
    )


def simulator_values(params_file=None, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Validated :data:`SIMULATOR_SPECS` values for an offline tool: config/simulator.yaml <- the
    parameter file <- ``overrides``, the live node's own parameters (:data:`NODE_ONLY`) ignored."""
    return load_params(SIMULATOR_SPECS, NODE_NAME, 'simulator.yaml', params_file, overrides,
                       ignore=NODE_ONLY)
