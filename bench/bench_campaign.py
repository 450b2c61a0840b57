"""Benchmark: the same 20-run campaign on 1 and on 2 local Dask workers.

The campaign: the smoke SPEC's drive (config/campaigns/smoke.yaml) lengthened to 180 s x damping
modes open_loop, full, partial, adaptive x seeds 1-5 = 20 runs of simulate -> process -> evaluate
(~5 s of CPU each: long enough that the cluster start, a few seconds, does not dominate, as it
does not in a real study of 500-3600 s runs). Prints the wall time
of each ``limu-damping campaign`` (cluster start and worker imports included: what a user waits for),
the mean wall and CPU time of one run on a worker (a run whose wall time exceeds its CPU time
waited for a core), the speed-up (target >= 1.7x on 2 cores) and whether the two
results tables are identical. The machine's load average is printed before and after: on a shared
machine the speed-up is only as good as the second core is free.

Usage: ``python bench/bench_campaign.py [--duration 180] [--seeds 5] [--workers 1 2]``.
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
MODES = ['open_loop', 'full', 'partial', 'adaptive']


def spec_doc(n_seeds: int, duration_s: float) -> dict:
    smoke = yaml.safe_load((REPO / 'config' / 'campaigns' / 'smoke.yaml').read_text())
    scenarios = [dict(s, set={**s['set'], 'simulator.duration_s': duration_s})
                 for s in smoke['scenarios']]
    return {'name': 'bench', 'scenarios': scenarios,
            'seeds': {'first': 1, 'count': n_seeds}, 'grid': {'secondary.damping_mode': MODES},
            'summary': smoke.get('summary')}


def run_once(spec: Path, out: Path, workers: int) -> float:
    from limu_damping.cli.main import main
    t0 = time.perf_counter()
    rc = main(['campaign', str(spec), '--out', str(out), '--workers', str(workers),
               '--no-progress', '--no-summary'])
    wall = time.perf_counter() - t0
    if rc != 0:
        raise SystemExit(f'campaign on {workers} worker(s) exited {rc}')
    return wall


def mean_run_s(out: Path) -> tuple[float, float]:
    """Mean wall and CPU time of one run on its worker (from the ledger)."""
    rec = [json.loads(ln) for ln in (out / 'runs.jsonl').read_text().splitlines()]
    return (sum(r['elapsed_s'] for r in rec) / len(rec), sum(r['cpu_s'] for r in rec) / len(rec))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=180.0, help='simulated seconds per run')
    ap.add_argument('--seeds', type=int, default=5, help='seeds per mode (runs = 4 x seeds)')
    ap.add_argument('--workers', type=int, nargs='+', default=[1, 2])
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix='bench_campaign_') as tmp:
        tmp = Path(tmp)
        spec = tmp / 'bench.yaml'
        spec.write_text(yaml.safe_dump(spec_doc(args.seeds, args.duration), sort_keys=False))
        n_runs = len(MODES) * args.seeds
        print(f'campaign: {n_runs} runs ({args.duration:g} s vehicle drive x {len(MODES)} modes x '
              f'{args.seeds} seeds), load average before: {os.getloadavg()[0]:.1f} on '
              f'{os.cpu_count()} cores')
        walls, outs = {}, {}
        for n in args.workers:
            outs[n] = tmp / f'workers_{n}'
            walls[n] = run_once(spec, outs[n], n)
            run_wall, run_cpu = mean_run_s(outs[n])
            print(f'  {n} worker(s): {walls[n]:7.1f} s wall; one run on a worker: {run_wall:5.1f} s '
                  f'wall, {run_cpu:5.1f} s CPU; load average now {os.getloadavg()[0]:.1f}')
        base = args.workers[0]
        csv = {n: (outs[n] / 'results.csv').read_bytes() for n in args.workers}
        for n in args.workers[1:]:
            print(f'speed-up {base} -> {n} workers: {walls[base] / walls[n]:.2f}x '
                  f'(target >= 1.7x for 1 -> 2); tables identical: '
                  f'{"yes" if csv[n] == csv[base] else "NO"}')


if __name__ == '__main__':
    main()
