"""``limu-damping export``: a bag's IMU, GNSS and a trajectory as text files another tool reads.

The counterpart of :mod:`limu_damping.offline.import_data`: ``export csv`` writes the generic CSV
layout (docs/importing.md) in the frames asked for, ``export kf-gins`` the KF-GINS text layout
(FRD increments, NED σ, a ``.nav`` trajectory). Exported and imported again, a bag gives the same
``process`` output: bit for bit through rates in CSV (floats written with 17 significant digits,
times in integer nanoseconds, frame conversions exact), to within a rounding of each increment
through increments (tested in test/test_import_export.py).

Files written into ``out``: ``imu.csv``, ``gnss.csv`` and ``reference.csv`` (csv), or ``imu.txt``,
``gnss.txt`` and ``reference.nav`` (kf-gins). The trajectory is the simulator's truth by default
(when the bag has it) or any Odometry / NavSatFix topic (``reference_topic``, e.g. the processed
``/limu/nav/odometry`` to compare the navigation in another tool).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from limu_damping.core.common.imu_stream import increments_from_rates
from limu_damping.io.bag import BagReader
from limu_damping.io.text import csv_format, kfgins
from limu_damping.io.text.series import GnssSeries
from limu_damping.offline.import_data import FORMATS, bag_defaults
from limu_damping.offline.linked_bag import open_processed
from limu_damping.offline.process import SIMULATOR_KEY, read_custom_json
from limu_damping.offline.reference import (
    TRUTH_ODOMETRY_TOPIC,
    reference_from_topic,
    simulator_truth_reference,
)

__all__ = ['export_bag', 'FILES']

FILES = {'csv': ('imu.csv', 'gnss.csv', 'reference.csv'),
         'kf-gins': ('imu.txt', 'gnss.txt', 'reference.nav')}


def _gnss(reader: BagReader, fix_topic: str, vel_topic: str) -> tuple[GnssSeries | None, str]:
    """The fixes (and velocities when they pair one to one with the fixes) as a series."""
    if fix_topic not in reader.topics:
        return None, f'no {fix_topic}'
    fix = reader.read_navsatfix(fix_topic)
    var = fix['position_covariance'].reshape(-1, 9)[:, [0, 4, 8]]
    gnss = GnssSeries(fix['t_ns'], fix['lat_lon_alt_deg'], np.sqrt(np.maximum(var, 0.0)))
    note = 'position only'
    if vel_topic in reader.topics:
        vel = reader.read_twist_cov(vel_topic)
        if np.array_equal(vel['t_ns'], fix['t_ns']):
            gnss.vel_enu = vel['linear']
            gnss.sigma_vel_enu = np.sqrt(np.maximum(vel['covariance'][:, [0, 7, 14]], 0.0))
            note = 'position and velocity'
        else:
            note = f'position only ({vel_topic} stamps do not pair with the fixes)'
    return gnss, note


def export_bag(bag, fmt: str, out, *, body_frame: str = 'FLU', nav_frame: str = 'ENU',
               increments: bool = False, reference_topic: str | None = None,
               overwrite: bool = False) -> dict:
    """Write the files of ``fmt`` for ``bag`` into the folder ``out``; returns what was written."""
    if fmt not in FORMATS:
        raise ValueError(f'unknown format {fmt!r} (known: {", ".join(FORMATS)})')
    if fmt == 'kf-gins' and (body_frame, nav_frame) != ('FLU', 'ENU'):
        raise ValueError('the KF-GINS layout has fixed frames; --body-frame/--nav-frame are for '
                         'csv')
    out = Path(out)
    names = FILES[fmt]
    if out.exists() and not overwrite and any((out / n).exists() for n in names):
        raise FileExistsError(f'{out} holds exported files; not overwriting (use --overwrite)')
    out.mkdir(parents=True, exist_ok=True)
    d = bag_defaults()
    summary: dict = {'format': fmt, 'files': {}}
    with open_processed(bag) as reader:           # a processed bag: its referenced inputs
        imu = reader.read_imu(d['imu_topic'])
        sim = read_custom_json(reader, SIMULATOR_KEY)
        nominal_dt_ns = (int(round(1e9 / sim['imu_rate_hz'])) if 'imu_rate_hz' in sim
                         else int(np.median(np.diff(imu.t_ns))))
        gap_ns = int(round(d['gap_factor'] * nominal_dt_ns))
        if fmt == 'kf-gins' or increments:
            dtheta = increments_from_rates(imu.t_ns, imu.angular_velocity, nominal_dt_ns, gap_ns)
            dv = increments_from_rates(imu.t_ns, imu.linear_acceleration, nominal_dt_ns, gap_ns)
        gnss, gnss_note = _gnss(reader, d['gps_fix_topic'], d['gps_vel_topic'])
        if reference_topic is not None:
            ref = reference_from_topic(reader, reference_topic)
        else:
            ref = simulator_truth_reference(reader)
        comment = f'exported by limu-damping from {bag}'
        if fmt == 'csv':
            if increments:
                csv_format.write_imu_csv(out / names[0], imu.t_ns, dtheta, dv, kind='increment',
                                         body_frame=body_frame, comment=comment)
            else:
                csv_format.write_imu_csv(out / names[0], imu.t_ns, imu.angular_velocity,
                                         imu.linear_acceleration, body_frame=body_frame,
                                         comment=comment)
            if gnss is not None:
                csv_format.write_gnss_csv(out / names[1], gnss, nav_frame=nav_frame,
                                          comment=comment)
            if ref is not None:
                csv_format.write_reference_csv(out / names[2], ref, nav_frame=nav_frame,
                                               body_frame=body_frame, comment=comment)
        else:
            kfgins.write_imu(out / names[0], imu.t_ns, dtheta, dv)
            if gnss is not None:
                kfgins.write_gnss(out / names[1], gnss)
                gnss_note = 'position only (the KF-GINS GNSS layout has no velocity)'
            if ref is not None:
                if ref.vel_enu is None or ref.quat_nb is None:
                    raise ValueError(f'a KF-GINS .nav file needs velocity and attitude; '
                                     f'{ref.source} has not both')
                kfgins.write_nav(out / names[2], ref)
    summary['files']['imu'] = str(out / names[0])
    summary['imu_samples'] = int(imu.t_ns.size)
    summary['imu'] = 'increments' if (fmt == 'kf-gins' or increments) else 'rates'
    if gnss is not None:
        summary['files']['gnss'] = str(out / names[1])
        summary['gnss'] = gnss_note
    if ref is not None:
        summary['files']['reference'] = str(out / names[2])
        summary['reference'] = ref.source
    elif reference_topic is None:
        summary['reference'] = f'none ({TRUTH_ODOMETRY_TOPIC} with the simulator origin is absent)'
    (out / 'export.json').write_text(json.dumps(summary, indent=1))
    return summary
