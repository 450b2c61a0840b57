"""PrimaryProcessor: chunking invariance, bad input, drift estimation against the physical limit,
angular-error reduction, rotation preservation, bypass, self-alignment, parameters."""
import numpy as np
import pytest

from limu_damping.core.common import earth
from limu_damping.core.primary import jit
from limu_damping.core.primary.attitude import bench_C_nb
from limu_damping.core.primary.classify import REJECT_REASONS, classify_block
from limu_damping.core.primary.epoch import EpochClock
from limu_damping.core.primary.processor import PrimaryProcessor
from limu_damping.params.primary import PRIMARY_SPECS, primary_config
from limu_damping.params.spec import ParameterError, config_dir, load_yaml_params

DEG_H = np.pi / 180 / 3600
ARCSEC = np.pi / 180 / 3600
LAT = np.radians(55.75)
PULSE = 3.3 * ARCSEC
ARW = 0.003 * np.pi / 180 / 60


def synthetic_imu(seed, dur_s, drift_deg_h=(0.3, -0.2, 0.4), heading=0.3, turns=(), spikes=0, rate=1000):
    """Bench IMU: Earth rate + constant drift + ARW, accumulated-angle quantization (random dither),
    VRW on the accelerometers; optional smooth 90 deg turns about body z and readout glitches.

    Returns t_ns, dtheta_b, dv_b, the true rotation angle per axis (cumulative) and the drift (rad/s).
    """
    rng = np.random.default_rng(seed)
    n = int(dur_s * rate)
    dt = 1.0 / rate
    t_ns = np.arange(1, n + 1, dtype=np.int64) * int(1e9 / rate)
    t = t_ns * 1e-9
    C = bench_C_nb(heading, 0.0, 0.0)
    w_b = C.T @ earth.omega_ie_n(LAT)
    drift = np.array(drift_deg_h) * DEG_H
    true = np.outer(t, w_b)
    for t0 in turns:                                   # turntable about body z (ignores Earth-rate change)
        u = np.clip((t - t0) / 4.0, 0.0, 1.0)
        true[:, 2] += (np.pi / 2) * (u - np.sin(2 * np.pi * u) / (2 * np.pi))
    theta = true + np.outer(t, drift) + np.cumsum(ARW * np.sqrt(dt) * rng.standard_normal((n, 3)), axis=0)
    th_q = PULSE * np.floor(theta / PULSE + rng.random((n, 3)))
    if spikes:
        idx = rng.choice(np.arange(20_000, n - 10), spikes, replace=False)
        ax = rng.integers(0, 3, spikes)
        th_q[idx, ax] += PULSE * rng.choice([-1, 1], spikes) * rng.integers(40, 300, spikes)
    dth = np.diff(np.vstack((np.zeros(3), th_q)), axis=0)
    f_b = C.T @ np.array([0.0, 0.0, earth.gravity_magnitude(LAT, 0.0)])
    dv = f_b * dt + 20e-6 * 9.80665 * np.sqrt(dt) * rng.standard_normal((n, 3))
    return t_ns, dth, dv, true, drift


def _cfg(**kw):
    base = dict(bench_heading_deg=float(np.degrees(0.3)))
    base.update(kw)
    return primary_config(base)


def _feed(proc, t, dth, dv, pattern, seed=0):
    """Feed in chunks: 'one' = one call, else random mix of single samples and chunks."""
    if pattern == 'one':
        o = proc.process(t, dth, dv)
        return o.t_ns, o.dtheta_b, o.drift_events
    rng = np.random.default_rng(seed)
    ts, ths, evs = [], [], []
    j = 0
    while j < t.size:
        L = 1 if rng.random() < 0.5 else int(rng.integers(2, 9000))
        if L == 1:
            for _ in range(int(rng.integers(1, 400))):
                if j >= t.size:
                    break
                o = proc.process(t[j:j + 1], dth[j:j + 1], dv[j:j + 1])
                ts.append(o.t_ns), ths.append(o.dtheta_b), evs.extend(o.drift_events)
                j += 1
            continue
        o = proc.process(t[j:j + L], dth[j:j + L], dv[j:j + L])
        ts.append(o.t_ns), ths.append(o.dtheta_b), evs.extend(o.drift_events)
        j += L
    return np.concatenate(ts), np.vstack(ths), evs


def _corrupt(t, dth, dv):
    """NaN/Inf rows, duplicates, a step back, zero dt, a gap and a looped-bag time jump."""
    t, dth, dv = t.copy(), dth.copy(), dv.copy()
    dth[5000, 1] = np.nan
    dv[6000, 2] = np.inf
    dth[6500, 0] = 1e30                                # finite but corrupt
    t = np.insert(t, 7000, t[6999])                    # duplicate stamp (zero dt)
    dth = np.insert(dth, 7000, dth[6999], axis=0)
    dv = np.insert(dv, 7000, dv[6999], axis=0)
    t = np.insert(t, 8000, t[7990])                    # 10 ms out of order (negative dt)
    dth = np.insert(dth, 8000, dth[7990], axis=0)
    dv = np.insert(dv, 8000, dv[7990], axis=0)
    keep = np.ones(t.size, bool)
    keep[20_000:20_300] = False                        # a 0.3 s gap
    t, dth, dv = t[keep], dth[keep], dv[keep]
    t = np.concatenate((t[:40_000], t[40_000:] - (t[40_000] - t[0])))      # looped bag: jump back
    return t, dth, dv


@pytest.fixture(scope='module')
def corrupted():
    t, dth, dv, _, _ = synthetic_imu(1, 60.0, spikes=6)
    return _corrupt(t, dth, dv)


def test_identical_numbers_for_any_chunking(corrupted):
    t, dth, dv = corrupted
    ref = _feed(PrimaryProcessor(_cfg()), t, dth, dv, 'one')
    got = _feed(PrimaryProcessor(_cfg()), t, dth, dv, 'mixed', seed=4)
    assert np.array_equal(ref[0], got[0])
    assert np.array_equal(ref[1], got[1])
    assert len(ref[2]) == len(got[2]) > 20
    for a, b in zip(ref[2], got[2]):
        assert a.t_ns == b.t_ns and np.array_equal(a.drift_b, b.drift_b) and a.stationary == b.stationary


@pytest.mark.skipif(not jit.HAVE_NUMBA, reason='numba not available: only the numpy path exists')
def test_compiled_paths_equal_numpy_reference(corrupted):
    # batch and one-sample calls through the compiled kernels == the pure-numpy/Python reference,
    # bit for bit, through bad input, a gap, a reset, spikes and an external drift request
    t, dth, dv = corrupted
    outs = []
    for compiled in (True, False):
        p = PrimaryProcessor(_cfg(), compiled=compiled)
        assert p.channels.compiled == compiled
        a = _feed(p, t[:30_000], dth[:30_000], dv[:30_000], 'mixed', seed=2)
        p.apply_external_drift([1e-6, -2e-6, 3e-7])
        b = _feed(p, t[30_000:], dth[30_000:], dv[30_000:], 'mixed', seed=3)
        outs.append((np.vstack((a[1], b[1])), [e.drift_b for e in a[2] + b[2]], p.status()))
    assert np.array_equal(outs[0][0], outs[1][0])
    assert np.array_equal(np.array(outs[0][1]), np.array(outs[1][1]))
    assert outs[0][2] == outs[1][2]


@pytest.mark.skipif(not jit.HAVE_NUMBA, reason='numba not available: only the numpy path exists')
def test_compiled_classify_equals_numpy_classify(monkeypatch):
    # the compiled one-pass check accepts exactly the inputs the numpy path keeps whole, with the
    # same gap marks; anything else is left to the numpy path (which counts the bad samples)
    t, dth, dv, _, _ = synthetic_imu(3, 2.0)
    cases = [('clean', t, dth, dv, None), ('after last', t, dth, dv, int(t[0]) - 1),
             ('gap after last', t, dth, dv, int(t[0]) - 10**9), ('stamp = last', t, dth, dv, int(t[0]))]
    tg = t.copy()
    tg[700:] += 5 * 10**7
    cases.append(('gap inside', tg, dth, dv, None))
    for name, i, j, val in (('nan', 5, 1, np.nan), ('inf', 9, 2, np.inf), ('range', 3, 0, 11.0)):
        bad = dth.copy()
        bad[i, j] = val
        cases.append((name + ' dth', t, bad, dv, None))
        bad = dv.copy()
        bad[i, j] = val * 100
        cases.append((name + ' dv', t, dth, bad, None))
    for name, k, step in (('duplicate', 40, 0), ('back', 40, -10**6), ('back far', 40, -10**10)):
        tb = t.copy()
        tb[k] = tb[k - 1] + step
        cases.append((name, tb, dth, dv, None))
    accepted = 0
    for name, tc, a, b, t_last in cases:
        got = []
        for compiled in (True, False):
            monkeypatch.setattr(jit, 'HAVE_NUMBA', compiled)
            counts = dict.fromkeys(REJECT_REASONS, 0)
            keep, kind = classify_block(tc, a, b, t_last, 2_500_000, 10**9, counts)
            if keep is None:                           # None: every sample accepted
                keep = np.ones(tc.size, dtype=bool)
            got.append((keep.tolist(), kind.tolist(), counts))
        assert got[0] == got[1], name
        accepted += all(got[0][0])
    # all kept: clean, after last, both gap cases, and the far jump back (a reset keeps its sample)
    assert accepted == 5


@pytest.mark.skipif(not jit.HAVE_NUMBA, reason='numba not available: only the numpy path exists')
def test_compiled_paths_equal_numpy_reference_through_bypass_switches():
    # smoothing switched off and on at run time, in one-sample calls and blocks: the compiled bank
    # (which takes the Python step while bypassed) equals the reference bit for bit
    t, dth, dv, _, _ = synthetic_imu(12, 26.0, spikes=3)
    outs = []
    for compiled in (True, False):
        p = PrimaryProcessor(_cfg(), compiled=compiled)
        parts = []
        for j, (a, b) in enumerate(((0, 3000), (3000, 3005), (3005, 9000), (9000, 9004), (9004, 26_000))):
            p.set_bypass(j in (1, 2))
            o = _feed(p, t[a:b], dth[a:b], dv[a:b], 'mixed', seed=j)
            parts.append((o[1], [e.drift_b for e in o[2]]))
        outs.append((np.vstack([x[0] for x in parts]), [d for x in parts for d in x[1]], p.status()))
    assert np.array_equal(outs[0][0], outs[1][0])
    assert np.array_equal(np.array(outs[0][1]), np.array(outs[1][1])) and len(outs[0][1]) >= 12
    assert outs[0][2] == outs[1][2]


def test_channel_kernels_record_the_sources_compiled_into_them():
    # numba checks a cached function against its own source file only, and the channel loops have
    # the smoother loop and the sum layout compiled into them: the digest they record must be the
    # current one, so that an edit of those sources is also an edit of channel_kernels.py (which
    # renews their cache)
    from limu_damping.core.primary import channel_kernels as ck
    assert ck.dependencies_digest() == ck.DEPENDENCIES_SHA256, (
        'gram/kernels.py or epoch_sums.py changed: set DEPENDENCIES_SHA256 in channel_kernels.py to '
        f'{ck.dependencies_digest()!r}')


def test_bad_input_counted_and_never_nan(corrupted):
    t, dth, dv = corrupted
    proc = PrimaryProcessor(_cfg())
    o = proc.process(t, dth, dv)
    st = proc.status()
    assert st['rejected'] == {'nonfinite': 2, 'out_of_range': 1, 'duplicate': 1, 'out_of_order': 1}
    assert st['gaps'] == 1 and st['resets'] == 1
    assert o.n_rejected == 5 and o.t_ns.size == t.size - 5
    assert np.all(np.isfinite(o.dtheta_b)) and np.all(np.isfinite(o.dv_b))
    assert np.all(np.diff(o.t_ns[:39_990]) > 0)
    assert sum(st['spikes']) >= 5                                 # glitches found before and after the reset
    # dv is passed through unchanged
    ok = np.isfinite(dth).all(1) & np.isfinite(dv).all(1) & (np.abs(dth) < 1).all(1)
    assert np.array_equal(o.dv_b[:100], dv[ok][:100])


def test_static_drift_estimate_near_limit_and_angle_error_reduced():
    errs, ratios = [], []
    for seed in range(3):
        drift_deg_h = (0.1 + 0.2 * seed, -0.3, 0.5 - 0.2 * seed)
        t, dth, dv, true, drift = synthetic_imu(10 + seed, 600.0, drift_deg_h)
        proc = PrimaryProcessor(_cfg())
        o = proc.process(t, dth, dv)
        ev = o.drift_events[-1]
        assert ev.stationary and ev.updated
        errs.extend((ev.drift_b - drift) / (ARW / np.sqrt(600.0)))
        raw_err = np.abs(dth.sum(0) - true[-1])
        cor_err = np.abs(o.dtheta_b.sum(0) - true[-1])
        ratios.extend(raw_err / cor_err)
        sig = ev.sigma_b / (ARW / np.sqrt(600.0))
        assert np.all((sig > 0.9) & (sig < 1.35))               # reported sigma close to the limit
    # 9 draws of (error / sigma_opt): RMS inside [0.4, 1.8] has > 99 % probability for a filter at
    # the limit, and would fail for one 2x worse
    rms = np.sqrt(np.mean(np.square(errs)))
    assert 0.4 < rms < 1.8
    assert min(ratios) > 10.0                                   # the paper's order of magnitude


def test_rotation_preserved_through_turns_spikes_and_degree_switches():
    t, dth, dv, true, drift = synthetic_imu(3, 120.0, turns=(30.0, 60.0, 61.5), spikes=8)
    proc = PrimaryProcessor(_cfg(K_omega=0.0))
    o = proc.process(t, dth, dv)
    # the same seed without glitches: identical draws up to the glitches, i.e. the glitch-free readout
    clean = np.cumsum(synthetic_imu(3, 120.0, turns=(30.0, 60.0, 61.5), spikes=0)[1], 0)
    d = np.cumsum(o.dtheta_b, 0) - clean
    assert np.max(np.abs(d)) < 10 * PULSE                       # bounded by the smoothing error ...
    assert np.max(np.abs(d[-1])) < 3 * PULSE                    # ... and not accumulating
    assert sum(proc.status()['spikes']) >= 8                    # every glitch replaced
    assert sum(proc.status()['discordant_accepted']) == 0
    # the smoothed angle follows the turns (degree adaptation): error against the truth + drift
    err_turn = np.cumsum(o.dtheta_b[:, 2]) - true[:, 2] - drift[2] * t * 1e-9
    assert np.max(np.abs(err_turn[29_000:70_000])) < 10 * PULSE
    assert np.all(np.isfinite(o.dtheta_b))


def test_bypass_outputs_raw_minus_compensation():
    t, dth, dv, _, _ = synthetic_imu(5, 20.0)
    p = PrimaryProcessor(_cfg(smoothing_bypass=True, K_omega=0.0))
    o = p.process(t, dth, dv)
    assert np.array_equal(o.dtheta_b, dth)
    # switched at run time, in both directions: the output angle stays within a few pulses of the raw
    p = PrimaryProcessor(_cfg(K_omega=0.0))
    outs = []
    for j, (a, b) in enumerate(((0, 5000), (5000, 9000), (9000, 9003), (9003, 20_000))):
        p.set_bypass(j % 2 == 1)
        outs.append(p.process(t[a:b], dth[a:b], dv[a:b]).dtheta_b)
    d = np.cumsum(np.vstack(outs), 0) - np.cumsum(dth, 0)
    assert np.max(np.abs(d)) < 5 * PULSE and np.all(np.isfinite(d))


@pytest.mark.parametrize('slow_pulses', [0, 4])
def test_smoothing_variance_matches_output_scatter(slow_pulses):
    # at rest the slow-staircase output (4) is the moving average, whose increments scatter less
    t, dth, dv, _, _ = synthetic_imu(6, 60.0, drift_deg_h=(0, 0, 0))
    p = PrimaryProcessor(_cfg(K_omega=0.0, degree_min=1, degree_max=1, slow_pulses_per_window=slow_pulses))
    o = p.process(t, dth, dv)
    x = o.dtheta_b[5000:]
    emp = np.var(x - x.mean(0), axis=0)
    pred = p.smoothing_variance()
    assert np.all(pred / emp > 0.6) and np.all(pred / emp < 1.6)
    raw = np.var(dth[5000:], axis=0)
    assert np.all(emp < raw / 20)                                 # quantization noise strongly reduced


def test_self_alignment_vertical_drift():
    t, dth, dv, true, drift = synthetic_imu(8, 400.0)
    p = PrimaryProcessor(_cfg(attitude_source='self_alignment', alignment_s=60.0))
    o = p.process(t, dth, dv)
    ev = o.drift_events[-1]
    assert p.status()['attitude_known']
    # the vertical axis is observable: Omega_z = Omega sin(lat) needs only levelling
    assert abs(ev.drift_b[2] - drift[2]) < 4 * ev.sigma_b[2]
    # horizontal drift is absorbed into the gyrocompass heading (documented limitation)
    assert np.all(np.isfinite(ev.drift_b))


def test_stationarity_detected_not_assumed():
    t, dth, dv, _, _ = synthetic_imu(9, 120.0, turns=(40.0,))
    p = PrimaryProcessor(_cfg())
    evs = p.process(t, dth, dv).drift_events
    flags = np.array([e.stationary for e in evs])
    times = np.array([e.t_ns for e in evs]) * 1e-9
    assert not flags[(times > 40.5) & (times < 44.5)].any()
    assert flags[(times < 39) | (times > 47)].all()


def test_parameters_yaml_and_validation():
    path = config_dir() / 'primary.yaml'
    from limu_damping.params.input_health import IMU_HEALTH_SPECS
    from limu_damping.params.lifetime import LIFETIME_SPECS
    from limu_damping.params.profiles import SENSOR_PROFILE_SPEC
    vals = load_yaml_params(path, 'primary_processing')
    node_table = [SENSOR_PROFILE_SPEC, *PRIMARY_SPECS, *IMU_HEALTH_SPECS, *LIFETIME_SPECS]
    assert set(vals) == {s.name for s in node_table}             # every parameter, nothing else
    primary = {s.name for s in PRIMARY_SPECS}
    cfg = primary_config({k: v for k, v in vals.items() if k in primary})
    assert cfg.smoothing.angle_quantum_rad == pytest.approx(3.3 * ARCSEC)
    with pytest.raises(ParameterError):
        primary_config({'degree_min': 3, 'degree_max': 2})
    with pytest.raises(ParameterError):
        primary_config({'K_omega': 1.5})


def test_on_simulator_static_scenario():
    from limu_damping.core.sim.simulator import simulate_all
    from limu_damping.params.simulator import simulator_config
    run = simulate_all(simulator_config({'scenario': 'static', 'duration_s': 300.0, 'seed': 2}))
    imu, truth = run.imu, run.truth
    proc = PrimaryProcessor(primary_config())               # defaults match the simulator's bench
    o = proc.process(imu.t_ns, imu.dtheta_b, imu.dv_b)
    ev = o.drift_events[-1]
    assert ev.stationary and ev.updated
    err = ev.drift_b - truth.gyro_drift_b[-1]
    assert np.all(np.abs(err) < 4.0 * ev.sigma_b)
    raw = np.abs(imu.dtheta_b.sum(0) - truth.angle_b[-1])
    cor = np.abs(o.dtheta_b.sum(0) - truth.angle_b[-1])
    assert np.all(raw / cor > 10.0)


def test_epoch_segments_vectorised_equal_the_boundary_loop():
    # one searchsorted over the epoch grid == the boundary-by-boundary rule, for irregular strictly
    # increasing stamps, boundaries before/inside/after the run, long intervals skipping boundaries
    clock = EpochClock(2.0, 1_000_000)
    rng = np.random.default_rng(3)
    n_multi = 0
    for _ in range(2000):
        n = int(rng.integers(1, 400))
        steps = rng.choice([1, 2, 5, 999, 1000, 1001, 3000, 7000], size=n,
                           p=[.05, .05, .05, .25, .3, .2, .05, .05])
        t = np.cumsum(steps).astype(np.int64) + int(rng.integers(0, 10000))
        clock.epoch_ns = int(rng.choice([1000, 2000, 2001, 50000]))
        clock.next_epoch = int(t[0]) + int(rng.integers(-5000, 20000))
        segs = clock.segments(t)
        assert segs == clock.segments_loop(t)
        n_multi += len(segs) > 2
    assert n_multi > 500


def test_spike_burst_right_after_a_gap_rejected():
    # a 1 s gap at 6 s (the spike threshold is known by then), then a burst of 10 readout glitches
    # (40-300 pulses on the accumulated angle, random axes) 50-500 ms after it, inside the windows'
    # warm-up: the spikes are replaced and the corrected angle stays within 3 pulses of the
    # glitch-free run (without the kept scale it was off by the glitch, up to 300 pulses); the
    # compiled and the numpy reference paths, batch and one-sample calls, give the same numbers
    t, dth, dv, _, _ = synthetic_imu(21, 9.0)
    keep = np.ones(t.size, bool)
    keep[6000:7000] = False
    rng = np.random.default_rng(8)
    k = 7000 + np.sort(rng.choice(np.arange(50, 500), 10, replace=False))
    g = PULSE * rng.choice([-1, 1], 10) * rng.integers(40, 300, 10)
    ax = rng.integers(0, 3, 10)
    spiky = dth.copy()
    spiky[k, ax] += g                                  # the accumulated angle glitches at sample k
    spiky[k + 1, ax] -= g
    t, dth, spiky, dv = t[keep], dth[keep], spiky[keep], dv[keep]

    clean = PrimaryProcessor(_cfg()).process(t, dth, dv).dtheta_b
    runs = []
    for compiled in (True, False) if jit.HAVE_NUMBA else (False,):
        for pattern in ('one', 'mixed'):
            p = PrimaryProcessor(_cfg(), compiled=compiled)
            runs.append((_feed(p, t, spiky, dv, pattern, seed=1)[1], p.status()))
    for out, st in runs[1:]:
        assert np.array_equal(out, runs[0][0]) and st == runs[0][1]
    out, st = runs[0]
    assert st['gaps'] == 1 and sum(st['spikes']) >= 10
    err = np.abs(np.cumsum(out - clean, axis=0)).max() / PULSE
    assert err < 3.0, err
