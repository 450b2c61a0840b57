"""``limu-damping export FORMAT BAG --out DIR``: a bag's IMU, GNSS and trajectory as text files.

FORMAT ``csv`` (the generic layout of docs/importing.md, in the frames asked for) or ``kf-gins``.
The trajectory file is the simulator's truth by default, or ``--reference-topic`` (e.g.
``/limu/nav/odometry`` of a processed bag); it reads back as ``evaluate --reference-file``. See
:mod:`limu_damping.offline.export_data`.
"""
from __future__ import annotations


def add_arguments(p):
    from limu_damping.offline.import_data import FORMATS
    p.add_argument('format', choices=FORMATS, help='layout of the files (docs/importing.md)')
    p.add_argument('bag', help='input bag folder')
    p.add_argument('--out', required=True, metavar='DIR', help='folder for the files')
    p.add_argument('--body-frame', default='FLU', metavar='FLU|FRD', help='csv: IMU body frame')
    p.add_argument('--nav-frame', default='ENU', metavar='ENU|NED', help='csv: navigation frame')
    p.add_argument('--increments', action='store_true',
                   help='csv: write increments (dtheta, dv) instead of rates')
    p.add_argument('--reference-topic', metavar='TOPIC',
                   help='trajectory to export (Odometry or NavSatFix; default: the simulator '
                        'truth)')
    p.add_argument('--overwrite', action='store_true', help='replace exported files in DIR')


def run(args):
    from limu_damping.core.common.frames import check_frame
    from limu_damping.offline.export_data import export_bag
    summary = export_bag(args.bag, args.format, args.out,
                         body_frame=check_frame(args.body_frame, 'body'),
                         nav_frame=check_frame(args.nav_frame, 'nav'),
                         increments=args.increments, reference_topic=args.reference_topic,
                         overwrite=args.overwrite)
    print(f"wrote {', '.join(summary['files'].values())} ({summary['imu_samples']} IMU samples as "
          f"{summary['imu']}; GNSS: {summary.get('gnss', 'none')}; trajectory: "
          f"{summary.get('reference', 'none')})")
    return 0
