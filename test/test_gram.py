"""Gram polynomials, FIR weights, the exact sliding smoother (streaming == batch), adaptation, spikes."""
import dataclasses
from fractions import Fraction

import numpy as np
import pytest
from scipy.signal import savgol_coeffs

from limu_damping.core.primary import jit
from limu_damping.core.primary.gram import kernels as _gk
from limu_damping.core.primary.gram.basis import fir_weights, gram_basis, noise_gain
from limu_damping.core.primary.gram.compiled import AdaptiveSmoother, AdaptiveSmootherKernel
from limu_damping.core.primary.gram.reference import AdaptiveSmootherNumpy
from limu_damping.params.primary import primary_config


def smoothing(**kw):
    """The smoothing configuration with parameter-table overrides."""
    return primary_config(kw).smoothing


@pytest.mark.parametrize('N,m', [(5, 0), (11, 2), (31, 4), (101, 3), (257, 2), (257, 3)])
def test_window_end_weights_match_savgol(N, m):
    w = fir_weights(N, m, N - 1)
    ref = savgol_coeffs(N, m, pos=N - 1, use='dot')          # 'dot': oldest sample first, like ours
    assert np.max(np.abs(w - ref)) <= 1e-9 * np.max(np.abs(ref))


def _exact_weights(N, m, s):
    t0 = Fraction(-(N - 1), 2)

    def P(i):
        t = t0 + i
        out = [Fraction(1), t]
        for k in range(1, m):
            out.append(t * out[k] - Fraction(k * k * (N * N - k * k), 4 * (4 * k * k - 1)) * out[k - 1])
        return out[:m + 1]
    h = [Fraction(N)]
    for k in range(1, m + 1):
        h.append(h[-1] * Fraction(k * k * (N * N - k * k), 4 * (4 * k * k - 1)))
    Ps = P(s)
    return np.array([float(sum(Ps[k] * Pi[k] / h[k] for k in range(m + 1))) for Pi in map(P, range(N))])


def test_large_window_weights_match_exact_rational():
    # savgol_coeffs itself loses ~4e-8 at N=1001, m=3 (least-squares conditioning); the recurrence
    # is checked against exact rational arithmetic instead
    for s in (1000, 1001):
        w = fir_weights(1001, 3, s)
        ref = _exact_weights(1001, 3, s)
        assert np.max(np.abs(w - ref)) <= 1e-12 * np.max(np.abs(ref))


@pytest.mark.parametrize('N,m', [(21, 1), (64, 3), (257, 2)])
def test_prediction_weights_match_least_squares(N, m):
    rng = np.random.default_rng(N + m)
    y = rng.standard_normal(N)
    x = (np.arange(N) - (N - 1) / 2) / N                        # scaled abscissa: well conditioned
    A = np.vander(x, m + 1)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    pred = np.vander([(N - (N - 1) / 2) / N], m + 1) @ coef
    assert fir_weights(N, m, N) @ y == pytest.approx(pred[0], rel=1e-9, abs=1e-12)


def test_basis_orthonormal_and_noise_gain():
    p = gram_basis(101, 4, np.arange(101))
    assert np.allclose(p @ p.T, np.eye(5), atol=1e-12)
    for m in range(4):
        w = fir_weights(1001, m, 1000)
        assert noise_gain(1001, m, 1000) == pytest.approx(np.sum(w ** 2), rel=1e-12)
        assert np.sum(w) == pytest.approx(1.0, abs=1e-12)           # unit DC gain
        assert noise_gain(1001, m, 1000) == pytest.approx((m + 1) ** 2 / 1001, rel=0.02)


def _turntable_counts(n, seed, spikes=40):
    """Accumulated angle counts: Earth-rate ramp, a smooth indexing motion, quantization, glitches."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    theta = 0.9 * t                                              # counts: ~Earth rate at 3 arcsec
    for t0 in (150.0, 450.0, 800.0):                             # smooth 90 deg turns of ~4 s
        u = np.clip((t - t0) / 4.0, 0.0, 1.0)
        theta += (np.pi / 2 / 1.6e-5) * (u - np.sin(2 * np.pi * u) / (2 * np.pi))
    y = np.floor(theta + rng.random(n)).astype(np.int64)
    idx = rng.choice(np.arange(10_000, n), spikes, replace=False)
    y[idx] += rng.choice([-1, 1], spikes) * rng.integers(30, 200, spikes)   # isolated readout glitches
    return y, np.sort(idx)


def test_streaming_equals_batch_bit_for_bit_over_1e6_samples():
    y, _ = _turntable_counts(1_000_000, seed=3)
    kw = smoothing(window_length=257, degree_min=1, degree_max=3, degree_block_samples=32,
                   mad_block_samples=4096)
    ref_sm = AdaptiveSmoother(kw)
    ref = ref_sm.run(y)
    mixed = AdaptiveSmoother(kw)
    rng = np.random.default_rng(0)
    parts = {k: [] for k in ref}
    j = 0
    n_step = 0
    while j < y.size:
        if rng.random() < 0.3 and n_step < 30_000:              # stretches of single steps
            L = int(rng.integers(1, 3000))
            for v in y[j:j + L]:
                d, yc, m, r, s = mixed.step(v)
                for k, x in zip(('delta', 'y_clean', 'degree', 'residual', 'spike'), (d, yc, m, r, s)):
                    parts[k].append(np.atleast_1d(x))
            n_step += L
        else:
            L = int(rng.integers(1, 120_000))
            out = mixed.run(y[j:j + L])
            for k in parts:
                parts[k].append(out[k])
        j += L
    for k in ref:
        got = np.concatenate(parts[k])[:y.size].astype(ref[k].dtype)
        assert np.array_equal(got, ref[k]), k
    assert mixed.n_spikes == ref_sm.n_spikes and mixed.n_accepted == ref_sm.n_accepted


def test_moment_smoother_equals_direct_fir():
    rng = np.random.default_rng(2)
    N, n = 257, 50_000
    y = np.floor(0.7 * np.arange(n) + rng.random(n)).astype(np.int64)
    sm = AdaptiveSmoother(smoothing(window_length=N, degree_min=2, degree_max=2))
    r = sm.run(y)
    w = fir_weights(N, 2, N - 1)
    direct = np.convolve((y - y[0]).astype(float), w[::-1], mode='valid') + y[0]
    assert np.max(np.abs((r['y_clean'] + r['delta'])[N - 1:] - direct)) < 1e-8    # counts
    assert np.all(r['delta'][:N - 1] == 0.0)                                     # warm-up: raw


def test_spikes_detected_replaced_and_integral_bounded():
    n = 1_000_000
    y, idx = _turntable_counts(n, seed=5, spikes=40)
    sm = AdaptiveSmoother(smoothing(window_length=257, degree_min=1, degree_max=3))
    r = sm.run(y)
    found = np.flatnonzero(r['spike'])
    assert set(idx.tolist()) <= set(found.tolist())               # every glitch replaced
    assert len(found) - len(idx) <= 10                            # few false replacements (turn onsets)
    # output angle vs the glitch-free input: bounded, not accumulating, through degree switches
    y_true = y.copy()
    y_true[idx] = r['y_clean'][idx]                               # compare off the glitches
    err = (r['y_clean'] + r['delta']) - y.astype(float)
    err[idx] = 0.0
    assert np.max(np.abs(err)) < 10                                # counts, through turns and degree switches
    assert abs(err[-1]) < 3.0                                     # static at the end: ~quantization
    assert len(np.unique(r['degree'][300:])) >= 2                 # the degree did switch


def test_degree_follows_motion():
    y, _ = _turntable_counts(600_000, seed=7, spikes=0)
    sm = AdaptiveSmoother(smoothing(window_length=257, degree_min=1, degree_max=3))
    deg = sm.run(y)['degree']
    static = deg[50_000:140_000]
    turning = deg[int(451.0e3):int(453.0e3)]
    assert np.mean(static == 1) > 0.8                             # low degree at rest (noise gain)
    assert np.mean(turning >= 2) > 0.8                            # higher degree under rotation


@pytest.mark.parametrize('seed', [21, 22])
def test_degree_switch_keeps_output_angle_continuous(seed):
    # dithered static counts: the degree switches now and then; at a switch the smoothed angle moves
    # no more than at any other sample (the old fit minus the new one is blended out over ~N samples;
    # without the blend the step there is ~0.2 counts against ~0.04 elsewhere)
    rng = np.random.default_rng(seed)
    n = 120_000
    y = np.floor(3.85e-3 * np.arange(n) + rng.random(n)).astype(np.int64)
    r = AdaptiveSmoother(smoothing(window_length=257, degree_min=1, degree_max=3,
                                   slow_pulses_per_window=0)).run(y)
    step = np.abs(np.diff(r['y_clean'] + r['delta']))
    switch = np.flatnonzero(np.diff(r['degree'].astype(int)))
    assert switch.size >= 10
    other = np.ones(step.size, bool)
    other[switch] = False
    other[:300] = False                                           # warm-up
    assert step[switch].max() <= 1.25 * step[other].max()
    # the blend offset decays: the output stays within the raw quantization of the input
    err = (r['y_clean'] + r['delta'] - y)[300:]
    assert np.max(np.abs(err)) < 1.5                              # counts


@pytest.mark.parametrize('readout', ['plain', 'dithered'])
def test_slow_staircase_is_smoothed_without_ringing(readout):
    # one pulse per ~260 samples (the static z gyro: 12.7 arcsec/s at 3.3 arcsec a pulse, a 257-sample
    # window): the window-end fit of degree >= 1 rings at each step (overshoot up to ~0.6 counts, the
    # +/-2 arcsec of Fig. 4 on a plain counter); the moving average of the slow mode does not.
    # Error against the true angle, its constant lag (rate x (N - 1) / 2) removed.
    rng = np.random.default_rng(31)
    n = 200_000
    theta = 3.85e-3 * np.arange(n) + np.cumsum(2.6e-4 * rng.standard_normal(n))   # counts; ARW
    u = 0.5 if readout == 'plain' else rng.random(n)
    y = np.floor(theta + u).astype(np.int64)
    err = {}
    for k in (0, 4):
        r = AdaptiveSmoother(smoothing(slow_pulses_per_window=k)).run(y)
        e = (r['y_clean'] + r['delta'] - theta)[1000:]
        err[k] = np.abs(e - np.median(e)).max()
    raw = np.abs((y - theta)[1000:] - np.median((y - theta)[1000:])).max()
    assert err[4] < 0.3 and err[4] < 0.5 * raw                    # counts
    if readout == 'plain':
        assert err[0] > 0.5                                        # the ringing it removes


def test_slow_output_leaves_when_the_rate_rises():
    # 60 s at ~Earth rate on z (slow: moving average), then a turn at 0.2 counts/sample (51 pulses a
    # window): from the first sample the window spans 8 pulses the output fit is the adaptive degree's
    # again, and the only difference left is the switch offset, decaying by exp(-1/N) per sample
    rng = np.random.default_rng(32)
    n0, n1, N = 60_000, 40_000, 257
    rate = np.concatenate((np.full(n0, 3.85e-3), np.full(n1, 0.2)))
    y = np.floor(np.cumsum(rate) + rng.random(n0 + n1)).astype(np.int64)
    out = {}
    for k in (0, 4):
        r = AdaptiveSmoother(smoothing(slow_pulses_per_window=k)).run(y)
        out[k] = r['y_clean'] + r['delta']
        deg = r['degree']
    assert np.array_equal(deg, AdaptiveSmoother(smoothing(slow_pulses_per_window=0)).run(y)['degree'])
    d = np.abs(out[4] - out[0])
    assert d[20_000:n0].min() > 0.0                          # at rest the output differs (slow)
    after = n0 + 60 + 20 * N                                 # 8 pulses reached, then 20 windows
    assert d[after:].max() < 1e-6 * max(1.0, d[n0 - 1000:n0].max())    # counts


def test_bad_arguments():
    # the smoother's own checks, below the parameter table's
    with pytest.raises(ValueError):
        AdaptiveSmoother(dataclasses.replace(smoothing(window_length=5, degree_min=2, degree_max=4),
                                             degree_max=5))
    with pytest.raises(ValueError):
        AdaptiveSmoother(dataclasses.replace(smoothing(window_length=101, degree_block_samples=32),
                                             mad_block_samples=100))


_KW = [dict(window_length=257, degree_min=1, degree_max=3),
       dict(window_length=101, degree_min=0, degree_max=4, degree_block_samples=16, mad_block_samples=1024,
            spike_max_run=1)]


@pytest.mark.skipif(not jit.HAVE_NUMBA, reason='numba not available: the numpy reference is in use')
@pytest.mark.parametrize('kw', _KW)
def test_compiled_kernel_equals_numpy_reference_bit_for_bit(kw):
    # glitch bursts longer than spike_max_run exercise the accepted-discordant branch, a reset the
    # warm-up, and the degree switches the block logic
    y, idx = _turntable_counts(400_000, seed=11, spikes=60)
    y[200_000:200_006] += 500
    ref, ker = AdaptiveSmootherNumpy(smoothing(**kw)), AdaptiveSmootherKernel(smoothing(**kw))
    for a, b in ((0, 150_000), (150_000, 150_007), (150_007, 400_000)):
        if a == 150_007:
            ref.reset(), ker.reset()
        r1, r2 = ref.run(y[a:b]), ker.run(y[a:b])
        for k in r1:
            assert np.array_equal(r1[k], r2[k].astype(r1[k].dtype)), k
    assert (ker.n_spikes, ker.n_accepted, ker.m_sel, ker.thr, ker.E) == \
        (ref.n_spikes, ref.n_accepted, ref.m_sel, ref.thr, ref.E)
    assert ker.n_spikes >= 60 and ker.n_accepted >= 1
    assert ker.step(int(y[-1]) + 1) == ref.step(int(y[-1]) + 1)


@pytest.mark.skipif(not jit.HAVE_NUMBA, reason='numba not available: the numpy reference is in use')
def test_compiled_median_equals_partition_median():
    """The histogram + selection median of the MAD buffer gives exactly the np.partition formula
    it replaced (odd and even lengths, ties, all-equal, values over 600 decades, negatives)."""
    rng = np.random.default_rng(11)
    for L in (1, 2, 3, 4, 7, 8, 64, 4095, 4096):
        for kind in range(6):
            if kind == 0:
                a = np.abs(rng.standard_normal(L))
            elif kind == 1:
                a = np.zeros(L)
            elif kind == 2:
                a = rng.integers(0, 3, L).astype(float)          # heavy ties
            elif kind == 3:
                a = np.sort(rng.random(L))[::-1].copy()
            elif kind == 4:
                a = np.abs(rng.standard_normal(L)) * 10.0 ** rng.integers(-300, 300, L)
            else:
                a = rng.standard_normal(L)                       # negatives: the np.partition path
            h = L // 2
            s = np.partition(a, h)
            ref = s[h] if L % 2 else (np.max(s[:h]) + s[h]) / 2.0
            b = a.copy()
            assert _gk._median_of(a) == ref, (L, kind)
            assert np.array_equal(a, b)                          # the buffer is left untouched


@pytest.mark.parametrize('kw', _KW)
def test_warm_up_after_a_gap_rejects_glitches_kernel_equals_reference(kw):
    # reset(keep_scale=True) (a gap) keeps the spike threshold: glitches in the N samples of the
    # warm-up are replaced by the median of the recent increments from the 5th sample on (odd and even
    # median lengths, a burst of 3 for the run limit); the compiled kernel equals the numpy reference
    # bit for bit, in one-sample steps and in arrays; a plain reset() is still blind (no scale)
    y, _ = _turntable_counts(40_000, seed=13, spikes=0)
    y_glitch = y.copy()
    restarts = (12_000, 20_000, 30_000)
    offs = np.array([2, 5, 8, 11, 14, 30, 60, 61, 62, 90])       # samples after the restart (2: blind)
    rng = np.random.default_rng(17)
    idx = np.concatenate([r + offs for r in restarts])
    y_glitch[idx] += rng.choice([-1, 1], idx.size) * rng.integers(40, 300, idx.size)
    classes = [AdaptiveSmootherNumpy] + ([AdaptiveSmootherKernel] if jit.HAVE_NUMBA else [])
    res = []
    for cls in classes:
        for feed in ('run', 'step'):
            sm = cls(smoothing(**kw))
            parts = []
            for a, b in zip((0,) + restarts, restarts + (y.size,)):
                if a:
                    sm.reset(keep_scale=a != restarts[-1])           # the last restart: plain reset
                if feed == 'run' or a == 0:
                    parts.append(sm.run(y_glitch[a:b]))
                else:
                    st = [sm.step(int(v)) for v in y_glitch[a:b]]
                    parts.append({k: np.array([s[i] for s in st])
                                  for i, k in enumerate(('delta', 'y_clean', 'degree', 'residual', 'spike'))})
            out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
            res.append((out, sm.n_spikes, sm.n_accepted, sm.thr, sm.E))
    for out, *rest in res[1:]:
        for k in out:
            assert np.array_equal(out[k].astype(res[0][0][k].dtype), res[0][0][k]), k
        assert tuple(rest) == tuple(res[0][1:])
    out = res[0][0]
    kept = np.concatenate([r + offs[1:] for r in restarts[:2]])      # testable: from the 5th sample
    if kw.get('spike_max_run', 3) >= 3:
        assert out['spike'][kept].all()
    else:                                            # run limit 1: inside the burst only the first
        assert out['spike'][kept[~np.isin(kept % 1000, (61, 62))]].all()
    assert not out['spike'][restarts[-1] + offs].any()               # plain reset: no scale yet
    if kw.get('spike_max_run', 3) < 3:
        return                   # the accepted burst is smoothed into the output (by design)
    # off the glitches, the output angle stays within the quantization of the glitch-free input
    err = (out['y_clean'] + out['delta']) - y.astype(float)
    off = np.ones(y.size, bool)
    off[idx] = False                                 # incl. the untested glitch at sample 2
    off[restarts[-1]:] = False
    assert np.max(np.abs(err[off])) < 4.0                            # counts
