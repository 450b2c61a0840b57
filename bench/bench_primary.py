"""Throughput of the primary processing against scipy.signal.savgol_filter, in the same run.

For N in (257, 513, 1001) on a synthetic static 3-axis 1 kHz record (Earth rate + drift + ARW +
accumulated-angle quantization), prints samples/s and x real time of

* ``savgol_filter(theta, N, 2, axis=0)`` on the accumulated angle (the baseline: smoothing only);
* the batch ``PrimaryProcessor.process`` over the whole array (smoothing + spikes + stationarity +
  drift filters + compensation), fixed degree m = 2 and adaptive 1..3;
* ``AdaptiveSmoother.run`` alone on the three count streams (smoothing only, like the baseline);

and the per-sample cost of the streaming path (one-sample calls, as the node makes them).
Figures are wall-clock on a shared machine: noisy; compare the ratios within one run.

    .venv/bin/python bench/bench_primary.py [--duration 600] [--repeat 3]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.signal import savgol_filter

from limu_damping.core.common import earth
from limu_damping.core.primary import jit
from limu_damping.core.primary.attitude import bench_C_nb
from limu_damping.core.primary.gram.compiled import AdaptiveSmoother
from limu_damping.core.primary.processor import PrimaryProcessor
from limu_damping.params.primary import primary_config

ARCSEC = np.pi / 180 / 3600


def synthetic(dur_s: float, seed: int = 1, rate: float = 1000.0):
    rng = np.random.default_rng(seed)
    n = int(dur_s * rate)
    dt = 1.0 / rate
    t_ns = np.arange(1, n + 1, dtype=np.int64) * int(1e9 / rate)
    lat = np.radians(55.75)
    C = bench_C_nb(0.3, 0.0, 0.0)
    w_b = C.T @ earth.omega_ie_n(lat) + np.array([0.3, -0.2, 0.4]) * ARCSEC
    arw = 0.003 * np.pi / 180 / 60
    theta = np.cumsum(w_b * dt + arw * np.sqrt(dt) * rng.standard_normal((n, 3)), axis=0)
    pulse = 3.3 * ARCSEC
    th_q = pulse * np.floor(theta / pulse + rng.random((n, 3)))
    dth = np.diff(np.vstack((np.zeros(3), th_q)), axis=0)
    f_b = C.T @ np.array([0.0, 0.0, earth.gravity_magnitude(lat, 0.0)])
    dv = f_b * dt + 2e-4 * np.sqrt(dt) * rng.standard_normal((n, 3))
    return t_ns, dth, dv, th_q


def timed(fn):
    """Wall-clock and process CPU seconds of one call."""
    w0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w0, time.process_time() - c0


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=600.0, help='record length, s (1 kHz, 3 axes)')
    ap.add_argument('--repeat', type=int, default=3, help='best of this many interleaved runs')
    ap.add_argument('--stream-samples', type=int, default=5000)
    args = ap.parse_args(argv)
    w0 = time.perf_counter()
    PrimaryProcessor(primary_config())        # loads (first time: compiles) the numba kernels
    print(f'numba kernels: {"yes" if jit.HAVE_NUMBA else "no (numpy fallback)"}; '
          f'first PrimaryProcessor incl. kernel load {time.perf_counter() - w0:.2f} s')
    t_ns, dth, dv, th_q = synthetic(args.duration)
    n = t_ns.size
    print(f'record: {args.duration:.0f} s, 3 axes at 1 kHz ({n} samples per axis); best of {args.repeat} '
          'interleaved runs; wall clock (cpu = process CPU time) on a shared machine: noisy')
    print(f"{'N':>5} {'method':<36} {'wall s':>7} {'cpu s':>7} {'samples/s':>10} {'x real time':>11} "
          f"{'x rt (cpu)':>10} {'vs savgol':>9} {'cpu vs sg':>9}")
    for N in (257, 513, 1001):
        methods = [('savgol_filter m=2 (baseline)', lambda N=N: savgol_filter(th_q, N, 2, axis=0))]
        for label, kw in (('PrimaryProcessor batch, m=2', dict(degree_min=2, degree_max=2)),
                          ('PrimaryProcessor batch, m=1..3', dict(degree_min=1, degree_max=3))):
            cfg = primary_config({'window_length': N, 'bench_heading_deg': float(np.degrees(0.3)), **kw})
            methods.append((label, lambda cfg=cfg: PrimaryProcessor(cfg).process(t_ns, dth, dv)))
        y = np.rint(th_q / (3.3 * ARCSEC)).astype(np.int64)
        sm_cfg = primary_config({'window_length': N, 'degree_min': 1, 'degree_max': 3}).smoothing
        methods.append(('AdaptiveSmoother.run x3, m=1..3', lambda sm_cfg=sm_cfg, y=y: [
            AdaptiveSmoother(sm_cfg).run(y[:, a]) for a in range(3)]))
        best = {label: [np.inf, np.inf] for label, _ in methods}
        for _ in range(args.repeat):
            for label, fn in methods:
                w, c = timed(fn)
                best[label] = [min(best[label][0], w), min(best[label][1], c)]
        w_sg, c_sg = best[methods[0][0]]
        for label, (w, c) in best.items():
            print(f'{N:>5} {label:<36} {w:7.3f} {c:7.3f} {3 * n / w:10.3e} {args.duration / w:11.0f} '
                  f'{args.duration / c:10.0f} {w_sg / w:9.2f} {c_sg / c:9.2f}')
    # per-epoch work in situ (batch run, N=257, m=1..3): thread CPU of _close_epoch (3 drift filters,
    # stationarity, events) incl. ~2 us of timer calls; the cold-cache cost, higher than a hot loop's
    cfg = primary_config({'bench_heading_deg': float(np.degrees(0.3))})
    spent = [0.0, 0]
    close = PrimaryProcessor._close_epoch

    def timed_close(self, *a):
        c0 = time.thread_time()
        close(self, *a)
        spent[0] += time.thread_time() - c0
        spent[1] += 1

    PrimaryProcessor._close_epoch = timed_close
    try:
        per_epoch = np.inf
        for _ in range(args.repeat):
            spent[:] = [0.0, 0]
            PrimaryProcessor(cfg).process(t_ns, dth, dv)
            per_epoch = min(per_epoch, spent[0] / spent[1])
    finally:
        PrimaryProcessor._close_epoch = close
    print(f'per-epoch work (batch, 3 axes): {per_epoch * 1e6:.1f} us cpu per {cfg.drift.epoch_s:g} s epoch '
          f'({spent[1]} epochs; best of {args.repeat})')
    # streaming: one-sample calls, after the warm-up
    cfg = primary_config({'bench_heading_deg': float(np.degrees(0.3))})
    proc = PrimaryProcessor(cfg)
    proc.process(t_ns[:3000], dth[:3000], dv[:3000])
    k = min(args.stream_samples, n - 3000)
    w0, c0 = time.perf_counter(), time.process_time()
    for j in range(3000, 3000 + k):
        proc.process(t_ns[j:j + 1], dth[j:j + 1], dv[j:j + 1])
    el, cpu = time.perf_counter() - w0, time.process_time() - c0
    print(f'streaming (N=257, m=1..3): {el / k * 1e6:.1f} us wall, {cpu / k * 1e6:.1f} us cpu per 3-axis '
          f'sample ({k} one-sample calls; budget at 1 kHz: 1000 us)')


if __name__ == '__main__':
    main()
