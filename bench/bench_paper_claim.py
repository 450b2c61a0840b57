"""Reproduce the paper's claim on the static bench scenario.

For each seed: simulate 1 h static at 1 kHz -> `process` (main, free-run and open-loop variants) ->
`evaluate`. Prints per-seed and pooled figures: angular-error reduction (min over axes), free-run
reduction, drift error over the optimal bound (pooled RMS over seeds, axes, 600 s and 3600 s), Allan
ratios; then the free-run reduction for turn-on drifts of 0.1 and 0.5 deg/h, and K_omega 0 / 0.5 / 1.

    .venv/bin/python bench/bench_paper_claim.py [--duration 3600] [--seeds 1 2 3 4 5] [--quick]
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from limu_damping.cli.commands.simulate import write_bag
from limu_damping.offline.evaluate import evaluate_run
from limu_damping.offline.process import process_bag
from limu_damping.params.simulator import simulator_values


def one_run(tmp: Path, tag: str, sim_overrides: dict, prim_overrides: dict | None = None,
            calibration_s: float = 600.0) -> dict:
    values = simulator_values(overrides=sim_overrides)
    sim_dir, proc_dir = tmp / f'{tag}_sim', tmp / f'{tag}_proc'
    t0 = time.perf_counter()
    write_bag(values, sim_dir, progress=False)
    t1 = time.perf_counter()
    process_bag(sim_dir, proc_dir, overrides=prim_overrides or {}, calibration_s=calibration_s,
                progress=False)
    t2 = time.perf_counter()
    m = evaluate_run(proc_dir)
    m['time_simulate_s'], m['time_process_s'] = t1 - t0, t2 - t1
    for d in (sim_dir, proc_dir):
        for f in d.iterdir():
            f.unlink()
        d.rmdir()
    return m


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=3600.0)
    ap.add_argument('--seeds', type=int, nargs='+', default=[1, 2, 3, 4, 5])
    ap.add_argument('--json', default=None, help='write all metrics to this file')
    ap.add_argument('--skip-extra', action='store_true', help='only the per-seed table')
    ap.add_argument('--extra-only', action='store_true',
                    help='only the drift-magnitude and K_omega tables')
    args = ap.parse_args()
    base = {'scenario': 'static', 'duration_s': args.duration}
    cal = min(600.0, args.duration / 3)
    out = {'seeds': {}, 'drift_magnitude': {}, 'K_omega': {}}
    with tempfile.TemporaryDirectory(prefix='limu_claim_') as tmp:
        tmp = Path(tmp)
        print(f'static {args.duration:.0f} s at 1 kHz, calibration window {cal:.0f} s')
        print(f'{"seed":>4} {"ang.red(min)":>12} {"free-run":>9} {"err/bound":>9} '
              f'{"Q ratio":>8} {"ARW ratio":>9} {"sim s":>6} {"proc s":>7}')
        ratios = []
        for seed in ([] if args.extra_only else args.seeds):
            m = one_run(tmp, f's{seed}', dict(base, seed=seed), calibration_s=cal)
            out['seeds'][seed] = m
            print(f'{seed:>4} {m["primary.angular_error_reduction"]:>12.1f} '
                  f'{m.get("primary.free_run_reduction", float("nan")):>9.1f} '
                  f'{m.get("primary.drift_error_over_bound", float("nan")):>9.2f} '
                  f'{m["primary.allan_quantization_ratio"]:>8.1f} {m["primary.allan_arw_ratio"]:>9.3f} '
                  f'{m["time_simulate_s"]:>6.1f} {m["time_process_s"]:>7.1f}')
            if 'primary.drift_error_over_bound' in m:
                ratios.append(m['primary.drift_error_over_bound'])
        red = [m['primary.angular_error_reduction'] for m in out['seeds'].values()]
        if red:
            pooled = float(np.sqrt(np.mean(np.square(ratios)))) if ratios else float('nan')
            out['pooled'] = {'angular_error_reduction_min': min(red),
                             'drift_error_over_bound_rms': pooled}
            print(f'angular-error reduction: min over seeds and axes {min(red):.1f}x, median '
                  f'{np.median(red):.1f}x; drift error / optimal bound pooled RMS {pooled:.2f}')
        if not args.skip_extra:
            print('\nfree-run reduction vs turn-on drift magnitude (seed 1):')
            for mag in (0.1, 0.5):
                m = one_run(tmp, f'mag{mag}', dict(base, seed=1, gyro_turn_on_drift_deg_per_h=[mag, mag]),
                            calibration_s=cal)
                out['drift_magnitude'][mag] = m
                print(f'  {mag} deg/h: free-run {m.get("primary.free_run_reduction", float("nan")):.1f}x, '
                      f'angular {m["primary.angular_error_reduction"]:.1f}x')
            print('\nopen loop vs damped (seed 1): K_omega, angular-error reduction, drift error 600 s:')
            for k in (0.0, 0.5, 1.0):
                m = one_run(tmp, f'k{k}', dict(base, seed=1), {'K_omega': k}, calibration_s=cal)
                out['K_omega'][k] = m
                err = m['primary.drift_error_deg_per_h'].get('600s')
                print(f'  K_omega={k}: angular {m["primary.angular_error_reduction"]:.2f}x, '
                      f'drift error 600 s {np.round(err, 4) if err else "n/a"} deg/h, '
                      f'err/bound {m.get("primary.drift_error_over_bound", float("nan")):.2f}')
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=float))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
