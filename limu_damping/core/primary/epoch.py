"""Epoch work of the primary level (:mod:`limu_damping.core.primary.processor`): the epoch grid, the exact
epoch sums, stationarity detection, the coarse self-alignment and the bank of per-axis
:class:`~limu_damping.core.primary.drift_filter.DriftFilter` with the Earth-rate invariant, which sets the
compensation rate applied to the next epoch (damping ``K_omega``).

Epochs end at the first accepted stamp at or after each boundary of the grid ``t_epoch0 + j * epoch_ns``.
The per-sample paths (:mod:`limu_damping.core.primary.channels`) add every sample to ``N_SUMS`` exact
int64 sums (fixed-point units below), so an epoch's figures do not depend on how the input was split:

====== ============================================================
index  sum over the epoch's samples
====== ============================================================
0-2    angle counts per axis
3-5    sub-quantum remainder per axis, units of ``FRAC_Q`` rad
6-8    velocity increment per axis, units of ``DV_Q`` m/s
9      squared velocity increment, units of ``DV2_Q`` (m/s)^2
10-12  squared one-step smoothing residual per axis, counts^2 * ``RES2_SCALE``
13     samples with warm smoothing windows
14     samples
====== ============================================================
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from limu_damping.core.common import earth
from limu_damping.core.primary import kernels as _pk

# fixed-point units of the exact epoch sums (int64): sub-quantum remainder (rad), velocity increment
# (m/s), its square, squared one-step residual (counts^2)
FRAC_Q = _pk.FRAC_Q            # defined with the compiled loops that use them too
DV_Q = _pk.DV_Q
DV2_Q = _pk.DV2_Q
RES2_SCALE = _pk.RES2_SCALE
N_SUMS = 15


def next_boundary(nxt: int, t_end: int, epoch_ns: int) -> int:
    """The first epoch boundary after ``t_end`` on the grid ``nxt + j * epoch_ns``."""
    nxt += epoch_ns
    if nxt <= t_end:
        nxt += ((t_end - nxt) // epoch_ns + 1) * epoch_ns
    return nxt


@dataclass
class DriftEpoch:
    """Drift estimate at the end of one epoch (what /limu/drift publishes)."""

    t_ns: int
    drift_b: np.ndarray          # total drift estimate, rad/s (compensation applied + residual)
    sigma_b: np.ndarray          # its standard deviation, rad/s
    stationary: bool
    updated: bool                # the invariant was used at this epoch
    omega_axis_b: np.ndarray     # Earth rate projected on the axes (nan before alignment)


def bench_C_nb(heading: float, roll: float, pitch: float) -> np.ndarray:
    """``C_nb`` (ENU <- FLU) of a bench with heading (clockwise from North), roll and pitch (rad)."""
    yaw = np.pi / 2 - heading
    return Rotation.from_euler('ZYX', [yaw, pitch, roll]).as_matrix()


def coarse_alignment(f_b: np.ndarray, omega_b: np.ndarray, lat: float) -> np.ndarray:
    """``C_nb`` from mean specific force and rate on a stationary base (levelling + gyrocompassing).

    The specific force is matched exactly (levelling); the Earth rate fixes heading. A horizontal gyro
    drift ``d`` tilts the estimated heading by ~``d / (Omega cos lat)`` and is absorbed into it.
    """
    g = earth.gravity_magnitude(lat, 0.0)
    a = np.array([[0.0, 0.0, g], earth.omega_ie_n(lat)])
    b = np.array([f_b, omega_b])
    rot, _ = Rotation.align_vectors(a, b, weights=[np.inf, 1.0])
    return rot.as_matrix()


class EpochMixin:
    """The epoch work of :class:`~limu_damping.core.primary.processor.PrimaryProcessor` (a mixin:
    it works on the processor's state -- ``acc``, ``ax``, ``sm``, ``df``, the epoch grid and the attitude)."""

    def _fold_acc(self) -> None:
        """Add the compiled path's pending epoch sums to ``self.acc`` (integers: order-free)."""
        k = self._acc_k
        if k[N_SUMS - 1]:
            acc = self.acc
            for i, v in enumerate(k.tolist()):
                acc[i] += v
            k[:] = 0

    def _zero_epoch_acc(self) -> None:
        self.acc = [0] * N_SUMS             # exact integer epoch sums (Python ints)
        self.e_n = 0
        self.e_act = 0
        self.e_dth = np.zeros(3)
        self.e_dv = np.zeros(3)
        self.e_res2 = np.zeros(3)

    @property
    def omega_axis_b(self) -> np.ndarray:
        """Earth rate in body axes (rad/s), nan until the attitude is known."""
        if self.C_nb is None:
            return np.full(3, np.nan)
        return self.C_nb.T @ self.omega_ie_n

    def _segments(self, t) -> list:
        """Epoch segments ``(a0, b, closes)`` of a run: each ends at the first stamp >= the next
        epoch boundary.

        The stamps of a run increase strictly, so the segment ends are the distinct first indices at
        or after every grid point ``next_epoch + j * epoch_ns`` up to the last stamp (a grid point
        skipped by a long interval maps to the same index): one ``searchsorted`` for the whole run.
        """
        n = t.size
        nxt, E = self.next_epoch, self.epoch_ns
        last = int(t[-1])
        if last < nxt:
            return [(0, n, False)]
        J = (last - nxt) // E + 1                      # grid points <= the last stamp
        if J > n + 2:                                  # a long jump ahead: the loop, bounded memory
            return self._segments_loop(t)
        ends = np.unique(np.searchsorted(t, nxt + E * np.arange(J, dtype=np.int64), side='left'))
        segs = []
        a0 = 0
        for k in ends.tolist():
            segs.append((a0, k + 1, True))
            a0 = k + 1
        if a0 < n:
            segs.append((a0, n, False))
        return segs

    def _segments_loop(self, t) -> list:
        """:meth:`_segments` one boundary at a time (the reference; any stamps)."""
        n = t.size
        segs = []
        a0 = 0
        nxt = self.next_epoch
        while a0 < n:
            k = int(np.searchsorted(t[a0:], nxt, side='left')) + a0
            segs.append((a0, min(k, n - 1) + 1, k < n))
            if k >= n:
                break
            nxt = next_boundary(nxt, int(t[k]), self.epoch_ns)
            a0 = k + 1
        return segs

    def _close_epoch(self, t_end: int, k: int, events, degree_k) -> None:
        """Close the epoch ending at stamp ``t_end``: stationarity, alignment, one drift-filter epoch
        per axis, the new compensation; appends a :class:`DriftEpoch` to ``events``. ``k`` indexes the
        per-axis ``_yc_arr`` / ``_de_arr`` of the last sample, ``degree_k`` its degree per axis."""
        c = self.cfg
        T = (t_end - self.t_epoch_start) * 1e-9
        if self._kern is not None:
            self._fold_acc()
        E = self.acc                                   # exact integer sums (Python ints)
        self.acc = [0] * N_SUMS
        n = E[14]
        q = self.q
        ax = self.ax
        ax[0].F_int += E[3]
        ax[1].F_int += E[4]
        ax[2].F_int += E[5]
        # scalar Python arithmetic, written out for the three axes (a handful of numbers per epoch;
        # the operations and their order are those of sum() over the axes)
        d0, d1, d2 = q * E[0] + E[3] * FRAC_Q, q * E[1] + E[4] * FRAC_Q, q * E[2] + E[5] * FRAC_Q
        v0, v1, v2 = E[6] * DV_Q, E[7] * DV_Q, E[8] * DV_Q
        self.e_n, self.e_act = n, E[13]
        self.e_res2 = [E[10] / RES2_SCALE, E[11] / RES2_SCALE, E[12] / RES2_SCALE]
        self.e_dth, self.e_dv = [d0, d1, d2], [v0, v1, v2]
        rate = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) / T
        dt_mean = T / n
        mean_sq = (v0 / n) ** 2 + (v1 / n) ** 2 + (v2 / n) ** 2
        var = (E[9] * DV2_Q / n - mean_sq) / dt_mean ** 2
        f_mean = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2) / T
        stationary = bool(rate < c['stat_max_rate'] and math.sqrt(max(var, 0.0)) < c['stat_max_accel_std']
                          and abs(f_mean - self.g) < c['stat_max_gravity_dev'])
        t_s = (t_end - self.t0) * 1e-9
        # invariant_until_s > 0: the invariant is used only in that calibration window, then the
        # estimate is held (the free-run test of the drift estimate itself).
        in_window = c.get('invariant_until_s', 0.0) <= 0.0 or t_s <= c['invariant_until_s']
        use = stationary and self.epoch_clean and in_window
        if c['attitude_source'] == 'self_alignment' and self.C_nb is None:
            if use:
                self._align[0] += T
                self._align[1] = self._align[1] + np.array(self.e_dth)
                self._align[2] = self._align[2] + np.array(self.e_dv)
                if self._align[0] >= c['alignment_s']:
                    Ta = self._align[0]
                    self.C_nb = coarse_alignment(self._align[2] / Ta, self._align[1] / Ta, c['latitude'])
            else:
                self._align = [0.0, np.zeros(3), np.zeros(3)]
        om_b = self._omega_axis if self._omega_axis is not None else self.omega_axis_b
        if self.C_nb is not None:
            self._omega_axis = om_b
        om_list = om_b.tolist()
        updated = False
        # Python floats read once and written back once (numpy scalar access costs more than the
        # arithmetic here); the same values as reading ``st.comp`` / ``self._ext[a]`` per axis
        comp, ext = self._ax_f[:, 1].tolist(), self._ext.tolist()
        yc_k = [self.ax[a]._yc_arr[k] for a in range(3)]
        de_k = [self.ax[a]._de_arr[k] for a in range(3)]
        deg = degree_k.tolist() if isinstance(degree_k, np.ndarray) else [int(m) for m in degree_k]
        # variance of the smoothed angle at the epoch end (rad^2), per axis: the epoch's residual MSE
        # / (1 + prediction gain) estimates the per-sample noise; times the window-end gain ~(m+1)^2/N
        # it is the smoothed-angle error. Raw quantization when the window is not warm.
        floor = c['angle_noise_floor'] ** 2
        n_act = self.e_act
        raw = self.bypass or n_act < n // 2 or n_act < 32
        drift, sigma = [0.0] * 3, [0.0] * 3
        try:
            for a in range(3):
                st, f = ax[a], self.df[a]
                # own compensation integral over this epoch: the external part is left out so that
                # the filter neither sees it as a drift change nor damps it away (exactly once)
                st.C += (comp[a] - ext[a]) * T
                theta_c = q * (float(yc_k[a]) + float(de_k[a])) + st.F_int * FRAC_Q - st.C
                if raw:
                    R = q ** 2 / 12.0 + floor
                else:
                    m, w = deg[a], self.sm[a].w
                    R = q ** 2 * ((self.e_res2[a] / n_act) / (1.0 + w.gain_pred[m])) * w.gain_end[m] + floor
                comp[a] += f.epoch(t_s, theta_c, use, om_list[a], R)
                updated = updated or f.last is not None
                drift[a], sigma[a] = f.drift, f.sigma
        finally:
            self._ax_f[:, 1] = comp
        self.stationary = stationary
        ds = np.array((drift, sigma))
        ev = DriftEpoch(t_end, ds[0], ds[1], stationary, updated, om_b)
        events.append(ev)
        self.last_event = ev
        self.n_epochs += 1
        self.t_epoch_start = t_end
        self.next_epoch = next_boundary(self.next_epoch, t_end, self.epoch_ns)
        self.epoch_clean = True
