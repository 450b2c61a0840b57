"""Gram (discrete Chebyshev) polynomial smoothing of an integer accumulated-angle stream
(docs/algorithms.md, Gram smoothing).

* :mod:`~limu_damping.core.primary.gram.basis` -- the polynomials, FIR weights, noise gains and the
  exact moment weights of the sliding fit;
* :mod:`~limu_damping.core.primary.gram.reference` -- :class:`AdaptiveSmootherNumpy`, the adaptive
  sliding smoother in Python/numpy (the reference, and the fallback without numba);
* :mod:`~limu_damping.core.primary.gram.kernels` -- the same per-sample loop compiled with numba, on a
  flat state layout;
* :mod:`~limu_damping.core.primary.gram.compiled` -- :class:`AdaptiveSmootherKernel`, the smoother
  object around that loop, and :data:`AdaptiveSmoother`, whichever of the two is in use.
"""
