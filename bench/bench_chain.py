"""Benchmark: the chain, simulator -> primary -> secondary, as a user runs it (`simulate`, `process`,
`evaluate` in one process), on the raw stream and on the corrected stream.

Scenarios (each with seeds, default 1-5): ``static`` 1 h, ``turntable`` 1800 s, ``vehicle`` 1800 s (stops
at several headings, no GPS outage), ``vehicle_60`` and ``vehicle_300`` (the same drive with one GPS
outage of 60 s / 300 s from 900 s). Cases: the secondary fed

* ``raw``: the raw stream (``K_omega = 0`` and smoothing bypassed);
* ``loose``: the corrected stream, loose coupling (the defaults);
* ``tight``: tight coupling, when ``process`` offers it (listed as not available otherwise);
* ``tight_filter``: tight, with ``feedback_fusion: filter`` (the secondary's drift an observation of
  the primary's drift filters);
* ``closed``: ``tight_filter`` with ``primary.attitude_from_secondary`` (the secondary's attitude,
  latitude and speed as attitude fixes of the primary's Earth-rate invariant);
* ``self_align``: as ``loose`` with ``attitude_source: self_alignment`` (for ``static``).

Per run: ``secondary.horizontal_rms_m``, ``secondary.max_outage_drift_m``, ``secondary.heading_rms_deg``,
``primary.residual_drift_deg_per_h`` of the stream the secondary was fed (the raw stream's for ``raw``)
and ``primary.angular_error_reduction_per_axis``. Prints Markdown tables pooled over seeds (RMS of the
per-seed figures; outage drift: the maximum) and writes every per-run figure to JSON.

Usage: ``python bench/bench_chain.py [--scenarios vehicle,vehicle_300] [--seeds 1,2] [--cases raw,loose]
[--duration-scale 1.0] [--json out.json] [--keep DIR]``. CPU-heavy (a 1800 s run is ~2-4 min of
`process` on this shared machine, per case): run it in the background with ``nice``.
"""
from __future__ import annotations

import os

for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

SCENARIOS = {
    'static': ('static', 3600.0, [0.0, 0.0]),
    'turntable': ('turntable', 1800.0, [0.0, 0.0]),
    'vehicle': ('vehicle', 1800.0, [0.0, 0.0]),
    'vehicle_60': ('vehicle', 1800.0, [900.0, 60.0]),
    'vehicle_300': ('vehicle', 1800.0, [900.0, 300.0]),
}
CASES = {
    'raw': {'primary.K_omega': 0.0, 'primary.smoothing_bypass': True},
    'loose': {},
    'tight': {'secondary.coupling': 'tight'},
    # tight, the secondary's drift an observation of the primary's drift filters (one estimate)
    'tight_filter': {'secondary.coupling': 'tight', 'secondary.feedback_fusion': 'filter'},
    # the loop closed as the Figs. 1 and 3 draw it: the drift as an observation, and the
    # secondary's attitude, latitude and speed as attitude fixes of the primary's invariant
    'closed': {'secondary.coupling': 'tight', 'secondary.feedback_fusion': 'filter',
               'primary.attitude_from_secondary': True},
    # the attitude from a self-alignment instead of the bench parameters (the static bench's claim
    # without knowing the orientation)
    'self_align': {'primary.attitude_source': 'self_alignment'},
}
METRICS = ('secondary.horizontal_rms_m', 'secondary.max_outage_drift_m', 'secondary.heading_rms_deg')


def tight_available() -> bool:
    """Whether ``process`` closes the loop (tight coupling) offline."""
    from limu_damping.offline import process
    return bool(getattr(process, 'TIGHT_COUPLING_OFFLINE', False))


def simulate(scenario: str, seed: int, folder: Path, scale: float) -> Path:
    from limu_damping.offline.simulate import resolve_simulator_values, write_bag
    kind, duration, outage = SCENARIOS[scenario]
    bag = folder / f'{scenario}_s{seed}'
    if not bag.exists():
        values = resolve_simulator_values({'scenario': kind, 'duration_s': duration * scale, 'seed': seed,
                                           'gps_outage_windows_s': [x * scale for x in outage]})
        write_bag(values, bag, progress=False)
    return bag


def run_case(bag: Path, case: str, folder: Path) -> dict:
    from limu_damping.offline.evaluate import evaluate_run
    from limu_damping.offline.process import process_bag
    out = folder / f'{bag.name}_{case}'
    t0 = time.perf_counter()
    process_bag(bag, out, overrides=CASES[case], variants=False, progress=False, overwrite=True)
    m = evaluate_run(out)
    shutil.rmtree(out, ignore_errors=True)
    fed = 'primary.raw_residual_drift_deg_per_h' if case == 'raw' else 'primary.residual_drift_deg_per_h'
    row = {k: m.get(k) for k in METRICS}
    row['residual_drift_deg_per_h'] = m.get(fed)
    row['angular_error_reduction_per_axis'] = m.get('primary.angular_error_reduction_per_axis')
    row['seconds'] = time.perf_counter() - t0
    return row


def pooled(rows: list[dict]) -> dict:
    def rms(key):
        v = [r[key] for r in rows if isinstance(r.get(key), (int, float))]
        return float(np.sqrt(np.mean(np.square(v)))) if v else None
    out = {k: rms(k) for k in ('secondary.horizontal_rms_m', 'secondary.heading_rms_deg')}
    od = [r['secondary.max_outage_drift_m'] for r in rows
          if isinstance(r.get('secondary.max_outage_drift_m'), (int, float))]
    out['secondary.max_outage_drift_m'] = float(max(od)) if od else None
    rd = [r['residual_drift_deg_per_h'] for r in rows if r.get('residual_drift_deg_per_h')]
    out['residual_drift_deg_per_h'] = (np.sqrt(np.mean(np.square(rd), axis=0)).tolist() if rd else None)
    red = [r['angular_error_reduction_per_axis'] for r in rows if r.get('angular_error_reduction_per_axis')]
    out['min_reduction_per_axis'] = np.min(red, axis=0).tolist() if red else None
    return out


def _fmt(v, nd=2):
    if v is None:
        return 'n/a'
    if isinstance(v, list):
        return '[' + ', '.join(f'{x:.{nd + 1}g}' for x in v) + ']'
    return f'{v:.{nd}f}'


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--scenarios', default=','.join(SCENARIOS))
    ap.add_argument('--seeds', default='1,2,3,4,5')
    ap.add_argument('--cases', default='raw,loose,tight')
    ap.add_argument('--duration-scale', type=float, default=1.0,
                    help='scale every duration and outage window (a quick look: 0.25)')
    ap.add_argument('--json', default=None)
    ap.add_argument('--keep', default=None, help='folder for the simulated bags (kept; reused)')
    a = ap.parse_args()
    seeds = [int(s) for s in a.seeds.split(',') if s]
    cases = [c for c in a.cases.split(',') if c]
    if not tight_available():
        print('tight: not available (process runs the levels one after the other)')
        cases = [c for c in cases if not c.startswith('tight')]
    folder = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix='bench_chain_'))
    folder.mkdir(parents=True, exist_ok=True)
    results: dict = {}
    for sc in [s for s in a.scenarios.split(',') if s]:
        for seed in seeds:
            bag = simulate(sc, seed, folder, a.duration_scale)
            for case in cases:
                row = run_case(bag, case, folder)
                results.setdefault(sc, {}).setdefault(case, []).append({'seed': seed, **row})
                print(f'{sc} seed {seed} {case}: ' + ', '.join(f'{k.split(".")[-1]} {_fmt(v)}'
                                                              for k, v in row.items()), flush=True)
            if not a.keep:
                shutil.rmtree(bag, ignore_errors=True)
    print(f'\nPooled over seeds {a.seeds} (duration scale {a.duration_scale:g}); horizontal and heading '
          'RMS: RMS over seeds; outage drift: max over seeds')
    print('| scenario | case | horizontal RMS m | max outage drift m | heading RMS deg | residual drift of '
          'the stream fed, deg/h | min angular-error reduction per axis |')
    print('|---|---|---|---|---|---|---|')
    summary = {}
    for sc, by_case in results.items():
        for case, rows in by_case.items():
            p = pooled(rows)
            summary.setdefault(sc, {})[case] = p
            print(f"| {sc} | {case} | {_fmt(p['secondary.horizontal_rms_m'])} | "
                  f"{_fmt(p['secondary.max_outage_drift_m'])} | {_fmt(p['secondary.heading_rms_deg'], 3)} | "
                  f"{_fmt(p['residual_drift_deg_per_h'])} | {_fmt(p['min_reduction_per_axis'])} |")
    if a.json:
        Path(a.json).write_text(json.dumps({'runs': results, 'pooled': summary, 'seeds': seeds,
                                            'duration_scale': a.duration_scale}, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
