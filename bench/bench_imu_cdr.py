"""Benchmark: bulk Imu CDR (``limu_damping.io.cdr.imu_bulk``) against rosbags per message.

Prints the time per message of ``encode_imu`` + ``decode_imu`` over whole arrays and of rosbags'
``serialize_cdr`` + ``deserialize_cdr`` one message at a time (the in-process baseline, same run),
and their ratio. Equality of the bytes is test/test_imu_cdr.py's job; this is speed only.

One process, one core; measured ~50-100x on an idle machine, less on this shared 2-core one (the
two paths are timed back to back, so the ratio holds up better than the absolute figures).
Usage: ``python bench/bench_imu_cdr.py [--n 100000] [--n-ref 2000] [--repeat 3]``.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np


def per_message_rosbags_s(n: int, rng) -> float:
    """Seconds per message of rosbags serialize_cdr + deserialize_cdr of random Imu messages."""
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    c, imu = ts.types, 'sensor_msgs/msg/Imu'
    msgs = []
    for i in range(n):
        sec, nsec = divmod(i * 1_000_000, 10**9)
        msgs.append(c[imu](
            header=c['std_msgs/msg/Header'](
                stamp=c['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec), frame_id='limu_link'),
            orientation=c['geometry_msgs/msg/Quaternion'](*rng.normal(size=4)),
            orientation_covariance=rng.normal(size=9),
            angular_velocity=c['geometry_msgs/msg/Vector3'](*rng.normal(size=3)),
            angular_velocity_covariance=rng.normal(size=9),
            linear_acceleration=c['geometry_msgs/msg/Vector3'](*rng.normal(size=3)),
            linear_acceleration_covariance=rng.normal(size=9)))
    t0 = time.perf_counter()
    for m in msgs:
        ts.deserialize_cdr(ts.serialize_cdr(m, imu), imu)
    return (time.perf_counter() - t0) / n


def per_message_bulk_s(n: int, rng) -> float:
    """Seconds per message of encode_imu + decode_imu over arrays of ``n`` messages."""
    from limu_damping.io.cdr.imu_bulk import decode_imu, encode_imu
    w, a, t_ns = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), np.arange(n) * 10**6
    decode_imu(encode_imu(t_ns[:1000], w[:1000], a[:1000]))          # warm-up
    t0 = time.perf_counter()
    out = decode_imu(encode_imu(t_ns, w, a, frame_id='limu_link'))
    dt = time.perf_counter() - t0
    assert len(out) == n
    return dt / n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--n', type=int, default=100_000, help='messages in the bulk arrays')
    ap.add_argument('--n-ref', type=int, default=2000, help='messages through rosbags')
    ap.add_argument('--repeat', type=int, default=3, help='alternating runs; the best of each')
    args = ap.parse_args()
    rng = np.random.default_rng(1)
    print(f'load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores')
    ref, bulk = [], []
    for _ in range(args.repeat):
        ref.append(per_message_rosbags_s(args.n_ref, rng))
        bulk.append(per_message_bulk_s(args.n, rng))
    r, b = min(ref), min(bulk)
    print(f'Imu CDR encode + decode per message: rosbags {r * 1e6:8.2f} us '
          f'({args.n_ref} messages), bulk {b * 1e6:8.3f} us ({args.n} messages)')
    print(f'bulk / rosbags speed ratio: {r / b:.1f}x (best of {args.repeat}, same run)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
