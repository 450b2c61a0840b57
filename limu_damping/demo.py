"""``make demo``: the main job on built-in scenarios, end to end, in a few minutes.

1. Live: simulator -> primary -> secondary composed in one process over real DDS topics (``limu-damping
   run``), recorded to a rosbag2 bag.
2. Offline, the paper's bench test: a static scenario simulated to a bag, processed by the same core
   objects (``limu-damping process``) and evaluated against truth (``limu-damping evaluate``): the
   angular-error reduction, the free-run reduction, the drift error against the optimal bound, plots.
3. Offline, a vehicle drive with GPS outliers: the primary and the secondary level.
4. One report page per scenario (``limu-damping report``): metrics with targets, plots.

    python -m limu_damping.demo --out out/demo [--overwrite] [--quick]
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

HEADLINE = ('primary.angular_error_reduction', 'primary.free_run_reduction',
            'primary.drift_error_over_bound', 'primary.allan_quantization_ratio',
            'primary.allan_arw_ratio', 'secondary.horizontal_rms_m', 'secondary.vertical_rms_m',
            'secondary.max_outage_drift_m', 'secondary.anees')


def cli(*args: str) -> None:
    """Run one ``limu-damping`` sub-command in a child process (its own DDS participant)."""
    cmd = [sys.executable, '-m', 'limu_damping.cli', *args]
    print('$ limu-damping ' + ' '.join(args), flush=True)
    subprocess.run(cmd, check=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--out', default='out/demo', help='output folder')
    ap.add_argument('--overwrite', action='store_true', help='replace an existing output folder')
    ap.add_argument('--quick', action='store_true', help='shorter scenarios')
    args = ap.parse_args(argv)
    out = Path(args.out)
    if out.exists():
        if not args.overwrite:
            print(f'demo: {out} exists; not overwriting (use --overwrite)', file=sys.stderr)
            return 1
        shutil.rmtree(out)
    out.mkdir(parents=True)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    t_start = time.monotonic()
    live_s = 5 if args.quick else 15
    static_s = 300 if args.quick else 900
    vehicle_s = 120 if args.quick else 300

    print(f'\n== 1. live pipeline over DDS: {live_s} s static scenario, recorded ==', flush=True)
    cli('run', '--scenario', 'static', '--duration', str(live_s), '--record', str(out / 'live_bag'))

    print(f'\n== 2. bench test (paper): static {static_s} s at 1 kHz, offline ==', flush=True)
    cal = str(static_s / 3)
    cli('simulate', '--scenario', 'static', '--duration', str(static_s), '--seed', '1',
        '--out', str(out / 'static_sim'), '--no-progress')
    cli('process', str(out / 'static_sim'), '--out', str(out / 'static_proc'), '--calibration-s', cal,
        '--quiet')
    cli('evaluate', str(out / 'static_proc'), '--json', str(out / 'static_metrics.json'),
        '--plots', str(out / 'static_plots'))

    print(f'\n== 3. vehicle drive {vehicle_s} s with GPS outliers, offline ==', flush=True)
    cli('simulate', '--scenario', 'vehicle', '--duration', str(vehicle_s), '--seed', '1',
        '--out', str(out / 'vehicle_sim'), '--no-progress')
    cli('process', str(out / 'vehicle_sim'), '--out', str(out / 'vehicle_proc'), '--no-variants',
        '--quiet')
    cli('evaluate', str(out / 'vehicle_proc'), '--json', str(out / 'vehicle_metrics.json'),
        '--plots', str(out / 'vehicle_plots'))

    print('\n== 4. one-page reports (Markdown + HTML with the plots) ==', flush=True)
    for name in ('static', 'vehicle'):
        cli('report', str(out / f'{name}_proc'), '--out', str(out / f'{name}_report'),
            '--metrics', str(out / f'{name}_metrics.json'), '--plots', str(out / f'{name}_plots'))

    print('\n== headline figures ==')
    for name in ('static', 'vehicle'):
        m = json.loads((out / f'{name}_metrics.json').read_text())
        for key in HEADLINE:
            if key in m and m[key] is not None:
                print(f'  {name:8s} {key:40s} {m[key]:.4g}')
    print(f'\nplots: {out / "static_plots"} and {out / "vehicle_plots"}; metrics: {out}/*_metrics.json; '
          f'live bag: {out / "live_bag"}')
    print(f'reports: {out / "static_report" / "report.html"} and '
          f'{out / "vehicle_report" / "report.html"} (report.md alongside)')
    print(f'demo finished in {time.monotonic() - t_start:.0f} s')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
