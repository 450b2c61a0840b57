"""Per-sample arithmetic of the primary level's three gyro channels
(:mod:`limu_damping.core.primary.processor`): integer angle counts, adaptive Gram smoothing,
corrected increments and the exact epoch sums.

Two forms of the same operations: the compiled kernels (:mod:`limu_damping.core.primary.kernels`,
:func:`~limu_damping.core.primary.kernels.sample3` per sample and
:func:`~limu_damping.core.primary.kernels.chunk3` per run) where numba is available, and the Python /
numpy reference (:meth:`ChannelMixin._one`, :meth:`ChannelMixin._run`) otherwise. Both give the same
numbers bit for bit (tested), for any split of the input into calls.
"""
from __future__ import annotations

import numpy as np

from limu_damping.core.primary import kernels as _pk
from limu_damping.core.primary.epoch import DV2_Q, DV_Q, FRAC_Q, N_SUMS, RES2_SCALE


class _Axis:
    """Per-axis streaming state; ``y, yc, delta, comp`` live in shared arrays (row ``a`` of ``ax_i``
    ``[y, yc]`` and ``ax_f`` ``[delta, comp]``) that the compiled per-sample step updates in place."""

    def __init__(self, ax_i: np.ndarray, ax_f: np.ndarray, a: int):
        self._i, self._f, self._a = ax_i, ax_f, a
        self.F_int = 0        # sum of sub-quantum remainders, units of FRAC_Q
        self.C = 0.0          # integral of the applied compensation (rad)

    # accumulated raw counts, last cleaned counts, last smoothed - cleaned, compensation rate (rad/s)
    y = property(lambda s: int(s._i[s._a, 0]), lambda s, v: s._i.__setitem__((s._a, 0), v))
    yc = property(lambda s: int(s._i[s._a, 1]), lambda s, v: s._i.__setitem__((s._a, 1), v))
    delta = property(lambda s: float(s._f[s._a, 0]), lambda s, v: s._f.__setitem__((s._a, 0), v))
    comp = property(lambda s: float(s._f[s._a, 1]), lambda s, v: s._f.__setitem__((s._a, 1), v))


_KERNELS_WARM = False


def _warm_up_kernels(proc) -> None:
    """Load (or compile, the first time on a machine) the compiled kernels once per process, at
    construction rather than at the first sample a node receives. Runs on copies of the state."""
    global _KERNELS_WARM
    if _KERNELS_WARM:
        return
    k = [x.copy() for x in proc._kern]
    z3 = np.zeros(3)
    _pk.sample3(k[0], k[1], k[2], k[3], k[4], k[5], z3, z3, proc._ax_i.copy(), proc._ax_f.copy(),
                np.zeros(N_SUMS, dtype=np.int64), proc.q, 1e-3, False, np.zeros(3),
                np.zeros(3, dtype=np.int64))
    proc.sm[0].__class__(**proc._sm_kw).run(np.zeros(2, dtype=np.int64))
    z2 = np.zeros((2, 3))
    sc = (np.zeros(2, np.int64), np.zeros(2), np.zeros(2, np.int64), np.zeros(2, np.int8), np.zeros(2),
          np.zeros(2, np.bool_))
    _pk.chunk3(k[0], k[1], k[2], k[3], k[4], k[5], z2, z2, proc.q, proc._ax_i.copy(), proc._ax_f.copy(),
               np.zeros(1, np.int64), False, np.zeros((2, 3)), np.zeros((1, 3), np.int64), np.zeros((1, 3)),
               np.zeros((1, 3), np.int64), np.zeros((1, N_SUMS), np.int64), *sc)
    _pk.subtract_comp(np.zeros((2, 3)), np.arange(1, 3, dtype=np.int64), 0, np.zeros(1, np.int64),
                      np.zeros((1, 3)))
    _pk.classify_clean(np.zeros(2, dtype=np.int64), np.zeros((2, 3)), np.zeros((2, 3)), 1.0, 1.0, 0, False,
                       1, np.zeros(2, dtype=np.int8))
    _KERNELS_WARM = True


class ChannelMixin:
    """The per-sample and per-run channel work of
    :class:`~limu_damping.core.primary.processor.PrimaryProcessor` (a mixin: it works on the
    processor's state). A *run* is a stretch of accepted samples with no
    reset or gap inside (except possibly at its first sample); epochs are closed as their last sample
    passes (:meth:`~limu_damping.core.primary.epoch.EpochMixin._close_epoch`)."""

    def _previous_stamp(self, t: int) -> int:
        """The stamp before sample ``t`` (one nominal interval back for the first sample, which
        also opens the epoch grid)."""
        if self.t0 is None:
            self.t0 = t
            self.t_epoch_start = t - self.dt_nom_ns
            self.next_epoch = self.t_epoch_start + self.epoch_ns
            self.epoch_clean = True
        return self.t_last if self.t_last is not None and t > self.t_last else t - self.dt_nom_ns

    def _one_compiled(self, t: int, dth, dv, events) -> list:
        """:meth:`_one` through the compiled step (same numbers)."""
        prev = self._previous_stamp(t)
        sm0 = self.sm[0]
        k = self._kern
        _pk.sample3(k[0], k[1], k[2], k[3], k[4], k[5], dth, dv, self._ax_i, self._ax_f, self._acc_k,
                    self.q, (t - prev) * 1e-9, sm0.c >= sm0.N, self._out3, self._deg3)
        self.t_last = t
        if t >= self.next_epoch:
            for st in self.ax:
                st._yc_arr, st._de_arr = (st.yc,), (st.delta,)
            self._close_epoch(t, 0, events, self._deg3.tolist())
        return self._out3.tolist()

    def _one(self, t: int, dth, dv, events) -> list:
        """One accepted sample (stamp ``t`` ns, increments as lists): its corrected ``dtheta``."""
        prev = self._previous_stamp(t)
        dt = (t - prev) * 1e-9
        q = self.q
        acc = self.acc
        out = [0.0, 0.0, 0.0]
        degs = [0, 0, 0]
        bypass = self.bypass
        active = (not bypass) and self.sm[0].c >= self.sm[0].N
        for a in range(3):
            st = self.ax[a]
            cnt = round(dth[a] / q)
            frac = dth[a] - float(cnt) * q
            st.y += cnt
            if bypass:
                delta, yc, m, v = 0.0, st.y, 0, 0.0
                base = dth[a]
            else:
                delta, yc, m, v, _spike = self.sm[a].step(st.y)
                base = q * (float(yc - st.yc) + (delta - st.delta)) + frac
            out[a] = base - st.comp * dt
            st.yc, st.delta = yc, delta
            st._yc_arr, st._de_arr = (yc,), (delta,)
            degs[a] = m
            acc[a] += cnt
            acc[3 + a] += round(frac / FRAC_Q)
            acc[6 + a] += round(dv[a] / DV_Q)
            acc[10 + a] += round(v * v * RES2_SCALE)
        acc[9] += round((dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2]) / DV2_Q)
        acc[13] += int(active)
        acc[14] += 1
        self.t_last = t
        if t >= self.next_epoch:
            self._close_epoch(t, 0, events, degs)
        return out

    def _run_compiled(self, t, dth, dv, events, out) -> np.ndarray:
        """:meth:`_run` with the per-sample arithmetic in compiled loops (same numbers)."""
        n = t.size
        prev = self._previous_stamp(int(t[0]))
        segs = self._segments(t)
        nseg = len(segs)
        starts = np.array([sg[0] for sg in segs], dtype=np.int64)
        sums = np.zeros((nseg, N_SUMS), dtype=np.int64)
        seg_yc = np.empty((nseg, 3), dtype=np.int64)
        seg_de = np.empty((nseg, 3))
        seg_deg = np.empty((nseg, 3), dtype=np.int64)
        sc = self._scratch
        if sc is None or sc[0].size < n:
            # per-axis scratch of the fused kernel, kept between calls (at most _CHUNK samples)
            m = max(n, 1024)
            sc = self._scratch = (np.empty(m, np.int64), np.empty(m), np.empty(m, np.int64),
                                  np.empty(m, np.int8), np.empty(m), np.empty(m, np.bool_))
        k = self._kern
        # counts, smoothing and increments in one compiled pass per axis; out = increments before the
        # compensation, which is subtracted per epoch segment below (it changes at each epoch)
        _pk.chunk3(k[0], k[1], k[2], k[3], k[4], k[5], np.ascontiguousarray(dth), np.ascontiguousarray(dv),
                   self.q, self._ax_i, self._ax_f, starts, self.bypass, out, seg_yc, seg_de, seg_deg, sums,
                   *(x[:n] for x in sc))
        for a in range(3):
            # _close_epoch indexes these by segment (its ``k``)
            self.ax[a]._yc_arr, self.ax[a]._de_arr = seg_yc[:, a], seg_de[:, a]
        self._fold_acc()
        comp_seg = np.empty((nseg, 3))          # compensation in force in each segment
        for s, ((_, b, closes), S) in enumerate(zip(segs, sums)):
            comp_seg[s] = self._ax_f[:, 1]
            if s == 0:                  # sums pending from before this call
                acc = self.acc
                for i, v in enumerate(S.tolist()):
                    acc[i] += v
            else:                       # the previous segment closed its epoch: the sums start at 0
                self.acc = S.tolist()
            if closes:
                self._close_epoch(int(t[b - 1]), s, events, seg_deg[s])
        _pk.subtract_comp(out, t, prev, starts, comp_seg)
        self.t_last = int(t[-1])
        return out

    def _run(self, t, dth, dv, events, out) -> np.ndarray:
        """A clean run of accepted samples (no reset/gap inside except possibly at its first sample);
        the corrected increments are written to ``out`` (n, 3)."""
        if self._kern is not None:
            return self._run_compiled(t, dth, dv, events, out)
        dst = out
        n = t.size
        prev = self._previous_stamp(int(t[0]))
        dt = np.diff(np.concatenate(([prev], t))) * 1e-9
        q = self.q
        dthT = np.ascontiguousarray(dth.T)             # (3, n): per-axis contiguous rows
        dvT = np.ascontiguousarray(dv.T)
        cntf = np.rint(dthT / q)
        frac = dthT - cntf * q
        cnt = cntf.astype(np.int64)
        # epoch sums in int64 fixed point: exact, so any split of the input gives identical sums
        I = np.empty((N_SUMS, n), dtype=np.int64)
        I[0:3] = cnt
        I[3:6] = np.rint(frac / FRAC_Q)
        I[6:9] = np.rint(dvT / DV_Q)
        I[9] = np.rint((dvT[0] * dvT[0] + dvT[1] * dvT[1] + dvT[2] * dvT[2]) / DV2_Q)
        I[14] = 1
        base = np.empty((3, n))
        degree = [None] * 3
        for a in range(3):
            st = self.ax[a]
            y = st.y + np.cumsum(cnt[a])
            st.y = int(y[-1])
            if self.bypass:
                base[a] = dthT[a]
                yc, de = y, np.zeros(n)
                I[10 + a] = 0
                degree[a] = np.zeros(n, dtype=np.int64)
                I[13] = 0
            else:
                c0 = self.sm[a].c
                r = self.sm[a].run(y) if n > 16 else self._step_many(self.sm[a], y)
                yc, de = r['y_clean'], r['delta']
                v = r['residual']                       # 0 where not active (warm-up)
                I[10 + a] = np.rint(v * v * RES2_SCALE)
                if a == 0:                             # the three windows restart together
                    I[13] = (c0 + np.arange(n)) >= self.sm[a].N
                degree[a] = r['degree']
                dyc = np.diff(np.concatenate(([st.yc], yc))).astype(float)
                dde = np.diff(np.concatenate(([st.delta], de)))
                base[a] = q * (dyc + dde) + frac[a]
            st._yc_arr, st._de_arr = yc, de
            st.yc, st.delta = int(yc[-1]), float(de[-1])
        segs = self._segments(t)              # epoch segments [a0, b)
        sums = np.add.reduceat(I, [sg[0] for sg in segs], axis=1).T
        out = np.empty((3, n))
        for (a0, b, closes), S in zip(segs, sums):
            for a in range(3):
                out[a, a0:b] = base[a, a0:b] - self.ax[a].comp * dt[a0:b]
            acc = self.acc
            for i, v in enumerate(S.tolist()):
                acc[i] += v
            if closes:
                self._close_epoch(int(t[b - 1]), b - 1, events, [d[b - 1] for d in degree])
        dst[...] = out.T
        out = dst
        self.t_last = int(t[-1])
        return out

    @staticmethod
    def _step_many(sm, y):
        """:meth:`AdaptiveSmootherNumpy.run`'s output dict from per-sample steps (short runs)."""
        res = [sm.step(int(v)) for v in y]
        return {'delta': np.array([r[0] for r in res]), 'y_clean': np.array([r[1] for r in res], np.int64),
                'degree': np.array([r[2] for r in res]), 'residual': np.array([r[3] for r in res])}
