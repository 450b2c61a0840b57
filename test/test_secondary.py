"""SecondaryProcessor on simulated vehicle data: accuracy against truth, streaming == batch, damping
modes, robustness to bad input, and the integrated (tight) feedback exchange."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from limu_damping.core.common import earth
from limu_damping.core.secondary.processor import SecondaryProcessor
from limu_damping.core.sim.simulator import simulate_all
from limu_damping.params.secondary import secondary_config
from limu_damping.params.simulator import simulator_config

DURATION = 420.0
OUTAGE = (300.0, 60.0)
N_SHORT = 240_000          # 240 s: 180 s of navigation after the 60 s alignment


@pytest.fixture(scope='module')
def sim():
    cfg = simulator_config({'scenario': 'vehicle', 'duration_s': DURATION, 'seed': 3,
                            'gps_outage_windows_s': [OUTAGE[0], OUTAGE[1], 0.0, 0.0]})
    return simulate_all(cfg)


@pytest.fixture(scope='module')
def ref_short(sim):
    """Default (full reset, loose) run over the first N_SHORT samples."""
    return _run(sim, _cfg(sim), N_SHORT)


def _cfg(sim, **over):
    lla0 = sim.truth.lla[0]
    base = {'initial_lat_deg': float(np.degrees(lla0[0])), 'initial_lon_deg': float(np.degrees(lla0[1])),
            'initial_alt_m': float(lla0[2])}
    base.update(over)
    return secondary_config(base)


def _run(sim, cfg, n=None):
    sec = SecondaryProcessor(cfg, record=True)
    g = sim.gps
    sec.add_gps_fix(g.t_ns, g.lla, g.sigma_pos_enu, g.status)
    sec.add_gps_vel(g.t_ns, g.vel_n, g.sigma_vel)
    n = n or sim.imu.t_ns.size
    sec.add_imu(sim.imu.t_ns[:n], sim.imu.dtheta_b[:n], sim.imu.dv_b[:n])
    return sec


def _errors(sim, out):
    tr = sim.truth
    idx = np.searchsorted(tr.t_ns, out.t_ns)
    keep = (idx < tr.t_ns.size)
    keep[keep] &= tr.t_ns[idx[keep]] == out.t_ns[keep]
    idx = idx[keep]
    lla0 = tr.lla[0]
    dpos = earth.lla_to_enu(out.lla[keep], lla0) - earth.lla_to_enu(tr.lla[idx], lla0)
    dvel = out.vel_n[keep] - tr.vel_n[idx]
    datt = (Rotation.from_quat(out.quat_nb[keep]) * Rotation.from_quat(tr.quat_nb[idx]).inv()).as_rotvec()
    return out.t_ns[keep] * 1e-9, dpos, dvel, datt, out.sigma[keep]


def _rms(a, axis=0):
    return np.sqrt(np.mean(np.square(a), axis=axis))


@pytest.mark.slow
def test_vehicle_accuracy_against_truth(sim):
    """Huber filter, full reset: measured here horizontal RMS ~1.4 m (GPS 2.5 m with GM noise),
    velocity ~0.02 m/s, heading ~0.1 deg after convergence; 60 s outage drift a few metres."""
    sec = _run(sim, _cfg(sim))
    t, dpos, dvel, datt, sig = _errors(sim, sec.outputs())
    assert np.all(np.isfinite(dpos)) and t[0] == pytest.approx(60.0, abs=0.2)   # after alignment
    with_gps = (t > 180.0) & ((t < OUTAGE[0]) | (t > OUTAGE[0] + OUTAGE[1] + 20.0))
    assert _rms(np.linalg.norm(dpos[with_gps, :2], axis=1)) < 3.0
    assert _rms(dvel[with_gps]).max() < 0.1
    assert np.degrees(_rms(datt[with_gps])).max() < 0.5
    outage = (t >= OUTAGE[0]) & (t <= OUTAGE[0] + OUTAGE[1])
    assert np.linalg.norm(dpos[outage, :2], axis=1).max() < 15.0
    # the filter's sigmas are honest: horizontal position errors mostly inside 3 sigma
    inside = np.abs(dpos[with_gps, :2]) < 3 * sig[with_gps, :2]
    assert inside.mean() > 0.95
    d = sec.diagnostics()
    assert d['alignment']['state'] == 'aligned' and d['alignment']['stationary']
    assert d['filter_counts']['pos_updates'] > 250
    lam_t, lam = sec.lambda_trace()
    assert lam_t.size == d['counts']['epochs'] and np.all(lam == 0.0)
    ep = sec.epoch_solutions()
    assert ep['t_ns'].size == lam_t.size and ep['P'].shape == (lam_t.size, 15, 15)
    assert np.all(np.linalg.eigvalsh(ep['P']) > 0)


def _stream_and_batch(sim, cfg, keep):
    """The same samples (``keep``: indices into the simulated IMU) fed once as whole arrays and once
    in random chunks (with a stretch of one-sample calls), GPS arriving before the IMU passes it."""
    g = sim.gps
    t_all, th_all, dv_all = sim.imu.t_ns[keep], sim.imu.dtheta_b[keep], sim.imu.dv_b[keep]
    batch = SecondaryProcessor(cfg)
    batch.add_gps_fix(g.t_ns, g.lla, g.sigma_pos_enu, g.status)
    batch.add_gps_vel(g.t_ns, g.vel_n, g.sigma_vel)
    batch.add_imu(t_all, th_all, dv_all)
    sec = SecondaryProcessor(cfg)
    rng = np.random.default_rng(0)
    n = t_all.size
    i, k_gps = 0, 0
    while i < n:
        size = 1 if 100_000 <= i < 101_500 else int(rng.integers(1, 3000))
        j = min(i + size, n)
        # a live receiver's fix arrives before the IMU samples that pass its stamp
        k_end = int(np.searchsorted(g.t_ns, t_all[j - 1], side='right'))
        if k_end > k_gps:
            sec.add_gps_fix(g.t_ns[k_gps:k_end], g.lla[k_gps:k_end], g.sigma_pos_enu[k_gps:k_end],
                            g.status[k_gps:k_end])
            sec.add_gps_vel(g.t_ns[k_gps:k_end], g.vel_n[k_gps:k_end], g.sigma_vel[k_gps:k_end])
            k_gps = k_end
        sec.add_imu(t_all[i:j], th_all[i:j], dv_all[i:j])
        i = j
    return sec, batch


def _assert_identical(stream, batch):
    assert np.array_equal(stream.t_ns, batch.t_ns)
    for name in ('lla', 'vel_n', 'quat_nb', 'sigma', 'gyro_bias_b', 'accel_bias_b'):
        assert np.array_equal(getattr(stream, name), getattr(batch, name)), name


def test_streaming_equals_batch(sim):
    # bit for bit: every sum that spans calls runs in sample order (core.accumulate); a rounding
    # difference would grow through the robust filter's decisions over an hour (the 1 h soak:
    # 4 cm / 0.19 m/s live vs offline before)
    sec, batch = _stream_and_batch(sim, _cfg(sim), np.arange(150_000))
    _assert_identical(sec.outputs(), batch.outputs())


def test_streaming_equals_batch_across_imu_gaps(sim):
    """A 60 ms and a 1 s IMU gap in motion: the covariance widening for the unseen motion happens at
    the gap sample whatever the chunking (applied from the start of a batch's segment instead, the
    recorded sigmas before the gap would differ for up to an epoch)."""
    keep = np.r_[0:100_030, 100_090:125_000, 126_000:150_000]
    sec, batch = _stream_and_batch(sim, _cfg(sim), keep)
    assert batch.counts['gaps_widened'] == 2 and sec.counts['gaps_widened'] == 2
    _assert_identical(sec.outputs(), batch.outputs())


@pytest.mark.slow
@pytest.mark.parametrize('mode', ['open_loop', 'partial', 'adaptive'])
def test_damping_modes_navigate(sim, ref_short, mode):
    """Every mode gives a usable solution of the same quality on this (nearly linear) run."""
    ref = _errors(sim, ref_short.outputs(clear=False))
    sec = _run(sim, _cfg(sim, damping_mode=mode), N_SHORT)
    t, dpos, dvel, datt, _ = _errors(sim, sec.outputs())
    late = t > 200.0
    h_ref = _rms(np.linalg.norm(ref[1][ref[0] > 200.0, :2], axis=1))
    h = _rms(np.linalg.norm(dpos[late, :2], axis=1))
    assert h < 1.5 * h_ref + 0.5
    assert np.all(np.isfinite(dvel)) and np.all(np.isfinite(datt))
    lam_t, lam = sec.lambda_trace()
    assert lam.shape == (lam_t.size, sec.n_nav) and sec.n_nav == 21     # scale factors by default
    if mode == 'open_loop':
        assert np.all(lam == 1.0)
        # nothing fed back: the SINS's own biases stay at zero, the estimate lives in x
        assert np.all(sec.b_g == 0.0) and np.abs(sec.kf.x[12:15]).max() > 0.0
    if mode == 'adaptive':
        assert lam.min() >= 0.0 and lam.max() <= 0.99 + 1e-12


def test_bad_input_is_survived_and_counted(sim):
    n = 200_000
    imu, g = sim.imu, sim.gps
    t, th, dv = imu.t_ns[:n].copy(), imu.dtheta_b[:n].copy(), imu.dv_b[:n].copy()
    th[120_000] = np.nan                                      # NaN sample
    t[130_001] = t[130_000]                                   # duplicated stamp
    keep = np.ones(n, bool)
    keep[140_000:140_200] = False                             # 0.2 s IMU gap
    t, th, dv = t[keep], th[keep], dv[keep]
    m = g.t_ns < t[-1]
    lla, sig, status = g.lla[m].copy(), g.sigma_pos_enu[m].copy(), g.status[m].copy()
    lla[100] = np.nan                                         # NaN fix
    status[101] = -1                                          # NO_FIX
    jump = lla[150].copy()
    lla_jump = earth.enu_to_lla(earth.lla_to_enu(jump, jump) + [100.0, 0, 0], jump)
    lla[150] = lla_jump                                       # a 100 m jump
    sec = SecondaryProcessor(_cfg(sim))
    sec.add_gps_fix(g.t_ns[m], lla, sig, status)
    sec.add_gps_vel(g.t_ns[m], g.vel_n[m], g.sigma_vel[m])
    sec.add_imu(t, th, dv)
    out = sec.outputs()
    assert np.all(np.isfinite(out.lla)) and np.all(np.isfinite(out.quat_nb))
    c = sec.diagnostics()
    assert c['counts']['imu_nonfinite'] == 1 and c['counts']['imu_dropped_bad_dt'] == 1
    assert c['counts']['imu_gaps'] == 1
    assert c['filter_counts']['pos_invalid'] == 2
    assert c['filter_counts']['pos_outliers'] >= 1           # Huber: down-weighted, not rejected
    _, dpos, _, _, _ = _errors(sim, out)
    assert np.abs(dpos[:, :2]).max() < 10.0                   # the jump did not pull it away
    # a looped bag: time jumps backwards -> clean reset, then navigation again
    sec.add_imu(imu.t_ns[:70_000], imu.dtheta_b[:70_000], imu.dv_b[:70_000])
    assert sec.diagnostics()['counts']['resets'] == 1
    assert sec.alignment['state'] == 'aligned'


class _FakePrimary:
    """The primary's side of the tight exchange (what the primary node must do), with latency:
    apply the newest request from its first sample at or after t_apply, echo what was applied."""

    def __init__(self):
        self.inbox = []            # (deliver_at_sample_index, request)
        self.applied = [(0, -1, np.zeros(3), np.zeros(3))]   # (seq, t_from, gyro, accel) history

    def process(self, a, t_ns, th, dv, dt):
        echoes = []
        for item in [it for it in self.inbox if it[0] <= a]:
            self.inbox.remove(item)
            req = item[1]
            if req.seq > self.applied[-1][0]:
                t_from = max(int(req.t_apply_ns), int(t_ns[0]))
                self.applied.append((req.seq, t_from, req.gyro_drift_b, req.accel_bias_b))
                echoes.append(self.applied[-1])
        th, dv = th.copy(), dv.copy()
        for seq, t_from, g, acc in self.applied:
            m = t_ns >= t_from
            if seq:
                prev = self.applied[[e[0] for e in self.applied].index(seq) - 1]
                th[m] -= (g - prev[2]) * dt
                dv[m] -= (acc - prev[3]) * dt
        return th, dv, echoes


@pytest.mark.slow
@pytest.mark.parametrize('latency,drop', [(50, False), (600, True)])
def test_tight_coupling_applies_every_correction_once(sim, ref_short, latency, drop):
    """Tight coupling through a fake primary with latency (and a lost echo): same navigation as the
    loose run, so no correction was applied twice or lost."""
    n = N_SHORT
    loose = ref_short
    sec = SecondaryProcessor(_cfg(sim, coupling='tight', feedback_period_s=5.0))
    g, imu = sim.gps, sim.imu
    sec.add_gps_fix(g.t_ns, g.lla, g.sigma_pos_enu, g.status)
    sec.add_gps_vel(g.t_ns, g.vel_n, g.sigma_vel)
    prim = _FakePrimary()
    sec.add_primary_echo(0, 0, np.zeros(3), np.zeros(3))      # the primary's start-up echo
    lost_one = False
    block = 250
    for a in range(0, n, block):
        b = min(a + block, n)
        th, dv, echoes = prim.process(a, imu.t_ns[a:b], imu.dtheta_b[a:b], imu.dv_b[a:b], 1e-3)
        for e in echoes:
            if drop and not lost_one:
                lost_one = True                               # this echo never arrives
                continue
            sec.add_primary_echo(*e)
        sec.add_imu(imu.t_ns[a:b], th, dv)
        req = sec.feedback_request()
        if req is not None:
            prim.inbox.append((b + latency, req))
    assert prim.applied[-1][0] >= 3
    # let the held samples through (end of data: the timeout would do it live)
    ref = loose.outputs(clear=False)
    out = sec.outputs()
    m = np.searchsorted(ref.t_ns, out.t_ns)
    ok = (m < ref.t_ns.size)
    ok[ok] &= ref.t_ns[m[ok]] == out.t_ns[ok]
    assert ok.sum() > 0.9 * out.t_ns.size
    d = earth.lla_to_enu(out.lla[ok], ref.lla[m[ok]][0]) - earth.lla_to_enu(ref.lla[m[ok]], ref.lla[m[ok]][0])
    assert np.abs(d).max() < 0.05
    att = (Rotation.from_quat(out.quat_nb[ok]) * Rotation.from_quat(ref.quat_nb[m[ok]]).inv()).magnitude()
    assert att.max() < 2e-6
    # the totals agree: sensor-level + SINS compensation equals the loose run's SINS compensation
    np.testing.assert_allclose(sec.b_g + sec.kf.x[12:15], loose.b_g + loose.kf.x[12:15],
                               atol=np.radians(0.005) / 3600)
    if drop:
        assert sec.counts['feedback_timeouts'] >= 1 or sec.counts['late_echo_fixups'] >= 1


@pytest.mark.slow
def test_scale_factor_states_estimate_large_scale_factors():
    """21 states on a drive with large scale factors (accelerometers x, y: 3000, -2000 ppm; gyro z:
    1000 ppm, seen in the turns): the estimates converge to the truth within 3 sigma, the sigmas shrink
    from the prior, and navigation beats the 15-state filter. Measured: s_a = 3417 +- 659,
    -2184 +- 802 ppm, s_g,z = 934 +- 944 ppm (prior 2000); horizontal RMS 1.51 vs 1.80 m, 60 s outage
    drift 4.4 vs 6.0 m. About 15 s."""
    cfg = simulator_config({'scenario': 'vehicle', 'duration_s': DURATION, 'seed': 3,
                            'gps_outage_windows_s': [OUTAGE[0], OUTAGE[1], 0.0, 0.0],
                            'accel_scale_factor_ppm': [3000.0, -2000.0, 0.0],
                            'gyro_scale_factor_ppm': [0.0, 0.0, 1000.0]})
    sim = simulate_all(cfg)
    prior = {'initial_sigma_accel_scale_ppm': 5000.0, 'initial_sigma_gyro_scale_ppm': 2000.0}
    res = {}
    for states in (15, 21):
        sec = _run(sim, _cfg(sim, scale_factor_states=states == 21, **prior))
        t, dpos, _, _, _ = _errors(sim, sec.outputs())
        outage = (t >= OUTAGE[0]) & (t <= OUTAGE[0] + OUTAGE[1])
        with_gps = (t > 180.0) & ~outage
        res[states] = (_rms(np.linalg.norm(dpos[with_gps, :2], axis=1)),
                       np.linalg.norm(dpos[outage, :2], axis=1).max(), sec)
    sec = res[21][2]
    assert sec.n_nav == 21 and res[15][2].n_nav == 15
    ep = sec.epoch_solutions()
    assert ep['P_nav'].shape[1:] == (21, 21) and ep['scale_b'].shape[1] == 6
    est = ep['scale_b'][-1]
    sig = np.sqrt(np.diag(ep['P_nav'][-1])[15:21])
    true = np.concatenate([cfg.accel.scale_factor, cfg.gyro.scale_factor])
    for j in (0, 1, 5):                   # the observable ones (x, y accelerations; yaw rate)
        assert abs(est[j] - true[j]) < 3.0 * sig[j], (j, est, sig)
    assert sig[0] < 0.3 * 5000e-6 and sig[1] < 0.3 * 5000e-6 and sig[5] < 0.7 * 2000e-6
    assert res[21][0] < res[15][0] and res[21][1] < res[15][1]
    d = sec.diagnostics()
    assert np.allclose(d['accel_scale_b'], est[:3]) and len(d['gyro_scale_b']) == 3


def test_gyro_misalignment_noise_widens_the_attitude_sigma_in_turns(sim, ref_short):
    """The unmodelled-misalignment noise (default 20 arcsec) against none: the attitude sigma grows
    where the body turns and not at rest; the solution stays as accurate (measured: same horizontal
    RMS to 1 %)."""
    from limu_damping.params.spec import ParameterError
    out = ref_short.outputs(clear=False)
    assert ref_short.noise.gyro_misalignment_sigma == pytest.approx(np.radians(20.0 / 3600.0))
    base = _run(sim, _cfg(sim, gyro_misalignment_noise_arcsec=0.0), N_SHORT).outputs()
    assert np.array_equal(out.t_ns, base.t_ns)
    t = out.t_ns * 1e-9
    ratio = out.sigma[:, 6:9] / base.sigma[:, 6:9]
    assert np.all(ratio >= 1.0 - 1e-9)                        # only ever adds uncertainty
    assert ratio[t > 200.0].max() > 1.1                       # after the turns of the drive
    assert ratio[t < 61.0].max() < 1.0 + 1e-6                 # at rest: the Earth rate only
    h = [_rms(np.linalg.norm(_errors(sim, o)[1][:, :2], axis=1)) for o in (out, base)]
    assert h[0] < 1.1 * h[1]
    with pytest.raises(ParameterError, match='gyro_misalignment_noise_arcsec'):
        _cfg(sim, gyro_misalignment_noise_arcsec=-1.0)
