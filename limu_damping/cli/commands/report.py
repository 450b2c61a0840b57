"""``limu-damping report DIR --out REPORT_DIR``: one page (Markdown + HTML, PNGs alongside) of a run.

``DIR`` is a processed bag (the output of ``limu-damping process``). By default it is evaluated here
(``REPORT_DIR/metrics.json`` and the PNGs written next to the page); ``--metrics FILE --plots DIR``
reuse an earlier ``limu-damping evaluate`` instead (the PNGs are copied). The reference options are
those of ``evaluate``. See :mod:`limu_damping.offline.report`.
"""
from __future__ import annotations


def add_arguments(p):
    p.add_argument('dir', help='processed bag folder (output of `limu-damping process`)')
    p.add_argument('--out', required=True, help='report folder to create (report.md, report.html, PNGs)')
    p.add_argument('--overwrite', action='store_true', help='replace an existing report folder')
    p.add_argument('--title', default=None, help='page title (default: from the scenario)')
    p.add_argument('--metrics', default=None,
                   help='metrics JSON of an earlier `evaluate` of DIR (skip evaluating again)')
    p.add_argument('--plots', default=None, help='PNG folder of that `evaluate` (needs --metrics)')
    p.add_argument('--no-html', action='store_true', help='write report.md only')
    from limu_damping.cli.commands.evaluate import add_reference_arguments
    add_reference_arguments(p)


def run(args):
    from limu_damping.cli.commands.evaluate import reference_options
    from limu_damping.offline.report import write_report
    reference = reference_options(args)
    if reference.given and args.metrics:
        raise ValueError('--reference-* options evaluate the bag; with --metrics the evaluation is '
                         'reused as it is')
    page = write_report(args.dir, args.out, metrics_file=args.metrics, plots_dir=args.plots,
                        overwrite=args.overwrite, title=args.title, html_page=not args.no_html,
                        reference=reference)
    print(f'report written to {page}' + ('' if args.no_html else f' and {page.with_suffix(".html")}'))
    return 0
