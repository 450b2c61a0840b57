"""Compile (and cache) the numba kernels once, at set-up time (the primary level's and the strapdown's).

The first ``PrimaryProcessor`` built on a machine compiles them (15-50 s); afterwards they load from the
cache (numba's, next to the installed modules) in a few seconds. ``make setup`` runs this after
installing; on a ROS machine run ``ros2 run limu_damping precompile`` once after each ``colcon build``
(the console script ``precompile``). Without numba it does nothing.
"""
from __future__ import annotations

import time

import numpy as np


def main() -> int:
    from limu_damping.core.primary import jit
    if not jit.HAVE_NUMBA:
        print('precompile: numba not available, the numpy path is used')
        return 0
    from limu_damping.core.primary.processor import PrimaryProcessor
    t0 = time.perf_counter()
    proc = PrimaryProcessor()
    n = 3000
    t_ns = np.arange(1, n + 1, dtype=np.int64) * 1_000_000
    proc.process(t_ns[:1], np.zeros((1, 3)), np.zeros((1, 3)))          # node path
    proc.process(t_ns[1:], np.zeros((n - 1, 3)), np.zeros((n - 1, 3)))  # batch path
    print(f'precompile: primary kernels ready in {time.perf_counter() - t0:.1f} s')
    from limu_damping.core.secondary.mechanization import Strapdown
    t0 = time.perf_counter()
    sd = Strapdown([1.0, 0.5, 100.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], 10)
    sd.run(np.full((20, 3), 1e-6), np.tile([0.0, 0.0, 9.8e-3], (20, 1)), 1e-3)   # batch path
    sd.step(np.zeros(3), np.zeros(3), 1e-3)                                    # node path
    print(f'precompile: strapdown kernel ready in {time.perf_counter() - t0:.1f} s')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
