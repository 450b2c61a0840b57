"""``limu-damping faults``: the fault-injection suite as a table.

Runs every fault of :data:`limu_damping.core.sim.faults.FAULTS` (one at a time, then the combinations of
:data:`limu_damping.offline.fault_suite.COMBINATIONS`) through the node emulation of
:mod:`limu_damping.offline.fault_suite` on one simulated vehicle run, prints the table, and writes it as
Markdown (``--out``, default ``out/faults/faults.md``, not overwritten without ``--overwrite``), with a
plot of the horizontal error with the fault windows marked, and optionally JSON.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def add_arguments(p) -> None:
    p.add_argument('--only', action='append', metavar='NAME',
                   help='run only this fault (repeatable; a combination by its label)')
    p.add_argument('--json', metavar='FILE', help='also write the rows as JSON')
    p.add_argument('--out', default='out/faults/faults.md', help='Markdown report (and a PNG beside it)')
    # --overwrite like every other sub-command; --force kept as its alias
    p.add_argument('--overwrite', '--force', dest='force', action='store_true',
                   help='overwrite existing report files')
    p.add_argument('--duration', type=float, default=None,
                   help='length of the simulated run, s (default: the last fault end + the recovery '
                        'window)')
    p.add_argument('--start', type=float, default=130.0, help='fault start, s (default 130)')
    p.add_argument('--recovery-window', type=float, default=60.0,
                   help='evaluate this long after each fault end, s (default 60)')
    p.add_argument('--tol', type=float, default=1.0,
                   help='recovered: horizontal error within this of the clean run, m (default 1)')
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--sensor-profile', metavar='NAME', default='navigation_rlg',
                   help='sensor profile of the simulated IMU and both levels (config/profiles/: '
                        'navigation_rlg (default), tactical_fog, industrial_mems, consumer_mems)')
    p.add_argument('--no-plot', action='store_true', help='skip the PNG')


def _check_out(path: Path, force: bool) -> None:
    if path.exists() and not force:
        raise FileExistsError(f'{path} exists (use --overwrite)')


def run(args) -> int:
    from limu_damping.offline.fault_suite import (
        RATE_CASES,
        FaultSuite,
        SuiteConfig,
        default_faults,
        markdown_table,
    )

    cfg = SuiteConfig(seed=args.seed, sensor_profile=args.sensor_profile, fault_start_s=args.start,
                      recovery_window_s=args.recovery_window, tol_m=args.tol)
    runs = default_faults(cfg.fault_start_s)
    rate_cases = list(RATE_CASES)
    if args.only:
        known = {label for label, _ in runs} | set(rate_cases)
        unknown = [n for n in args.only if n not in known]
        if unknown:
            raise ValueError(f'unknown fault {unknown[0]!r} (known: {", ".join(sorted(known))})')
        runs = [r for r in runs if r[0] in args.only]
        rate_cases = [k for k in rate_cases if k in args.only]
    out = Path(args.out)
    outs = [out] + ([] if args.no_plot else [out.with_suffix('.png')]) + \
        ([Path(args.json)] if args.json else [])
    for p in outs:
        _check_out(p, args.force)
    head = (f"{'fault':40s} {'surv':4s} {'NaN-free':8s} {'det':3s} {'level':5s} {'lines':>5s} "
            f"{'worst m':>8s} {'clean m':>7s} {'recov s':>7s}  flagged")

    def show(r):
        rec = 'no' if r.recovery_s is None else f'{r.recovery_s:.1f}'
        det = 'n/a' if not r.flag_expected else 'yes' if r.detected else 'NO'
        print(f"{r.name:40s} {'yes' if r.survived else 'NO':4s} {'yes' if r.nan_free else 'NO':8s} "
              f"{det:3s} {r.level:5s} {r.log_lines:5d} {r.worst_err_m:8.2f} "
              f"{r.clean_worst_err_m:7.2f} {rec:>7s}  {', '.join(r.flagged) or '-'}", flush=True)

    suite = FaultSuite(cfg, duration_s=args.duration, faults=runs, progress=show,
                       rate_cases=rate_cases)
    print(f'simulated {suite.duration_s:.0f} s vehicle run in {suite.t_sim_s:.1f} s; '
          f'{len(runs) + len(rate_cases)} fault runs from t = {cfg.fault_start_s:g} s', flush=True)
    print(head)
    results = suite.run()
    timing = (f'simulation {suite.t_sim_s:.1f} s, clean run {suite.t_clean_s:.1f} s, '
              f'{len(results)} fault runs {suite.t_faults_s:.1f} s (wall)')
    print(timing)
    out.parent.mkdir(parents=True, exist_ok=True)
    extra = f'Run time: {timing}.'
    if not args.no_plot:
        try:
            _plot(suite, results, out.with_suffix('.png'))
            extra += f' Plot: [{out.with_suffix(".png").name}]({out.with_suffix(".png").name}).'
        except ImportError as exc:           # matplotlib missing: the table is still written
            print(f'no plot: {exc}', file=sys.stderr)
    out.write_text(markdown_table(results, cfg, extra))
    print(f'wrote {out}')
    if args.json:
        Path(args.json).write_text(json.dumps([r.row() for r in results], indent=1))
        print(f'wrote {args.json}')
    bad = [r.name for r in results if not (r.survived and r.nan_free)]
    return 1 if bad else 0


def _plot(suite, results, path) -> None:
    """Horizontal error against truth: the clean run, and every fault whose error left the clean
    run's by more than the tolerance, with its window shaded in its colour."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(11, 5))
    ax.plot(suite.clean_t * 1e-9, suite.clean_h, 'k-', lw=1.2, label='clean run')
    shown = [r for r in results if r.t_ns is not None and r.t_ns.size
             and r.worst_err_m > r.clean_worst_err_m + suite.cfg.tol_m]
    for i, r in enumerate(shown):
        c = f'C{i % 10}'
        ax.axvspan(r.start_s, max(r.end_s, r.start_s + 0.3), alpha=0.08, color=c)
        rec = 'not recovered' if r.recovery_s is None else f'recovered {r.recovery_s:.0f} s'
        ax.plot(r.t_ns * 1e-9, np.maximum(r.h_err_m, 1e-2), '-', lw=0.8, color=c,
                label=f'{r.name} ({rec})')
    ax.set_yscale('log')
    ax.set_xlabel('time (s)')
    ax.set_ylabel('horizontal error (m)')
    ax.set_title(f'{len(results)} fault runs from t = {suite.cfg.fault_start_s:g} s: the '
                 f'{len(results) - len(shown)} not shown stayed within {suite.cfg.tol_m:g} m of the '
                 'clean run')
    ax.legend(loc='upper right', fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
