"""``limu-damping evaluate DIR --json FILE --plots DIR``: metrics and plots of a processed bag."""
from __future__ import annotations

from pathlib import Path


def add_arguments(p):
    p.add_argument('dir', help='processed bag folder (output of `limu-damping process`)')
    p.add_argument('--json', required=True, help='metrics file to write (JSON)')
    p.add_argument('--plots', default=None, help='folder for the PNG plots')
    p.add_argument('--overwrite', action='store_true', help='replace an existing metrics file')


def run(args):
    from limu_damping.offline.evaluate import dump_metrics, evaluate_run
    out = Path(args.json)
    if out.exists() and not args.overwrite:
        raise FileExistsError(f'{out} exists; not overwriting (use --overwrite)')
    metrics = evaluate_run(args.dir, args.plots)
    dump_metrics(metrics, out)
    for key in ('primary.angular_error_reduction', 'primary.free_run_reduction',
                'primary.drift_error_over_bound', 'secondary.horizontal_rms_m', 'secondary.anees'):
        if key in metrics:
            print(f'{key} = {metrics[key]:.4g}')
    print(f'metrics written to {out}')
    return 0
