"""Allan figures of the Gram smoothing per readout regime, on the simulator's static bench.

For each regime and seed: simulate a static bench (1 kHz, the simulator's defaults otherwise), smooth
each gyro channel's angle counts with the primary's smoother (the defaults of config/primary.yaml or
``--set``), and report for gyro z the Allan quantization ratio (raw / smoothed at one sample) and the
ARW ratio (fitted N, smoothed / raw), as ``evaluate`` computes them, plus the fitted N against the
simulated one and the worst angle step of the smoothed output at a degree switch.

Regimes: ``dithered`` (the default random readout), ``plain`` (constant readout phase: a plain
counter), ``staircase`` (a plain counter with the ARW 10x smaller, so the pulses come as a regular
staircase, one per ~0.27 s on z).

    .venv/bin/python bench/bench_smoothing.py [--duration 3600] [--seeds 11 12 13] [--set k=v ...]
"""
from __future__ import annotations

import argparse

import numpy as np

from limu_damping.core.primary.gram.compiled import AdaptiveSmoother
from limu_damping.core.sim.simulator import simulate_all
from limu_damping.offline.evaluate import _allan_metrics
from limu_damping.params.primary import primary_config
from limu_damping.params.simulator import simulator_config

REGIMES = {
    'dithered': {},
    'plain': {'gyro_random_readout': False},
    'staircase': {'gyro_random_readout': False, 'gyro_arw_deg_per_sqrt_h': 0.0003},
}
ARCSEC = np.pi / 180.0 / 3600.0


def _value(text: str):
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {'true': True, 'false': False}.get(text.lower(), text)


def one(regime: str, seed: int, duration: float, prim: dict) -> dict:
    sim = dict(REGIMES[regime], scenario='static', duration_s=duration, seed=seed)
    chunk = simulate_all(simulator_config(sim))
    cfg = primary_config(prim).smoothing
    q = cfg.angle_quantum_rad
    dth = chunk.imu.dtheta_b
    th_sm = np.empty_like(dth)
    worst_switch = 0.0
    for a in range(3):
        y = np.cumsum(np.rint(dth[:, a] / q).astype(np.int64))
        r = AdaptiveSmoother(cfg).run(y)
        s = r['y_clean'] + r['delta']
        th_sm[:, a] = q * np.diff(np.concatenate(([0.0], s)))
        sw = np.flatnonzero(np.diff(r['degree'].astype(int)))
        if sw.size:
            worst_switch = max(worst_switch, float(np.abs(np.diff(s)[sw]).max()) * q / ARCSEC)
    m, _ = _allan_metrics(dth, th_sm, 1000.0, {})
    n = m.get('primary.allan_arw_deg_per_sqrt_h', {})
    return {'Q': m['primary.allan_quantization_ratio'], 'ARW': m['primary.allan_arw_ratio'],
            'N_raw': n.get('raw', np.nan), 'N_sm': n.get('smoothed', np.nan),
            'N_sim': REGIMES[regime].get('gyro_arw_deg_per_sqrt_h', 0.003), 'switch': worst_switch}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=3600.0)
    ap.add_argument('--seeds', type=int, nargs='+', default=[11, 12, 13])
    ap.add_argument('--regimes', nargs='+', default=list(REGIMES))
    ap.add_argument('--set', nargs='*', default=[], metavar='NAME=VALUE', help='primary parameters')
    args = ap.parse_args()
    prim = {k: _value(v) for k, v in (kv.split('=', 1) for kv in args.set)}
    print(f'static {args.duration:.0f} s, primary overrides {prim or "none"}')
    print(f'{"regime":>10} {"seed":>4} {"Q ratio":>8} {"ARW ratio":>9} {"N raw":>8} {"N smoothed":>10} '
          f'{"N sim":>7} {"switch step":>11}')
    for regime in args.regimes:
        for seed in args.seeds:
            r = one(regime, seed, args.duration, prim)
            print(f'{regime:>10} {seed:>4} {r["Q"]:>8.1f} {r["ARW"]:>9.3f} {r["N_raw"]:>8.5f} '
                  f'{r["N_sm"]:>10.5f} {r["N_sim"]:>7.4f} {r["switch"]:>10.3f}"', flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
