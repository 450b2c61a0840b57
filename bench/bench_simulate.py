"""Benchmark: `limu-damping simulate` (static, 1 kHz) in x real time, and the bulk bag paths.

Prints
* simulate: x real time including writing, and the simulator core alone (same run, no writing);
* Imu bag writing: bulk records vs rosbags' per-message ``serialize_cdr`` + ``Writer.write``
  (the in-process baseline), msg/s and ratio;
* Imu bag reading: bulk decode vs rosbags' ``Reader.messages`` + ``deserialize_cdr``, msg/s, ratio.

One process, one core. On this shared 2-core machine the figures are noisy (±20 %).
Usage: ``python bench/bench_simulate.py [--duration 600]``.
"""
from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def _simulate(duration_s: float, out: Path) -> tuple[float, float]:
    from limu_damping.cli.commands.simulate import write_bag
    from limu_damping.core.sim.simulator import Simulator
    from limu_damping.params.simulator import SIMULATOR_SPECS, simulator_config
    from limu_damping.params.spec import resolve

    values = resolve(SIMULATOR_SPECS, {'scenario': 'static', 'duration_s': duration_s, 'seed': 1,
                                       'imu_rate_hz': 1000})
    t0 = time.perf_counter()
    sim = Simulator(simulator_config(values))
    while sim.next_chunk(10_000) is not None:
        pass
    t_core = time.perf_counter() - t0
    t0 = time.perf_counter()
    write_bag(values, out, progress=False)
    t_all = time.perf_counter() - t0
    return t_all, t_core


def _write_rates(n: int, tmp: Path) -> tuple[float, float]:
    from rosbags.rosbag2 import StoragePlugin, Writer

    from limu_damping.io.bag import TYPESTORE, BagWriter
    from limu_damping.io.cdr.imu_bulk import encode_imu

    rng = np.random.default_rng(0)
    t_ns = np.arange(1, n + 1, dtype=np.int64) * 1_000_000
    w, a = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    T = TYPESTORE.types
    # Baseline: what a straightforward rosbags writer does per message.
    t0 = time.perf_counter()
    with Writer(tmp / 'ref', version=9, storage_plugin=StoragePlugin.MCAP) as wr:
        c = wr.add_connection('/limu/imu/raw', 'sensor_msgs/msg/Imu', typestore=TYPESTORE)
        for i in range(n):
            sec, nsec = divmod(int(t_ns[i]), 10**9)
            m = T['sensor_msgs/msg/Imu'](
                header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec, nsec),
                                                frame_id='limu_link'),
                orientation=T['geometry_msgs/msg/Quaternion'](0.0, 0.0, 0.0, 1.0),
                orientation_covariance=np.r_[-1.0, np.zeros(8)],
                angular_velocity=T['geometry_msgs/msg/Vector3'](*w[i]),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=T['geometry_msgs/msg/Vector3'](*a[i]),
                linear_acceleration_covariance=np.zeros(9))
            wr.write(c, int(t_ns[i]), bytes(TYPESTORE.serialize_cdr(m, 'sensor_msgs/msg/Imu')))
    rate_ref = n / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    with BagWriter(tmp / 'bulk') as bw:
        for k in range(0, n, 10_000):
            bw.write_imu(t_ns[k:k + 10_000], w[k:k + 10_000], a[k:k + 10_000])
    rate_bulk = n / (time.perf_counter() - t0)
    # Pre-serialized records through rosbags' Writer.write (is the writer itself the bottleneck?)
    rec = encode_imu(t_ns, w, a)
    t0 = time.perf_counter()
    with Writer(tmp / 'pre', version=9, storage_plugin=StoragePlugin.MCAP) as wr:
        c = wr.add_connection('/limu/imu/raw', 'sensor_msgs/msg/Imu', typestore=TYPESTORE)
        for i in range(n):
            wr.write(c, int(t_ns[i]), rec[i].tobytes())
    rate_pre = n / (time.perf_counter() - t0)
    return rate_ref, rate_bulk, rate_pre


def _read_rates(bag: Path, n_ref: int) -> tuple[float, float, int]:
    from rosbags.rosbag2 import Reader

    from limu_damping.io.bag import TYPESTORE, BagReader

    t0 = time.perf_counter()
    with BagReader(bag) as br:
        imu = br.read_imu()
    rate_bulk = len(imu) / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    k = 0
    with Reader(bag) as r:
        conns = [c for c in r.connections if c.topic == '/limu/imu/raw']
        for _, _, raw in r.messages(connections=conns):
            m = TYPESTORE.deserialize_cdr(raw, 'sensor_msgs/msg/Imu')
            _ = (m.angular_velocity.x, m.linear_acceleration.x)
            k += 1
            if k == n_ref:
                break
    rate_ref = k / (time.perf_counter() - t0)
    return rate_ref, rate_bulk, len(imu)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=600.0, help='simulated seconds (static)')
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix='bench_simulate_'))
    try:
        _simulate(1.0, tmp / 'warm')                      # imports, first-call costs
        t_all, t_core = _simulate(args.duration, tmp / 'bag')
        size = sum(p.stat().st_size for p in (tmp / 'bag').iterdir())
        print(f'simulate static 1 kHz, {args.duration:g} s: {t_all:.2f} s wall -> '
              f'{args.duration / t_all:.0f}x real time incl. writing (target >= 100x); '
              f'core alone {args.duration / t_core:.0f}x; bag {size / 2**20:.0f} MiB')
        n = 100_000
        ref, bulk, pre = _write_rates(n, tmp)
        print(f'Imu write: bulk {bulk / 1e3:.0f}k msg/s vs rosbags per-message serialize+write '
              f'{ref / 1e3:.0f}k msg/s -> {bulk / ref:.1f}x; rosbags Writer.write of '
              f'pre-serialized records alone {pre / 1e3:.0f}k msg/s')
        ref_r, bulk_r, n_imu = _read_rates(tmp / 'bag', 100_000)
        print(f'Imu read ({n_imu} msgs): bulk {bulk_r / 1e3:.0f}k msg/s vs rosbags '
              f'Reader+deserialize_cdr {ref_r / 1e3:.0f}k msg/s -> {bulk_r / ref_r:.1f}x')
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == '__main__':
    main()
