"""What the secondary processing records besides its state: the navigation outputs on the output
grid, and (opt-in, for the offline evaluation) the per-epoch solutions, the Lambda trace and the GPS
innovations.

What the records are for: docs/algorithms.md, Evaluation.

The navigation outputs are what a node publishes: it drains them with
:meth:`NavOutputSampler.outputs` after every input. The evaluation records grow with the run, so a
processor keeps them only when built with ``record=True`` (``limu-damping process`` does, the node
does not).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from limu_damping.core.secondary.error_model import ATT, BA, BG, N_STATES, POS, SA, SG, VEL, lla_remove_error

__all__ = ['NavOutputs', 'NavOutputSampler', 'EvaluationRecorder']


@dataclass
class NavOutputs:
    """Navigation solutions at the output rate (corrected by the current error estimate)."""

    t_ns: np.ndarray
    lla: np.ndarray
    vel_n: np.ndarray
    quat_nb: np.ndarray
    sigma: np.ndarray            # (m, 15) one-sigma of the 15 error states (ENU m, m/s, rad, ...)
    gyro_bias_b: np.ndarray      # total estimate of the stream's gyro drift, rad/s
    accel_bias_b: np.ndarray     # m/s^2
    P: np.ndarray | None = None  # full filter covariance at the last output (15 or 18 states)


class NavOutputSampler:
    """Solutions on the output grid (every ``output_period_ns`` from the navigation start), each at
    the first major epoch at or after its grid time, corrected by ``x(t) = x + (t - t_i) F x``."""

    def __init__(self, output_period_ns: int):
        self._out_ns = int(output_period_ns)
        self.clear()

    def clear(self) -> None:
        self._rows: list = []
        self._next_ns: int | None = None

    def start(self, t_ns: int | None) -> None:
        """The grid starts at the navigation start ``t_ns`` (None: no navigation)."""
        self._next_ns = None if t_ns is None else int(t_ns)

    def sample(self, stamps, out, filt) -> None:
        """Grid solutions among the major epochs ``stamps`` of one segment (``out``: the strapdown's
        :class:`~limu_damping.core.secondary.mechanization.NavArrays`) of the
        :class:`~limu_damping.core.secondary.epoch_filter.EpochFilter` ``filt``."""
        if self._out_ns <= 0 or stamps.size == 0 or stamps[-1] < self._next_ns:
            return
        grid_end = int(stamps[-1])
        n_grid = (grid_end - self._next_ns) // self._out_ns + 1
        grid = self._next_ns + self._out_ns * np.arange(n_grid, dtype=np.int64)
        ks = np.unique(np.searchsorted(stamps, grid, side='left'))
        ts = stamps[ks]
        kf = filt.kf
        dt = (ts - filt.t_epoch_ns) * 1e-9
        x = kf.x[None, :] + dt[:, None] * (filt.F @ kf.x)[None, :]
        q = (Rotation.from_rotvec(x[:, ATT]) * Rotation.from_quat(out.quat_nb[ks])).as_quat()
        sig = np.sqrt(np.maximum(kf.cov.diag[:N_STATES], 0.0))
        self._rows.append((ts, lla_remove_error(out.lla[ks], x[:, POS]), out.vel_n[ks] - x[:, VEL], q,
                           np.tile(sig, (ks.size, 1)), filt.b_g + x[:, BG], filt.b_a + x[:, BA]))
        last = int(ts[-1])
        self._next_ns = self._next_ns + self._out_ns * ((last - self._next_ns) // self._out_ns + 1)

    def newest(self):
        """The newest recorded solution ``(t_ns, lla, vel_n, quat_nb, sigma)``, or None."""
        if not self._rows:
            return None
        r = self._rows[-1]
        return int(r[0][-1]), r[1][-1], r[2][-1], r[3][-1], r[4][-1]

    def outputs(self, P, clear: bool = True) -> NavOutputs:
        """Solutions recorded since the last call (``clear``) or since the start; ``P``: the filter
        covariance to attach (None without a filter)."""
        rows = self._rows
        if clear:
            self._rows = []
        if not rows:
            z3 = np.zeros((0, 3))
            return NavOutputs(np.zeros(0, np.int64), z3, z3, np.zeros((0, 4)), np.zeros((0, 15)),
                              z3, z3, P)
        cols = [np.concatenate(c) for c in zip(*rows)]
        return NavOutputs(cols[0].astype(np.int64), *cols[1:], P=P)


class EvaluationRecorder:
    """Per-epoch solutions and covariances, the Lambda trace and the GPS innovations."""

    EPOCH_KEYS = ('t_ns', 'lla', 'vel_n', 'quat_nb', 'gyro_bias_b', 'accel_bias_b', 'P', 'scale_b',
                  'P_nav')

    def __init__(self):
        self.clear()

    def clear(self) -> None:
        self._epochs: list = []
        self._lambdas: list = []
        self._innovations: list = []

    def add_innovation(self, t_ns: int, kind: str, report) -> None:
        self._innovations.append((t_ns, kind, report.innovation, report.beta, report.flagged, report.nis))

    def add_epoch(self, t_ns: int, filt, lam) -> None:
        """After the epoch's updates: ``lam`` the damping's Lambda, and the corrected solution and
        covariance of :class:`~limu_damping.core.secondary.epoch_filter.EpochFilter` ``filt``."""
        self._lambdas.append((t_ns, lam))
        x, sd = filt.kf.x, filt.sd
        q = (Rotation.from_rotvec(x[ATT]) * Rotation.from_quat(sd.quat_nb)).as_quat()
        P = filt.kf.P
        sf = np.concatenate([filt.s_a + x[SA], filt.s_g + x[SG]]) if filt.sf else np.zeros(6)
        self._epochs.append((t_ns, lla_remove_error(sd.lla, x[POS]), sd.vel_n - x[VEL], q,
                             filt.b_g + x[BG], filt.b_a + x[BA], P[:N_STATES, :N_STATES], sf,
                             P[:filt.n_nav, :filt.n_nav]))

    def lambda_trace(self, n_nav: int, clear: bool = True):
        rows = self._lambdas
        if clear:
            self._lambdas = []
        if not rows:
            return np.zeros(0, np.int64), np.zeros((0, n_nav))
        return np.array([r[0] for r in rows], np.int64), np.array([r[1] for r in rows])

    def epoch_solutions(self, clear: bool = True) -> dict:
        rows = self._epochs
        if clear:
            self._epochs = []
        if not rows:
            return {k: np.zeros((0,)) for k in self.EPOCH_KEYS}
        out = {k: np.array(v) for k, v in zip(self.EPOCH_KEYS, zip(*rows))}
        out['t_ns'] = out['t_ns'].astype(np.int64)
        return out

    def innovations(self, clear: bool = True) -> list:
        rows = self._innovations
        if clear:
            self._innovations = []
        return rows
