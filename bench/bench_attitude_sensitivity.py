"""Benchmark: how the primary's angular-error reduction depends on the attitude it projects the Earth
rate with, on the static bench (the simulator's truth heading 0, level).

Cases: the bench attitude exact, its heading off by 0.1 deg and by 1 deg (the stated
``bench_heading_sigma_deg`` then 0.1 / 1 deg, so that the invariant's noise says so), roll off by
0.1 deg, and ``attitude_source: self_alignment``. Per case: the per-axis reduction of the angular
error (raw / corrected at the end) and the final drift-estimate error. The primary alone, in memory
(no bag).

Usage: ``python bench/bench_attitude_sensitivity.py [--duration 900] [--seed 1]``.
"""
from __future__ import annotations

import os

for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import argparse  # noqa: E402

import numpy as np  # noqa: E402

from limu_damping.core.primary.processor import PrimaryProcessor  # noqa: E402
from limu_damping.core.sim.simulator import simulate_all  # noqa: E402
from limu_damping.offline import metrics as ev  # noqa: E402
from limu_damping.params.primary import primary_config  # noqa: E402
from limu_damping.params.simulator import simulator_config  # noqa: E402

CASES = {
    'bench exact': {},
    'heading +0.1 deg': {'bench_heading_deg': 0.1, 'bench_heading_sigma_deg': 0.1},
    'heading +1 deg': {'bench_heading_deg': 1.0, 'bench_heading_sigma_deg': 1.0},
    'roll +0.1 deg': {'bench_roll_deg': 0.1, 'bench_tilt_sigma_deg': 0.1},
    'self-alignment': {'attitude_source': 'self_alignment'},
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--duration', type=float, default=900.0)
    ap.add_argument('--seed', type=int, default=1)
    a = ap.parse_args()
    run = simulate_all(simulator_config({'scenario': 'static', 'duration_s': a.duration, 'seed': a.seed}),
                       full_rate_truth=False)
    imu, tr = run.imu, run.truth
    e_raw = ev.angular_error(imu.t_ns, imu.dtheta_b, tr.t_ns, tr.angle_b)
    print(f'static {a.duration:g} s seed {a.seed}\n')
    print('| attitude | reduction x / y / z | drift error at the end x / y / z, deg/h |')
    print('|---|---|---|')
    for name, params in CASES.items():
        p = PrimaryProcessor(primary_config(params))
        outs, events = [], []
        for j in range(0, imu.t_ns.size, 200_000):
            o = p.process(imu.t_ns[j:j + 200_000], imu.dtheta_b[j:j + 200_000], imu.dv_b[j:j + 200_000])
            outs.append(o)
            events += o.drift_events
        t = np.concatenate([o.t_ns for o in outs])
        th = np.concatenate([o.dtheta_b for o in outs])
        red = ev.error_reduction(e_raw, ev.angular_error(t, th, tr.t_ns, tr.angle_b))
        e = events[-1]
        true = np.array([np.interp(e.t_ns, tr.t_ns, tr.gyro_drift_b[:, k]) for k in range(3)])
        derr = (np.asarray(e.drift_b) - true) / ev.DEG_PER_H
        print(f"| {name} | {' / '.join(f'{r:.3g}' for r in red)} | "
              f"{' / '.join(f'{d:+.4f}' for d in derr)} |", flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
