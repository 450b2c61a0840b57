"""``limu-damping evaluate DIR --json FILE --plots DIR``: metrics and plots of a processed bag.

The navigation is compared with the simulator's truth when the bag has it, or with the reference
given by ``--reference-topic`` / ``--reference-file`` (docs/evaluation.md); a metric that cannot be
computed is listed under ``not_available`` in the JSON with the reason.
"""
from __future__ import annotations

import math

#: Printed after evaluating: the headline figures (``n/a`` when not available).
HEADLINE = ('primary.angular_error_reduction', 'primary.free_run_reduction',
            'primary.drift_error_over_bound', 'secondary.horizontal_rms_m',
            'secondary.vertical_rms_m', 'secondary.velocity_rms_mps', 'secondary.heading_rms_deg',
            'secondary.anees')


def add_reference_arguments(p) -> None:
    """The reference options of ``evaluate`` and ``report``."""
    from limu_damping.offline.reference import REFERENCE_FORMATS
    g = p.add_argument_group('reference (default: the simulator truth in the bag)')
    g.add_argument('--reference-topic', metavar='TOPIC',
                   help='a sensor_msgs/NavSatFix or nav_msgs/Odometry topic of the bag')
    g.add_argument('--reference-origin', metavar='LAT,LON,H',
                   help='ENU origin (deg, deg, m) of an Odometry reference topic, when the bag '
                        'does not say')
    g.add_argument('--reference-file', metavar='FILE',
                   help='a reference trajectory file (docs/evaluation.md)')
    g.add_argument('--reference-format', choices=REFERENCE_FORMATS, default='csv',
                   help='layout of --reference-file: the generic CSV or a KF-GINS .nav file')
    g.add_argument('--reference-nav-frame', metavar='ENU|NED',
                   help="navigation frame of a CSV reference without a '# nav_frame:' line")
    g.add_argument('--reference-body-frame', metavar='FLU|FRD',
                   help="body frame of a CSV reference's attitude without a '# body_frame:' line")
    g.add_argument('--reference-time-offset', type=float, default=0.0, metavar='SECONDS',
                   help="added to the reference file's times (to match the bag's time base)")


def reference_options(args):
    """:class:`~limu_damping.offline.reference.ReferenceOptions` from the parsed arguments."""
    from limu_damping.offline.reference import ReferenceOptions
    if args.reference_origin is not None and args.reference_topic is None:
        raise ValueError('--reference-origin belongs to --reference-topic')
    return ReferenceOptions(topic=args.reference_topic, file=args.reference_file,
                            file_format=args.reference_format, origin=args.reference_origin,
                            nav_frame=args.reference_nav_frame,
                            body_frame=args.reference_body_frame,
                            time_offset_s=args.reference_time_offset)


def add_arguments(p):
    p.add_argument('dir', help='processed bag folder (output of `limu-damping process`)')
    p.add_argument('--json', required=True, help='metrics file to write (JSON)')
    p.add_argument('--plots', default=None,
                   help='folder for the PNG plots (refused if it already holds PNGs, unless '
                        '--overwrite)')
    p.add_argument('--overwrite', action='store_true',
                   help='replace an existing metrics file and PNGs of the same names')
    add_reference_arguments(p)


def headline_lines(metrics: dict) -> list[str]:
    """``name = value`` for the headline metrics present or not available."""
    lines = []
    na = metrics.get('not_available', {})
    for key in HEADLINE:
        v = metrics.get(key)
        if isinstance(v, (int, float)) and math.isfinite(v):
            lines.append(f'{key} = {v:.4g}')
        elif key in na:
            lines.append(f'{key} = n/a ({na[key]})')
    return lines


def run(args):
    import contextlib

    from limu_damping.io.atomic import check_output_file, check_output_folder, output_dir
    from limu_damping.offline.evaluate import dump_metrics, evaluate_run
    # both outputs checked before the work; the plots appear only when all are drawn
    out = check_output_file(args.json, overwrite=args.overwrite, what='metrics file')
    plots = None
    if args.plots is not None:
        plots = check_output_folder(args.plots, overwrite=args.overwrite, what='plots folder',
                                    pattern='*.png')
    with (output_dir(plots, merge=True) if plots is not None
          else contextlib.nullcontext()) as plots_tmp:
        metrics = evaluate_run(args.dir, plots_tmp, reference_options(args))
        dump_metrics(metrics, out)
    if metrics.get('reference'):
        print(f"reference: {metrics['reference']['source']}")
    for line in headline_lines(metrics):
        print(line)
    if metrics.get('not_available'):
        print(f"{len(metrics['not_available'])} metrics not available (reasons in {out})")
    print(f'metrics written to {out}')
    return 0
