"""``limu-damping import FORMAT --imu FILE [--gnss FILE] --out BAG``: a bag from text files.

FORMAT ``kf-gins`` (the KF-GINS text layout: FRD increments, GNSS with σ north/east/down) or ``csv``
(the generic layout with a header, rates or increments, stated frames); both are described in
docs/importing.md. The bag holds /limu/imu/raw, /gps/fix and (with GNSS velocity) /gps/vel, as a
simulated one does; see :mod:`limu_damping.offline.import_data`.
"""
from __future__ import annotations


def _triple(text: str):
    try:
        values = [float(x) for x in text.split(',')]
    except ValueError:
        values = []
    if len(values) != 3:
        raise ValueError(f'--lever-arm expects X,Y,Z in metres, got {text!r}')
    return values


def add_arguments(p):
    from limu_damping.offline.import_data import FORMATS
    p.add_argument('format', choices=FORMATS, help='layout of the input files (docs/importing.md)')
    p.add_argument('--imu', required=True, metavar='FILE', help='IMU file')
    p.add_argument('--gnss', metavar='FILE', help='GNSS file (fixes, optionally velocities)')
    p.add_argument('--out', required=True, metavar='BAG', help='output bag folder')
    p.add_argument('--imu-rate', type=float, metavar='HZ',
                   help='nominal IMU rate (default: from the median sample interval)')
    p.add_argument('--body-frame', metavar='FLU|FRD',
                   help="csv: body frame of the IMU file (else its '# body_frame:' line)")
    p.add_argument('--nav-frame', metavar='ENU|NED',
                   help="csv: navigation frame of the GNSS file (else its '# nav_frame:' line)")
    p.add_argument('--time-offset', type=float, default=0.0, metavar='SECONDS',
                   help='added to every time of the files (e.g. to move GNSS seconds of week to '
                        'another time base)')
    p.add_argument('--lever-arm', type=_triple, metavar='X,Y,Z',
                   help='GNSS antenna position in the IMU body frame of the file, m (recorded; '
                        'printed as the secondary parameter in FLU)')
    p.add_argument('--overwrite', action='store_true', help='replace an existing output bag')
    p.add_argument('--compress', action='store_true', help='zstd-compress the MCAP chunks')


def run(args):
    from limu_damping.offline.import_data import import_files, process_hint
    summary = import_files(args.format, args.imu, args.gnss, args.out, imu_rate_hz=args.imu_rate,
                           body_frame=args.body_frame, nav_frame=args.nav_frame,
                           time_offset_s=args.time_offset, lever_arm=args.lever_arm,
                           overwrite=args.overwrite, compress=args.compress)
    imu = summary['imu']
    gnss = summary.get('gnss') or {}
    print(f"wrote {args.out}: {summary['imu_samples']} IMU samples, {summary['duration_s']:.3f} s "
          f"at {summary['imu_rate_hz']:.6g} Hz ({summary['imu_rate_from']}; body "
          f"{imu['body_frame']} -> FLU, {summary['imu_gaps']} gaps), {summary['gnss_fixes']} GNSS "
          f"fixes" + (f" ({gnss['nav_frame']} -> ENU, "
                      f"{'with' if gnss.get('velocity') else 'no'} velocity)" if gnss else ''))
    for part in ('imu', 'gnss'):
        ignored = (summary.get(part) or {}).get('ignored_columns')
        if ignored:
            print(f'{part} columns ignored: {", ".join(ignored)}')
    print('process it with: ' + process_hint(summary, args.out))
    return 0
