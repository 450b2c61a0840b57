"""What the corrected stream says about motion, sample by sample: the carried attitude and the spread of
short-bin rates over an epoch.

One state vector (:data:`N_STATE` float64, layout below) is advanced by every corrected angle increment
``dtheta_b`` and velocity increment ``dv_b``, in sample order:

* ``q_nb`` (scalar first, ``C_nb`` = ENU <- FLU) is right-multiplied by the rotation of the increment,
  ``q <- q (x) dq(dtheta_b)``. The Earth's rotation of the navigation frame multiplies from the left,
  which commutes with the right products, so it is applied once per epoch
  (:mod:`limu_damping.core.primary.attitude`). ``dq`` uses the series of ``cos(theta/2)`` and
  ``sin(theta/2)/theta`` to ``theta^6`` below 0.1 rad (error < 1e-15), the exact functions above;
* the increments are summed over bins of ``bin_samples`` samples; each full bin adds its angle and
  velocity sums and their squares to the epoch's totals (the partial bin at an epoch close is dropped).
  The bin rates' spread shows a vehicle's rocking or a turntable's motion that the epoch's net rotation
  and mean specific force can hide (:mod:`limu_damping.core.primary.stationarity`).

Only additions, multiplications, divisions and square roots in a fixed order: the compiled loop and
the Python one give the same bits, so the block and the per-sample paths of the processor agree.
"""
from __future__ import annotations

import math

import numpy as np

from limu_damping.core.primary import jit

__all__ = ['N_STATE', 'Q', 'BIN_N', 'BINS', 'TH_SUM', 'TH_SQ', 'DV_SUM', 'DV_SQ', 'new_state',
           'step_sample', 'step_rows', 'restart_bins']

# layout of the state vector
Q = 0            # q_nb, 4 (scalar first)
BIN_N = 4        # samples in the current bin
BIN_TH = 5       # the current bin's angle sum, 3
BIN_DV = 8       # the current bin's velocity sum, 3
BINS = 11        # full bins this epoch
TH_SUM = 12      # sum over full bins of the bin angle, 3
TH_SQ = 15       # sum of its squares, 3
DV_SUM = 18      # sum over full bins of the bin velocity increment, 3
DV_SQ = 21       # sum of its squares, 3
N_STATE = 24


def new_state() -> list:
    """Identity attitude, no bins."""
    s = [0.0] * N_STATE
    s[Q] = 1.0
    return s


def restart_bins(s: list) -> None:
    """An epoch close, gap or reset: the bins start over (the attitude is kept)."""
    for i in range(BIN_N, N_STATE):
        s[i] = 0.0


def step_sample(s: list, dx, dy, dz, vx, vy, vz, bin_samples: float, carry: bool) -> None:
    """One sample (angle increment ``d*`` rad, velocity increment ``v*`` m/s) into ``s`` (a list)."""
    if carry:
        t2 = dx * dx + dy * dy + dz * dz
        if t2 < 1e-2:
            c = 1.0 - t2 / 8.0 + t2 * t2 / 384.0 - t2 * t2 * t2 / 46080.0
            h = 0.5 - t2 / 48.0 + t2 * t2 / 3840.0 - t2 * t2 * t2 / 645120.0
        else:
            th = math.sqrt(t2)
            c = math.cos(0.5 * th)
            h = math.sin(0.5 * th) / th
        bx, by, bz = h * dx, h * dy, h * dz
        q0, q1, q2, q3 = s[0], s[1], s[2], s[3]
        s[0] = q0 * c - q1 * bx - q2 * by - q3 * bz
        s[1] = q0 * bx + q1 * c + q2 * bz - q3 * by
        s[2] = q0 * by - q1 * bz + q2 * c + q3 * bx
        s[3] = q0 * bz + q1 * by - q2 * bx + q3 * c
    s[5] += dx
    s[6] += dy
    s[7] += dz
    s[8] += vx
    s[9] += vy
    s[10] += vz
    s[4] += 1.0
    if s[4] >= bin_samples:
        s[11] += 1.0
        for a in range(3):
            b = s[5 + a]
            s[12 + a] += b
            s[15 + a] += b * b
            v = s[8 + a]
            s[18 + a] += v
            s[21 + a] += v * v
            s[5 + a] = 0.0
            s[8 + a] = 0.0
        s[4] = 0.0


@jit.njit(cache=True)
def _step_rows_compiled(s, d, v, bin_samples, carry):
    for i in range(d.shape[0]):
        dx, dy, dz = d[i, 0], d[i, 1], d[i, 2]
        if carry:
            t2 = dx * dx + dy * dy + dz * dz
            if t2 < 1e-2:
                c = 1.0 - t2 / 8.0 + t2 * t2 / 384.0 - t2 * t2 * t2 / 46080.0
                h = 0.5 - t2 / 48.0 + t2 * t2 / 3840.0 - t2 * t2 * t2 / 645120.0
            else:
                th = math.sqrt(t2)
                c = math.cos(0.5 * th)
                h = math.sin(0.5 * th) / th
            bx, by, bz = h * dx, h * dy, h * dz
            q0, q1, q2, q3 = s[0], s[1], s[2], s[3]
            s[0] = q0 * c - q1 * bx - q2 * by - q3 * bz
            s[1] = q0 * bx + q1 * c + q2 * bz - q3 * by
            s[2] = q0 * by - q1 * bz + q2 * c + q3 * bx
            s[3] = q0 * bz + q1 * by - q2 * bx + q3 * c
        s[5] += dx
        s[6] += dy
        s[7] += dz
        s[8] += v[i, 0]
        s[9] += v[i, 1]
        s[10] += v[i, 2]
        s[4] += 1.0
        if s[4] >= bin_samples:
            s[11] += 1.0
            for a in range(3):
                b = s[5 + a]
                s[12 + a] += b
                s[15 + a] += b * b
                w = s[8 + a]
                s[18 + a] += w
                s[21 + a] += w * w
                s[5 + a] = 0.0
                s[8 + a] = 0.0
            s[4] = 0.0


def step_rows(s: list, dtheta_b: np.ndarray, dv_b: np.ndarray, bin_samples: float, carry: bool,
              compiled: bool) -> None:
    """The rows of ``dtheta_b``, ``dv_b`` (n, 3) in order into ``s`` (a list, updated in place)."""
    n = dtheta_b.shape[0]
    if n == 0:
        return
    if compiled:
        a = np.array(s, dtype=np.float64)
        _step_rows_compiled(a, np.ascontiguousarray(dtheta_b, dtype=np.float64),
                            np.ascontiguousarray(dv_b, dtype=np.float64), float(bin_samples), bool(carry))
        s[:] = a.tolist()
        return
    for (dx, dy, dz), (vx, vy, vz) in zip(dtheta_b.tolist(), dv_b.tolist()):
        step_sample(s, dx, dy, dz, vx, vy, vz, bin_samples, carry)
