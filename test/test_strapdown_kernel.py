"""The compiled strapdown loop (core/secondary/strapdown_kernel.py) against its numpy/Python reference
(Strapdown with numba switched off): the same bits for every output, in batch and streaming use."""
from __future__ import annotations

import numpy as np
import pytest

from limu_damping.core.primary import jit
from limu_damping.core.secondary.mechanization import Strapdown

pytestmark = pytest.mark.skipif(not jit.HAVE_NUMBA,
                                reason='numba not available: only the numpy reference exists')


def _increments(seed: int, n: int):
    """A manoeuvring 1 kHz IMU: turn rates up to ~1 rad/s, accelerations of a few m/s^2 on gravity,
    jittered intervals, a few exact zeros and negative zeros (signs of zero must survive too)."""
    rng = np.random.default_rng(seed)
    dt = 1e-3 + rng.normal(0.0, 2e-6, n)
    rate = np.cumsum(rng.normal(0.0, 0.02, (n, 3)), axis=0) + [0.3, -0.2, 0.5]
    acc = np.cumsum(rng.normal(0.0, 0.05, (n, 3)), axis=0) + [0.5, 0.2, 9.81]
    th, dv = rate * dt[:, None], acc * dt[:, None]
    th[5:9] = 0.0
    dv[12:14, 1] = -0.0
    return th, dv, dt


def _run(compiled: bool, monkeypatch, chunks, k: int, th, dv, dt):
    monkeypatch.setattr(jit, 'HAVE_NUMBA', compiled)
    q0 = np.array([0.1, -0.2, 0.3, 0.9])
    sd = Strapdown([0.97, 0.65, 150.0], [3.0, -1.0, 0.2], q0 / np.linalg.norm(q0), k)
    outs, a = [], 0
    for n in chunks:
        if n == 1:
            sd.step(th[a], dv[a], dt[a])
        else:
            outs.append(sd.run(th[a:a + n], dv[a:a + n], dt[a:a + n]))
        a += n
    fields = [np.concatenate([getattr(o, f) for o in outs]) for f in
              ('t', 'sample_index', 'lla', 'vel_n', 'quat_nb')]
    state = [sd.lla, sd.vel_n, sd.quat_nb, np.array([sd.t]), np.array([sd.samples]), sd.f_n,
             sd.omega_ib_b, sd._th_prev, sd._dv_prev]
    return fields + state


@pytest.mark.parametrize('k', [1, 10])
def test_compiled_strapdown_equals_numpy_reference_bit_for_bit(monkeypatch, k):
    n = 6000
    th, dv, dt = _increments(3, n)
    # batch calls of uneven lengths (partly filled major intervals carried over), single steps
    chunks = [7, 1, 1, 993, 2000, 1, 1000, 3, 1994]
    assert sum(chunks) == n
    ref = _run(False, monkeypatch, chunks, k, th, dv, dt)
    got = _run(True, monkeypatch, chunks, k, th, dv, dt)
    assert ref[0].size >= n // k - 4           # every major interval but those closed by step()
    for a, b in zip(ref, got):
        assert a.dtype == b.dtype and a.shape == b.shape
        assert np.array_equal(a.view(np.uint8), b.view(np.uint8))     # the bits, signs of zero too


def test_compiled_strapdown_propagates_non_finite_input_as_the_reference(monkeypatch):
    th, dv, dt = _increments(4, 200)
    th[50, 1] = np.nan
    ref = _run(False, monkeypatch, [200], 10, th, dv, dt)
    got = _run(True, monkeypatch, [200], 10, th, dv, dt)
    for a, b in zip(ref, got):
        assert np.array_equal(np.isnan(a), np.isnan(b))
        assert np.array_equal(a[np.isfinite(a)], b[np.isfinite(b)])
