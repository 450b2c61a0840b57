"""The three gyro channels of the primary level: integer angle counts, adaptive Gram smoothing, corrected
increments and the exact epoch sums (docs/algorithms.md, Gram smoothing).

Corrected increment of axis ``a`` at sample ``k``::

    dtheta_out = q * ((y_k - y_{k-1}) + (delta_k - delta_{k-1})) + frac_k - c_a * dt_k

``y`` = cleaned angle counts, ``delta`` = smoothed minus cleaned angle (counts), ``frac`` = the part of
the raw increment below one quantum ``q`` (passed through, so nothing is lost), ``c_a`` = the
compensation rate in force. Sums of output increments telescope: the output angle stays within the
smoothing error of the raw angle minus the compensation (bounded, not accumulating). Every sample also
adds to the exact epoch sums (:mod:`limu_damping.core.primary.epoch_sums`).

Two forms of the same operations: :class:`ChannelBank`, in Python/numpy (the reference, and the
fallback without numba), and :class:`CompiledChannelBank`, through the compiled loops of
:mod:`limu_damping.core.primary.channel_kernels`. They give the same numbers bit for bit (tested), for
any split of the input into calls.

A *run* is a stretch of accepted samples with no reset or gap inside (except possibly at its first
sample); the epoch clock cuts it into *segments*, each ending at an epoch boundary or at the end of the
run (:meth:`limu_damping.core.primary.epoch.EpochClock.segments`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from limu_damping.core.primary import channel_kernels as ck
from limu_damping.core.primary import jit
from limu_damping.core.primary.classify import classify_clean
from limu_damping.core.primary.epoch_sums import (
    COUNTS,
    DV,
    DV2,
    DV2_Q,
    DV_Q,
    FRAC,
    FRAC_Q,
    N_SUMS,
    RES2,
    RES2_SCALE,
    SAMPLES,
    WARM,
    EpochSums,
)
from limu_damping.core.primary.gram.basis import fir_weights
from limu_damping.core.primary.gram.compiled import AdaptiveSmootherKernel
from limu_damping.core.primary.gram.reference import AdaptiveSmootherNumpy
from limu_damping.params.primary import SmoothingConfig

__all__ = ['ChannelBank', 'CompiledChannelBank', 'RunEnds', 'channel_bank']


@dataclass
class RunEnds:
    """What a run leaves per epoch segment (rows): the sums of its samples and, at its last sample,
    the cleaned counts ``y_clean``, smoothed minus cleaned ``delta`` and the degree, per axis."""

    sums: np.ndarray          # (nseg, N_SUMS) int64
    y_clean: np.ndarray       # (nseg, 3) int64
    delta: np.ndarray         # (nseg, 3) float
    degree: np.ndarray        # (nseg, 3) int64

    def state(self, s: int) -> tuple[list, list, list]:
        """``(y_clean, delta, degree)`` per axis at the end of segment ``s``."""
        return self.y_clean[s].tolist(), self.delta[s].tolist(), self.degree[s].tolist()


class ChannelBank:
    """Three channels of smoother + compensation, in Python/numpy (module docstring).

    State per axis ``a``: ``_y[a] = [y, y_clean]`` (accumulated raw counts, last cleaned counts) and
    ``_f[a] = [delta, compensation]`` (last smoothed minus cleaned, counts; compensation rate in force,
    rad/s) -- two small arrays the compiled loops update in place -- and ``frac_units[a]``, the sum of
    the sub-quantum remainders over closed epochs (units of ``FRAC_Q``).
    """

    compiled = False
    _smoother_cls = AdaptiveSmootherNumpy

    def __init__(self, smoothing: SmoothingConfig):
        self.smoothing = smoothing
        self.q = float(smoothing.angle_quantum_rad)
        self.bypass = bool(smoothing.bypass)
        N, M = smoothing.window_length, smoothing.degree_max
        # variance gain of one output increment (difference of consecutive window-end fits) per degree
        self._inc_gain = []
        for m in range(M + 1):
            w = fir_weights(N, m, N - 1)
            d = np.concatenate((w, [0.0])) - np.concatenate(([0.0], w))
            self._inc_gain.append(float(np.sum(d ** 2)))
        self._spikes_before = np.zeros(3, dtype=np.int64)      # over the runs before this one
        self._accepted_before = np.zeros(3, dtype=np.int64)
        self.smoothers = []
        self.reset()

    # -- lifecycle -------------------------------------------------------------------------------
    def reset(self) -> None:
        """A new run: fresh windows and integer state, no compensation (the counters carry on)."""
        if self.smoothers:
            self._spikes_before += [s.n_spikes for s in self.smoothers]
            self._accepted_before += [s.n_accepted for s in self.smoothers]
        self.smoothers = [self._smoother_cls(self.smoothing) for _ in range(3)]
        self._y = np.zeros((3, 2), dtype=np.int64)
        self._f = np.zeros((3, 2))
        self.frac_units = [0, 0, 0]
        self._pending = [0] * N_SUMS            # sums of the per-sample path not yet taken
        self._last_degrees = [0, 0, 0]

    def resync(self) -> None:
        """A gap: restart the windows; they keep their spike threshold (the residual scale is the
        sensor's, not the window's), so spikes are rejected during the warm-up too."""
        for s in self.smoothers:
            s.reset(keep_scale=True)

    def set_bypass(self, bypass: bool) -> None:
        """Smoothing off/on; the output angle keeps a constant offset of at most one smoothing error
        (no jump accumulates); re-enabling restarts the windows (warm-up)."""
        self.bypass = bool(bypass)
        for a, sm in enumerate(self.smoothers):
            self._y[a, 1], self._f[a, 0] = int(self._y[a, 0]), 0.0
            sm.reset()

    # -- compensation --------------------------------------------------------------------------------
    @property
    def compensation_rates(self) -> list:
        """Compensation rate in force per axis (rad/s)."""
        return self._f[:, 1].tolist()

    def set_compensation_rates(self, rates: list) -> None:
        self._f[:, 1] = rates

    def add_compensation(self, delta_b: np.ndarray) -> None:
        """Compensate an extra ``delta_b`` (rad/s per axis) from the next sample on."""
        for a in range(3):
            self._f[a, 1] = float(self._f[a, 1]) + float(delta_b[a])

    # -- one sample ------------------------------------------------------------------------------
    def step(self, th: list, dv: list, dt: float, th_arr: np.ndarray, dv_arr: np.ndarray) -> list:
        """One accepted sample (increments as lists; ``th_arr, dv_arr`` the same as arrays, for the
        compiled form) after an interval ``dt`` (s): its corrected ``dtheta``; its sums are kept
        until :meth:`drain_sums`."""
        q = self.q
        acc = self._pending
        out = [0.0, 0.0, 0.0]
        degs = [0, 0, 0]
        bypass = self.bypass
        sm = self.smoothers
        ys, fs = self._y, self._f
        active = (not bypass) and sm[0].c >= sm[0].N
        for a in range(3):
            cnt = round(th[a] / q)
            frac = th[a] - float(cnt) * q
            y = int(ys[a, 0]) + cnt
            ys[a, 0] = y
            if bypass:
                delta, yc, m, v = 0.0, y, 0, 0.0
                base = th[a]
            else:
                delta, yc, m, v, _spike = sm[a].step(y)
                base = q * (float(yc - int(ys[a, 1])) + (delta - float(fs[a, 0]))) + frac
            out[a] = base - float(fs[a, 1]) * dt
            ys[a, 1] = yc
            fs[a, 0] = delta
            degs[a] = m
            acc[COUNTS + a] += cnt
            acc[FRAC + a] += round(frac / FRAC_Q)
            acc[DV + a] += round(dv[a] / DV_Q)
            acc[RES2 + a] += round(v * v * RES2_SCALE)
        acc[DV2] += round((dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2]) / DV2_Q)
        acc[WARM] += int(active)
        acc[SAMPLES] += 1
        self._last_degrees = degs
        return out

    def state(self) -> tuple[list, list, list]:
        """``(y_clean, delta, degree)`` per axis after the last sample of the per-sample path."""
        return self._y[:, 1].tolist(), self._f[:, 0].tolist(), list(self._last_degrees)

    def drain_sums(self, into: list) -> None:
        """Add the per-sample path's pending sums to ``into`` (integers: order-free) and clear them."""
        acc = self._pending
        if acc[SAMPLES]:
            for i, v in enumerate(acc):
                into[i] += v
            self._pending = [0] * N_SUMS

    # -- a run -----------------------------------------------------------------------------------
    def run(self, t: np.ndarray, dth: np.ndarray, dv: np.ndarray, starts: np.ndarray,
            out: np.ndarray) -> RunEnds:
        """A clean run (stamps ``t``, increments (n, 3)) cut into segments starting at ``starts``:
        the increments before the compensation go to ``out`` (n, 3), see
        :meth:`subtract_compensation`."""
        n = t.size
        q = self.q
        dthT = np.ascontiguousarray(dth.T)             # (3, n): per-axis contiguous rows
        dvT = np.ascontiguousarray(dv.T)
        cntf = np.rint(dthT / q)
        frac = dthT - cntf * q
        cnt = cntf.astype(np.int64)
        I = np.empty((N_SUMS, n), dtype=np.int64)
        I[COUNTS:COUNTS + 3] = cnt
        I[FRAC:FRAC + 3] = np.rint(frac / FRAC_Q)
        I[DV:DV + 3] = np.rint(dvT / DV_Q)
        I[DV2] = np.rint((dvT[0] * dvT[0] + dvT[1] * dvT[1] + dvT[2] * dvT[2]) / DV2_Q)
        I[SAMPLES] = 1
        nseg = starts.size
        last = np.append(starts[1:] - 1, n - 1)         # the last sample of each segment
        y_clean, delta = np.empty((nseg, 3), dtype=np.int64), np.empty((nseg, 3))
        degrees = np.empty((nseg, 3), dtype=np.int64)
        ys, fs = self._y, self._f
        for a in range(3):
            y = int(ys[a, 0]) + np.cumsum(cnt[a])
            ys[a, 0] = int(y[-1])
            if self.bypass:
                out[:, a] = dthT[a]
                yc, de, degree = y, np.zeros(n), np.zeros(n, dtype=np.int64)
                I[RES2 + a] = 0
                I[WARM] = 0
            else:
                sm = self.smoothers[a]
                c0 = sm.c
                r = sm.run(y) if n > 16 else _step_many(sm, y)
                yc, de, degree = r['y_clean'], r['delta'], r['degree']
                v = r['residual']                       # 0 where not active (warm-up)
                I[RES2 + a] = np.rint(v * v * RES2_SCALE)
                if a == 0:                             # the three windows restart together
                    I[WARM] = (c0 + np.arange(n)) >= sm.N
                dyc = np.diff(np.concatenate(([int(ys[a, 1])], yc))).astype(float)
                dde = np.diff(np.concatenate(([float(fs[a, 0])], de)))
                out[:, a] = q * (dyc + dde) + frac[a]
            y_clean[:, a], delta[:, a], degrees[:, a] = yc[last], de[last], degree[last]
            ys[a, 1], fs[a, 0] = int(yc[-1]), float(de[-1])
        ends = RunEnds(np.add.reduceat(I, starts, axis=1).T, y_clean, delta, degrees)
        return ends

    def subtract_compensation(self, out: np.ndarray, t: np.ndarray, t_prev: int, starts: np.ndarray,
                              comp_seg: np.ndarray) -> None:
        """``out[i, a] -= comp_seg[s, a] * dt_i`` with ``s`` the segment of sample ``i`` and
        ``dt_i = (t_i - t_{i-1}) * 1e-9`` (``t_{-1} = t_prev``)."""
        dt = np.diff(np.concatenate(([t_prev], t))) * 1e-9
        bounds = starts.tolist() + [t.size]
        for s in range(starts.size):
            a0, b = bounds[s], bounds[s + 1]
            for a in range(3):
                out[a0:b, a] = out[a0:b, a] - comp_seg[s, a] * dt[a0:b]

    # -- epoch end -------------------------------------------------------------------------------
    def smoothed_angles(self, sums: EpochSums, y_clean: list, delta: list) -> list:
        """Smoothed accumulated angle per axis at the epoch end (rad, before any compensation), with
        the epoch's sub-quantum remainders added to :attr:`frac_units`."""
        q, F = self.q, self.frac_units
        out = [0.0, 0.0, 0.0]
        for a in range(3):
            F[a] += sums.frac_units[a]
            out[a] = q * (float(y_clean[a]) + float(delta[a])) + F[a] * FRAC_Q
        return out

    def angle_variances(self, sums: EpochSums, degree: list, floor_rad: float) -> list:
        """Variance (rad^2) of the smoothed angle at the epoch end per axis.

        The epoch's residual MSE / (1 + prediction gain) estimates the per-sample noise; times the
        window-end gain ~(m+1)^2/N it is the smoothed-angle error. Raw quantization when the windows
        were not warm over most of the epoch.
        """
        q = self.q
        floor = floor_rad ** 2
        n, n_act = sums.n_samples, sums.n_warm
        if self.bypass or n_act < n // 2 or n_act < 32:
            return [q ** 2 / 12.0 + floor] * 3
        out = [0.0, 0.0, 0.0]
        for a in range(3):
            m, w = degree[a], self.smoothers[a].w
            var_y = (sums.res2_counts2[a] / n_act) / (1.0 + w.gain_pred[m])
            out[a] = q ** 2 * var_y * w.gain_end[m] + floor
        return out

    # -- diagnostics -----------------------------------------------------------------------------
    def smoothing_variance(self) -> np.ndarray:
        """Variance (rad^2) of one corrected increment per axis, for the output covariance."""
        out = np.empty(3)
        for a, sm in enumerate(self.smoothers):
            if self.bypass or not sm.warm or sm.E is None:
                out[a] = self.q ** 2 / 6.0            # difference of two independent quantization errors
            else:
                # the input noise from the adaptive degree's prediction MSE; the increment gain of
                # the degree actually output (0 while a slow staircase gets the moving average)
                m = sm.m_sel
                var_y = sm.E[m] / (1.0 + sm.w.gain_pred[m])
                out[a] = self.q ** 2 * var_y * self._inc_gain[sm.m_out]
        return out

    @property
    def n_spikes_since_reset(self) -> int:
        """Discordant samples replaced since the last reset (all axes)."""
        return sum(s.n_spikes for s in self.smoothers)

    def status(self) -> dict:
        """Degree, residual RMS, spikes and discordant samples accepted (since start) per axis."""
        q = self.q
        return {
            'degree': [s.m_sel for s in self.smoothers],
            'residual_rms_rad': [q * float(np.sqrt(s.E[s.m_sel])) if s.E is not None else float('nan')
                                 for s in self.smoothers],
            'spikes': (self._spikes_before + [s.n_spikes for s in self.smoothers]).tolist(),
            'discordant_accepted': (self._accepted_before + [s.n_accepted for s in self.smoothers]).tolist(),
        }


def _step_many(sm, y) -> dict:
    """The smoother's ``run`` output from per-sample steps (short runs)."""
    res = [sm.step(int(v)) for v in y]
    return {'delta': np.array([r[0] for r in res]), 'y_clean': np.array([r[1] for r in res], np.int64),
            'degree': np.array([r[2] for r in res]), 'residual': np.array([r[3] for r in res])}


class CompiledChannelBank(ChannelBank):
    """:class:`ChannelBank` through the compiled loops (same numbers): the smoothers keep their state in
    flat arrays that :func:`~limu_damping.core.primary.channel_kernels.sample3` (one sample) and
    :func:`~limu_damping.core.primary.channel_kernels.chunk3` (a run) update in place."""

    compiled = True
    _smoother_cls = AdaptiveSmootherKernel
    _kernels_loaded = False

    def __init__(self, smoothing: SmoothingConfig):
        super().__init__(smoothing)
        self._out3 = np.zeros(3)
        self._deg3 = np.zeros(3, dtype=np.int64)
        self._scratch = None
        self._load_kernels()

    def reset(self) -> None:
        super().reset()
        self._kern = [x for s in self.smoothers for x in s.state_arrays]
        self._pending_k = np.zeros(N_SUMS, dtype=np.int64)

    def step(self, th: list, dv: list, dt: float, th_arr: np.ndarray, dv_arr: np.ndarray) -> list:
        if self.bypass:                         # the compiled sample has no bypass branch
            return super().step(th, dv, dt, th_arr, dv_arr)
        sm0 = self.smoothers[0]
        k = self._kern
        ck.sample3(k[0], k[1], k[2], k[3], k[4], k[5], th_arr, dv_arr, self._y, self._f, self._pending_k,
                   self.q, dt, sm0.c >= sm0.N, self._out3, self._deg3)
        self._last_degrees = self._deg3
        return self._out3.tolist()

    def state(self) -> tuple[list, list, list]:
        d = self._last_degrees
        return (self._y[:, 1].tolist(), self._f[:, 0].tolist(),
                d.tolist() if isinstance(d, np.ndarray) else list(d))

    def drain_sums(self, into: list) -> None:
        super().drain_sums(into)
        k = self._pending_k
        if k[SAMPLES]:
            for i, v in enumerate(k.tolist()):
                into[i] += v
            k[:] = 0

    def run(self, t, dth, dv, starts, out) -> RunEnds:
        n = t.size
        nseg = starts.size
        ends = RunEnds(np.zeros((nseg, N_SUMS), dtype=np.int64), np.empty((nseg, 3), dtype=np.int64),
                       np.empty((nseg, 3)), np.empty((nseg, 3), dtype=np.int64))
        sc = self._scratch
        if sc is None or sc[0].size < n:
            # per-axis scratch of the fused loop, kept between calls
            m = max(n, 1024)
            sc = self._scratch = (np.empty(m, np.int64), np.empty(m), np.empty(m, np.int64),
                                  np.empty(m, np.int8), np.empty(m), np.empty(m, np.bool_))
        k = self._kern
        # counts, smoothing and increments in one compiled pass per axis; out = increments before the
        # compensation, which changes at each epoch close
        ck.chunk3(k[0], k[1], k[2], k[3], k[4], k[5], np.ascontiguousarray(dth), np.ascontiguousarray(dv),
                  self.q, self._y, self._f, starts, self.bypass, out, ends.y_clean, ends.delta, ends.degree,
                  ends.sums, *(x[:n] for x in sc))
        return ends

    def subtract_compensation(self, out, t, t_prev, starts, comp_seg) -> None:
        ck.subtract_comp(out, t, t_prev, starts, comp_seg)

    def _load_kernels(self) -> None:
        """Load (or compile, the first time on a machine) the compiled loops once per process, at
        construction rather than at the first sample a node receives. Runs on copies of the state."""
        if CompiledChannelBank._kernels_loaded:
            return
        k = [x.copy() for x in self._kern]
        z3 = np.zeros(3)
        ck.sample3(k[0], k[1], k[2], k[3], k[4], k[5], z3, z3, self._y.copy(), self._f.copy(),
                   np.zeros(N_SUMS, dtype=np.int64), self.q, 1e-3, False, np.zeros(3),
                   np.zeros(3, dtype=np.int64))
        self._smoother_cls(self.smoothing).run(np.zeros(2, dtype=np.int64))
        z2 = np.zeros((2, 3))
        sc = (np.zeros(2, np.int64), np.zeros(2), np.zeros(2, np.int64), np.zeros(2, np.int8), np.zeros(2),
              np.zeros(2, np.bool_))
        ck.chunk3(k[0], k[1], k[2], k[3], k[4], k[5], z2, z2, self.q, self._y.copy(), self._f.copy(),
                  np.zeros(1, np.int64), False, np.zeros((2, 3)), np.zeros((1, 3), np.int64),
                  np.zeros((1, 3)), np.zeros((1, 3), np.int64), np.zeros((1, N_SUMS), np.int64), *sc)
        ck.subtract_comp(np.zeros((2, 3)), np.arange(1, 3, dtype=np.int64), 0, np.zeros(1, np.int64),
                         np.zeros((1, 3)))
        classify_clean(np.zeros(2, dtype=np.int64), np.zeros((2, 3)), np.zeros((2, 3)), 1.0, 1.0, 0, False,
                       1, np.zeros(2, dtype=np.int8))
        CompiledChannelBank._kernels_loaded = True


def channel_bank(smoothing: SmoothingConfig, compiled: bool | None = None) -> ChannelBank:
    """The channel bank: compiled where numba is available (``compiled=None``), or as asked."""
    if compiled is None:
        compiled = jit.HAVE_NUMBA
    if compiled and not jit.HAVE_NUMBA:
        raise ValueError('compiled channels need numba, which is not available')
    return CompiledChannelBank(smoothing) if compiled else ChannelBank(smoothing)
