"""The adaptive Gram smoother around its compiled loop (docs/algorithms.md, Gram smoothing).

:class:`AdaptiveSmootherKernel` keeps the state of
:class:`~limu_damping.core.primary.gram.reference.AdaptiveSmootherNumpy` in the two flat arrays of
:mod:`limu_damping.core.primary.gram.kernels` and runs one compiled per-sample function for
:meth:`~AdaptiveSmootherKernel.step` and :meth:`~AdaptiveSmootherKernel.run` alike, so they agree by
construction and equal the reference bit for bit (tested). :data:`AdaptiveSmoother` is the form in use:
this one where numba is available, the reference otherwise.
"""
from __future__ import annotations

import numpy as np

from limu_damping.core.primary import jit
from limu_damping.core.primary.gram import kernels as _gk
from limu_damping.core.primary.gram.reference import AdaptiveSmootherNumpy, wrap64

__all__ = ['AdaptiveSmootherKernel', 'AdaptiveSmoother']


class AdaptiveSmootherKernel(AdaptiveSmootherNumpy):
    """:class:`AdaptiveSmootherNumpy` with its state in two flat arrays and its loop compiled.

    Same parameters, attributes and results (bit for bit); :meth:`step` and :meth:`run` call one
    compiled per-sample function (:mod:`limu_damping.core.primary.gram.kernels`), so they agree by
    construction. Requires numba (:data:`limu_damping.core.primary.jit.HAVE_NUMBA`).
    """

    def _init_state(self) -> None:
        K = _gk
        w = self.w
        self._I = np.zeros(K.I_HIST + self.N, dtype=np.int64)
        self._F = np.zeros(K.F_MAD + self.L_mad)
        I, F = self._I, self._F
        I[K.I_N], I[K.I_MMIN], I[K.I_MMAX] = self.N, self.m_min, self.m_max
        I[K.I_B], I[K.I_LMAD], I[K.I_MAXRUN] = self.B, self.L_mad, self.max_run
        I[K.I_SLOWK] = self.slow_k
        for r in range(self.m_max + 1):
            I[K.I_BINOM_N + r] = wrap64(w.binom_N[r])
            I[K.I_BINOM_N1 + r] = wrap64(w.binom_N1[r])
        F[K.F_LAM], F[K.F_OML] = self.lam, self.one_minus_lam
        F[K.F_SPIKEK], F[K.F_FLOOR] = self.spike_k, self.spike_floor
        F[K.F_BLEND_RHO] = self.blend_rho
        for m in range(self.m_max + 1):
            F[K.F_GEND + m * K.R_SLOTS:K.F_GEND + m * K.R_SLOTS + m + 1] = w.end[m]
            F[K.F_GPRED + m * K.R_SLOTS:K.F_GPRED + m * K.R_SLOTS + m + 1] = w.pred[m]
        self._step_fn, self._run_fn = _gk.step, _gk.run
        self.reset()

    @property
    def state_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The two flat state arrays ``(I, F)`` themselves (not copies), for a caller that runs the
        compiled loop of several smoothers in one call (the channel bank)."""
        return self._I, self._F

    def reset(self, keep_scale: bool = False) -> None:
        """Empty the window (next sample restarts the warm-up); counters are kept.

        ``keep_scale``: keep the discordance threshold and the MAD buffer (see the reference class).
        """
        K, I, F = _gk, self._I, self._F
        keep = keep_scale and I[K.I_THRVALID] != 0
        for k in (K.I_C, K.I_YLAST, K.I_BLKPOS, K.I_CONSEC, K.I_HEAD, K.I_EVALID, K.I_SLOW):
            I[k] = 0
        if not keep:
            I[K.I_MADLEN] = I[K.I_THRVALID] = 0
            F[K.F_THR] = 0.0
        I[K.I_MSEL] = I[K.I_MOUT] = self.m_max
        I[K.I_S:K.I_S + K.R_SLOTS] = 0
        F[K.F_LASTRES] = F[K.F_OFS] = 0.0
        F[K.F_DPRED:K.F_GEND] = 0.0                     # dpred, blk_acc, E

    # state views with the names of the reference class
    c = property(lambda self: int(self._I[_gk.I_C]))
    m_sel = property(lambda self: int(self._I[_gk.I_MSEL]))
    m_out = property(lambda self: int(self._I[_gk.I_MOUT]))
    last_residual = property(lambda self: float(self._F[_gk.F_LASTRES]))
    n_spikes = property(lambda self: int(self._I[_gk.I_NSPIKES]),
                        lambda self, v: self._I.__setitem__(_gk.I_NSPIKES, v))
    n_accepted = property(lambda self: int(self._I[_gk.I_NACC]),
                          lambda self, v: self._I.__setitem__(_gk.I_NACC, v))

    @property
    def E(self):
        """EW prediction MSE per degree (list indexed by degree), None before the first block."""
        if not self._I[_gk.I_EVALID]:
            return None
        return self._F[_gk.F_E:_gk.F_E + self.m_max + 1].tolist()

    @property
    def thr(self):
        """Current discordance threshold (counts), None before the first MAD block."""
        return float(self._F[_gk.F_THR]) if self._I[_gk.I_THRVALID] else None

    def mse(self) -> float:
        """Exponentially weighted one-step prediction MSE of the degree in use (counts^2), nan if none."""
        E = self.E
        return float('nan') if E is None else E[self.m_sel]

    def step(self, y: int):
        """Process one sample; returns ``(delta, y_clean, degree, residual, spike)``."""
        d, yc, m, v, s = self._step_fn(self._I, self._F, int(y))
        return d, int(yc), int(m), v, bool(s)

    def run(self, y, segment: int = 65536) -> dict:
        """Process an array of counts; returns arrays ``delta, y_clean, degree, residual, spike``.

        Bit-identical to calling :meth:`step` on every element (``segment`` is ignored).
        """
        y = np.ascontiguousarray(y, dtype=np.int64)
        n = y.size
        out = {'delta': np.empty(n), 'y_clean': np.empty(n, dtype=np.int64),
               'degree': np.empty(n, dtype=np.int8), 'residual': np.empty(n),
               'spike': np.empty(n, dtype=bool)}
        self._run_fn(self._I, self._F, y, out['delta'], out['y_clean'], out['degree'], out['residual'],
                     out['spike'])
        return out


#: the smoother in use: compiled where numba is available, else the reference
AdaptiveSmoother = AdaptiveSmootherKernel if jit.HAVE_NUMBA else AdaptiveSmootherNumpy
