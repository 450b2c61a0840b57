"""``limu-damping campaign SPEC.yaml --out DIR``: Monte-Carlo runs over scenarios x seeds x grids.

Each run simulates, processes and evaluates (:mod:`limu_damping.offline.campaign`, docs/campaigns.md)
on a Dask LocalCluster (one worker process per core; ``--workers N``) or an existing cluster
(``--scheduler tcp://HOST:PORT``). The SPEC is validated whole before any run starts. Re-running
the same command resumes: runs already in ``DIR/runs.jsonl`` are not redone.

Exit codes: 0 every run succeeded, 1 bad input (SPEC, scheduler) or the cluster was lost, 2 some runs
failed (recorded in the table's ``error`` column), 130 interrupted (the finished rows are kept).
"""
from __future__ import annotations

from pathlib import Path

from limu_damping.params.exit_codes import CAMPAIGN_RUNS_FAILED


def add_arguments(p):
    p.add_argument('spec', type=Path, help='campaign SPEC (YAML; see docs/campaigns.md)')
    p.add_argument('--out', required=True, type=Path, metavar='DIR',
                   help='output folder: results.parquet, results.csv, summary.md/.html, runs.jsonl')
    where = p.add_mutually_exclusive_group()
    where.add_argument('--workers', type=int, metavar='N',
                       help='local Dask worker processes (default: one per core)')
    where.add_argument('--scheduler', metavar='tcp://HOST:PORT',
                       help='use an existing Dask cluster (limu_damping installed on its workers)')
    where.add_argument('--serial', action='store_true',
                       help='run in this process one after another, without Dask (debugging)')
    p.add_argument('--keep-bags', action='store_true',
                   help="keep each run's bags and metrics.json under DIR/bags/KEY")
    p.add_argument('--retry-failed', action='store_true',
                   help='redo the runs the ledger records as failed (default: keep their error)')
    p.add_argument('--dry-run', action='store_true',
                   help='validate the SPEC, print the plan and exit without running')
    p.add_argument('--no-summary', action='store_true', help='do not write the summary page')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')


def run(args) -> int:
    import sys

    from limu_damping.offline.campaign.driver import run_campaign
    from limu_damping.offline.campaign.executor import DaskExecutor, SerialExecutor
    from limu_damping.offline.campaign.spec import load_spec

    if args.workers is not None and args.workers < 1:
        raise ValueError(f'--workers must be >= 1, got {args.workers}')
    plan = load_spec(args.spec)
    if args.dry_run:
        _print_plan(plan)
        return 0
    if args.serial:
        executor = SerialExecutor
    else:
        executor = lambda: DaskExecutor(workers=args.workers, scheduler=args.scheduler)  # noqa: E731
    outcome = run_campaign(plan, args.out, executor, keep_bags=args.keep_bags,
                           retry_failed=args.retry_failed, progress=not args.no_progress,
                           summary=not args.no_summary)
    if outcome.failed:
        print(f'limu-damping campaign: {outcome.failed} of {outcome.rows} runs failed (see the '
              f'error column of {args.out / "results.csv"})', file=sys.stderr)
        return CAMPAIGN_RUNS_FAILED
    return 0


def _print_plan(plan) -> None:
    import json
    distinct = plan.unique_runs()
    cells = {json.dumps([r.labels.get(c, r.columns.get(c)) for c in plan.cell_columns])
             for r in plan.runs}
    seeds = sorted({r.seed for r in plan.runs})
    print(f'campaign {plan.name}: {len(plan.runs)} runs ({len(distinct)} distinct), '
          f'{len(cells)} cells x {plan.group_by or "one group"}, seeds {seeds[0]}..{seeds[-1]} '
          f'({len(seeds)})')
    for r in plan.runs:
        print(f'  {r.key}  {plan.describe(r)}')
