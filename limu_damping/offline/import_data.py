"""``limu-damping import``: a bag in the package's layout from IMU and GNSS text files.

The bag holds what ``limu-damping simulate`` and the nodes' inputs hold (README, "Replaying your own
bag"): ``/limu/imu/raw`` (sensor_msgs/Imu, body FLU, average rates over the interval ending at the
stamp), ``/gps/fix`` (NavSatFix, degrees, covariance diag(σ²) in ENU) and, when the GNSS file has
velocity, ``/gps/vel`` (TwistWithCovarianceStamped, ENU). Frame ids are the simulator's defaults, so
an imported bag and a simulated one go through ``process`` alike. Bag time = header stamp = the
file's time (plus ``time_offset_s``).

Increments become rates by the interval rule the nodes use to turn them back
(:meth:`~limu_damping.io.text.series.ImuSeries.rates`): the interval from the previous stamp, or the
nominal one (``1 / imu_rate_hz``, default the median interval of the file) for the first sample and
across a gap longer than the primary's default ``gap_factor`` nominal intervals. What was read and
converted is stored in metadata.yaml ``custom_data`` under :data:`IMPORT_KEY`.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from limu_damping.io.bag import BagWriter
from limu_damping.io.text import csv_format, kfgins
from limu_damping.io.text.series import GnssSeries, ImuSeries

__all__ = ['IMPORT_KEY', 'FORMATS', 'read_inputs', 'write_import_bag', 'import_files',
           'bag_defaults', 'process_hint']

IMPORT_KEY = 'limu_damping.import'
FORMATS = ('kf-gins', 'csv')


def bag_defaults() -> dict:
    """Frame ids and topics of the simulator and the primary's gap rule: one source of defaults."""
    from limu_damping.params.primary import PRIMARY_SPECS
    from limu_damping.params.simulator import SIMULATOR_SPECS
    from limu_damping.params.topics import bag_names
    d = bag_names({s.name: s.default for s in list(SIMULATOR_SPECS)})
    d['gap_factor'] = next(s.default for s in PRIMARY_SPECS if s.name == 'gap_factor')
    return d


def read_inputs(fmt: str, imu_path, gnss_path=None, *, body_frame=None, nav_frame=None,
                time_offset_ns: int = 0) -> tuple[ImuSeries, GnssSeries | None, dict]:
    """Read the IMU (and GNSS) files of ``fmt``; returns the series and what was read."""
    if fmt == 'kf-gins':
        if body_frame or nav_frame:
            raise ValueError('the KF-GINS layout has fixed frames (body FRD, GNSS sigma NED); '
                             '--body-frame/--nav-frame are for the csv format')
        imu = kfgins.read_imu(imu_path, time_offset_ns)
        gnss = None if gnss_path is None else kfgins.read_gnss(gnss_path, time_offset_ns)
        info = {'imu': {'body_frame': 'FRD', 'gyro': 'dtheta_xyz_rad', 'accel': 'dv_xyz_m_s'},
                'gnss': {'nav_frame': 'NED', 'velocity': False} if gnss is not None else None}
    elif fmt == 'csv':
        imu, imu_info = csv_format.read_imu_csv(imu_path, body_frame, time_offset_ns)
        gnss, gnss_info = (None, None) if gnss_path is None else csv_format.read_gnss_csv(
            gnss_path, nav_frame, time_offset_ns)
        info = {'imu': imu_info, 'gnss': gnss_info}
    else:
        raise ValueError(f'unknown format {fmt!r} (known: {", ".join(FORMATS)})')
    return imu, gnss, info


def write_import_bag(imu: ImuSeries, gnss: GnssSeries | None, out, *, imu_rate_hz: float | None,
                     info: dict, overwrite: bool = False, compress: bool = False) -> dict:
    """Write ``out`` from the series (module docstring); returns the summary stored in metadata."""
    d = bag_defaults()
    if imu_rate_hz is not None and not imu_rate_hz > 0:
        raise ValueError(f'--imu-rate must be > 0 Hz, got {imu_rate_hz}')
    nominal_dt_ns = (int(round(1e9 / imu_rate_hz)) if imu_rate_hz else imu.median_interval_ns())
    gap_ns = int(round(d['gap_factor'] * nominal_dt_ns))
    rate_w, rate_f = imu.rates(nominal_dt_ns, gap_ns)
    dt = np.diff(imu.t_ns)
    summary = {
        **info, 'imu_samples': len(imu), 'imu_rate_hz': 1e9 / nominal_dt_ns,
        'imu_rate_from': 'given' if imu_rate_hz else 'median interval',
        'imu_gaps': int(np.count_nonzero(dt > gap_ns)),
        'start_s': imu.t_ns[0] * 1e-9, 'duration_s': (imu.t_ns[-1] - imu.t_ns[0]) * 1e-9,
        'gnss_fixes': 0 if gnss is None else len(gnss)}
    if gnss is not None and len(gnss):
        summary['first_fix_lat_lon_h_deg'] = gnss.lat_lon_h_deg[0].tolist()
    with BagWriter(out, overwrite=overwrite, compress=compress) as bw:
        bw.write_imu(imu.t_ns, rate_w, rate_f, topic=d['imu_topic'], frame_id=d['frame_id'])
        if gnss is not None and len(gnss):
            bw.write_navsatfix_deg(gnss.t_ns, gnss.lat_lon_h_deg, gnss.sigma_enu,
                                   topic=d['gps_fix_topic'], frame_id=d['gps_frame_id'])
            if gnss.vel_enu is not None:
                bw.write_twist_cov(gnss.t_ns, gnss.vel_enu, gnss.sigma_vel_enu,
                                   topic=d['gps_vel_topic'], frame_id=d['world_frame_id'])
        bw.set_custom_data(IMPORT_KEY, json.dumps(summary, sort_keys=True))
    return summary


def import_files(fmt: str, imu_path, gnss_path, out, *, imu_rate_hz=None, body_frame=None,
                 nav_frame=None, time_offset_s: float = 0.0, lever_arm=None,
                 overwrite: bool = False, compress: bool = False) -> dict:
    """Read the files and write the bag (``limu-damping import``); returns the summary.
    ``lever_arm``: the GNSS antenna in the IMU file's body frame (m), recorded in FLU for the
    secondary's ``gps_lever_arm_b_m``."""
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f'output {out} exists; not overwriting (use --overwrite)')
    imu, gnss, info = read_inputs(fmt, imu_path, gnss_path, body_frame=body_frame,
                                  nav_frame=nav_frame,
                                  time_offset_ns=int(round(time_offset_s * 1e9)))
    info = {'format': fmt, 'imu_file': str(imu_path),
            'gnss_file': None if gnss_path is None else str(gnss_path),
            'time_offset_s': float(time_offset_s), **info}
    if lever_arm is not None:
        from limu_damping.core.common.frames import body_to_flu
        info['gps_lever_arm_b_m'] = body_to_flu(np.asarray(lever_arm, float).reshape(3),
                                                info['imu']['body_frame']).tolist()
    return write_import_bag(imu, gnss, out, imu_rate_hz=imu_rate_hz, info=info,
                            overwrite=overwrite, compress=compress)


def process_hint(summary: dict, bag, out=None) -> str:
    """The ``limu-damping process`` command for an imported bag: the parameters that differ from
    the defaults (IMU rate, lever arm)."""
    from limu_damping.params.primary import PRIMARY_SPECS
    from limu_damping.params.secondary import SECONDARY_SPECS
    sec = {s.name: s.default for s in SECONDARY_SPECS}
    prim_rate = next(s.default for s in PRIMARY_SPECS if s.name == 'imu_rate_hz')
    sec_rate = sec['nominal_imu_rate_hz']
    rate = float(summary['imu_rate_hz'])
    sets = []
    if prim_rate and abs(rate - prim_rate) > 1e-9 * prim_rate:     # 0: measured from the stamps
        sets.append(f'imu_rate_hz={rate:.10g}')
    if abs(rate - sec_rate) > 1e-9 * sec_rate:
        sets.append(f'secondary.nominal_imu_rate_hz={rate:.10g}')
    arm = summary.get('gps_lever_arm_b_m')
    if arm is not None and list(arm) != list(sec['gps_lever_arm_b_m']):
        sets.append('secondary.gps_lever_arm_b_m=[' + ','.join(f'{a:.6g}' for a in arm) + ']')
    out = out or f'{bag}_processed'
    return f'limu-damping process {bag} --out {out}' + ''.join(f' --set {s}' for s in sets)
